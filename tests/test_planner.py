"""The text planner: which words become lexicon signs, fingerspelling or generated motion."""
from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from signgen.core.io.skels import read_skels
from signgen.core.sequence import KeypointSequence
from signgen.planner import planner
from signgen.planner.lexicon import Lexicon, LexiconError
from signgen.planner.planner import PlanError, PlannedSigning, plan_and_generate


class PhoenixGenerator:
    """Test double with `Generator.generate`'s signature that answers with real PHOENIX14T dev
    sequences (about half a second per word), and knows the PHOENIX training words."""

    def __init__(self, shared_data: Path, known: bool = True) -> None:
        folder = shared_data / "phoenix14t_pt50"
        self.clips = read_skels(folder / "dev.skels")
        if known:
            words = (folder / "train.text").read_text(encoding="utf-8").split()
            self.known_words = {w.strip(".,!?").lower() for w in words}
        self.calls: list[dict] = []

    def generate(self, text: str, *, language: str = "de", seed: int = 0,
                 speed: float = 1.0, rest: bool = True) -> KeypointSequence:
        if not text.strip():
            raise ValueError("empty text")
        self.calls.append({"text": text, "language": language, "seed": seed, "speed": speed})
        clip = self.clips[seed % len(self.clips)]
        frames = min(clip.num_frames, max(10, int(12 * len(text.split()) / speed)))
        return clip.slice_frames(0, frames).copy(text=text)


@pytest.fixture(scope="module")
def lexicon(shared_data: Path) -> Lexicon:
    return Lexicon([shared_data / "fingerspelling", shared_data / "lexicon_sgg"])


@pytest.fixture()
def phoenix(shared_data: Path) -> PhoenixGenerator:
    return PhoenixGenerator(shared_data)


def test_sgg_sentence_is_four_lexicon_signs(lexicon: Lexicon):
    result = plan_and_generate("kleine kinder essen pizza", sign_language="sgg", lexicon=lexicon)
    assert isinstance(result, PlannedSigning)
    assert result.words == [("kleine", "lexicon"), ("kinder", "lexicon"), ("essen", "lexicon"),
                            ("pizza", "lexicon")]
    plan = result.sequence.meta["plan"]
    assert [p["text"] for p in plan] == ["kleine", "kinder", "essen", "pizza"]
    assert all(p["source"].endswith(f"sgg/{p['text']}.pose") for p in plan)
    # item ranges in order, inside the sequence, separated by the in-betweens
    edges = [(p["start"], p["stop"]) for p in plan]
    assert all(a < b for a, b in edges) and all(b1 <= a2 for (_, b1), (a2, _) in zip(edges, edges[1:]))
    assert edges[-1][1] <= result.sequence.num_frames
    joins = result.sequence.meta["joins"]
    assert len(joins) == 5  # rest -> kleine, three between signs, pizza -> rest
    assert [j["stop"] for j in joins[:-1]] == [p["start"] for p in plan]
    assert result.sequence.fps == 25.0 and result.sequence.meta["sign_language"] == "sgg"


def test_the_sign_keeps_its_recorded_length(lexicon: Lexicon):
    result = plan_and_generate("pizza", sign_language="sgg", lexicon=lexicon)
    item = result.sequence.meta["plan"][0]
    start, stop = item["recording_frames"]
    assert item["stop"] - item["start"] == stop - start
    faster = plan_and_generate("pizza", sign_language="sgg", lexicon=lexicon, speed=2.0)
    fast_item = faster.sequence.meta["plan"][0]
    assert abs((fast_item["stop"] - fast_item["start"]) - (stop - start) / 2) <= 1


def test_unknown_name_is_fingerspelled_in_gsg(lexicon: Lexicon, phoenix: PhoenixGenerator):
    result = plan_and_generate("Anna", sign_language="gsg", lexicon=lexicon, generator=phoenix)
    assert result.words == [("Anna", "fingerspelled")]
    letters = result.sequence.meta["plan"][0]["letters"]
    assert [l["letter"] for l in letters] == ["A", "N", "N", "A"]
    assert all("/fingerspelling/gsg/" in l["source"] for l in letters)
    assert phoenix.calls == []  # nothing left for the generator


def test_mixed_sentence_kinds_and_one_generator_call_per_phrase(lexicon: Lexicon,
                                                                 phoenix: PhoenixGenerator):
    result = plan_and_generate("morgen gewitter und Anna isst pizza", sign_language="sgg",
                               lexicon=lexicon, generator=phoenix, seed=3, speed=1.5)
    assert result.words == [("morgen", "generated"), ("gewitter", "generated"), ("und", "generated"),
                            ("Anna", "fingerspelled"), ("isst", "fingerspelled"),
                            ("pizza", "lexicon")]
    assert phoenix.calls == [{"text": "morgen gewitter und", "language": "de", "seed": 3,
                              "speed": 1.5}]
    kinds = [p["kind"] for p in result.sequence.meta["plan"]]
    assert kinds == ["generated", "fingerspelled", "fingerspelled", "lexicon"]


