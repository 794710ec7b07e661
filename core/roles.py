"""The one map between the 50-joint skeleton and a rig's roles, and the canonical frame on a rig.

Roles are the keys of a rig preset's bone map (docs/INTERFACES.md): "neck", "head",
"{side}_shoulder" (clavicle), "{side}_upper_arm", "{side}_forearm", "{side}_hand",
"{side}_{finger}_{0..4}" (0 metacarpal, 4 tip), optional "spine", "chest", "hips".

    role_segment(role)        the (from, to) joints the bone of `role` points along
    bone_for_joint(bone_map)  joint name -> the bone that carries the joint (highlight, select)
    joint_points(bone_map)    joint index -> (bone, 'head' | 'tail'): the bone end that IS the
                              joint on the rig (measure it there)
    measured_segments(map)    (role, next mapped role of its chain, from, to) of every arm and
                              finger bone the accuracy measurements compare
    shoulder_frame(l, r, up)  the canonical frame placed on a rig (how the retargeter fits it)

The neck (settled here; operators' `joint_bones` gave it the neck bone, the rig-layer check's
`joint_points` left it out; the latter was right): the canonical neck is the mid-point of the
shoulders (core/skeleton.py) and the retargeter puts it midway between the upper-arm heads
(`shoulder_frame`). No rig bone starts, ends or turns at that point: the neck bone starts
higher and behind it and does not move it, and the clavicles turn about their own heads, so
a measured neck would "stretch" on every shrug. So the neck has neither a point nor a bone on
the rig. Nothing is lost: core.kals reports no span at the neck (it is the skeleton's root, has
no angle and no mirror partner); its neck->shoulder bones are reported at the shoulders.
"""
from __future__ import annotations

import dataclasses
from typing import Mapping

import numpy as np

from .skeleton import (ARM_JOINTS, FINGER_CHAINS, FINGERS, HAND_START, JOINT_NAMES, NECK, NOSE,
                       SIDES)

ARM_PARTS: tuple[str, ...] = ("shoulder", "upper_arm", "forearm", "hand")


@dataclasses.dataclass(frozen=True)
class JointRoles:
    """Where one joint of the skeleton is on a rig; the first mapped role of each list wins."""

    owners: tuple[str, ...]                 # roles whose bone carries the joint
    points: tuple[tuple[str, str], ...]     # (role, 'head' | 'tail') lying at the joint


def _finger_joints(side: str, finger: str) -> list[int]:
    """The finger's four joints (root .. tip) as skeleton indices."""
    return [HAND_START[side] + k for k in FINGER_CHAINS[finger]]


def _build_table() -> dict[int, JointRoles]:
    # A joint belongs to the bone that starts there (the elbow to the forearm); a finger tip
    # to its last phalanx; it lies at that bone's head (a tip: the tip bone's head, else the
    # last phalanx's tail; a wrist without a hand bone: the forearm's tail).
    table = {NOSE: JointRoles(owners=("head", "neck"), points=()),  # the head carries it
             NECK: JointRoles(owners=(), points=())}                # see the module docstring
    for side in SIDES:
        shoulder, elbow, wrist = ARM_JOINTS[side]
        hand = f"{side}_hand"
        wrist_roles = JointRoles((hand,), ((hand, "head"), (f"{side}_forearm", "tail")))
        table[shoulder] = JointRoles((f"{side}_upper_arm", f"{side}_shoulder"),
                                     ((f"{side}_upper_arm", "head"),))
        table[elbow] = JointRoles((f"{side}_forearm",), ((f"{side}_forearm", "head"),))
        table[wrist] = table[HAND_START[side]] = wrist_roles
        for finger in FINGERS:
            for k, joint in enumerate(_finger_joints(side, finger)):
                owners = tuple(f"{side}_{finger}_{n}" for n in range(min(k + 1, 3), 0, -1))
                points = (((f"{side}_{finger}_{k + 1}", "head"),) if k < 3 else
                          ((f"{side}_{finger}_4", "head"), (f"{side}_{finger}_3", "tail")))
                table[joint] = JointRoles(owners + (hand,), points)
    return table


JOINT_ROLES: dict[int, JointRoles] = _build_table()


def _first(roles: tuple, bone_map: Mapping[str, str]):
    return next((r for r in roles if (r[0] if isinstance(r, tuple) else r) in bone_map), None)


def bone_for_joint(bone_map: Mapping[str, str]) -> dict[str, str]:
    """Joint name -> the rig bone that carries it, for every joint the rig has a bone for."""
    out = {}
    for joint, roles in JOINT_ROLES.items():
        role = _first(roles.owners, bone_map)
        if role is not None:
            out[JOINT_NAMES[joint]] = bone_map[role]
    return out


