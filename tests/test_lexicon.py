"""Lexicon folders: the shared fingerspelling alphabets and sgg signs, user folders, caching."""
from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from signgen.core.skeleton import L_SHOULDER, NECK, RIGHT_HAND_START, R_SHOULDER
from signgen.planner import lexicon as lexmod
from signgen.planner.lexicon import Lexicon, LexiconError, read_index

HEADER = "path,spoken_language,signed_language,start,end,words,glosses,priority\n"


@pytest.fixture(scope="module")
def shared_lexicon(shared_data: Path) -> Lexicon:
    return Lexicon([shared_data / "fingerspelling", shared_data / "lexicon_sgg"])


def _spelled(lexicon: Lexicon, lang: str, word: str) -> list[str]:
    return [e.words for e in lexicon.spell(lang, word)]


def test_shared_folders_load_with_their_kinds(shared_lexicon: Lexicon):
    kinds = {f.root.name: f.kind for f in shared_lexicon.folders}
    assert kinds == {"fingerspelling": "letters", "lexicon_sgg": "words"}
    assert len(shared_lexicon.languages()) == 20
    assert sum(len(f.entries) for f in shared_lexicon.folders if f.kind == "letters") == 626
    assert sorted(shared_lexicon.word_list("sgg")) == ["essen", "kinder", "kleine", "pizza"]
    assert shared_lexicon.word_list("gsg") == []  # gsg has letters only
    assert len(shared_lexicon.alphabet("gsg")) == 30


def test_greedy_longest_letters_as_the_index_defines_them(shared_lexicon: Lexicon):
    assert _spelled(shared_lexicon, "sgg", "Schach") == ["SCH", "A", "CH"]
    assert _spelled(shared_lexicon, "cse", "chata") == ["Ch", "A", "T", "A"]
    assert _spelled(shared_lexicon, "ise", "Pippo") == ["P", "I", "pp", "O"]
    assert _spelled(shared_lexicon, "gsg", "Straße") == ["S", "T", "R", "A", "ß", "E"]
    assert _spelled(shared_lexicon, "gsg", "Jürgen") == ["J", "ü", "R", "G", "E", "N"]
    assert _spelled(shared_lexicon, "csq", "Njegoš") == ["Nj", "E", "G", "O", "Š"]
    # Turkish dotted and dotless i are different letters; Greek final sigma is sigma
    assert _spelled(shared_lexicon, "tsm", "Iİıi") == ["I", "İ", "I", "İ"]
    assert _spelled(shared_lexicon, "gss", "Κώστας") == ["Κ", "Ω", "Σ", "Τ", "Α", "Σ"]
    # a diacritic the alphabet lacks falls back to its base letter; hyphens are not signed
    assert _spelled(shared_lexicon, "gsg", "René-Jo") == ["R", "E", "N", "E", "J", "O"]


def test_unknown_letters_and_languages_are_named(shared_lexicon: Lexicon):
    with pytest.raises(LexiconError, match=r"no letter for 'ø'.*gsg alphabet is: A ä B"):
        shared_lexicon.spell("gsg", "Søren")
    with pytest.raises(LexiconError, match=r"no letter for 'o'.*ukl alphabet is: А Б"):
        shared_lexicon.spell("ukl", "Olga")
    with pytest.raises(LexiconError, match=r"unknown sign language 'xyz'; available: ase, asq"):
        shared_lexicon.spell("xyz", "a")
    with pytest.raises(LexiconError, match="no letter for '2'"):
        shared_lexicon.spell("gsg", "R2D2")


