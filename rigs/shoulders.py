"""Where a rig's shoulders are with its arms down: its rest clavicles lowered by the
scapulohumeral rhythm (pure numpy, no bpy).

A rig's rest pose carries its arms somewhere (A-pose ~40 deg from the body, T-pose ~90 deg),
and a human shoulder girdle rises with the arm: the clavicle elevates about a third of a degree
per degree of arm abduction beyond the first ~30 deg (the scapulohumeral rhythm; the MPFB
human's A-pose and T-pose exports differ by 14.9 deg of clavicle for 46.9 deg of arm: 0.32).
The retargeter turns clavicles RELATIVE to their rest (the signer's median shoulder line maps
to the rig's rest one), so a T-pose rig would sign with its shoulders shrugged 0.12 shoulder
widths high and every hand placed relative to that raised shoulder line (chest-level hands
near its face). Here the rest clavicle is brought down to where the rhythm puts it for a
hanging arm: the solver poses the clavicles from there, and sign space (rigs.solver's place
mode, rigs.fidelity's targets, the rig's measured nose) starts at the lowered upper-arm heads.

    clavicle_drops(rig, bone_map, up)     side -> (3, 3) armature-space rotation of the clavicle
    relaxed_shoulders(rig, bone_map, up)  side -> (3,) armature-space upper-arm head, lowered
"""
from __future__ import annotations

from typing import Mapping

import numpy as np

from ..core.rotations import axis_angle_matrix, cross, unit
from ..core.skeleton import SIDES

RHYTHM = 0.32              # clavicle elevation per degree of arm abduction (see above)
SETTING_DEG = 30.0         # abduction below which the shoulder girdle barely moves
MAX_DROP_DEG = 25.0        # never lower a clavicle by more (a rig posed arms-up is not a rest)
# Where a rig has no mesh to measure its nose on: the MPFB human's nose tip, above / in front of
# the mid-point of these shoulders, in their widths (measured on its mesh: 0.615 / 0.417 from
# the A-pose export, 0.616 / 0.425 from the T-pose one).
DEFAULT_NOSE = (0.615, 0.417)


def arm_abduction_deg(upper_arm: np.ndarray, up: np.ndarray) -> float:
    """Angle (degrees) between an upper-arm direction and straight down (0 = hanging)."""
    d = unit(np.asarray(upper_arm, float))
    return float(np.degrees(np.arccos(np.clip(-np.dot(d, unit(np.asarray(up, float))), -1.0, 1.0))))


def drop_deg(abduction_deg: float) -> float:
    """How far (degrees) the rhythm lowers a clavicle from an arm at `abduction_deg` to a
    hanging arm."""
    return float(min(RHYTHM * max(abduction_deg - SETTING_DEG, 0.0), MAX_DROP_DEG))


def clavicle_drops(rig, bone_map: Mapping[str, str], up: np.ndarray) -> dict[str, np.ndarray]:
    """side -> the armature-space rotation (about the clavicle's head) that lowers the rest
    clavicle to the hanging-arm shoulder, for each side with a clavicle, upper arm and
    forearm bone whose rest arm is lifted beyond SETTING_DEG (other sides: none)."""
    out: dict[str, np.ndarray] = {}
    up = unit(np.asarray(up, float))
    for side in SIDES:
        clav, ua, fa = (bone_map.get(f"{side}_{p}") for p in ("shoulder", "upper_arm", "forearm"))
        if not (clav and ua and fa):
            continue
        head, shoulder = rig.bones[clav].head, rig.bones[ua].head
        along = shoulder - head
        axis = cross(along, up)
        angle = drop_deg(arm_abduction_deg(rig.effective_end(ua, fa) - shoulder, up))
        if angle <= 0.0 or np.linalg.norm(axis) < 1e-9 * max(np.linalg.norm(along), 1e-12):
            continue
        # a rotation about along x up by +angle raises `along`: lower it
        out[side] = axis_angle_matrix(unit(axis), np.radians(-angle))
    return out


def relaxed_shoulders(rig, bone_map: Mapping[str, str], up: np.ndarray) -> dict[str, np.ndarray]:
    """side -> (3,) armature-space upper-arm head with the clavicle lowered (`clavicle_drops`);
    the rest head for a side without a drop (no clavicle bone, or an arm already hanging)."""
    drops = clavicle_drops(rig, bone_map, up)
    out: dict[str, np.ndarray] = {}
    for side in SIDES:
        ua = bone_map.get(f"{side}_upper_arm")
        if not ua:
            continue
        shoulder = rig.bones[ua].head
        if side in drops:
            head = rig.bones[bone_map[f"{side}_shoulder"]].head
            shoulder = head + drops[side] @ (shoulder - head)
        out[side] = np.asarray(shoulder, float)
    return out
