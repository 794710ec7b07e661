"""Text -> plan (lexicon signs, fingerspelled letters, generated phrases) -> one joined signing.

Plan rules, per word of the sentence (markup first):
  #word          fingerspelled letter by letter (names: `#Anna`)
  [some words]   sent to the neural generator as they are (no lexicon, no fingerspelling)
  otherwise      the longest run of words that is an entry of the sign language's word lexicon
                 -> that sign; numbers (spelled out in the spoken language first, de/en/zh),
                 all-capital acronyms, capitalised names (in languages that do not capitalise
                 nouns, not sentence-initially) and words the generator reports it does not know
                 -> fingerspelled; the rest -> the generator, consecutive words as one phrase.
Letters are matched greedily, longest first, as the alphabet's index spells them ("SCH", "Ch").
"""
from __future__ import annotations

import dataclasses
import os
import re
import unicodedata
from typing import Any, Callable, Iterable, Sequence

import numpy as np

from ..core import kals
from ..core.cleaning import resample
from ..core.sequence import KeypointSequence
from ..core.skeleton import FPS, HAND_START
from ..model.inference import Generator
from . import joins
from .lexicon import Lexicon, LexiconEntry, LexiconError, match_key

KINDS = ("fingerspelled", "lexicon", "generated")
LETTER_HOLD_S = 0.28          # how long a static letter's hand shape is held at speed 1
JOIN_SPEED = 0.12             # in-between speed cap, shoulder widths/frame at speed 1 (3 per s)
LETTER_JOIN_SPEED = 0.2       # between letters of one word: the hand shape changes, the arm
                              # barely moves (the letter recordings raise the hand at 0.2-0.35)
_NOUN_CAPITALISING = {"de"}   # spoken languages whose capitals do not mark names
_NORMALISABLE = {"de", "en", "zh"}  # model.text spells numbers out in these
_MAX_PHRASE_WORDS = 6  # longest lexicon entry looked for, in words
_MARKUP = re.compile(r"\[([^\[\]]*)\]|#([^\W_][\w'’\-]*)|([^\s\[\]#]+)")
_WORD = re.compile(r"[^\W_](?:[\w'’\-]*[^\W_])?")


class PlanError(ValueError):
    """The text cannot be planned (bad markup, nothing to sign, no generator for a word)."""


@dataclasses.dataclass
class PlannedSigning:
    sequence: KeypointSequence
    words: list[tuple[str, str]]  # (word, kind) with kind in KINDS, in sentence order


@dataclasses.dataclass
class PlanItem:
    kind: str                       # one of KINDS
    text: str                       # the word, lexicon phrase or generator phrase
    words: list[str]                # the words it covers, as typed
    entries: list[LexiconEntry] = dataclasses.field(default_factory=list)


# ----- text -> plan ----------------------------------------------------------------------------
def _normalise_word(word: str, spoken: str) -> str:
    """Numbers spelled out (model.text.normalize_text) where the language is supported."""
    if spoken in _NORMALISABLE:
        from ..model.text import normalize_text
        return normalize_text(word, spoken)
    return unicodedata.normalize("NFC", word).lower()


# Sign languages the generator may sign without any lexicon data here (the add-on offers them):
# their words are generated; fingerspelling them needs an alphabet folder.
GENERATOR_ONLY_LANGUAGES = {"bfi": "en", "csl": "zh"}


def _check_language(lexicon: Lexicon, sign_language: str) -> str:
    lang = sign_language.strip().lower()
    if not lexicon.languages() and lang:
        return lang  # no lexicon folders at all: the generator signs everything
    if lang in GENERATOR_ONLY_LANGUAGES and lang not in lexicon.languages():
        return lang
    try:
        return lexicon.check_language(lang)
    except LexiconError:
        raise LexiconError(
            f"unknown sign language {sign_language!r}; available: {', '.join(lexicon.languages())}"
            f" (lexicon folders), {', '.join(sorted(GENERATOR_ONLY_LANGUAGES))} (generator only)"
        ) from None


def check_sign_language(sign_language: str,
                        lexicon_dirs: Sequence[str | os.PathLike] | None = None) -> str:
    """The normalised code when SignGen can sign `sign_language` (a lexicon folder or the
    generator), else LexiconError listing the available ones. For checking arguments early."""
    return _check_language(_cached_lexicon(lexicon_dirs), sign_language)


