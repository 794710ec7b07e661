"""SignGen .npz and BVH: exact round trips, rotations that reproduce positions, bad input."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from signgen.core.io.bvh import NODES, read_bvh, read_bvh_positions, rest_offsets, write_bvh
from signgen.core.io.npz import read_npz, write_npz
from signgen.core.io.posefile import read_pose
from signgen.core.io.skels import read_skels
from signgen.core.kinematics import bone_vectors
from signgen.core.sequence import KeypointError, KeypointSequence
from signgen.core.skeleton import JOINT_NAMES, NUM_JOINTS, PARENTS


@pytest.fixture(scope="module")
def phoenix(shared_data: Path) -> list[KeypointSequence]:
    return read_skels(shared_data / "phoenix14t_pt50" / "dev")


def test_npz_round_trip(phoenix: list[KeypointSequence], shared_data: Path, tmp_path: Path) -> None:
    for seq in [phoenix[0], read_pose(shared_data / "lexicon_sgg" / "sgg" / "kinder.pose")[0]]:
        write_npz(seq, tmp_path / "a.npz")
        back = read_npz(tmp_path / "a.npz", normalise=False)[0]
        np.testing.assert_array_equal(back.joints, seq.joints)
        np.testing.assert_array_equal(back.confidence, seq.confidence)
        assert (back.fps, back.text, back.gloss) == (seq.fps, seq.text, seq.gloss)
        assert back.meta["written_from"]["source"] == seq.meta["source"]
        assert back.meta.get("id") == seq.meta.get("id") and back.meta["format"] == "npz"


def test_npz_refuses_pickles_and_bad_content(tmp_path: Path) -> None:
    good = dict(joints=np.zeros((4, 50, 3), np.float32), confidence=np.ones((4, 50), np.float32),
                fps=np.float64(25.0))
    good["joints"][:, 5, 0], good["joints"][:, 2, 0] = 0.5, -0.5
    cases = {
        "pickle": dict(good, meta=np.array([{"evil": 1}], dtype=object)),
        "shape": dict(good, joints=np.zeros((4, 49, 3), np.float32)),
        "nan": dict(good, joints=np.where(np.arange(50)[None, :, None] == 3, np.nan,
                                          good["joints"])),
        "conf": dict(good, confidence=np.full((4, 50), 2.0, np.float32)),
        "missing": {"joints": good["joints"]},
        "meta": dict(good, meta=np.str_("{not json")),
    }
    for name, arrays in cases.items():
        path = tmp_path / f"{name}.npz"
        np.savez(path, **arrays)
        with pytest.raises(KeypointError) as info:
            read_npz(path)
        assert str(path) in str(info.value), name
    (tmp_path / "zip.npz").write_bytes(b"PK\x03\x04 broken zip")
    with pytest.raises(KeypointError, match="zip.npz"):
        read_npz(tmp_path / "zip.npz")
    np.savez(tmp_path / "ok.npz", **good)
    assert read_npz(tmp_path / "ok.npz")[0].num_frames == 4


def _rigid(seq: KeypointSequence) -> KeypointSequence:
    """The same motion with every bone at its median length (rebuilt outwards from the neck)."""
    lengths = np.median(np.linalg.norm(seq.joints - seq.joints[:, np.maximum(PARENTS, 0)], axis=-1),
                        axis=0)
    joints = np.zeros_like(seq.joints, dtype=np.float64)
    order = sorted(range(NUM_JOINTS), key=lambda j: _depth(j))
    for j in order:
        p = PARENTS[j]
        if p < 0:
            joints[:, j] = seq.joints[:, j]
            continue
        v = seq.joints[:, j] - seq.joints[:, p]
        n = np.linalg.norm(v, axis=-1, keepdims=True)
        joints[:, j] = joints[:, p] + np.where(n > 1e-9, v / np.maximum(n, 1e-12), 0) * lengths[j]
    return seq.copy(joints=joints.astype(np.float32))


def _depth(j: int) -> int:
    depth = 0
    while PARENTS[j] >= 0:
        j, depth = int(PARENTS[j]), depth + 1
    return depth


def _bvh_joints(path: Path) -> np.ndarray:
    names, positions, _ = read_bvh_positions(path)
    return positions[:, [names.index(n) for n in JOINT_NAMES]]


def test_bvh_reproduces_rigid_motion_exactly(phoenix: list[KeypointSequence],
                                             tmp_path: Path) -> None:
    seq = _rigid(phoenix[1])
    write_bvh(seq, tmp_path / "r.bvh")
    error = np.linalg.norm(_bvh_joints(tmp_path / "r.bvh") - seq.joints, axis=-1)
    assert error.max() < 1e-4  # 6-decimal text is the only loss


def test_bvh_on_real_data(phoenix: list[KeypointSequence], tmp_path: Path) -> None:
    seq = phoenix[1]
    path = write_bvh(seq, tmp_path / "p.bvh")
    text = path.read_text()
    assert text.startswith("HIERARCHY\nROOT neck") and f"Frames: {seq.num_frames}" in text
    assert "Frame Time: 0.04000000" in text
    fk = _bvh_joints(path)
    # every bone points exactly where the data's does; only length changes are lost
    got, want = bone_vectors(fk), bone_vectors(seq.joints)
    cos = np.sum(got * want, -1) / (np.linalg.norm(got, axis=-1) * np.linalg.norm(want, axis=-1))
    assert np.degrees(np.arccos(np.clip(cos, -1, 1))).max() < 0.05
    error = np.linalg.norm(fk - seq.joints, axis=-1)
    assert error.mean() < 0.03 and error.max() < 0.2
    back = read_bvh(path, normalise=False)[0]
    np.testing.assert_allclose(back.joints, fk, atol=1e-6)
    assert back.fps == pytest.approx(25.0)


def test_bvh_with_a_hand_never_seen(shared_data: Path, tmp_path: Path) -> None:
    seq = read_pose(shared_data / "lexicon_sgg" / "sgg" / "kinder.pose")[0]  # no left hand
    offsets = rest_offsets(seq)
    assert np.isfinite(offsets).all()
    # the unseen left hand borrows the right hand's mirrored rest shape
    left = JOINT_NAMES.index("left_hand_index_mcp")
    right = JOINT_NAMES.index("right_hand_index_mcp")
    np.testing.assert_allclose(offsets[left] * [-1, 1, 1], offsets[right])
    fk = _bvh_joints(write_bvh(seq, tmp_path / "k.bvh"))
    assert np.isfinite(fk).all()
    # bones seen in a frame still point where the data's do (MediaPipe hand lengths vary
    # ~30 %, so positions drift by that much; directions do not)
    from signgen.core.kinematics import bone_mask

    seen = bone_mask(seq.mask)
    got, want = bone_vectors(fk)[seen], bone_vectors(seq.joints)[seen]
    cos = np.sum(got * want, -1) / (np.linalg.norm(got, axis=-1) * np.linalg.norm(want, axis=-1))
    assert seen.sum() > 800 and np.degrees(np.arccos(np.clip(cos, -1, 1))).max() < 0.1


def test_bad_bvh(tmp_path: Path, phoenix: list[KeypointSequence]) -> None:
    good = write_bvh(phoenix[0], tmp_path / "g.bvh").read_text()
    cases = {"empty.bvh": "", "nohier.bvh": "MOTION\n", "short.bvh": good[: len(good) - 200],
             "text.bvh": good.replace("OFFSET", "OFFSET x", 1)}
    for name, text in cases.items():
        path = tmp_path / name
        path.write_text(text)
        with pytest.raises(KeypointError) as info:
            read_bvh(path)
        assert str(path) in str(info.value), name


def test_bvh_opens_in_blender(phoenix: list[KeypointSequence], tmp_path: Path) -> None:
    """Blender's own BVH importer puts the bones where our forward kinematics does."""
    bpy = pytest.importorskip("bpy")
    import addon_utils

    seq = phoenix[0]
    path = write_bvh(seq, tmp_path / "b.bvh")
    fk = _bvh_joints(path)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    addon_utils.enable("io_anim_bvh", default_set=True)
    try:
        bpy.ops.import_anim.bvh(filepath=str(path), axis_forward="-Z", axis_up="Y",
                                rotate_mode="NATIVE", update_scene_fps=False)
        arm = bpy.context.object
        assert arm.type == "ARMATURE" and len(arm.data.bones) == len(NODES)
        scene = bpy.context.scene
        for frame in (0, seq.num_frames // 2, seq.num_frames - 1):
            scene.frame_set(int(scene.frame_start) + frame)
            for name in ("nose", "left_shoulder", "right_elbow", "left_hand_index_tip",
                         "right_hand_thumb_tip"):
                head = np.array(arm.matrix_world @ arm.pose.bones[name].head)
                want = fk[frame, JOINT_NAMES.index(name)]
                # canonical (x, y, z) is Blender (x, -z, y)
                np.testing.assert_allclose(head, [want[0], -want[2], want[1]], atol=1e-3)
    finally:
        bpy.ops.wm.read_factory_settings(use_empty=True)


def test_meta_is_json(phoenix: list[KeypointSequence], tmp_path: Path) -> None:
    seq = phoenix[0].copy(meta=dict(phoenix[0].meta, unusual=Path("x")))
    write_npz(seq, tmp_path / "m.npz")
    with np.load(tmp_path / "m.npz", allow_pickle=False) as archive:
        assert json.loads(str(archive["meta"]))["unusual"] == "x"


def test_euler_matches_scipy_including_gimbal_lock() -> None:
    """The closed-form ZXY Euler (no scipy in Blender) rebuilds every rotation exactly."""
    from scipy.spatial.transform import Rotation

    from signgen.core.io.bvh import _euler_zxy

    rots = Rotation.random(500, random_state=3).as_matrix()
    locked = Rotation.from_euler("ZXY", [[30, 90, 0], [-50, -90, 0]], degrees=True).as_matrix()
    matrices = np.concatenate([rots, locked])
    angles = _euler_zxy(matrices[:, None])[:, 0]
    rebuilt = Rotation.from_euler("ZXY", angles, degrees=True).as_matrix()
    np.testing.assert_allclose(rebuilt, matrices, atol=1e-6)
