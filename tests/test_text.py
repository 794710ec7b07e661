"""Text front end: number normalisation (zh/de/en), phrase splitting, tokenizer, on real
CSL-Daily and PHOENIX14T annotations."""
from __future__ import annotations

import csv
import io
import json
import random
from pathlib import Path

import numpy as np
import pytest
import torch

from signgen.model.text import (GLOSS_PREFIX, Tokenizer, normalize_text, number_to_words,
                                resolve_language, split_phrases)


def _rows(shared_data: Path, name: str, split: str) -> list[dict[str, str]]:
    path = shared_data / "annotations" / f"{name}.{split}.tsv"
    with path.open(encoding="utf-8") as f:
        return list(csv.DictReader(f, delimiter="\t"))


@pytest.mark.parametrize("text, expected", [
    ("2023", "二零二三"),
    ("5月", "五月"),
    ("2023年5月12日", "二零二三年五月十二日"),
    ("她今年50岁。", "她今年五十岁。"),
    ("你已经吃了3块蛋糕了", "你已经吃了三块蛋糕了"),
    ("2个人", "两个人"),
    ("10000元", "一万元"),
    ("3600个", "三千六百个"),
    ("105", "一百零五"),
    ("70%是", "百分之七十是"),
    ("3.5米", "三点五米"),
    ("１２月", "十二月"),  # full-width digits
])
def test_chinese_numbers_and_dates(text: str, expected: str) -> None:
    assert normalize_text(text, "zh") == expected


@pytest.mark.parametrize("text, expected", [
    ("12", "zwölf"),
    ("Am 12. August", "am zwölften august"),
    ("der 1. Tag", "der erste tag"),
    ("21 Grad", "einundzwanzig grad"),
    ("-5 Grad", "minus fünf grad"),
    ("1993", "neunzehnhundertdreiundneunzig"),
    ("2023", "zweitausenddreiundzwanzig"),
    ("101", "hunderteins"),
    ("3,5 %", "drei komma fünf prozent"),
    ("1.000 Leute", "tausend leute"),
    ("Tiefer Luftdruck bestimmt unser Wetter .", "tiefer luftdruck bestimmt unser wetter."),
])
def test_german_numbers(text: str, expected: str) -> None:
    assert normalize_text(text, "de") == expected


@pytest.mark.parametrize("text, expected", [
    ("12", "twelve"),
    ("the 21st of May", "the twenty-first of may"),
    ("2nd", "second"),
    ("1999", "nineteen ninety-nine"),
    ("2005", "two thousand five"),
    ("350 right now", "three hundred fifty right now"),
    ("1,000,000", "one million"),
    ("42%", "forty-two percent"),
    ("3.5", "three point five"),
])
def test_english_numbers(text: str, expected: str) -> None:
    assert normalize_text(text, "en") == expected


def test_number_words_kinds() -> None:
    assert number_to_words(7, "de", kind="ordinal") == "siebte"
    assert number_to_words(20, "de", kind="ordinal") == "zwanzigste"
    assert number_to_words(12, "en", kind="ordinal") == "twelfth"
    assert number_to_words(2023, "zh", kind="year") == "二零二三"
    assert number_to_words(15, "csl") == "十五"
    with pytest.raises(ValueError):
        number_to_words(-1, "en")


def test_language_codes() -> None:
    assert resolve_language("gsg") == "de"
    assert resolve_language("ase") == "en"
    assert resolve_language("auto", "今天") == "zh"
    assert resolve_language(None, "morgen regen") == "de"


def test_real_annotations_normalise_idempotently(shared_data: Path) -> None:
    csl = _rows(shared_data, "csl_daily", "train")
    with_digits = [r["text"] for r in csl if any(c.isdigit() for c in r["text"])]
    assert len(with_digits) > 100  # CSL-Daily really has numerals to normalise
    for text in with_digits:
        norm = normalize_text(text, "zh")
        assert not any("0" <= c <= "9" for c in norm), (text, norm)
        assert normalize_text(norm, "zh") == norm
    phoenix = _rows(shared_data, "phoenix14t", "train")
    for row in phoenix[:2000]:
        norm = normalize_text(row["text"], "de")
        assert norm == norm.lower() and " ." not in norm
        assert normalize_text(norm, "de") == norm


def test_split_phrases() -> None:
    assert split_phrases("tiefer luftdruck, bestimmt. das 3.5 ist gut!? ja") == [
        "tiefer luftdruck,", "bestimmt.", "das 3.5 ist gut!?", "ja"]
    assert split_phrases("你们好！今天星期几？") == ["你们好！", "今天星期几？"]
    assert split_phrases("no punctuation here") == ["no punctuation here"]
    assert split_phrases("  ... ") == []