def _spell(lexicon: Lexicon, lang: str, word: str) -> list[LexiconEntry]:
    if not lexicon.folders:
        raise PlanError(f"cannot fingerspell {word!r}: no lexicon folders were found; name your "
                        "fingerspelling/lexicon folders in the add-on preferences or set "
                        "SIGNGEN_LEXICON_DIRS")
    if lang not in lexicon.letters:
        raise PlanError(f"cannot fingerspell {word!r}: {lang} has no fingerspelling alphabet in the "
                        f"lexicon folders (alphabets: {', '.join(sorted(lexicon.letters))}); "
                        "add an alphabet folder or let the generator sign it ([word])")
    return lexicon.spell(lang, word)


def _spoken_language(lexicon: Lexicon, sign_language: str) -> str:
    if sign_language in GENERATOR_ONLY_LANGUAGES and sign_language not in lexicon.languages():
        return GENERATOR_ONLY_LANGUAGES[sign_language]
    for table in (lexicon.words, lexicon.letters):
        for group in table.get(sign_language, {}).values():
            if group[0].spoken_language:
                return group[0].spoken_language
    from ..model.text import resolve_language
    return resolve_language(sign_language) if sign_language in ("gsg", "sgg", "ase") else ""


def _knows(generator: Any) -> Callable[[str], bool] | None:
    """A word test from the generator, if it exposes one: `known_words` (a set or callable),
    else its tokenizer's `oov` (a word tokenizer: the word; a character tokenizer: its letters,
    so a name in another script is fingerspelled); None when it cannot tell."""
    if generator is None:
        return None
    known = getattr(generator, "known_words", None)
    if callable(known):
        return lambda w: bool(known(w))
    if known is not None:
        vocabulary = {match_key(w) for w in known}
        return lambda w: match_key(w) in vocabulary
    tokenizer = getattr(generator, "tokenizer", None)
    if tokenizer is not None and hasattr(tokenizer, "oov"):
        # word tokenizer: the word is in the vocabulary; character tokenizer: all its letters are
        return lambda w: not tokenizer.oov(w)
    return None


def _segments(text: str) -> list[tuple[str, str]]:
    """[(mode, text)] with mode spell | generate | auto, in order."""
    if text.count("[") != text.count("]"):
        raise PlanError(f"unbalanced [ ] in {text!r}: '[words]' sends words to the generator")
    out: list[tuple[str, str]] = []
    for match in _MARKUP.finditer(text):
        forced, spelled, plain = match.groups()
        if forced is not None:
            if forced.strip():
                out.append(("generate", forced.strip()))
        elif spelled is not None:
            out.append(("spell", spelled))
        elif plain is not None and plain.strip("#"):
            out.append(("auto", plain))
    return out


def check_spoken_language(spoken_language: str) -> str:
    """The normalised code ('de', 'en', ... or 'auto'), else PlanError. For checking arguments
    early too (the batch's --language)."""
    chosen = (spoken_language or "auto").strip().lower()
    if not re.fullmatch(r"auto|[a-z]{2,3}", chosen):
        raise PlanError(f"spoken language must be a 2- or 3-letter language code or 'auto', "
                        f"got {spoken_language!r}")
    return chosen


def spoken_language_for(lexicon: Lexicon, sign_language: str, spoken_language: str = "auto") -> str:
    """The spoken language the text is read in: the user's choice, or ("auto") the one the
    lexicon's entries for `sign_language` were glossed from ("" where nothing says)."""
    chosen = check_spoken_language(spoken_language)
    return _spoken_language(lexicon, sign_language) if chosen == "auto" else chosen


