"""pose-format reader/writer on the real DGS, lexicon and fingerspelling samples."""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from signgen.core.io.posefile import read_pose, write_pose
from signgen.core.sequence import KeypointError
from signgen.core.skeleton import (HAND_START, L_ELBOW, L_SHOULDER, L_WRIST, NECK, NOSE, R_ELBOW,
                                   R_SHOULDER, R_WRIST)


def _files(shared_data: Path) -> dict[str, list[Path]]:
    rows = list(csv.DictReader((shared_data / "fingerspelling" / "index.csv").open()))
    spelling = [shared_data / "fingerspelling" / r["path"] for r in rows[::40]]
    return {"dgs": sorted((shared_data / "dgs_corpus_sample").glob("*/*.pose")),
            "lexicon": sorted((shared_data / "lexicon_sgg").glob("*/*.pose")),
            "fingerspelling": spelling}


@pytest.fixture(scope="module")
def pose_files(shared_data: Path) -> dict[str, list[Path]]:
    files = _files(shared_data)
    assert len(files["dgs"]) == 32 and len(files["lexicon"]) == 4
    assert len(files["fingerspelling"]) > 10
    return files


def _frac(condition: np.ndarray, valid: np.ndarray) -> float:
    return float(condition[valid].mean())


def test_layouts_and_fps(pose_files: dict[str, list[Path]]) -> None:
    fps_seen = set()
    for kind, files in pose_files.items():
        for path in files:
            seq = read_pose(path)[0]
            assert seq.joints.shape == (seq.num_frames, 50, 3)
            assert seq.meta["layout"] == "mediapipe_holistic" and seq.meta["format"] == "pose"
            fps_seen.add(seq.fps)
            if kind == "fingerspelling":
                assert seq.meta["nose_from"] == "pose NOSE"
            else:
                assert "face mesh" in seq.meta["nose_from"]
    assert 24.0 in fps_seen and 25.0 in fps_seen  # both rates exist in the samples


def test_anatomy(pose_files: dict[str, list[Path]]) -> None:
    elbow_fractions: list[float] = []
    for files in pose_files.values():
        for path in files:
            seq = read_pose(path)[0]
            j, m = seq.joints, seq.mask
            # the person's left is +X
            assert _frac(j[:, L_SHOULDER, 0] > 0, m[:, L_SHOULDER]) == 1.0, path
            assert _frac(j[:, R_SHOULDER, 0] < 0, m[:, R_SHOULDER]) == 1.0, path
            assert _frac(j[:, NOSE, 1] > j[:, NECK, 1], m[:, NOSE]) == 1.0, path  # up = +Y
            for elbow, shoulder in ((L_ELBOW, L_SHOULDER), (R_ELBOW, R_SHOULDER)):
                valid = m[:, elbow] & (seq.confidence[:, elbow] > 0.5)
                if valid.sum() >= 5:  # elbows below the shoulders in most frames
                    below = _frac(j[:, elbow, 1] < j[:, shoulder, 1], valid)
                    assert below > 0.5, path
                    elbow_fractions.append(below)
            for side, wrist in (("left", L_WRIST), ("right", R_WRIST)):
                root = HAND_START[side]
                seen = m[:, root]
                if seen.any():  # hand root on its own arm's wrist
                    assert np.abs(j[seen, root] - j[seen, wrist]).max() < 1e-5, path
    assert np.mean(elbow_fractions) > 0.9


def test_hands_in_front_where_depth_is_real(pose_files: dict[str, list[Path]]) -> None:
    """Lexicon and fingerspelling files carry MediaPipe depth: the signing hand is in front of
    the neck (+Z). (The DGS sample's depth is flattened, wrists sit at the face's depth.)"""
    fractions = []
    for path in pose_files["lexicon"] + pose_files["fingerspelling"]:
        seq = read_pose(path)[0]
        for side in ("left", "right"):
            middle = HAND_START[side] + 9
            seen = seq.mask[:, middle]
            if seen.sum() >= 5:
                fractions.append(_frac(seq.joints[:, middle, 2] > 0, seen))
    fractions_array = np.array(fractions)
    assert len(fractions) >= 10
    assert (fractions_array > 0.5).mean() >= 0.9 and fractions_array.mean() > 0.85


