"""PT .skels reader on the real PHOENIX14T sample: layout, axes by anatomy, metadata."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from signgen.core.io.skels import read_skels
from signgen.core.kinematics import bone_lengths
from signgen.core.sequence import KeypointError
from signgen.core.skeleton import (BONE_NAMES, L_ELBOW, L_SHOULDER, L_WRIST, LEFT_HAND_START,
                                   NECK, NOSE, R_ELBOW, R_SHOULDER, R_WRIST, RIGHT_HAND_START)


@pytest.fixture(scope="module")
def phoenix(shared_data: Path) -> Path:
    return shared_data / "phoenix14t_pt50"


def test_reads_every_split_with_sidecars(phoenix: Path) -> None:
    total = 0
    for split in ("train", "dev", "test"):
        seqs = read_skels(phoenix / f"{split}.skels")
        texts = (phoenix / f"{split}.text").read_text(encoding="utf-8").splitlines()
        glosses = (phoenix / f"{split}.gloss").read_text(encoding="utf-8").splitlines()
        ids = (phoenix / f"{split}.files").read_text(encoding="utf-8").splitlines()
        assert len(seqs) == len(texts) == 5
        for seq, text, gloss, name in zip(seqs, texts, glosses, ids):
            assert seq.joints.shape == (seq.num_frames, 50, 3)
            assert seq.text == text.strip() and seq.gloss == gloss.strip()
            assert seq.meta["dataset"] == "phoenix14t" and seq.meta["split"] == split
            assert seq.meta["id"] == name.split("/")[-1] and seq.meta["format"] == "pt_skels"
            assert seq.fps == 25.0 and seq.mask.all()
            assert seq.meta["signer"].startswith("Signer")  # from annotations/phoenix14t.*.tsv
            total += seq.num_frames
    assert total == 1942  # DATA.md: 1,942 frames


def test_prefix_and_frame_count_match_the_file(phoenix: Path) -> None:
    by_prefix = read_skels(phoenix / "dev")
    by_file = read_skels(phoenix / "dev.skels")
    first_line = (phoenix / "dev.skels").read_text().split("\n")[0].split()
    assert by_prefix[0].num_frames == len(first_line) // 151
    np.testing.assert_array_equal(by_prefix[0].joints, by_file[0].joints)


def test_axes_by_anatomy(phoenix: Path) -> None:
    for seq in read_skels(phoenix / "train", normalise=False):
        j = seq.joints
        assert np.abs(j[:, NECK]).max() < 1e-4  # neck at the origin in the PT data
        assert (j[:, L_SHOULDER, 0] > 0).all() and (j[:, R_SHOULDER, 0] < 0).all()
        assert (j[:, NOSE, 1] > j[:, NECK, 1]).all()  # nose above the neck: +Y is up
        assert (j[:, L_ELBOW, 1] < j[:, L_SHOULDER, 1]).mean() > 0.9
        assert (j[:, R_ELBOW, 1] < j[:, R_SHOULDER, 1]).mean() > 0.9
        # hands in front of the body (+Z forward) in most frames
        assert (j[:, LEFT_HAND_START + 9, 2] > 0).mean() > 0.8
        assert (j[:, RIGHT_HAND_START + 9, 2] > 0).mean() > 0.8
        # hand roots on their own wrists: near (the PT lifting leaves them ~0.16 shoulder
        # widths apart) and always nearer their own wrist than the other one
        width = np.linalg.norm(j[:, L_SHOULDER] - j[:, R_SHOULDER], axis=-1)
        for root, own, other in ((LEFT_HAND_START, L_WRIST, R_WRIST),
                                 (RIGHT_HAND_START, R_WRIST, L_WRIST)):
            d_own = np.linalg.norm(j[:, root] - j[:, own], axis=-1)
            d_other = np.linalg.norm(j[:, root] - j[:, other], axis=-1)
            assert (d_own < 0.25 * width).all() and (d_own < d_other).all()

def test_normalised_shoulder_width_and_stable_arm_bones(phoenix: Path) -> None:
    arm = [BONE_NAMES.index(n) for n in ("right_shoulder->right_elbow", "right_elbow->right_wrist",
                                         "left_shoulder->left_elbow", "left_elbow->left_wrist")]
    for seq in read_skels(phoenix / "test"):
        width = np.linalg.norm(seq.joints[:, L_SHOULDER] - seq.joints[:, R_SHOULDER], axis=-1)
        assert np.median(width) == pytest.approx(1.0, abs=1e-5)
        lengths = bone_lengths(seq.joints)[:, arm]
        assert (lengths.std(axis=0) / lengths.mean(axis=0) < 0.05).all()


def _write(tmp_path: Path, text: str, name: str = "bad") -> Path:
    path = tmp_path / f"{name}.skels"
    path.write_text(text)
    return path


def test_bad_skels(tmp_path: Path, phoenix: Path) -> None:
    line = (phoenix / "dev.skels").read_text().split("\n")[0]
    cases = {
        "empty": "",
        "truncated": line[: len(line) // 2 - 7],
        "text": line.replace(" ", " x ", 1),
        "nan": line.replace(line.split()[3], "nan", 1),
        "blank_line": line + "\n\n" + line + "\n",
        "no_counter": " ".join(line.split()[:150]) * 1,
    }
    for name, text in cases.items():
        path = _write(tmp_path, text, name)
        with pytest.raises(KeypointError) as info:
            read_skels(path)
        assert str(path) in str(info.value), name
    with pytest.raises(KeypointError, match="not found"):
        read_skels(tmp_path / "missing_prefix")
    ok = _write(tmp_path, line + "\n", "split")
    (tmp_path / "split.text").write_text("one\ntwo\n")
    with pytest.raises(KeypointError, match="2 lines"):
        read_skels(ok)