def plan_text(text: str, sign_language: str, lexicon: Lexicon,
              knows: Callable[[str], bool] | None = None, *,
              spoken_language: str = "auto") -> list[PlanItem]:
    """The plan of `text` in `sign_language` (see the module docstring). `spoken_language`
    decides how numbers are spelled out and whether capitals mark names to fingerspell."""
    lang = _check_language(lexicon, sign_language)
    spoken = spoken_language_for(lexicon, lang, spoken_language)
    if not isinstance(text, str) or not text.strip():
        raise PlanError("nothing to sign: the text is empty")
    tokens: list[tuple[str, str, bool]] = []  # (mode, word, sentence-initial)
    initial = True
    for mode, piece in _segments(unicodedata.normalize("NFC", text)):
        if mode == "generate":
            tokens.append(("generate", piece, initial))
            initial = False
            continue
        words = _WORD.findall(piece)
        for word in words:
            tokens.append((mode, word, initial))
            initial = False
        if piece.rstrip()[-1:] in ".!?":
            initial = True
    if not tokens:
        raise PlanError(f"nothing to sign in {text!r}")
    items: list[PlanItem] = []
    k = 0
    while k < len(tokens):
        mode, word, first = tokens[k]
        if mode == "generate":
            items.append(PlanItem("generated", word, word.split()))
            k += 1
            continue
        if mode == "spell":
            items.append(PlanItem("fingerspelled", word, [word], _spell(lexicon, lang, word)))
            k += 1
            continue
        run = []  # the auto words from k on, for a multi-word lexicon match
        while (k + len(run) < len(tokens) and tokens[k + len(run)][0] == "auto"
               and len(run) < _MAX_PHRASE_WORDS):
            run.append(tokens[k + len(run)][1])
        found = lexicon.find_word(lang, [_normalise_word(w, spoken) for w in run])
        if found is not None:
            entry, count = found
            items.append(PlanItem("lexicon", " ".join(run[:count]), run[:count], [entry]))
            k += count
            continue
        if lang in lexicon.letters and _should_spell(word, first, spoken, knows):
            spelled = _normalise_word(word, spoken) if any(ch.isdigit() for ch in word) else word
            if any(ch.isdigit() for ch in spelled):
                raise PlanError(f"cannot fingerspell the number {word!r} in {lang}: there are no "
                                f"digit signs and numbers are spelled out only for "
                                f"{', '.join(sorted(_NORMALISABLE))}; write it as a word")
            items.append(PlanItem("fingerspelled", word, [word], _spell(lexicon, lang, spelled)))
        else:
            items.append(PlanItem("generated", word, [word]))
        k += 1
    return _merge_generated(items)


def _should_spell(word: str, sentence_initial: bool, spoken: str,
                  knows: Callable[[str], bool] | None) -> bool:
    if any(ch.isdigit() for ch in word):
        return True
    letters = [ch for ch in word if ch.isalpha()]
    if len(letters) >= 2 and all(ch.isupper() for ch in letters):
        return True  # acronym
    if (spoken not in _NOUN_CAPITALISING and not sentence_initial and letters
            and letters[0].isupper()):
        return True  # a name in a language that does not capitalise nouns
    return knows is not None and not knows(word)


def _merge_generated(items: list[PlanItem]) -> list[PlanItem]:
    merged: list[PlanItem] = []
    for item in items:
        if item.kind == "generated" and merged and merged[-1].kind == "generated":
            merged[-1] = PlanItem("generated", f"{merged[-1].text} {item.text}",
                                  merged[-1].words + item.words)
        else:
            merged.append(item)
    return merged


# ----- plan -> clips -----------------------------------------------------------------------------
def _retime(seq: KeypointSequence, speed: float) -> KeypointSequence:
    if abs(speed - 1.0) < 1e-6 or seq.num_frames < 2:
        return seq
    return resample(seq.copy(fps=seq.fps * speed), FPS)


def _letter_clip(lexicon: Lexicon, entry: LexiconEntry, speed: float, dominant: str
                 ) -> tuple[KeypointSequence, dict]:
    raw = lexicon.clip(entry)
    side = joins.active_side(raw)
    hold = max(2, int(round(LETTER_HOLD_S * FPS / speed)))
    start, stop, moving = joins.letter_segment(raw, hold, side)
    clip = raw.slice_frames(start, stop)
    if moving:
        clip = _retime(clip, speed)
    elif clip.num_frames < hold:  # a short recording: hold its last frame
        pad = hold - clip.num_frames
        clip = clip.copy(joints=np.concatenate([clip.joints, np.repeat(clip.joints[-1:], pad, 0)]),
                         confidence=np.concatenate([clip.confidence,
                                                    np.repeat(clip.confidence[-1:], pad, 0)]))
    other = "left" if side == "right" else "right"
    one_handed = clip.mask[:, HAND_START[other]].mean() < 0.1
    mirrored = one_handed and side != dominant
    if mirrored:
        clip = joins.mirror_clip(clip)
    info = {"letter": entry.words, "source": str(entry.path), "lexicon_row": entry.where,
            "recording_frames": [start, stop], "moving": bool(moving), "mirrored": bool(mirrored),
            "hand": dominant if mirrored else side}
    return clip, info


