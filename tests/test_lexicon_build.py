"""scripts/build_lexicon.py / model.lexicon_build on the ASL landmark set (development data:
built into tmp_path only, never into the repository) and the planner signing from it."""
from __future__ import annotations

import copy
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from signgen.core.io import load_keypoints
from signgen.core.skeleton import BONES
from signgen.planner import joins
from signgen.planner.lexicon import Lexicon, read_index
from signgen.planner.lexicon_build import LexiconBuildError, build_lexicon, collect_sources
from signgen.planner.planner import plan_and_generate

ROOT = Path(__file__).resolve().parents[1]
ASL = "asl_signs_mediapipe/signs"


@pytest.fixture(scope="module")
def asl_lexicon(tmp_path_factory, shared_data: Path) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("asl_lexicon")
    proc = subprocess.run([sys.executable, str(ROOT / "scripts" / "build_lexicon.py"),
                           str(shared_data / ASL), "--sign-language", "ase", "--out", str(out)],
                          cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    return out, summary


def test_build_writes_the_planner_format(asl_lexicon, shared_data: Path) -> None:
    out, summary = asl_lexicon
    assert summary["signs"] == 74 and summary["letters"] == 26 and summary["failed"] == 0
    words, letters = read_index(out), read_index(out / "letters")
    assert words.kind == "words" and letters.kind == "letters"
    assert {e.words for e in letters.entries} == set("ABCDEFGHIJKLMNOPQRSTUVWXYZ")
    assert "thank you" in {e.words for e in words.entries}
    assert all(e.signed_language == "ase" and e.spoken_language == "en" for e in words.entries)
    # the per-word both-hands share is recomputed here from the raw JSON (nothing is trimmed
    # from these tight dictionary clips: their hands are up from the first frame)
    report = {r["word"]: r for r in json.loads((out / "report.json").read_text())["per_word"]}
    for word in ("hello", "family", "bad", "now", "want"):
        raw = json.loads((shared_data / ASL / f"{word}.json").read_text())["frames"]
        both = np.mean([f["left_hand"] is not None and f["left_hand"][0] is not None
                        and f["right_hand"] is not None and f["right_hand"][0] is not None
                        for f in raw])
        assert report[word]["kept"] == [0, len(raw)]
        assert report[word]["both_hands"] == pytest.approx(both, abs=1e-3), word
    assert summary["both_hands"]["hello"] == 0.0 and summary["both_hands"]["family"] == 1.0


def test_signs_have_the_reference_proportions_and_keep_their_masks(asl_lexicon, shared_data):
    out, _ = asl_lexicon
    sign = load_keypoints(out / "water.pose", normalise=False, fill_gaps=False)[0]
    raw = load_keypoints(shared_data / ASL / "water.json", fill_gaps=False)[0]
    assert np.array_equal(sign.mask, raw.mask)  # missing stays missing, nothing invented
    seen = sign.mask
    lengths = []
    for b, (p, c) in enumerate(BONES):
        ok = seen[:, p] & seen[:, c]
        if ok.any():
            got = np.linalg.norm(sign.joints[ok, c] - sign.joints[ok, p], axis=-1)
            lengths.append(np.abs(got - joins.REFERENCE_BONE_LENGTHS[b]).max())
    assert max(lengths) < 1e-4  # every observed bone at the reference signer's length


def test_sentence_signs_known_words_spells_names_generates_the_rest(asl_lexicon) -> None:
    out, _ = asl_lexicon
    dirs = [str(out), str(out / "letters")]
    signing = plan_and_generate("hello mother, i need water now please", sign_language="ase",
                                lexicon_dirs=dirs)
    kinds = dict(signing.words)
    assert kinds == {"hello": "lexicon", "mother": "lexicon", "i": "generated",
                     "need": "lexicon", "water": "lexicon", "now": "lexicon",
                     "please": "lexicon"}
    plan = signing.sequence.meta["plan"]
    assert [Path(p["source"]).name for p in plan if p["kind"] == "lexicon"] == [
        "hello.pose", "mother.pose", "need.pose", "water.pose", "now.pose", "please.pose"]
    assert all(Path(p["source"]).parent == out for p in plan if p["kind"] == "lexicon")
    named = plan_and_generate("Hello Anna, thank you", sign_language="ase", lexicon_dirs=dirs)
    spelled = [p for p in named.sequence.meta["plan"] if p["kind"] == "fingerspelled"]
    assert [p["text"] for p in spelled] == ["Anna"]
    assert [(l["letter"], Path(l["source"]).relative_to(out).as_posix())
            for l in spelled[0]["letters"]] == [
        ("A", "letters/a.pose"), ("N", "letters/n.pose"), ("N", "letters/n.pose"),
        ("A", "letters/a.pose")]
    assert dict(named.words)["thank"] == "lexicon"


def test_rest_frames_are_trimmed_and_bad_items_reported(tmp_path: Path, shared_data: Path):
    raw = json.loads((shared_data / ASL / "mother.json").read_text())
    rest = copy.deepcopy(raw["frames"][0])
    rest["left_hand"] = rest["right_hand"] = None
    for k in (13, 14, 15, 16):  # elbows and wrists hang down: y grows downward in the image
        rest["pose"][k][1] = min(rest["pose"][k][1] + 0.6, 0.99)
    raw["frames"] = [rest] * 5 + raw["frames"] + [rest] * 7
    source = tmp_path / "recordings"
    source.mkdir()
    (source / "mother.json").write_text(json.dumps(raw))
    (source / "broken.json").write_text('{"frames": [{"pose": [[0, 0, 0]]}]}')
    csv = tmp_path / "list.csv"
    csv.write_text("word,file\nmom,recordings/mother.json\nwater,"
                   f"{shared_data / ASL / 'water.json'}\n")
    summary = build_lexicon(source, tmp_path / "lex", "ase")
    by_word = {r["word"]: r for r in summary["per_word"]}
    assert by_word["mother"]["kept"] == [5, 5 + 57] and by_word["mother"]["frames"] == 69
    assert by_word["broken"]["status"] == "failed" and "broken.json" in by_word["broken"]["error"]
    assert summary["signs"] == 1 and summary["failed"] == 1
    from_csv = build_lexicon(csv, tmp_path / "lex_csv", "ase")
    assert sorted(e.words for e in read_index(tmp_path / "lex_csv").entries) == ["mom", "water"]
    assert from_csv["failed"] == 0
    lexicon = Lexicon([tmp_path / "lex_csv"])
    clip = lexicon.clip(lexicon.find_word("ase", ["mom"])[0])
    assert clip.num_frames == 1 + int(56 / 29.97 * 25)  # the 57 kept frames, at 25 fps
    (tmp_path / "empty").mkdir()
    with pytest.raises(LexiconBuildError, match="no recordings"):
        collect_sources(tmp_path / "empty")