def joint_points(bone_map: Mapping[str, str]) -> dict[int, tuple[str, str]]:
    """Joint index -> (bone, 'head' | 'tail') giving that joint on the rig; joints no bone end
    lies at (the nose, the neck) are left out."""
    out = {}
    for joint, roles in JOINT_ROLES.items():
        point = _first(roles.points, bone_map)
        if point is not None:
            out[joint] = (bone_map[point[0]], point[1])
    return out


def role_segment(role: str) -> tuple[int, int] | None:
    """(from, to) joints whose direction the bone of `role` points along; None for roles the
    keypoints give no direction (head, neck, torso, finger tips)."""
    side, _, part = role.partition("_")
    if side not in SIDES:
        return None
    shoulder, elbow, wrist = ARM_JOINTS[side]
    arm = {"shoulder": (NECK, shoulder), "upper_arm": (shoulder, elbow),
           "forearm": (elbow, wrist), "hand": (wrist, HAND_START[side] + 9)}  # 9: middle MCP
    if part in arm:
        return arm[part]
    finger, _, k = part.rpartition("_")
    if finger not in FINGERS or not k.isdigit():
        return None
    chain = [HAND_START[side]] + _finger_joints(side, finger)  # wrist, root .. tip
    k = int(k)
    return (chain[k], chain[k + 1]) if k < len(chain) - 1 else None


def measured_segments(bone_map: Mapping[str, str]) -> list[tuple[str, str | None, int, int]]:
    """(role, next mapped role of its chain or None, joint from, joint to) of every mapped
    upper arm, forearm and finger bone (metacarpal to last phalanx): the bones whose
    direction the retarget accuracy is measured on."""
    out = []
    for side in SIDES:
        upper, fore, hand = (f"{side}_{part}" for part in ("upper_arm", "forearm", "hand"))
        for role, nxt in ((upper, fore), (fore, hand)):  # an arm bone ends at the next one only
            if role in bone_map:
                out.append((role, nxt if nxt in bone_map else None, *role_segment(role)))
        for finger in FINGERS:  # a finger bone ends at the next mapped bone of its finger
            chain = [f"{side}_{finger}_{k}" for k in range(5)]
            for k, role in enumerate(chain[:-1]):
                if role in bone_map:
                    nxt = next((r for r in chain[k + 1:] if r in bone_map), None)
                    out.append((role, nxt, *role_segment(role)))
    return out


# ---------------------------------------------------------------------------- canonical frame

@dataclasses.dataclass(frozen=True)
class CanonicalFrame:
    """The canonical frame (core/skeleton.py) placed in a space (a rig's armature or the world):
    point = origin + linear @ canonical."""

    linear: np.ndarray   # (3, 3) columns: canonical +X, +Y, +Z in the space, one unit long each
    origin: np.ndarray   # (3,) where the canonical origin (the neck) lands

    @property
    def scale(self) -> float:
        """Length of one canonical unit (one shoulder width) in the space."""
        return float(np.linalg.norm(self.linear[:, 0]))

    @property
    def rotation(self) -> np.ndarray:
        """(3, 3) canonical directions -> the space's (the linear part without its scale)."""
        return self.linear / self.scale

    def to_space(self, canonical: np.ndarray) -> np.ndarray:
        return np.asarray(canonical, dtype=np.float64) @ self.linear.T + self.origin

    def to_canonical(self, points: np.ndarray) -> np.ndarray:
        return (np.asarray(points, dtype=np.float64) - self.origin) @ np.linalg.inv(self.linear).T

    def transformed(self, matrix: np.ndarray) -> "CanonicalFrame":
        """The same frame seen through the (4, 4) affine `matrix` (armature -> world)."""
        m = np.asarray(matrix, dtype=np.float64)
        return CanonicalFrame(m[:3, :3] @ self.linear, m[:3, :3] @ self.origin + m[:3, 3])


def shoulder_frame(left_shoulder: np.ndarray, right_shoulder: np.ndarray, up: np.ndarray
                   ) -> CanonicalFrame:
    """How the retargeter places the canonical frame on a rig: origin midway between the
    shoulder joints (upper-arm heads), +X from the right to the left one, +Y the space's `up`
    made orthogonal to +X, +Z = X x Y (the character's forward), one unit = the shoulder
    width. Raises ValueError when the shoulders coincide."""
    left_shoulder, right_shoulder = (np.asarray(v, dtype=np.float64)
                                     for v in (left_shoulder, right_shoulder))
    across = left_shoulder - right_shoulder
    width = float(np.linalg.norm(across))
    if width <= 1e-9:
        raise ValueError("the two shoulder joints coincide: no canonical frame")
    x = across / width
    y = np.asarray(up, dtype=np.float64) - np.dot(up, x) * x
    y /= max(float(np.linalg.norm(y)), 1e-12)
    axes = np.stack([x, y, np.cross(x, y)], axis=-1)
    return CanonicalFrame(axes * width, (left_shoulder + right_shoulder) / 2)
