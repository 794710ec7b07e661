"""KALS on both layers of a take: the SOURCE keypoints as given and the BAKED RIG as Blender
evaluates it.

source  `core.kals.check` on the clip's canonical joints and mask: bone lengths against the
        clip's own per-sequence median, angles, symmetry (gated by the text), torso.
rig     after baking, the rig is evaluated through the depsgraph on the take's frames; the
        pose-bone heads (finger tips: the tip bone's head, else the last finger bone's tail)
        give the 50 joints, which are put into the canonical frame by the inverse of the
        solver's canonical -> world placement and checked with reference bone lengths from
        the rig's rest pose. A stretched source bone cannot show here (rig bones keep their
        length); a bend the rig copied does.

`LayeredKals` is the union the highlights and the violations list show: every span carries
its `layer`, frames are keypoint frames of the clip on both layers.
"""
from __future__ import annotations

import dataclasses
from typing import Any, Mapping

import numpy as np

from ..core import kals
from ..core import kinematics as kin
from ..core.skeleton import ARM_JOINTS, FINGER_CHAINS, FINGERS, HAND_START, NUM_JOINTS, SIDES

LAYERS: tuple[str, ...] = ("source", "rig")
LIMIT_CHOICES: tuple[str, ...] = ("CALIBRATED", "ANATOMICAL")


def thresholds(limits: str = "CALIBRATED", *, bone_tolerance: float = 0.05,
               symmetry_tolerance: float = 0.25, torso_margin: float | None = 0.05
               ) -> kals.KalsThresholds:
    """The KALS thresholds of a take: 'CALIBRATED' (core.kals' default: anatomical limits
    widened to the training percentiles) or 'ANATOMICAL' (the strict textbook ranges)."""
    choice = (limits or "CALIBRATED").upper()
    if choice not in LIMIT_CHOICES:
        raise ValueError(f"KALS limits must be one of {', '.join(LIMIT_CHOICES)} "
                         f"(case-insensitive), got {limits!r}")
    common = dict(bone_tolerance=bone_tolerance, symmetry_tolerance=symmetry_tolerance,
                  torso_margin=torso_margin)
    if choice == "ANATOMICAL":
        return kals.KalsThresholds.anatomical(**common)
    return kals.KalsThresholds(**common)  # type: ignore[arg-type]


# ---------------------------------------------------------------------------- the union

@dataclasses.dataclass(frozen=True)
class LayeredSpan(kals.ViolationSpan):
    """A `core.kals.ViolationSpan` with the layer it was found on."""

    layer: str = "source"

    @classmethod
    def of(cls, layer: str, span: kals.ViolationSpan) -> "LayeredSpan":
        return cls(**dataclasses.asdict(span), layer=layer)

    def to_dict(self) -> dict:
        return {"layer": self.layer, **super().to_dict()}


@dataclasses.dataclass
class LayeredKals:
    """Both layers' `KalsResult`s and their union (what `apply_highlights` is given)."""

    source: kals.KalsResult
    rig: kals.KalsResult | None
    spans: list[LayeredSpan]
    joint_flags: np.ndarray   # (T, 50) flagged on either layer
    frame_valid: np.ndarray   # (T,) every bone and angle valid on both layers

    @property
    def kvr(self) -> float:
        """Share of frames valid (KVR rule) on both layers."""
        return float(self.frame_valid.mean()) if self.frame_valid.size else 1.0

    def layer(self, name: str) -> kals.KalsResult | None:
        if name not in LAYERS:
            raise ValueError(f"unknown KALS layer {name!r} (known: {', '.join(LAYERS)})")
        return self.source if name == "source" else self.rig

    def layer_spans(self, name: str) -> list[LayeredSpan]:
        self.layer(name)
        return [s for s in self.spans if s.layer == name]


def combine(source: kals.KalsResult, rig: kals.KalsResult | None) -> LayeredKals:
    spans = [LayeredSpan.of("source", s) for s in source.spans]
    flags, valid = source.joint_flags.copy(), source.frame_valid.copy()
    if rig is not None:
        if rig.joint_flags.shape != source.joint_flags.shape:
            raise ValueError(f"rig layer has {rig.joint_flags.shape[0]} frames, source "
                             f"{source.joint_flags.shape[0]}")
        spans += [LayeredSpan.of("rig", s) for s in rig.spans]
        flags |= rig.joint_flags
        valid &= rig.frame_valid
    spans.sort(key=lambda s: (s.start, s.layer, s.rule, s.joint))
    return LayeredKals(source, rig, spans, flags, valid)


