"""core.finger_depth: a finger segment's depth the wrong way round is mirrored back, nothing
else moves, and the MediaPipe readers apply it (on the real DGS / ASL samples)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from signgen.core.finger_depth import (BACKWARDS_DEG, FLEXION_MAX, LONG_FINGERS,
                                       plausible_finger_depth, signed_bends)
from signgen.core.io import load_keypoints
from signgen.core.skeleton import FINGER_CHAINS, HAND_START, SIDES
from signgen.rigs.fidelity import tracked_hands


@pytest.fixture(scope="module")
def dgs_raw(shared_data: Path):
    """DGS test_3 as the reader gives it before normalising, without the mirroring."""
    return load_keypoints(shared_data / "dgs_corpus_sample" / "test" / "test_3_original.pose",
                          normalise=False, fill_gaps=False, finger_depth=False)[0]


def _mirror_segment(joints: np.ndarray, t: int, chain: list[int], i: int) -> np.ndarray:
    """A detector's error: segment chain[i] -> chain[i+1] of frame t mirrored in depth (Z),
    the rest of the finger carried."""
    out = joints.copy()
    v = out[t, chain[i + 1]] - out[t, chain[i]]
    out[t, chain[i + 1]:chain[3] + 1, 2] -= 2.0 * v[2]
    return out


def test_a_segment_mirrored_in_depth_is_mirrored_back_exactly(dgs_raw) -> None:
    """In real frames whose fingers all bend plausibly, mirror one PIP -> DIP or DIP -> tip
    segment where that bends the joint backwards: the frame's hand comes out as it does
    from the unbroken clip."""
    joints = dgs_raw.joints.astype(np.float64)
    mask = dgs_raw.mask
    tracked = tracked_hands(mask)
    reference, _ = plausible_finger_depth(joints, mask)   # what the clip gets unbroken
    cases = 0
    for s, side in enumerate(SIDES):
        bends = signed_bends(joints, side)
        plausible = tracked[:, s] & (bends > -BACKWARDS_DEG).all(axis=1)
        root = HAND_START[side]
        for t in np.flatnonzero(plausible)[::3]:
            for f, finger in enumerate(LONG_FINGERS):
                chain = [root + k for k in FINGER_CHAINS[finger]]
                for i in (1, 2):
                    broken = _mirror_segment(joints, t, chain, i)
                    if signed_bends(broken[t:t + 1], side)[0, 2 * f + i - 1] >= -BACKWARDS_DEG:
                        continue            # this mirror is not a backwards bend: not a case
                    fixed, _ = plausible_finger_depth(broken, mask)
                    hand = slice(root, root + 21)
                    np.testing.assert_allclose(fixed[t, hand], reference[t, hand], atol=1e-6)
                    cases += 1
    assert cases >= 50, cases


def test_only_backwards_bends_change_and_the_picture_stays(dgs_raw) -> None:
    joints = dgs_raw.joints.astype(np.float64)
    fixed, count = plausible_finger_depth(joints, dgs_raw.mask)
    assert count > 20
    # image-plane coordinates never move, and only hand points do
    np.testing.assert_array_equal(fixed[..., :2], joints[..., :2])
    moved = np.abs(fixed - joints).max(axis=-1) > 0
    hand_points = [HAND_START[s] + k for s in SIDES for k in range(21)]
    assert not np.delete(moved, hand_points, axis=1).any()
    # segment lengths are kept
    for side in SIDES:
        root = HAND_START[side]
        for finger in LONG_FINGERS:
            chain = [root + k for k in FINGER_CHAINS[finger]]
            for a, b in zip(chain, chain[1:]):
                np.testing.assert_allclose(np.linalg.norm(fixed[:, b] - fixed[:, a], axis=-1),
                                           np.linalg.norm(joints[:, b] - joints[:, a], axis=-1),
                                           atol=1e-9)
    # frame by frame (turn_weight 0) a joint is mirrored at only where it bent out of its
    # range (backwards past the limit, or flexed past the anatomical maximum), and then bends
    # out of it less; nothing else changes
    single, _ = plausible_finger_depth(joints, dgs_raw.mask, turn_weight=0.0)

    def out_of_range(bends: np.ndarray, k: int) -> np.ndarray:
        return (np.maximum(-bends - BACKWARDS_DEG, 0.0)
                + np.maximum(bends - FLEXION_MAX[k], 0.0))

    for side in SIDES:
        before, after = signed_bends(joints, side), signed_bends(single, side)
        changed = np.abs(after - before) > 1e-9
        pip, dip = changed[:, 0::2], changed[:, 1::2]        # (T, 4) per finger
        assert pip.any() or dip.any()
        assert (out_of_range(before[:, 0::2], 0)[pip] > out_of_range(after[:, 0::2], 0)[pip]).all()
        alone = dip & ~pip                   # a DIP also moves with its PIP's segment
        assert (out_of_range(before[:, 1::2], 1)[alone]
                > out_of_range(after[:, 1::2], 1)[alone]).all()
        np.testing.assert_array_equal(after[~changed], before[~changed])


def test_a_backwards_bend_in_the_image_plane_has_no_other_depth(dgs_raw) -> None:
    joints = dgs_raw.joints.astype(np.float64).copy()
    joints[..., 2] = 0.0                     # a flat (2-D) hand: mirroring cannot help
    fixed, count = plausible_finger_depth(joints, dgs_raw.mask)
    assert count == 0
    np.testing.assert_array_equal(fixed, joints)


def test_unseen_frames_are_left_alone(dgs_raw) -> None:
    joints = dgs_raw.joints.astype(np.float64)
    mask = dgs_raw.mask.copy()
    mask[:, HAND_START["right"]:HAND_START["right"] + 21] = False
    fixed, _ = plausible_finger_depth(joints, mask)
    right = slice(HAND_START["right"], HAND_START["right"] + 21)
    np.testing.assert_array_equal(fixed[:, right], joints[:, right])


def test_readers_mirror_by_default_and_say_so(shared_data: Path) -> None:
    """The DGS test clips and the ASL landmark signs, as the add-on loads them: the share of
    PIP / DIP joint-frames bent backwards by > 30 deg falls (measured: DGS 4.98 -> 3.91 %,
    ASL 4.87 -> 1.89 %); finger_depth=False keeps the detector's points."""
    sets = {"dgs": (sorted((shared_data / "dgs_corpus_sample" / "test").glob("*.pose")),
                    0.0498, 0.0391),
            "asl": (sorted((shared_data / "asl_signs_mediapipe" / "signs").glob("*.json")),
                    0.0487, 0.0189)}
    for name, (files, before_want, after_want) in sets.items():
        counts = {True: [0, 0], False: [0, 0]}
        mirrored = 0
        for path in files:
            for on in (True, False):
                seq = load_keypoints(path, normalise=False, fill_gaps=False, finger_depth=on)[0]
                if on:
                    mirrored += seq.meta["finger_depth_mirrored"]
                else:
                    assert "finger_depth_mirrored" not in seq.meta
                tracked = tracked_hands(seq.mask)
                for s, side in enumerate(SIDES):
                    bends = signed_bends(seq.joints, side)[tracked[:, s]]
                    counts[on][0] += int((bends < -BACKWARDS_DEG).sum())
                    counts[on][1] += bends.size
        before = counts[False][0] / counts[False][1]
        after = counts[True][0] / counts[True][1]
        assert before == pytest.approx(before_want, abs=0.001), name
        assert after == pytest.approx(after_want, abs=0.001), name
        assert mirrored > 100, name