def _sign_clip(lexicon: Lexicon, entry: LexiconEntry, speed: float) -> tuple[KeypointSequence, dict]:
    raw = lexicon.clip(entry)
    start, stop = joins.trim_to_hands(raw)
    clip = _retime(raw.slice_frames(start, stop), speed)
    return clip, {"source": str(entry.path), "lexicon_row": entry.where,
                  "recording_frames": [start, stop]}


_BUNDLED: dict[str, Any] = {}


def _bundled_generator() -> Any:
    """The bundled generator, loaded once, lazily (only when a plan needs it)."""
    if "generator" not in _BUNDLED:
        try:
            _BUNDLED["generator"] = Generator.load()
        except Exception as exc:  # GeneratorError, a missing or damaged bundled checkpoint
            raise PlanError(f"the bundled neural generator cannot be loaded ({exc}); "
                            "mark words #word to fingerspell them") from None
    return _BUNDLED["generator"]


def plan_and_generate(text: str, *, sign_language: str = "gsg", generator: Any = None,
                      lexicon_dirs: Sequence[str | os.PathLike] | None = None, seed: int = 0,
                      speed: float = 1.0, lexicon: Lexicon | None = None,
                      dominant_hand: str = "right", spoken_language: str = "auto"
                      ) -> PlannedSigning:
    """Sign `text` in `sign_language`: lexicon signs, fingerspelling and generated phrases,
    fitted to one signer and joined with generated in-betweens (planner.joins).

    sequence.meta["plan"]: one dict per item {kind, text, words, start, stop (frames,
    [start, stop)), ...; fingerspelled items list their "letters" with their own ranges};
    meta["joins"]: [{start, stop, max_speed, kals: [rules violated inside], new_kals:
    ["rule:joint:detail" not already broken by that joint in the clip before or after it]}]
    for every in-between.
    `lexicon_dirs` are extra lexicon folders (a user's own signs), searched before the default
    ones (lexicon.default_lexicon_dirs); `lexicon` (a loaded Lexicon) replaces both.
    `spoken_language` is the language the text is written in ('de', 'en', ...; 'auto': the
    one the sign language's lexicon entries were glossed from): numbers are spelled out in it,
    lexicon words matched in it, and the generator reads its phrases as that language.
    """
    if not (np.isfinite(speed) and 0.25 <= speed <= 4.0):
        raise PlanError(f"speed must be between 0.25 and 4, got {speed}")
    if dominant_hand not in ("left", "right"):
        raise PlanError(f"dominant_hand must be 'left' or 'right', got {dominant_hand!r}")
    lexicon = lexicon or _cached_lexicon(lexicon_dirs)
    lang = _check_language(lexicon, sign_language)
    items = plan_text(text, lang, lexicon, _knows(generator), spoken_language=spoken_language)
    spoken = spoken_language_for(lexicon, lang, spoken_language) or "auto"
    if generator is None and any(i.kind == "generated" for i in items):
        generator = _bundled_generator()
        if _knows(generator) is not None:  # the real vocabulary may move words to spelling
            items = plan_text(text, lang, lexicon, _knows(generator),
                              spoken_language=spoken_language)

    clips: list[KeypointSequence] = []
    owners: list[tuple[int, dict]] = []  # (item index, clip info)
    for index, item in enumerate(items):
        if item.kind == "fingerspelled":
            for entry in item.entries:
                clip, info = _letter_clip(lexicon, entry, speed, dominant_hand)
                clips.append(clip)
                owners.append((index, info))
        elif item.kind == "lexicon":
            clip, info = _sign_clip(lexicon, item.entries[0], speed)
            clips.append(clip)
            owners.append((index, info))
        else:
            # rest=False: join_clips eases the whole plan in and out of rest, not each phrase
            seq = generator.generate(item.text, language=spoken, seed=seed, speed=speed,
                                     rest=False)
            if abs(seq.fps - FPS) > 1e-6:
                seq = resample(seq, FPS)
            clips.append(seq)
            owners.append((index, {"source": "generator"}))
    fitted = [joins.fit_to_reference(c)[0] for c in clips]
    for index, item in enumerate(items):  # a fingerspelled word is signed in one place
        members = [k for k, (i, _) in enumerate(owners) if i == index]
        if item.kind == "fingerspelled" and len(members) > 1:
            hands = [owners[k][1]["hand"] for k in members]
            # the hand most letters use; on a tie the dominant one (not set order, which
            # changes with PYTHONHASHSEED)
            side = max((dominant_hand, "left" if dominant_hand == "right" else "right"),
                       key=hands.count)
            for k, clip in zip(members, joins.steady_arm([fitted[k] for k in members], side)):
                fitted[k] = clip
    same_word = [a[0] == b[0] and items[a[0]].kind == "fingerspelled"
                 for a, b in zip(owners, owners[1:])]
    joined = joins.join_clips(fitted, max_speed=JOIN_SPEED * speed, lead_in=True,
                              join_speeds=[LETTER_JOIN_SPEED * speed if same else None
                                           for same in same_word])
    out = joined.sequence
    plan = _plan_meta(items, owners, joined)
    result = kals.check(out.joints, reference_lengths=joins.REFERENCE_BONE_LENGTHS)
    joins_meta = []
    for (start, stop), cap in zip(joined.transitions, joined.speeds):
        # per joint (a torso span's detail is the same for every joint), against the clips on
        # either side: a rule a joint already breaks in its neighbouring sign is not new
        inside = _broken(result.spans, start, stop)
        near: set[tuple[str, str, str]] = set()
        for a, b in joined.items:
            if b == start or a == stop:
                near |= _broken(result.spans, a, b)
        joins_meta.append({"start": start, "stop": stop, "max_speed": cap,
                           "kals": sorted({rule for rule, _, _ in inside}),
                           "new_kals": sorted(f"{rule}:{joint}:{detail}"
                                              for rule, joint, detail in inside - near)})
    out.text = text
    out.meta.update(source="planner", sign_language=lang, plan=plan, joins=joins_meta,
                    speed=float(speed), seed=int(seed), kvr=result.kvr)
    words = [(w, item.kind) for item in items for w in item.words]
    return PlannedSigning(sequence=out, words=words)