def test_markup_forces_spelling_and_the_generator(lexicon: Lexicon, phoenix: PhoenixGenerator):
    result = plan_and_generate("#Pizza [kleine kinder] essen", sign_language="sgg",
                               lexicon=lexicon, generator=phoenix)
    assert result.words == [("Pizza", "fingerspelled"), ("kleine", "generated"),
                            ("kinder", "generated"), ("essen", "lexicon")]
    assert [c["text"] for c in phoenix.calls] == ["kleine kinder"]
    letters = result.sequence.meta["plan"][0]["letters"]
    assert [l["letter"] for l in letters] == ["P", "I", "Z", "Z", "A"]
    with pytest.raises(PlanError, match=r"unbalanced \[ \]"):
        plan_and_generate("[kleine kinder", sign_language="sgg", lexicon=lexicon)


def test_numbers_acronyms_and_names(lexicon: Lexicon, phoenix: PhoenixGenerator):
    result = plan_and_generate("12 schauer", sign_language="gsg", lexicon=lexicon, generator=phoenix)
    assert result.words == [("12", "fingerspelled"), ("schauer", "generated")]
    assert [l["letter"] for l in result.sequence.meta["plan"][0]["letters"]] == \
        ["Z", "W", "ö", "L", "F"]
    result = plan_and_generate("ARD heute", sign_language="gsg", lexicon=lexicon, generator=phoenix)
    assert result.words[0] == ("ARD", "fingerspelled")
    # English does not capitalise nouns: a capital inside the sentence marks a name
    english = PhoenixGenerator.__new__(PhoenixGenerator)
    english.clips, english.calls = phoenix.clips, []
    result = plan_and_generate("today we meet Bob", sign_language="ase", lexicon=lexicon,
                               generator=english)
    assert result.words == [("today", "generated"), ("we", "generated"), ("meet", "generated"),
                            ("Bob", "fingerspelled")]
    assert english.calls[0]["language"] == "en"
    with pytest.raises(PlanError, match="cannot fingerspell the number '7' in cse"):
        plan_and_generate("#Eva 7", sign_language="cse", lexicon=lexicon, generator=phoenix)


def test_the_spoken_language_setting_decides_numbers_names_and_the_generators_language(
        lexicon: Lexicon, phoenix: PhoenixGenerator):
    def letters(result: PlannedSigning) -> list[str]:
        return [l["letter"].lower() for l in result.sequence.meta["plan"][0]["letters"]]

    auto = plan_and_generate("12 schauer", sign_language="gsg", lexicon=lexicon, generator=phoenix)
    english = plan_and_generate("12 schauer", sign_language="gsg", lexicon=lexicon,
                                generator=phoenix, spoken_language="en")
    assert letters(auto) == list("zwölf")            # auto: DGS is glossed from German
    assert letters(english) == list("twelve")        # the text says English: twelve
    assert [c["language"] for c in phoenix.calls] == ["de", "en"]
    # German capitalises nouns, English marks names: the same sentence plans differently
    german = plan_and_generate("morgen gibt es Gewitter", sign_language="gsg", lexicon=lexicon,
                               generator=phoenix, spoken_language="de")
    read_as_english = plan_and_generate("morgen gibt es Gewitter", sign_language="gsg",
                                        lexicon=lexicon, generator=phoenix, spoken_language="en")
    assert german.words[-1] == ("Gewitter", "generated")  # a German noun the generator knows
    assert read_as_english.words[-1] == ("Gewitter", "fingerspelled")  # a capital: a name
    with pytest.raises(PlanError, match="spoken language must be a 2- or 3-letter"):
        plan_and_generate("12", sign_language="gsg", lexicon=lexicon, generator=phoenix,
                          spoken_language="German!")


def test_a_character_tokenizer_decides_what_the_generator_knows(lexicon: Lexicon,
                                                                 phoenix: PhoenixGenerator,
                                                                 shared_data: Path):
    from signgen.model.text import Tokenizer
    texts = (shared_data / "phoenix14t_pt50" / "train.text").read_text(encoding="utf-8")
    del phoenix.known_words
    phoenix.tokenizer = Tokenizer.build(texts.splitlines(), mode="char", language="de")
    result = plan_and_generate("heute Zoë", sign_language="gsg", lexicon=lexicon, generator=phoenix)
    assert result.words == [("heute", "generated"), ("Zoë", "fingerspelled")]  # no 'ë' in training
    assert [l["letter"] for l in result.sequence.meta["plan"][1]["letters"]] == ["Z", "O", "E"]