# ---------------------------------------------------------------------------- rig joints

def joint_points(bone_map: Mapping[str, str]) -> dict[int, tuple[str, str]]:
    """Joint index -> (bone, 'head' | 'tail') giving that joint on the rig (joints the rig has
    no bone for, such as the nose and the neck, are left out: unmeasured on the rig layer).
    A joint is the head of the bone that starts there (the elbow: the forearm's head); a
    finger tip is the head of the tip bone, else the tail of the last finger bone (as the
    solver places it)."""
    # No neck: no rig point is rigidly tied to both shoulders the way the canonical neck is
    # (the clavicles turn about their own heads), so neck->shoulder would "stretch" on every
    # shrug; left unmeasured, the arm, hand, torso and symmetry rules are unaffected.
    out: dict[int, tuple[str, str]] = {}
    for side in SIDES:
        shoulder, elbow, wrist = ARM_JOINTS[side]
        root = HAND_START[side]
        for joint, role in ((shoulder, "upper_arm"), (elbow, "forearm"), (wrist, "hand"),
                            (root, "hand")):
            if f"{side}_{role}" in bone_map:
                out[joint] = (bone_map[f"{side}_{role}"], "head")
        if f"{side}_hand" not in bone_map and f"{side}_forearm" in bone_map:
            out[wrist] = out[root] = (bone_map[f"{side}_forearm"], "tail")
        for finger in FINGERS:
            chain = [root + k for k in FINGER_CHAINS[finger]]
            for k in range(3):
                role = f"{side}_{finger}_{k + 1}"
                if role in bone_map:
                    out[chain[k]] = (bone_map[role], "head")
            tip, last = f"{side}_{finger}_4", f"{side}_{finger}_3"
            if tip in bone_map:
                out[chain[3]] = (bone_map[tip], "head")
            elif last in bone_map:
                out[chain[3]] = (bone_map[last], "tail")
    return out


def canonical_transform(rig: Any, bone_map: Mapping[str, str], fitted: np.ndarray | None,
                        source: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(A, origin) with canonical = (world - origin) @ A: the inverse of the solver's placement
    (rigs.solver: canonical direction -> armature by its left/up/forward axes from the rest
    upper-arm heads and the world up, neck at their midpoint, one shoulder width = the rig's).

    A rig without both upper arms (a hand rig): a similarity fitted once between the solver's
    fitted world joints and the canonical source joints."""
    world = np.asarray(rig.world_matrix, dtype=np.float64)
    if "left_upper_arm" in bone_map and "right_upper_arm" in bone_map:
        hl = rig.bones[bone_map["left_upper_arm"]].head
        hr = rig.bones[bone_map["right_upper_arm"]].head
        width = float(np.linalg.norm(hl - hr))
        if width > 1e-9:
            left = (hl - hr) / width
            up = rig.direction_to_armature(np.array([0.0, 0.0, 1.0]))
            up = up - np.dot(up, left) * left
            up /= max(float(np.linalg.norm(up)), 1e-12)
            axes = np.stack([left, up, np.cross(left, up)], axis=-1)  # canonical -> armature
            linear = world[:3, :3]
            # world = W (centre + width * axes @ c) + t  =>  c = (world - origin) @ A
            origin = linear @ ((hl + hr) / 2) + world[:3, 3]
            forward = linear @ axes * width                             # canonical -> world
            return np.linalg.inv(forward).T, origin
    if fitted is None:
        raise ValueError("the rig has no upper arms and the retargeter gave no fitted joints")
    return _similarity(np.asarray(fitted, float).reshape(-1, 3),
                       np.asarray(source, float).reshape(-1, 3))


def _similarity(world: np.ndarray, canonical: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares c = s R (w - mu_w) + mu_c (Umeyama), returned as (A, origin)."""
    ok = np.isfinite(world).all(1) & np.isfinite(canonical).all(1)
    w, c = world[ok], canonical[ok]
    mw, mc = w.mean(0), c.mean(0)
    u, s, vt = np.linalg.svd((c - mc).T @ (w - mw) / len(w))
    d = np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))])
    rot = u @ d @ vt
    scale = float(np.trace(np.diag(s) @ d) / max(((w - mw) ** 2).sum(1).mean(), 1e-12))
    a = (scale * rot).T
    return a, mw - np.linalg.solve(a.T, mc)