def test_tokenizer_statistics_on_csl_and_phoenix(shared_data: Path) -> None:
    for name, lang, max_oov, max_p99 in (("csl_daily", "zh", 0.01, 64),
                                         ("phoenix14t", "de", 0.001, 200)):
        train = _rows(shared_data, name, "train")
        test = _rows(shared_data, name, "test")
        tok = Tokenizer.build([r["text"] for r in train], glosses=[r["gloss"] for r in train],
                              language=lang)
        lengths = np.array([len(tok.encode(r["text"])) for r in test])
        oov = sum(len(tok.oov(r["text"])) for r in test)
        total = sum(len(tok.split(r["text"])) for r in test)
        # measured: CSL-Daily test 0.36 % OOV chars, p99 32 tokens; PHOENIX 0 %, p99 157
        assert oov / total < max_oov, (name, oov / total)
        assert np.percentile(lengths, 99) < max_p99
        assert tok.vocab_size > tok.num_text_tokens  # gloss tokens appended
        for row in train[:3000]:
            assert tok.decode(tok.encode(row["text"])) == normalize_text(row["text"], lang)


def test_tokenizer_gloss_and_oov() -> None:
    tok = Tokenizer.build(["hallo welt", "das wetter."], glosses=["REGEN WETTER"], language="de")
    ids = tok.encode("Hallo Welt 😀", gloss="REGEN UNBEKANNT")
    assert ids[0] == tok.bos_id and ids[-1] == tok.eos_id and tok.sep_id in ids
    assert tok.stoi[GLOSS_PREFIX + "REGEN"] in ids
    assert ids.count(tok.unk_id) == 2
    assert tok.oov("Hallo 😀 Welt", gloss="REGEN UNBEKANNT") == ["😀", "UNBEKANNT"]
    assert tok.decode(tok.encode("hallo welt", gloss="REGEN"), keep_gloss=True) == \
        "hallo welt | REGEN"
    assert tok.itos[:5] == ["<pad>", "<unk>", "<bos>", "<eos>", "<sep>"]


def test_tokenizer_never_crashes_on_any_unicode() -> None:
    tok = Tokenizer.build(["abc"], language="en")
    word = Tokenizer.build(["abc def"], mode="word", language="en")
    rng = random.Random(0)
    samples = ["", " ", "\x00\x1f", "\ud800lone surrogate", "\U0010ffff", "٣٤٥", "Ⅻ", "ﬁ",
               "\u200b\u200d", "e\u0301"]
    for _ in range(300):
        length = rng.randrange(1, 20)
        samples.append("".join(chr(rng.randrange(0, 0x110000)) for _ in range(length)))
    for text in samples:
        for t in (tok, word):
            ids = t.encode(text)
            assert all(0 <= i < len(t) for i in ids)
            t.decode(ids)
    assert tok.decode([999, 5]).startswith("<unk>")


def test_tokenizer_dict_is_json_and_weights_only_safe() -> None:
    tok = Tokenizer.build(["今天星期几？", "他今年四岁。"], glosses=["今天 星期"],
                          language="zh")
    data = json.loads(json.dumps(tok.to_dict()))
    again = Tokenizer.from_dict(data)
    assert again.itos == tok.itos and again.encode("今天几岁") == tok.encode("今天几岁")
    buffer = io.BytesIO()
    torch.save({"tokenizer": tok.to_dict()}, buffer)
    buffer.seek(0)
    loaded = torch.load(buffer, weights_only=True)
    assert Tokenizer.from_dict(loaded["tokenizer"]).itos == tok.itos
    with pytest.raises(ValueError, match="signgen tokenizer"):
        Tokenizer.from_dict({"tokens": []})
    with pytest.raises(ValueError):
        Tokenizer.build(["x"], mode="bpe")


def test_word_mode_round_trip(shared_data: Path) -> None:
    rows = _rows(shared_data, "phoenix14t", "dev")
    tok = Tokenizer.build([r["text"] for r in rows], mode="word", language="de")
    for row in rows:
        assert tok.decode(tok.encode(row["text"])) == normalize_text(row["text"], "de")
    assert tok.oov("regen und quarkspeise") == ["quarkspeise"]


def test_language_detection_on_real_sentences(shared_data: Path) -> None:
    # every DGS sample sentence (German, often without umlauts) and its English translation
    metas = sorted((shared_data / "dgs_corpus_sample").rglob("*_metadata.json"))
    german = english = 0
    for path in metas:
        sentence = json.loads(path.read_text(encoding="utf-8"))["sentence"]
        german += resolve_language("auto", sentence["german"]) == "de"
        if sentence["english"]:
            english += resolve_language("auto", sentence["english"]) == "en"
    assert german == len(metas) and english >= len(metas) - 2, (german, english, len(metas))
    phoenix = [r["text"] for r in _rows(shared_data, "phoenix14t", "train")]
    share = sum(resolve_language("auto", t) == "de" for t in phoenix) / len(phoenix)
    assert share > 0.99  # measured 99.8 %
    how2sign = (shared_data / "how2sign_openpose" / "dev.text").read_text(encoding="utf-8")
    lines = how2sign.splitlines()
    assert sum(resolve_language("auto", t) == "en" for t in lines) / len(lines) > 0.99
    tok = Tokenizer.build(["Ich nahm 2.", "I took 2."], languages=["de", "en"])
    assert set("zwei") <= set(tok.itos) and set("two") <= set(tok.itos)
    with pytest.raises(ValueError, match="languages"):
        Tokenizer.build(["a", "b"], languages=["de"])