def test_clip_is_on_the_primal_skeleton_at_25_fps(shared_lexicon: Lexicon):
    entry = shared_lexicon.letters["gsg"]["a"][0]
    clip = shared_lexicon.clip(entry)
    assert clip.fps == 25.0 and clip.meta["resampled_from_fps"] == 30.0
    source_frames = 22  # the file: 22 frames at 30 fps
    assert clip.num_frames == int((source_frames - 1) / 30 * 25) + 1
    assert np.allclose(clip.joints[:, NECK], 0.0, atol=1e-5)
    width = np.linalg.norm(clip.joints[:, L_SHOULDER, :2] - clip.joints[:, R_SHOULDER, :2], axis=-1)
    assert abs(np.median(width) - 1.0) < 0.02
    assert clip.joints[0, L_SHOULDER, 0] > 0 > clip.joints[0, R_SHOULDER, 0]  # +X = signer's left
    assert clip.mask[:, RIGHT_HAND_START].all() and not clip.mask[:, RIGHT_HAND_START - 21].any()
    assert clip.meta["lexicon_row"].endswith("index.csv line %d" % entry.line)
    assert entry.line == entry.row + 1  # the header is line 1 (no blank or multi-line rows)


def _user_folder(tmp_path: Path, shared_data: Path, rows: list[str], name: str = "mine") -> Path:
    folder = tmp_path / name
    (folder / "signs").mkdir(parents=True)
    shutil.copy(shared_data / "lexicon_sgg" / "sgg" / "pizza.pose", folder / "signs" / "pizza.pose")
    (folder / "index.csv").write_text(HEADER + "".join(r + "\n" for r in rows), encoding="utf-8")
    return folder


def test_start_end_trim_in_milliseconds(tmp_path: Path, shared_data: Path):
    folder = _user_folder(tmp_path, shared_data, [
        "signs/pizza.pose,de,gsg,0,0,pizza,PIZZA,0",
        "signs/pizza.pose,de,gsg,400,1200,pizza kurz,PIZZA,0",
        "signs/pizza.pose,de,gsg,0,99999,pizza lang,PIZZA,0"])
    lexicon = Lexicon([folder])
    whole, short, long = (lexicon.clip(e) for e in read_index(folder).entries)
    source = lexmod.read_pose_primal(folder / "signs" / "pizza.pose")
    assert (source.fps, source.num_frames) == (24.0, 53)
    assert whole.num_frames == int(52 / 24 * 25) + 1  # resampled to 25 fps
    assert short.num_frames == int((29 - 10 - 1) / 24 * 25) + 1  # source frames 10..28
    assert long.num_frames == whole.num_frames  # an end past the file is clipped to it
    # the trimmed clip starts at source frame round(0.4 s * 24) = 10
    assert np.allclose(short.joints[0], source.joints[10], atol=1e-5)
    assert lexicon.find_word("gsg", ["pizza", "kurz", "bitte"])[1] == 2  # longest phrase first


@pytest.mark.parametrize("rows, message", [
    (["signs/pizza.pose,de,gsg,0,0,pizza,PIZZA"], "wrong number of fields"),
    (["../outside.pose,de,gsg,0,0,x,X,0"], "line 2: path '../outside.pose' points outside"),
    (["/etc/passwd.pose,de,gsg,0,0,x,X,0"], "line 2: path '/etc/passwd.pose' must be relative"),
    (["signs/pizza.pose,de,gsg,0,0,pizza,P,0", "signs/none.pose,de,gsg,0,0,x,X,0"],
     "line 3: pose file 'signs/none.pose' does not exist"),
    (["signs/pizza.pose,de,gsg,0,0,pizza,P,0", "", "signs/none.pose,de,gsg,0,0,x,X,0"],
     "line 4: pose file 'signs/none.pose' does not exist"),  # the file's line, blank included
    (["signs/pizza.pose,de,gsg,zero,0,x,X,0"], "line 2: column 'start' must be an integer"),
    (["signs/pizza.pose,de,gsg,500,100,x,X,0"], "line 2: start/end must be ms"),
    (["signs/pizza.pose,de,gsg,0,0,,X,0"], "line 2: empty 'words'"),
    (["signs/pizza.pose,de,,0,0,x,X,0"], "line 2: empty 'signed_language'"),
    (["index.csv,de,gsg,0,0,x,X,0"], "is not a .pose file"),
    ([], "the index has no entries"),
])
def test_untrusted_index_rows_give_clear_errors(tmp_path: Path, shared_data: Path, rows, message):
    folder = _user_folder(tmp_path, shared_data, rows)
    with pytest.raises(LexiconError) as info:
        read_index(folder)
    assert message in str(info.value)
    assert str(folder / "index.csv") in str(info.value) or "index.csv" in str(info.value)