def rest_joints(obj: Any, points: Mapping[int, tuple[str, str]]) -> tuple[np.ndarray, np.ndarray]:
    """(50, 3) world joints of the rig's rest pose and the (50,) mask of those it has."""
    out, mask = np.zeros((NUM_JOINTS, 3)), np.zeros(NUM_JOINTS, bool)
    matrix = np.array(obj.matrix_world, dtype=np.float64)
    for joint, (bone, end) in points.items():
        data = obj.data.bones[bone]
        local = np.array(data.head_local if end == "head" else data.tail_local, float)
        out[joint] = matrix[:3, :3] @ local + matrix[:3, 3]
        mask[joint] = True
    return out, mask


def evaluate_joints(scene: Any, obj: Any, points: Mapping[int, tuple[str, str]],
                    frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(T, 50, 3) world joints of the EVALUATED rig at scene `frames` (float: subframes for a
    retimed take) and the (50,) mask of the joints it has. One depsgraph evaluation per frame
    (`frame_set`); the pose is read in two bulk `foreach_get` calls; the current frame is put
    back afterwards."""
    bones = obj.pose.bones
    index = {pb.name: i for i, pb in enumerate(bones)}
    joints = np.array(sorted(points), dtype=int)
    heads_of = np.array([index[points[j][0]] for j in joints], dtype=int)
    use_tail = np.array([points[j][1] == "tail" for j in joints], dtype=bool)
    mask = np.zeros(NUM_JOINTS, bool)
    mask[joints] = True
    out = np.zeros((len(frames), NUM_JOINTS, 3))
    head = np.empty(len(bones) * 3, dtype=np.float32)
    tail = np.empty(len(bones) * 3, dtype=np.float32)
    current, subframe = scene.frame_current, scene.frame_subframe
    try:
        for t, frame in enumerate(np.asarray(frames, dtype=np.float64)):
            whole = int(np.floor(frame + 1e-9))
            scene.frame_set(whole, subframe=float(max(frame - whole, 0.0)))
            bones.foreach_get("head", head)
            bones.foreach_get("tail", tail)
            arm = np.where(use_tail[:, None], tail.reshape(-1, 3)[heads_of],
                           head.reshape(-1, 3)[heads_of]).astype(np.float64)
            matrix = np.array(obj.matrix_world, dtype=np.float64)
            out[t, joints] = arm @ matrix[:3, :3].T + matrix[:3, 3]
    finally:
        scene.frame_set(current, subframe=subframe)
    return out, mask


def to_canonical(world: np.ndarray, transform: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    a, origin = transform
    return (np.asarray(world, float) - origin) @ a


def rig_check(scene: Any, obj: Any, rig: Any, bone_map: Mapping[str, str],
              fitted: np.ndarray | None, source: np.ndarray, frames: np.ndarray,
              limits: kals.KalsThresholds, symmetric: bool | np.ndarray) -> kals.KalsResult:
    """KALS on the baked rig at scene `frames` (one per keypoint frame of the clip)."""
    points = joint_points(bone_map)
    transform = canonical_transform(rig, bone_map, fitted, source)
    world, mask = evaluate_joints(scene, obj, points, frames)
    rest, rest_mask = rest_joints(obj, points)
    joints = to_canonical(world, transform)
    rest_c = to_canonical(rest[None], transform)
    reference = kin.bone_lengths(rest_c)[0]
    reference[~kin.bone_mask(rest_mask[None])[0]] = np.nan
    frame_mask = np.broadcast_to(mask, (len(frames), NUM_JOINTS))
    return kals.check(joints, frame_mask, reference_lengths=reference, thresholds=limits,
                      symmetric=symmetric)
