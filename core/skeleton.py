"""The 50-joint primal skeleton every data source maps into and every rig is retargeted from.

Joint order is the Progressive Transformers layout of PHOENIX14T (see ../shared/data/DATA.md):
0 nose, 1 neck, 2-4 right shoulder/elbow/wrist, 5-7 left shoulder/elbow/wrist,
8-28 left hand, 29-49 right hand; each hand in OpenPose order
(wrist; thumb 1-4; index 5-8; middle 9-12; ring 13-16; pinky 17-20).

Canonical frame (what `KeypointSequence.joints` holds):
    origin  = the neck joint (mid-shoulders for sources without a neck)
    +X      = the signer's left, +Y = up, +Z = the signer's forward (towards the camera)
    unit    = the signer's shoulder width (distance right shoulder - left shoulder)
    rate    = 25 frames per second
It is right-handed. Blender's world is Z-up with characters facing -Y, so a canonical point
(x, y, z) is Blender (x, -z, y): `canonical_to_blender` / `blender_to_canonical`.
"""
from __future__ import annotations

import numpy as np

NUM_JOINTS = 50
FPS = 25.0

FINGERS: tuple[str, ...] = ("thumb", "index", "middle", "ring", "pinky")
# Joint names inside one 21-point OpenPose hand, in order.
HAND_POINT_NAMES: tuple[str, ...] = (
    "wrist",
    "thumb_cmc", "thumb_mcp", "thumb_ip", "thumb_tip",
    "index_mcp", "index_pip", "index_dip", "index_tip",
    "middle_mcp", "middle_pip", "middle_dip", "middle_tip",
    "ring_mcp", "ring_pip", "ring_dip", "ring_tip",
    "pinky_mcp", "pinky_pip", "pinky_dip", "pinky_tip",
)
HAND_SIZE = len(HAND_POINT_NAMES)  # 21
# Local (0..20) indices of each finger chain, from its root on the palm to its tip.
FINGER_CHAINS: dict[str, tuple[int, int, int, int]] = {
    finger: tuple(range(1 + 4 * k, 5 + 4 * k)) for k, finger in enumerate(FINGERS)  # type: ignore[misc]
}

NOSE, NECK = 0, 1
R_SHOULDER, R_ELBOW, R_WRIST = 2, 3, 4
L_SHOULDER, L_ELBOW, L_WRIST = 5, 6, 7
LEFT_HAND_START, RIGHT_HAND_START = 8, 29
LEFT_HAND = slice(LEFT_HAND_START, LEFT_HAND_START + HAND_SIZE)
RIGHT_HAND = slice(RIGHT_HAND_START, RIGHT_HAND_START + HAND_SIZE)

SIDES: tuple[str, str] = ("left", "right")
HAND_START = {"left": LEFT_HAND_START, "right": RIGHT_HAND_START}
ARM_JOINTS = {  # side -> (shoulder, elbow, wrist)
    "left": (L_SHOULDER, L_ELBOW, L_WRIST),
    "right": (R_SHOULDER, R_ELBOW, R_WRIST),
}


def hand_joint(side: str, local_index: int) -> int:
    """Global joint index of point `local_index` (0..20) of the `side` hand."""
    if not 0 <= local_index < HAND_SIZE:
        raise ValueError(f"hand point index {local_index} out of range 0..20")
    return HAND_START[side] + local_index


def _build_names() -> tuple[str, ...]:
    names = ["nose", "neck",
             "right_shoulder", "right_elbow", "right_wrist",
             "left_shoulder", "left_elbow", "left_wrist"]
    for side in ("left", "right"):
        names += [f"{side}_hand_{p}" for p in HAND_POINT_NAMES]
    return tuple(names)


JOINT_NAMES: tuple[str, ...] = _build_names()
JOINT_INDEX: dict[str, int] = {n: i for i, n in enumerate(JOINT_NAMES)}