def test_left_hand_attaches_to_left_wrist(pose_files: dict[str, list[Path]]) -> None:
    """In the raw file, LEFT_HAND_LANDMARKS' wrist is nearer POSE LEFT_WRIST than RIGHT_WRIST."""
    from pose_format import Pose

    for path in pose_files["lexicon"] + pose_files["fingerspelling"][:6]:
        pose = Pose.read(path.read_bytes())
        data = np.ma.getdata(pose.body.data[:, 0])[..., :2]
        conf = pose.body.confidence[:, 0]
        idx = {(c.name, p): None for c in pose.header.components for p in c.points}
        names = list(idx)
        lw = names.index(("POSE_LANDMARKS", "LEFT_WRIST"))
        rw = names.index(("POSE_LANDMARKS", "RIGHT_WRIST"))
        for comp, own, other in (("LEFT_HAND_LANDMARKS", lw, rw), ("RIGHT_HAND_LANDMARKS", rw, lw)):
            h = names.index((comp, "WRIST"))
            seen = (conf[:, h] > 0) & (conf[:, own] > 0.5) & (conf[:, other] > 0.5)
            if seen.sum() < 3:
                continue
            d_own = np.linalg.norm(data[seen, h] - data[seen, own], axis=-1)
            d_other = np.linalg.norm(data[seen, h] - data[seen, other], axis=-1)
            assert (d_own < d_other).mean() > 0.9, (path, comp)


def test_missing_hands_are_masked(pose_files: dict[str, list[Path]]) -> None:
    seq = read_pose(pose_files["lexicon"][1])[0]  # kinder.pose: the left hand never seen
    assert not seq.mask[:, HAND_START["left"]:HAND_START["left"] + 21].any()
    assert (seq.joints[~seq.mask] == 0).all()
    assert seq.mask[:, HAND_START["right"]].any()


@pytest.mark.parametrize("kind", ["dgs", "lexicon", "fingerspelling"])
def test_round_trip_is_exact(pose_files: dict[str, list[Path]], kind: str, tmp_path: Path) -> None:
    path = pose_files[kind][0]
    first = read_pose(path)[0]
    write_pose(first, tmp_path / "a.pose")
    second = read_pose(tmp_path / "a.pose")[0]
    assert second.meta["layout"] == "signgen50"
    np.testing.assert_array_equal(second.confidence, first.confidence)
    np.testing.assert_allclose(second.joints, first.joints, atol=2e-6)
    assert second.fps == pytest.approx(first.fps)
    write_pose(second, tmp_path / "b.pose")
    third = read_pose(tmp_path / "b.pose")[0]
    np.testing.assert_allclose(third.joints, second.joints, atol=2e-6)


def test_written_header_opens_in_pose_format(pose_files: dict[str, list[Path]],
                                             tmp_path: Path) -> None:
    from pose_format import Pose

    seq = read_pose(pose_files["dgs"][0])[0]
    write_pose(seq, tmp_path / "x.pose")
    pose = Pose.read((tmp_path / "x.pose").read_bytes())
    names = [c.name for c in pose.header.components]
    assert names == ["SIGNGEN_UPPER_BODY", "SIGNGEN_LEFT_HAND", "SIGNGEN_RIGHT_HAND"]
    assert pose.body.data.shape == (seq.num_frames, 1, 50, 3)
    hand = pose.header.components[1]
    assert len(hand.limbs) == 20 and hand.points[5] == "INDEX_FINGER_MCP"
    # drawn upright in image coordinates: the nose above (smaller y than) the neck
    body = pose.header.components[0]
    nose, neck = body.points.index("NOSE"), body.points.index("NECK")
    assert (pose.body.data[:, 0, nose, 1] < pose.body.data[:, 0, neck, 1]).all()