def test_errors_name_the_problem(lexicon: Lexicon, phoenix: PhoenixGenerator):
    with pytest.raises(LexiconError, match=r"unknown sign language 'bsl'; available: ase.*bfi, csl"):
        plan_and_generate("hallo", sign_language="bsl", lexicon=lexicon, generator=phoenix)
    with pytest.raises(LexiconError, match="no letter for 'ø'.*gsg alphabet is"):
        plan_and_generate("#Søren", sign_language="gsg", lexicon=lexicon)
    with pytest.raises(PlanError, match="empty"):
        plan_and_generate("   ", sign_language="gsg", lexicon=lexicon)
    with pytest.raises(PlanError, match="speed must be between"):
        plan_and_generate("#Eva", sign_language="gsg", lexicon=lexicon, speed=0.0)


def test_generator_only_languages(lexicon: Lexicon, phoenix: PhoenixGenerator):
    result = plan_and_generate("today it rains", sign_language="bfi", lexicon=lexicon,
                               generator=phoenix)
    assert [k for _, k in result.words] == ["generated"] * 3
    assert phoenix.calls[0]["language"] == "en"
    with pytest.raises(PlanError, match="bfi has no fingerspelling alphabet.*alphabets: ase"):
        plan_and_generate("#Bob", sign_language="bfi", lexicon=lexicon, generator=phoenix)


def test_without_lexicon_folders_the_generator_signs_everything(phoenix: PhoenixGenerator):
    empty = Lexicon([])
    result = plan_and_generate("morgen gewitter", sign_language="gsg", lexicon=empty,
                               generator=phoenix)
    assert result.words == [("morgen", "generated"), ("gewitter", "generated")]
    assert phoenix.calls[0]["language"] == "de"
    with pytest.raises(PlanError, match="no lexicon folders were found.*SIGNGEN_LEXICON_DIRS"):
        plan_and_generate("#Eva", sign_language="gsg", lexicon=empty, generator=phoenix)


def test_lexicon_dirs_add_a_users_signs(tmp_path: Path, shared_data: Path):
    folder = tmp_path / "meine_gebaerden"
    folder.mkdir()
    shutil.copy(shared_data / "lexicon_sgg" / "sgg" / "essen.pose", folder / "essen.pose")
    (folder / "index.csv").write_text(
        "path,spoken_language,signed_language,start,end,words,glosses,priority\n"
        "essen.pose,de,gsg,0,0,guten appetit,GUTEN-APPETIT,0\n", encoding="utf-8")
    result = plan_and_generate("Guten Appetit #Eva", sign_language="gsg", lexicon_dirs=[folder])
    assert result.words == [("Guten", "lexicon"), ("Appetit", "lexicon"), ("Eva", "fingerspelled")]
    assert result.sequence.meta["plan"][0]["source"] == str((folder / "essen.pose").resolve())


def test_without_a_generator_the_plan_says_what_to_do(lexicon: Lexicon, monkeypatch,
                                                      tmp_path: Path):
    """No usable bundled checkpoint (an install without model/assets): a word that needs the
    generator gives a PlanError that says how to fingerspell it; spelling still works."""
    from signgen.model import inference
    missing = tmp_path / "assets" / "bundled.pt"
    monkeypatch.setattr(inference, "BUNDLED", missing)  # what Generator.load() falls back to
    monkeypatch.setattr(planner, "_BUNDLED", {})  # forget a generator loaded by other tests
    with pytest.raises(PlanError, match=r"neural generator cannot be loaded \(.*bundled\.pt.*\)"
                                        r".*mark words #word to fingerspell them"):
        plan_and_generate("guten morgen", sign_language="gsg", lexicon=lexicon)
    assert planner._BUNDLED == {}  # nothing half-loaded is kept
    # words that need no generator never load it
    result = plan_and_generate("#guten #morgen", sign_language="gsg", lexicon=lexicon)
    assert [kind for _, kind in result.words] == ["fingerspelled", "fingerspelled"]
    # a damaged checkpoint is reported the same way, naming the file
    missing.parent.mkdir()
    missing.write_bytes(b"not a checkpoint")
    with pytest.raises(PlanError, match=r"cannot be loaded \(.*bundled\.pt"):
        plan_and_generate("guten morgen", sign_language="gsg", lexicon=lexicon)


def test_with_the_real_bundled_generator(lexicon: Lexicon):
    from signgen.model import inference
    assert inference.BUNDLED.is_file(), f"the bundled checkpoint {inference.BUNDLED} is missing"
    result = plan_and_generate("#Eva morgen gewitter", sign_language="gsg", lexicon=lexicon, seed=1)
    assert result.words[0] == ("Eva", "fingerspelled")
    assert {kind for _, kind in result.words[1:]} <= {"generated", "fingerspelled"}
    generated = [p for p in result.sequence.meta["plan"] if p["kind"] == "generated"]
    for item in generated:
        assert item["stop"] > item["start"]
    assert np.isfinite(result.sequence.joints).all()