def _broken(spans: list[kals.ViolationSpan], start: int, stop: int) -> set[tuple[str, str, str]]:
    """(rule, joint, detail) of the spans that touch frames [start, stop)."""
    return {(s.rule, s.joint, s.detail) for s in spans if s.start < stop and s.end >= start}


def _plan_meta(items: list[PlanItem], owners: list[tuple[int, dict]], joined: joins.Joined
               ) -> list[dict]:
    plan: list[dict] = []
    for index, item in enumerate(items):
        ranges = [(r, info) for (i, info), r in zip(owners, joined.items) if i == index]
        entry: dict[str, Any] = {"kind": item.kind, "text": item.text, "words": list(item.words),
                                 "start": ranges[0][0][0], "stop": ranges[-1][0][1]}
        if item.kind == "fingerspelled":
            entry["letters"] = [dict(info, start=r[0], stop=r[1]) for r, info in ranges]
        else:
            entry.update(ranges[0][1])
        plan.append(entry)
    return plan


_LEXICONS: dict[tuple[str, ...], Lexicon] = {}


def _cached_lexicon(dirs: Iterable[str | os.PathLike] | None) -> Lexicon:
    """One Lexicon (with its clip cache) per folder list; index.csv changes reload it.
    SIGNGEN_LEXICON_CACHE names a folder for the on-disk .npz clip cache."""
    from .lexicon import default_lexicon_dirs
    chosen = [str(os.path.abspath(os.fspath(d))) for d in [*(dirs or []), *default_lexicon_dirs()]]
    chosen = list(dict.fromkeys(chosen))
    stamp = []
    for d in chosen:
        index = os.path.join(d, "index.csv")
        stamp.append(f"{d}:{os.stat(index).st_mtime_ns if os.path.exists(index) else 0}")
    key = tuple(stamp)
    if key not in _LEXICONS:
        cache = os.environ.get("SIGNGEN_LEXICON_CACHE", "").strip() or None
        _LEXICONS[key] = Lexicon(chosen, cache_dir=cache)
    return _LEXICONS[key]