def test_normalised_load_is_the_mirrored_raw_load(shared_data: Path) -> None:
    """Mirroring happens before normalising (in the camera's axes): the normalised load is
    the mirrored raw load, normalised."""
    from signgen.core.cleaning import normalise
    path = shared_data / "dgs_corpus_sample" / "test" / "test_3_original.pose"
    raw = load_keypoints(path, normalise=False, fill_gaps=False)[0]
    loaded = load_keypoints(path, fill_gaps=False)[0]
    np.testing.assert_allclose(normalise(raw).joints, loaded.joints, atol=1e-5)
    plain = load_keypoints(path, fill_gaps=False, finger_depth=False)[0]
    assert not np.allclose(plain.joints, loaded.joints, atol=1e-5)


@pytest.mark.parametrize("side", ["right", "left"])
def test_finger_bends_are_signed_towards_the_palm(side):
    """A finger curled towards the palm bends positive, one bent backwards negative, on
    either hand (the left one the right's mirror image); the backwards one, its distal
    segments coming out of the picture, is mirrored to the curled one."""
    mirror = 1.0 if side == "right" else -1.0
    root = HAND_START[side]

    def hand(curl: float) -> np.ndarray:
        joints = np.zeros((1, 50, 3))
        mcp_x = {"thumb": 0.5, "index": 0.3, "middle": 0.0, "ring": -0.2, "pinky": -0.4}
        for finger, chain in FINGER_CHAINS.items():
            mcp = np.array([mirror * mcp_x[finger], 1.0, 0.0])
            pip = mcp + [0.0, 0.5, 0.0]
            step = np.array([0.0, np.cos(np.radians(45)), curl * np.sin(np.radians(45))]) * 0.4
            for k, point in zip(chain, (mcp, pip, pip + step, pip + 2 * step)):
                joints[0, root + k] = point
        return joints

    # index MCP towards +x (right) / -x (left), fingers along +y: the palm faces +z on both
    assert np.allclose(signed_bends(hand(+1.0), side)[0, 0::2], 45.0)    # PIPs curl in
    assert np.allclose(signed_bends(hand(-1.0), side)[0, 0::2], -45.0)   # bent back
    assert np.allclose(signed_bends(hand(+1.0), side)[0, 1::2], 0.0)     # DIPs straight
    # the backwards PIPs' distal segments point the other way in depth (z): mirrored back
    fixed, count = plausible_finger_depth(hand(-1.0), np.ones((1, 50), dtype=bool))
    # each finger: the PIP's segment, then the DIP's (carried along straight, the DIP would
    # bend 90 deg backwards against the mirrored one)
    assert count == 8
    assert np.allclose(signed_bends(fixed, side)[0, 0::2], 45.0)
    fingers = slice(root + 5, root + 21)           # index..pinky; the thumb is left alone
    np.testing.assert_allclose(fixed[0, fingers], hand(+1.0)[0, fingers], atol=1e-12)
    np.testing.assert_array_equal(fixed[0, root:root + 5], hand(-1.0)[0, root:root + 5])


