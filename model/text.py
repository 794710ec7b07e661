"""Text front end: normalisation (numbers to words), phrase splitting and the tokenizer.

Numbers are spelled out because every numeral is signed separately (spec, "Semantic
encoder"): Chinese "2023" -> "二零二三", "5月" -> "五月"; German "12" -> "zwölf";
English "12" -> "twelve". German and English are lower-cased; punctuation is kept (it is
where `split_phrases` cuts). `normalize_text` is idempotent.

The `Tokenizer` is JSON-safe (`to_dict`/`from_dict` hold only str/int/list/dict) so it can
live inside a `torch.load(weights_only=True)` checkpoint.
"""
from __future__ import annotations

import collections
import re
import unicodedata
from typing import Iterable

__all__ = ["normalize_text", "resolve_language", "detect_language", "split_phrases",
           "number_to_words", "Tokenizer", "PAD", "UNK", "BOS", "EOS", "SEP", "SPECIAL_TOKENS",
           "GLOSS_PREFIX"]

# ---------------------------------------------------------------- languages

# Sign-language and spoken-language codes -> the spoken language whose text we normalise.
_LANGUAGE_ALIASES = {
    "de": "de", "deu": "de", "ger": "de", "german": "de", "gsg": "de", "dgs": "de",
    "sgg": "de", "dsgs": "de", "gss": "de",
    "en": "en", "eng": "en", "english": "en", "ase": "en", "asl": "en", "bfi": "en",
    "bsl": "en",
    "zh": "zh", "zho": "zh", "chi": "zh", "cmn": "zh", "chinese": "zh", "csl": "zh",
    "csq": "zh", "cse": "zh",
}
_CJK = re.compile(r"[\u3400-\u4dbf\u4e00-\u9fff\uf900-\ufaff]")
_DE_WORDS = frozenset("""der die das den dem des und ist nicht ich wir es ein eine einen zu mit auf
für sie er war hat sind auch noch nach bei von aus wie wenn dann aber oder schon nur mal ja
nein heute morgen regen wetter wird sich man kann muss im am vom zum kein keine habe haben bin
mich mir dir uns guten abend liebe nacht tag""".split())
# words spelled the same in both languages (was, so, an, in, man ...) are in neither list
_EN_WORDS = frozenset("""the and is are not i we it a to with on for she he has have be of
at from what when then but or just only yes no today you this that they will can""".split())


def detect_language(text: str) -> str:
    """'zh' if the text has Han characters; else 'de' or 'en' by umlauts/ß and common
    function words (ties and unknowns: 'en')."""
    if _CJK.search(text):
        return "zh"
    lowered = text.lower()
    words = re.findall(r"[a-zäöüß]+", lowered)
    german = sum(w in _DE_WORDS for w in words) + 2 * len(re.findall(r"[äöüß]", lowered))
    english = sum(w in _EN_WORDS for w in words)
    return "de" if german > english else "en"


def resolve_language(language: str | None, text: str = "") -> str:
    """Map a spoken or sign-language code ('de', 'gsg', 'ase', 'csl', ...) or None/'auto'
    to one of 'de', 'en', 'zh'. Unknown codes fall back to detection from `text`."""
    if language is None or language.lower() in ("", "auto"):
        return detect_language(text)
    return _LANGUAGE_ALIASES.get(language.lower(), detect_language(text))


# ---------------------------------------------------------------- English numbers

_EN_SMALL = ("zero one two three four five six seven eight nine ten eleven twelve thirteen "
             "fourteen fifteen sixteen seventeen eighteen nineteen").split()
_EN_TENS = "_ _ twenty thirty forty fifty sixty seventy eighty ninety".split()
_EN_SCALES = ((10 ** 12, "trillion"), (10 ** 9, "billion"), (10 ** 6, "million"),
              (1000, "thousand"))