def test_missing_columns_and_folders(tmp_path: Path):
    folder = tmp_path / "bad"
    folder.mkdir()
    (folder / "index.csv").write_text("path,words\nx.pose,a\n", encoding="utf-8")
    with pytest.raises(LexiconError, match="missing column.*spoken_language, signed_language"):
        read_index(folder)
    with pytest.raises(LexiconError, match="lexicon folder not found"):
        read_index(tmp_path / "nowhere")
    with pytest.raises(LexiconError, match="no index.csv"):
        read_index(tmp_path)


def test_damaged_pose_file_names_the_row(tmp_path: Path, shared_data: Path):
    folder = _user_folder(tmp_path, shared_data, ["signs/pizza.pose,de,gsg,0,0,pizza,P,0"])
    (folder / "signs" / "pizza.pose").write_bytes(b"not a pose file at all")
    lexicon = Lexicon([folder])
    with pytest.raises(LexiconError, match=r"index.csv line 2: .*pizza.pose"):
        lexicon.clip(lexicon.words["gsg"]["pizza"][0])


def test_user_folder_first_and_priority(tmp_path: Path, shared_data: Path):
    mine = _user_folder(tmp_path, shared_data, ["signs/pizza.pose,de,sgg,0,0,pizza,MEINE,0"])
    lexicon = Lexicon([mine, shared_data / "lexicon_sgg"])
    assert lexicon.words["sgg"]["pizza"][0].glosses == "MEINE"  # earlier folder wins a tie
    better = _user_folder(tmp_path, shared_data, ["signs/pizza.pose,de,sgg,0,0,pizza,BESSER,5"],
                          name="better")
    lexicon = Lexicon([mine, better])
    assert lexicon.words["sgg"]["pizza"][0].glosses == "BESSER"  # higher priority wins


def test_disk_cache_is_npz_keyed_by_file_stat(tmp_path: Path, shared_data: Path, monkeypatch):
    folder = _user_folder(tmp_path, shared_data, ["signs/pizza.pose,de,gsg,0,0,pizza,P,0"])
    cache = tmp_path / "cache"
    first = Lexicon([folder], cache_dir=cache)
    clip = first.clip(first.words["gsg"]["pizza"][0])
    files = list(cache.glob("*.npz"))
    assert len(files) == 1
    with np.load(files[0], allow_pickle=False) as data:  # plain arrays, no pickled objects
        assert data["joints"].dtype == np.float32 and data["joints"].shape == clip.joints.shape

    def no_reading(path):
        raise AssertionError(f"read {path} although it is cached")

    monkeypatch.setattr(lexmod, "read_pose_primal", no_reading)
    second = Lexicon([folder], cache_dir=cache)
    again = second.clip(second.words["gsg"]["pizza"][0])
    assert np.array_equal(again.joints, clip.joints) and again.fps == 25.0
    # a changed file (new mtime) is read again
    pose = folder / "signs" / "pizza.pose"
    stat = pose.stat()
    os.utime(pose, ns=(stat.st_atime_ns, stat.st_mtime_ns + 10_000_000_000))
    third = Lexicon([folder], cache_dir=cache)
    with pytest.raises(AssertionError, match="although it is cached"):
        third.clip(third.words["gsg"]["pizza"][0])


def test_memory_cache_hands_out_copies(shared_lexicon: Lexicon):
    entry = shared_lexicon.words["sgg"]["kinder"][0]
    clip = shared_lexicon.clip(entry)
    clip.joints[:] = 123.0
    assert not np.allclose(shared_lexicon.clip(entry).joints, 123.0)