def test_bad_pose_files(pose_files: dict[str, list[Path]], tmp_path: Path) -> None:
    good = pose_files["lexicon"][0].read_bytes()
    cases = {"empty.pose": b"", "truncated.pose": good[: len(good) // 2],
             "garbage.pose": b"\x00\x01not a pose file at all" * 10}
    for name, data in cases.items():
        path = tmp_path / name
        path.write_bytes(data)
        with pytest.raises(KeypointError) as info:
            read_pose(path)
        assert str(path) in str(info.value)
    with pytest.raises(KeypointError, match="no such file"):
        read_pose(tmp_path / "missing.pose")


def test_unknown_layout(tmp_path: Path) -> None:
    from pose_format import Pose
    from pose_format.numpy.pose_body import NumPyPoseBody
    from pose_format.pose_header import PoseHeader, PoseHeaderComponent, PoseHeaderDimensions

    component = PoseHeaderComponent("BODY_135", [f"P{k}" for k in range(4)], [(0, 1)],
                                    [(255, 0, 0)], "XYC")
    header = PoseHeader(0.2, PoseHeaderDimensions(100, 100, 0), [component])
    body = NumPyPoseBody(25.0, np.ones((3, 1, 4, 2), np.float32), np.ones((3, 1, 4), np.float32))
    path = tmp_path / "other.pose"
    with path.open("wb") as handle:
        Pose(header, body).write(handle)
    with pytest.raises(KeypointError, match="unknown pose layout.*BODY_135"):
        read_pose(path)


def test_nan_in_detected_points(pose_files: dict[str, list[Path]], tmp_path: Path) -> None:
    seq = read_pose(pose_files["dgs"][0])[0]
    write_pose(seq, tmp_path / "ok.pose")
    from pose_format import Pose

    pose = Pose.read((tmp_path / "ok.pose").read_bytes())
    pose.body.data[2, 0, 5, 0] = np.nan
    with (tmp_path / "nan.pose").open("wb") as handle:
        pose.write(handle)
    with pytest.raises(KeypointError, match="NaN"):
        read_pose(tmp_path / "nan.pose")


def test_text_from_sidecars(shared_data: Path) -> None:
    dgs = read_pose(shared_data / "dgs_corpus_sample" / "train" / "train_10_original.pose")[0]
    assert dgs.text == "Ich hatte dann nicht sofort einen Beruf gefunden."
    assert dgs.gloss.split()[0] == "ICH1" and dgs.meta["dataset"] == "dgs_corpus"
    assert dgs.meta["split"] == "train" and dgs.meta["english"].startswith("I couldn")
    word = read_pose(shared_data / "lexicon_sgg" / "sgg" / "kinder.pose")[0]
    assert (word.text, word.gloss, word.meta["signed_language"]) == ("kinder", "Kinder", "sgg")
    letter = read_pose(shared_data / "fingerspelling" / "ase"
                       / "fs-stse28e9ac023b0e29ca0a3acc12dc46540.pose")[0]
    assert letter.text == "A" and letter.meta["dataset"] == "fingerspelling"


def _rewrite(source: Path, target: Path, order: list[str], face_points: int = 0,
             drop_z: bool = False) -> None:
    """A copy of `source` with its components reordered (and optionally a synthetic face mesh
    of `face_points` named points, or 2-D points), to check the mapping goes by names."""
    from pose_format import Pose
    from pose_format.numpy.pose_body import NumPyPoseBody
    from pose_format.pose_header import PoseHeader, PoseHeaderComponent

    pose = Pose.read(source.read_bytes())
    data = np.ma.getdata(pose.body.data)
    conf = np.asarray(pose.body.confidence)
    parts, offset = {}, 0
    for c in pose.header.components:
        parts[c.name] = (c, data[:, :, offset:offset + len(c.points)],
                         conf[:, :, offset:offset + len(c.points)])
        offset += len(c.points)
    if face_points:
        pose_xyz = parts["POSE_LANDMARKS"][1]
        nose = pose_xyz[:, :, parts["POSE_LANDMARKS"][0].points.index("NOSE")]
        face = np.repeat(nose[:, :, None], face_points, axis=2) + 1.0  # nose tip = point "1"
        face[:, :, 1] = nose
        face_c = np.ones(face.shape[:3], np.float32)
        header = PoseHeaderComponent("FACE_LANDMARKS", [str(k) for k in range(face_points)],
                                     [], [(255, 255, 255)], "XYZC")
        parts["FACE_LANDMARKS"] = (header, face, face_c)
    comps, arrays, confs = [], [], []
    for name in order:
        c, d, k = parts[name]
        fmt = "XYC" if drop_z else "XYZC"
        comps.append(PoseHeaderComponent(c.name, list(c.points), list(c.limbs), list(c.colors),
                                         fmt))
        arrays.append(d[..., :2] if drop_z else d)
        confs.append(k)
    body = NumPyPoseBody(pose.body.fps, np.concatenate(arrays, axis=2).astype(np.float32),
                         np.concatenate(confs, axis=2).astype(np.float32))
    with target.open("wb") as handle:
        Pose(PoseHeader(0.2, pose.header.dimensions, comps), body).write(handle)


def test_mapping_goes_by_names_not_offsets(pose_files: dict[str, list[Path]],
                                           tmp_path: Path) -> None:
    source = pose_files["fingerspelling"][0]  # POSE_LANDMARKS 33 + both hands
    original = read_pose(source)[0]
    target = tmp_path / "reordered.pose"
    _rewrite(source, target, ["RIGHT_HAND_LANDMARKS", "LEFT_HAND_LANDMARKS", "POSE_LANDMARKS"])
    again = read_pose(target)[0]
    np.testing.assert_allclose(again.joints, original.joints, atol=1e-5)
    np.testing.assert_array_equal(again.mask, original.mask)


def test_full_holistic_with_face_mesh(pose_files: dict[str, list[Path]], tmp_path: Path) -> None:
    source = pose_files["fingerspelling"][0]
    target = tmp_path / "holistic.pose"
    _rewrite(source, target, ["POSE_LANDMARKS", "FACE_LANDMARKS", "LEFT_HAND_LANDMARKS",
                              "RIGHT_HAND_LANDMARKS"], face_points=468)
    seq = read_pose(target)[0]
    assert seq.meta["nose_from"] == "pose NOSE"  # the pose's own nose wins over the mesh
    np.testing.assert_allclose(seq.joints, read_pose(source)[0].joints, atol=1e-5)


def test_two_dimensional_pose_file(pose_files: dict[str, list[Path]], tmp_path: Path) -> None:
    source = pose_files["fingerspelling"][0]
    target = tmp_path / "flat.pose"
    _rewrite(source, target, ["POSE_LANDMARKS", "LEFT_HAND_LANDMARKS", "RIGHT_HAND_LANDMARKS"],
             drop_z=True)
    seq = read_pose(target)[0]
    assert seq.meta["is_2d"] is True and np.all(seq.joints[..., 2] == 0)
    assert (seq.joints[seq.mask[:, L_SHOULDER], L_SHOULDER, 0] > 0).all()


def test_nose_from_face_mesh_tip(pose_files: dict[str, list[Path]], tmp_path: Path) -> None:
    """Without a pose NOSE, the face mesh's nose tip (point "1") is the nose, at neck depth."""
    from pose_format import Pose

    source = pose_files["dgs"][0]
    pose = Pose.read(source.read_bytes())
    face = next(c for c in pose.header.components if c.name == "FACE_LANDMARKS")
    face.points[face.points.index("4") if "4" in face.points else 3] = "1"
    target = tmp_path / "tip.pose"
    with target.open("wb") as handle:
        pose.write(handle)
    seq = read_pose(target, normalise=False)[0]
    assert seq.meta["nose_from"] == "face mesh point 1"
    names = [(c.name, p) for c in pose.header.components for p in c.points]
    raw = np.ma.getdata(pose.body.data[:, 0, names.index(("FACE_LANDMARKS", "1"))])
    np.testing.assert_allclose(seq.joints[:, NOSE, :2], raw[:, :2] * [1, -1], atol=1e-3)
    np.testing.assert_allclose(seq.joints[:, NOSE, 2], seq.joints[:, NECK, 2])


def test_wrong_point_dimension(tmp_path: Path) -> None:
    from pose_format import Pose
    from pose_format.numpy.pose_body import NumPyPoseBody
    from pose_format.pose_header import PoseHeader, PoseHeaderComponent, PoseHeaderDimensions

    names = ["LEFT_SHOULDER", "RIGHT_SHOULDER", "LEFT_ELBOW", "RIGHT_ELBOW", "LEFT_WRIST",
             "RIGHT_WRIST"]
    component = PoseHeaderComponent("POSE_LANDMARKS", names, [], [(255, 0, 0)], "XYZWC")
    header = PoseHeader(0.2, PoseHeaderDimensions(100, 100, 0), [component])
    body = NumPyPoseBody(25.0, np.ones((3, 1, 6, 4), np.float32), np.ones((3, 1, 6), np.float32))
    path = tmp_path / "four.pose"
    with path.open("wb") as handle:
        Pose(header, body).write(handle)
    with pytest.raises(KeypointError, match="4 dimensions"):
        read_pose(path)