def _build_parents() -> np.ndarray:
    parents = np.full(NUM_JOINTS, -1, dtype=np.int64)
    parents[NOSE] = NECK
    parents[R_SHOULDER], parents[R_ELBOW], parents[R_WRIST] = NECK, R_SHOULDER, R_ELBOW
    parents[L_SHOULDER], parents[L_ELBOW], parents[L_WRIST] = NECK, L_SHOULDER, L_ELBOW
    for side in SIDES:
        root = HAND_START[side]
        parents[root] = ARM_JOINTS[side][2]  # the hand root coincides with the arm's wrist
        for chain in FINGER_CHAINS.values():
            previous = root
            for local in chain:
                parents[root + local] = previous
                previous = root + local
    return parents


# Parent of every joint; the neck (index 1) is the root and has parent -1.
PARENTS: np.ndarray = _build_parents()

# Zero-length links: a hand root sits on its arm's wrist (two detectors, one point).
ZERO_LENGTH_LINKS: frozenset[tuple[int, int]] = frozenset(
    {(L_WRIST, LEFT_HAND_START), (R_WRIST, RIGHT_HAND_START)})

# Bones as (parent, child) pairs with a real length; order is fixed and used everywhere.
BONES: tuple[tuple[int, int], ...] = tuple(
    (int(PARENTS[j]), j) for j in range(NUM_JOINTS)
    if PARENTS[j] >= 0 and (int(PARENTS[j]), j) not in ZERO_LENGTH_LINKS)
BONE_NAMES: tuple[str, ...] = tuple(f"{JOINT_NAMES[p]}->{JOINT_NAMES[c]}" for p, c in BONES)
NUM_BONES = len(BONES)


def _build_mirror() -> np.ndarray:
    mirror = np.arange(NUM_JOINTS)
    for right, left in zip(ARM_JOINTS["right"], ARM_JOINTS["left"]):
        mirror[right], mirror[left] = left, right
    for k in range(HAND_SIZE):
        mirror[LEFT_HAND_START + k] = RIGHT_HAND_START + k
        mirror[RIGHT_HAND_START + k] = LEFT_HAND_START + k
    return mirror


# MIRROR_INDEX[j] is the joint that j becomes under a left/right swap.
MIRROR_INDEX: np.ndarray = _build_mirror()
LEFT_RIGHT_PAIRS: tuple[tuple[int, int], ...] = tuple(
    (j, int(MIRROR_INDEX[j])) for j in range(NUM_JOINTS)
    if JOINT_NAMES[j].startswith("left_"))

# Canonical (x left, y up, z forward) -> Blender world (x left-of-character, -y forward, z up).
CANONICAL_TO_BLENDER = np.array([[1.0, 0.0, 0.0],
                                 [0.0, 0.0, -1.0],
                                 [0.0, 1.0, 0.0]])


def canonical_to_blender(points: np.ndarray) -> np.ndarray:
    """Map (..., 3) canonical points to Blender's Z-up world axes (character facing -Y)."""
    return np.asarray(points, dtype=np.float64) @ CANONICAL_TO_BLENDER.T


def blender_to_canonical(points: np.ndarray) -> np.ndarray:
    """Inverse of `canonical_to_blender`."""
    return np.asarray(points, dtype=np.float64) @ CANONICAL_TO_BLENDER


def mirror_sagittal(joints: np.ndarray) -> np.ndarray:
    """Reflect (..., 50, 3) canonical joints in the sagittal plane x = 0 and swap left/right,
    so a left-handed signing becomes the same signing done right-handed."""
    joints = np.asarray(joints)
    reflected = joints[..., MIRROR_INDEX, :].copy()
    reflected[..., 0] *= -1.0
    return reflected


def mirror_confidence(confidence: np.ndarray) -> np.ndarray:
    """Swap the (..., 50) per-joint confidence the way `mirror_sagittal` swaps joints."""
    return np.asarray(confidence)[..., MIRROR_INDEX]