def test_video_import_says_how_many_segments_took_the_other_depth() -> None:
    from types import SimpleNamespace

    from signgen.app.video_import import hands_summary
    found = {"left": 0.5, "right": 0.75}
    assert "depth" not in hands_summary(SimpleNamespace(meta={"hand_detected": found}))
    text = hands_summary(SimpleNamespace(meta={"hand_detected": found,
                                               "finger_depth_mirrored": 12}))
    assert "hands found in 50% (left) / 75% (right)" in text
    assert "12 finger segment-frames took the other depth the picture allows" in text


def _finger_frames(bends_deg: list[float]) -> np.ndarray:
    """(T, 50, 3) right hands whose index..pinky PIPs bend by the given angles (degrees, one
    a frame; negative = the distal segments coming out of the picture the other way), DIPs
    straight, palm facing +z (as in the test above)."""
    joints = np.zeros((len(bends_deg), 50, 3))
    root = HAND_START["right"]
    mcp_x = {"thumb": 0.5, "index": 0.3, "middle": 0.0, "ring": -0.2, "pinky": -0.4}
    for t, bend in enumerate(bends_deg):
        for finger, chain in FINGER_CHAINS.items():
            mcp = np.array([mcp_x[finger], 1.0, 0.0])
            pip = mcp + [0.0, 0.5, 0.0]
            step = np.array([0.0, np.cos(np.radians(bend)), np.sin(np.radians(bend))]) * 0.4
            for k, point in zip(chain, (mcp, pip, pip + step, pip + 2 * step)):
                joints[t, root + k] = point
    return joints


def test_a_borderline_frame_between_mirrored_ones_does_not_pop() -> None:
    """The signer's PIPs bend 40 deg in every frame but one (25); the detector gets the
    depth wrong in that frame and the one before (-40, -25). Frame by frame only the -40
    frame is past the limit, and the finger pops between 40, -25 and 40; over time both
    frames are mirrored back to the signer's."""
    truth = _finger_frames([40, 40, 40, 40, 40, 40, 25, 40, 40, 40])
    detected = _finger_frames([40, 40, 40, 40, 40, -40, -25, 40, 40, 40])
    mask = np.ones(truth.shape[:2], dtype=bool)
    fingers = slice(HAND_START["right"] + 5, HAND_START["right"] + 21)
    single, _ = plausible_finger_depth(detected, mask, turn_weight=0.0)
    assert np.allclose(signed_bends(single, "right")[:, 0], [40] * 6 + [-25] + [40] * 3)
    over_time, _ = plausible_finger_depth(detected, mask)
    np.testing.assert_allclose(over_time[:, fingers], truth[:, fingers], atol=1e-9)
    # with nothing wrong, nothing changes
    kept, count = plausible_finger_depth(truth, mask)
    assert count == 0
    np.testing.assert_array_equal(kept, truth)


def test_choosing_over_time_adds_no_pops_on_real_clips(shared_data: Path) -> None:
    """Finger segments turning > 90 deg between two tracked frames (a pop on the rig), over
    the 16 DGS test clips and the 100 ASL signs: measured 359 in the detector's points, 363
    as loaded, 572 when each frame is chosen alone (turn_weight 0)."""
    files = sorted((shared_data / "dgs_corpus_sample" / "test").glob("*.pose")) + sorted(
        (shared_data / "asl_signs_mediapipe" / "signs").glob("*.json"))
    pops = {"detector": 0, "loaded": 0, "frame_by_frame": 0}
    for path in files:
        seq = load_keypoints(path, normalise=False, fill_gaps=False, finger_depth=False)[0]
        joints = seq.joints.astype(np.float64)
        versions = {"detector": joints,
                    "loaded": plausible_finger_depth(joints, seq.mask)[0],
                    "frame_by_frame": plausible_finger_depth(joints, seq.mask, turn_weight=0.0)[0]}
        tracked = tracked_hands(seq.mask)
        for s, side in enumerate(SIDES):
            both = tracked[1:, s] & tracked[:-1, s]
            root = HAND_START[side]
            for finger in LONG_FINGERS:
                chain = [root + k for k in FINGER_CHAINS[finger]]
                for a, b in zip(chain, chain[1:]):
                    for name, x in versions.items():
                        v = x[:, b] - x[:, a]
                        v = v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)
                        cos = np.sum(v[1:] * v[:-1], axis=-1)
                        pops[name] += int((both & (cos < 0.0)).sum())
    assert pops["detector"] == pytest.approx(359, abs=5)
    assert pops["loaded"] <= 1.05 * pops["detector"]
    assert pops["frame_by_frame"] >= 1.4 * pops["detector"]