def _en_below_1000(n: int) -> str:
    words = []
    if n >= 100:
        words.append(f"{_EN_SMALL[n // 100]} hundred")
        n %= 100
    if n >= 20:
        words.append(_EN_TENS[n // 10] + (f"-{_EN_SMALL[n % 10]}" if n % 10 else ""))
    elif n or not words:
        words.append(_EN_SMALL[n])
    return " ".join(words)


def _en_cardinal(n: int) -> str:
    if n < 1000:
        return _en_below_1000(n)
    for scale, name in _EN_SCALES:
        if n >= scale:
            head, rest = divmod(n, scale)
            tail = f" {_en_cardinal(rest)}" if rest else ""
            return f"{_en_cardinal(head)} {name}{tail}"
    raise AssertionError("unreachable")


def _en_year(n: int) -> str:
    if 2000 <= n <= 2009:
        return _en_cardinal(n)
    head, tail = divmod(n, 100)
    if tail == 0:
        return f"{_en_cardinal(head)} hundred"
    return f"{_en_cardinal(head)} " + (f"oh {_EN_SMALL[tail]}" if tail < 10 else _en_cardinal(tail))


_EN_ORDINAL_IRREGULAR = {"one": "first", "two": "second", "three": "third", "five": "fifth",
                         "eight": "eighth", "nine": "ninth", "twelve": "twelfth"}


def _en_ordinal(n: int) -> str:
    words = _en_cardinal(n)
    match = re.search(r"([a-z]+)$", words)
    assert match is not None
    last = match.group(1)
    if last in _EN_ORDINAL_IRREGULAR:
        new = _EN_ORDINAL_IRREGULAR[last]
    elif last.endswith("y"):
        new = last[:-1] + "ieth"
    else:
        new = last + "th"
    return words[: match.start(1)] + new


# ---------------------------------------------------------------- German numbers

_DE_SMALL = ("null eins zwei drei vier fünf sechs sieben acht neun zehn elf zwölf dreizehn "
             "vierzehn fünfzehn sechzehn siebzehn achtzehn neunzehn").split()
_DE_TENS = "_ _ zwanzig dreißig vierzig fünfzig sechzig siebzig achtzig neunzig".split()


def _de_below_100(n: int, final: bool) -> str:
    if n < 20:
        word = _DE_SMALL[n]
        return word if (final or n != 1) else "ein"
    unit, ten = n % 10, _DE_TENS[n // 10]
    if unit == 0:
        return ten
    return ("ein" if unit == 1 else _DE_SMALL[unit]) + "und" + ten


def _de_below_1000(n: int, final: bool = True) -> str:
    hundreds, rest = divmod(n, 100)
    out = ""
    if hundreds:
        out = ("ein" if hundreds == 1 else _DE_SMALL[hundreds]) + "hundert"
        if hundreds == 1:
            out = "hundert"
    if rest or not out:
        out += _de_below_100(rest, final)
    return out


def _de_cardinal(n: int) -> str:
    if n < 1000:
        return _de_below_1000(n)
    if n < 10 ** 6:
        head, rest = divmod(n, 1000)
        head_words = "" if head == 1 else _de_below_1000(head, final=False)
        return head_words + "tausend" + (_de_below_1000(rest) if rest else "")
    for scale, one, many in ((10 ** 12, "billion", "billionen"), (10 ** 9, "milliarde",
                                                                  "milliarden"),
                             (10 ** 6, "million", "millionen")):
        if n >= scale:
            head, rest = divmod(n, scale)
            head_words = f"eine {one}" if head == 1 else f"{_de_cardinal(head)} {many}"
            return head_words + (f" {_de_cardinal(rest)}" if rest else "")
    raise AssertionError("unreachable")


def _de_year(n: int) -> str:
    head, tail = divmod(n, 100)
    return _de_below_100(head, True) + "hundert" + (_de_below_100(tail, True) if tail else "")


_DE_ORDINAL_IRREGULAR = {"eins": "ers", "drei": "drit", "sieben": "sieb", "acht": "ach"}


def _de_ordinal_stem(n: int) -> str:
    words = _de_cardinal(n)
    if n % 100 < 20 and n % 100 != 0:
        small = _DE_SMALL[n % 100]
        base = words[: len(words) - len(small)]
        return base + _DE_ORDINAL_IRREGULAR.get(small, small) + "t"
    return words + "st"


# ---------------------------------------------------------------- Chinese numbers

_ZH_DIGITS = "零一二三四五六七八九"
_ZH_UNITS = ("", "十", "百", "千")
_ZH_BIG = ("", "万", "亿", "万亿")
# Before these measure words "2" is read 两 (两个, 两小时), as people say it.
_ZH_LIANG_BEFORE = set("个位件只张块条本次天年岁小点分种口人辆家层台")


def _zh_group(n: int) -> str:
    """0 < n < 10000, with inner zeros read as one 零."""
    digits = f"{n:04d}"
    out, zero = "", False
    for k, ch in enumerate(digits):
        d = int(ch)
        if d == 0:
            zero = bool(out)
            continue
        if zero:
            out += "零"
            zero = False
        out += _ZH_DIGITS[d] + _ZH_UNITS[3 - k]
    return out


def _zh_cardinal(n: int) -> str:
    if n == 0:
        return "零"
    groups = []
    while n:
        n, g = divmod(n, 10000)
        groups.append(g)
    out = ""
    need_zero = False
    for level in range(len(groups) - 1, -1, -1):
        g = groups[level]
        if g == 0:
            need_zero = bool(out)
            continue
        if out and (need_zero or g < 1000):
            out += "零"
        out += _zh_group(g) + _ZH_BIG[level]
        need_zero = False
    if out.startswith("一十"):  # 十五, not 一十五
        out = out[1:]
    return out


def _zh_digitwise(digits: str) -> str:
    return "".join(_ZH_DIGITS[int(d)] for d in digits)


# ---------------------------------------------------------------- public number API


def number_to_words(n: int, language: str, *, kind: str = "cardinal") -> str:
    """Spell out a non-negative integer. kind: 'cardinal', 'year', 'ordinal' (de: the stem
    plus 'e', e.g. 'zwölfte'), 'digits' (one word per digit)."""
    if n < 0:
        raise ValueError(f"number_to_words expects n >= 0, got {n}")
    lang = resolve_language(language)
    if kind == "digits":
        return (_zh_digitwise(str(n)) if lang == "zh" else
                " ".join((_DE_SMALL if lang == "de" else _EN_SMALL)[int(d)] for d in str(n)))
    if lang == "zh":
        if kind == "year":
            return _zh_digitwise(str(n))
        return ("第" if kind == "ordinal" else "") + _zh_cardinal(n)
    if lang == "de":
        if kind == "year" and 1100 <= n <= 1999:
            return _de_year(n)
        if kind == "ordinal":
            return _de_ordinal_stem(n) + "e"
        return _de_cardinal(n)
    if kind == "year" and 1100 <= n <= 2099:
        return _en_year(n)
    if kind == "ordinal":
        return _en_ordinal(n)
    return _en_cardinal(n)


_DE_MONTHS = ("januar februar märz april mai juni juli august september oktober november "
              "dezember").split()
_DE_ORDINAL_CUES = {"der", "die", "das", "den", "dem", "des", "am", "vom", "zum", "im", "beim",
                    "bis", "ab", "seit"}
_DE_DATIVE_CUES = {"den", "dem", "des", "am", "vom", "zum", "im", "beim", "bis", "ab", "seit"}
_MAX_SPOKEN = 10 ** 15  # longer digit runs (ids, phone numbers) are read digit by digit


def _spell(digits: str, lang: str, kind: str) -> str:
    if len(digits) > 1 and digits.startswith("0") or int(digits) >= _MAX_SPOKEN:
        kind = "digits"
    return number_to_words(int(digits), lang, kind=kind)


def _normalize_numbers_zh(text: str) -> str:
    def percent(m: re.Match[str]) -> str:
        return "百分之" + _decimal_zh(m.group(1))

    def decimal_zh(m: re.Match[str]) -> str:
        return _decimal_zh(m.group(0))

    text = re.sub(r"(\d+(?:\.\d+)?)%", percent, text)
    text = re.sub(r"(\d{1,2}):(\d{2})(?!\d)",
                  lambda m: _zh_cardinal(int(m.group(1))) + "点"
                  + (_zh_cardinal(int(m.group(2))) + "分" if int(m.group(2)) else ""), text)

    def integer(m: re.Match[str]) -> str:
        digits, after = m.group(1), text[m.end():m.end() + 1]
        if after == "年" and len(digits) >= 3 or (len(digits) == 4 and not _CJK.match(after)):
            return _zh_digitwise(digits)  # a year: 二零二三(年)
        if digits == "2" and after in _ZH_LIANG_BEFORE:
            return "两"
        return _spell(digits, "zh", "cardinal")

    text = re.sub(r"\d+\.\d+", decimal_zh, text)
    return re.sub(r"(\d+)", integer, text)


def _decimal_zh(number: str) -> str:
    whole, _, frac = number.partition(".")
    out = _zh_cardinal(int(whole)) if len(whole) < 16 else _zh_digitwise(whole)
    return out + ("点" + _zh_digitwise(frac) if frac else "")


def _normalize_numbers_de(text: str) -> str:
    text = re.sub(r"(?<![\w.,])(\d{1,3}(?:\.\d{3})+)(?![\d,]|\.\d)",
                  lambda m: m.group(1).replace(".", ""), text)  # 1.000 -> 1000
    text = re.sub(r"(?<![\w-])-(?=\d)", "minus ", text)
    text = re.sub(r"(\d+(?:,\d+)?)\s*%", lambda m: f"{m.group(1)} prozent", text)
    text = re.sub(r"(\d+),(\d+)", lambda m: f"{_spell(m.group(1), 'de', 'cardinal')} komma "
                  + number_to_words(int(m.group(2)), "de", kind="digits"), text)
    text = re.sub(r"(\d+)\s*°\s*c?\b", lambda m: f"{m.group(1)} grad", text)
    text = re.sub(r"(\d{1,2}):(\d{2})(?!\d)", lambda m: f"{int(m.group(1))} uhr "
                  + (str(int(m.group(2))) if int(m.group(2)) else ""), text)

    def ordinal(m: re.Match[str]) -> str:
        before = text[:m.start()].split()
        previous = before[-1] if before else ""
        following = m.group(2)
        if following not in _DE_MONTHS and previous not in _DE_ORDINAL_CUES:
            return m.group(0)
        ending = "en" if previous in _DE_DATIVE_CUES else "e"
        return _de_ordinal_stem(int(m.group(1))) + ending + " " + following

    text = re.sub(r"(?<![\w.])(\d{1,4})\.\s+([a-zäöüß]+)", ordinal, text)
    text = re.sub(r"(\d+)", lambda m: _spell(m.group(1), "de", "year" if len(m.group(1)) == 4
                                                else "cardinal"), text)
    return text


_EN_ORDINAL_SUFFIX = re.compile(r"(\d+)(st|nd|rd|th)\b")


def _normalize_numbers_en(text: str) -> str:
    text = re.sub(r"(?<![\w.,])(\d{1,3}(?:,\d{3})+)(?![\d.]|,\d)",
                  lambda m: m.group(1).replace(",", ""), text)  # 1,000 -> 1000
    text = re.sub(r"(?<![\w-])-(?=\d)", "minus ", text)
    text = re.sub(r"(\d+(?:\.\d+)?)\s*%", lambda m: f"{m.group(1)} percent", text)
    text = re.sub(r"(\d+)\.(\d+)", lambda m: f"{_spell(m.group(1), 'en', 'cardinal')} point "
                  + number_to_words(int(m.group(2)), "en", kind="digits"), text)
    text = re.sub(r"(\d+)\s*°\s*[cf]?\b", lambda m: f"{m.group(1)} degrees", text)
    text = re.sub(r"(\d{1,2}):(\d{2})(?!\d)", lambda m: f"{int(m.group(1))} "
                  + (f"{int(m.group(2)):02d}" if int(m.group(2)) else "o'clock"), text)
    text = _EN_ORDINAL_SUFFIX.sub(lambda m: number_to_words(int(m.group(1)), "en",
                                                            kind="ordinal"), text)

    def integer(m: re.Match[str]) -> str:
        digits = m.group(1)
        if digits.startswith("0") and len(digits) == 2:  # "10:05" minutes: "oh five"
            return "oh " + _EN_SMALL[int(digits)]
        return _spell(digits, "en", "year" if len(digits) == 4 else "cardinal")

    return re.sub(r"(\d+)", integer, text)


_SPACE_BEFORE_PUNCT = re.compile(r"\s+([.,;:!?。，、；：！？…])")


def normalize_text(text: str, language: str | None = "auto") -> str:
    """Normalise `text` for the tokenizer (idempotent).

    NFKC (full-width digits/punctuation to ASCII), numbers/dates/percent/times spelled out in
    the language, lower-case for German/English, whitespace collapsed, no space before
    punctuation. `language` is a spoken or sign-language code or 'auto'.
    """
    if not isinstance(text, str):
        raise TypeError(f"normalize_text expects str, got {type(text).__name__}")
    text = unicodedata.normalize("NFKC", text)
    text = "".join(ch for ch in text
                   if unicodedata.category(ch) not in ("Cc", "Cf") or ch in "\t\n")
    lang = resolve_language(language, text)
    if lang != "zh":
        text = text.lower()
    if lang == "zh":
        text = _normalize_numbers_zh(text)
    elif lang == "de":
        text = _normalize_numbers_de(text)
    else:
        text = _normalize_numbers_en(text)
    text = re.sub(r"\s+", " ", text).strip()
    text = _SPACE_BEFORE_PUNCT.sub(r"\1", text)
    if lang == "zh":  # no spaces between Han characters
        text = re.sub(r"(?<=[\u3400-\u9fff]) (?=[\u3400-\u9fff])", "", text)
    return text


# ---------------------------------------------------------------- phrase splitting

_PHRASE_END = ".,;:!?。，、；：！？…"


def split_phrases(text: str) -> list[str]:
    """Cut at phrase punctuation (kept at the end of its phrase); a '.' or ',' between digits
    is not a cut. Empty pieces are dropped; text without punctuation is one phrase."""
    phrases: list[str] = []
    current = ""
    for k, ch in enumerate(text):
        current += ch
        if ch in _PHRASE_END:
            between_digits = (ch in ".," and k > 0 and text[k - 1].isdigit()
                              and k + 1 < len(text) and text[k + 1].isdigit())
            next_is_punct = k + 1 < len(text) and text[k + 1] in _PHRASE_END
            if not between_digits and not next_is_punct:
                if current.strip(" " + _PHRASE_END):
                    phrases.append(current.strip())
                elif phrases:  # lone punctuation: attach to the previous phrase
                    phrases[-1] += current.strip()
                current = ""
    if current.strip(" " + _PHRASE_END):
        phrases.append(current.strip())
    return phrases


# ---------------------------------------------------------------- tokenizer

PAD, UNK, BOS, EOS, SEP = "<pad>", "<unk>", "<bos>", "<eos>", "<sep>"
SPECIAL_TOKENS: tuple[str, ...] = (PAD, UNK, BOS, EOS, SEP)
GLOSS_PREFIX = "gloss:"  # gloss tokens share the vocabulary, prefixed so they never clash
_WORD = re.compile(r"[\u3400-\u4dbf\u4e00-\u9fff\uf900-\ufaff]|[^\W_]+(?:['’][^\W_]+)*|\S")


class Tokenizer:
    """Character or word vocabulary with <pad>=0, <unk>=1, <bos>=2, <eos>=3, <sep>=4, then the
    text tokens (frequency order), then gloss tokens ('gloss:REGEN') when glosses were given.

    `encode` normalises (with `language`) unless `normalize=False`, and maps anything unseen
    to <unk>, so it never fails on any Unicode string.
    """

    def __init__(self, tokens: Iterable[str], *, mode: str = "char", language: str = "auto",
                 gloss_tokens: Iterable[str] = (), normalize: bool = True) -> None:
        if mode not in ("char", "word"):
            raise ValueError(f"tokenizer mode must be 'char' or 'word', got {mode!r}")
        self.mode = mode
        self.language = language
        self.normalize = normalize
        vocab = list(SPECIAL_TOKENS)
        seen = set(vocab)
        for tok in tokens:
            if tok not in seen:
                vocab.append(tok)
                seen.add(tok)
        self.num_text_tokens = len(vocab)
        for g in gloss_tokens:
            tok = GLOSS_PREFIX + g
            if tok not in seen:
                vocab.append(tok)
                seen.add(tok)
        self.itos: list[str] = vocab
        self.stoi: dict[str, int] = {t: i for i, t in enumerate(vocab)}

    # ids of the special tokens
    pad_id, unk_id, bos_id, eos_id, sep_id = 0, 1, 2, 3, 4

    @classmethod
    def build(cls, texts: Iterable[str], mode: str = "char", min_freq: int = 1, *,
              glosses: Iterable[str] | None = None, language: str = "auto",
              normalize: bool = True, gloss_min_freq: int = 1,
              languages: Iterable[str] | None = None) -> "Tokenizer":
        """Vocabulary of every token seen at least `min_freq` times in `texts` (normalised
        first, with `languages[i]` for text i when given, e.g. each sequence's
        meta['language'], else `language`), most frequent first; `glosses` (space-separated
        gloss strings) add gloss tokens."""
        probe = cls((), mode=mode, language=language, normalize=normalize)
        counts: collections.Counter[str] = collections.Counter()
        texts = list(texts)
        langs = list(languages) if languages is not None else [None] * len(texts)
        if len(langs) != len(texts):
            raise ValueError(f"{len(langs)} languages for {len(texts)} texts")
        for text, lang in zip(texts, langs):
            counts.update(probe.split(text, lang))
        tokens = [t for t, c in sorted(counts.items(), key=lambda kv: (-kv[1], kv[0]))
                  if c >= min_freq]
        gloss_tokens: list[str] = []
        if glosses is not None:
            gcounts: collections.Counter[str] = collections.Counter()
            for g in glosses:
                gcounts.update(g.split())
            gloss_tokens = [t for t, c in sorted(gcounts.items(), key=lambda kv: (-kv[1], kv[0]))
                            if c >= gloss_min_freq]
        return cls(tokens, mode=mode, language=language, gloss_tokens=gloss_tokens,
                   normalize=normalize)

    def __len__(self) -> int:
        return len(self.itos)

    @property
    def vocab_size(self) -> int:
        return len(self.itos)

    def prepare(self, text: str, language: str | None = None) -> str:
        """The text as the tokenizer sees it (normalised unless normalize=False)."""
        if not isinstance(text, str):
            raise TypeError(f"Tokenizer expects str, got {type(text).__name__}")
        if not self.normalize:
            return text
        return normalize_text(text, language or self.language)

    def split(self, text: str, language: str | None = None) -> list[str]:
        """Text tokens (strings) of `text`, before the vocabulary lookup."""
        text = self.prepare(text, language)
        if self.mode == "char":
            return list(text)
        return _WORD.findall(text)

    def encode(self, text: str, gloss: str | None = None, *, language: str | None = None,
               add_special: bool = True) -> list[int]:
        """<bos> text tokens [<sep> gloss tokens] <eos> as ids; unknown tokens -> <unk>."""
        ids = [self.stoi.get(t, self.unk_id) for t in self.split(text, language)]
        if gloss:
            ids = ids + [self.sep_id] + [self.stoi.get(GLOSS_PREFIX + g, self.unk_id)
                                         for g in gloss.split()]
        if add_special:
            ids = [self.bos_id] + ids + [self.eos_id]
        return ids

    def oov(self, text: str, gloss: str | None = None, *, language: str | None = None) -> list[str]:
        """The tokens of `text` (and gloss) that would become <unk>, in order of appearance."""
        missing = [t for t in self.split(text, language) if t not in self.stoi]
        if gloss:
            missing += [g for g in gloss.split() if GLOSS_PREFIX + g not in self.stoi]
        return missing

    def decode(self, ids: Iterable[int], *, keep_gloss: bool = False) -> str:
        """Text of `ids`: specials dropped, gloss tokens dropped unless keep_gloss (then they
        follow ' | '). Ids outside the vocabulary decode as <unk>."""
        text_tokens: list[str] = []
        gloss_tokens: list[str] = []
        for i in ids:
            i = int(i)
            tok = self.itos[i] if 0 <= i < len(self.itos) else UNK
            if tok in (PAD, BOS, EOS, SEP):
                if tok == EOS:
                    break
                continue
            if tok.startswith(GLOSS_PREFIX) and i >= self.num_text_tokens:
                gloss_tokens.append(tok[len(GLOSS_PREFIX):])
            else:
                text_tokens.append(tok)
        if self.mode == "char":
            text = "".join(text_tokens)
        else:
            text = _SPACE_BEFORE_PUNCT.sub(r"\1", " ".join(text_tokens))
            text = re.sub(r"(?<=[\u3400-\u9fff]) (?=[\u3400-\u9fff])", "", text)
        if keep_gloss and gloss_tokens:
            text += " | " + " ".join(gloss_tokens)
        return text

    def to_dict(self) -> dict:
        """JSON-safe description (str/int/bool/list only)."""
        return {"format": "signgen-tokenizer", "version": 1, "mode": self.mode,
                "language": self.language, "normalize": bool(self.normalize),
                "tokens": list(self.itos[len(SPECIAL_TOKENS):self.num_text_tokens]),
                "gloss_tokens": [t[len(GLOSS_PREFIX):] for t in self.itos[self.num_text_tokens:]]}

    @classmethod
    def from_dict(cls, data: dict) -> "Tokenizer":
        if not isinstance(data, dict) or data.get("format") != "signgen-tokenizer":
            raise ValueError("not a signgen tokenizer dictionary (missing format "
                             "'signgen-tokenizer')")
        if int(data.get("version", 0)) != 1:
            raise ValueError(f"unsupported tokenizer version {data.get('version')!r}")
        return cls(data["tokens"], mode=data["mode"], language=data.get("language", "auto"),
                   gloss_tokens=data.get("gloss_tokens", []),
                   normalize=bool(data.get("normalize", True)))

    def __repr__(self) -> str:
        return (f"Tokenizer(mode={self.mode!r}, size={len(self)}, "
                f"gloss={len(self) - self.num_text_tokens})")
