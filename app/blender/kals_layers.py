"""KALS on both layers of a take: the SOURCE keypoints as given and the BAKED RIG as Blender
evaluates it.

source  `core.kals.check` on the clip's canonical joints and mask: bone lengths against the
        clip's own per-sequence median, angles, symmetry (gated by the text), torso.
rig     after baking, the rig is evaluated on the take's frames (forward kinematics in numpy
        from the baked channels, checked against the depsgraph on one frame; the depsgraph on
        every frame where the FK model cannot follow the rig, e.g. an NLA take, see
        `rig_joints`); the bone ends core.roles.joint_points names (finger tips: the tip
        bone's head, else the last finger bone's tail; no neck, see core.roles) give the 50
        joints, which are put into the canonical frame by the inverse of the solver's
        canonical -> world placement and checked with reference bone lengths from the rig's
        rest pose. A stretched source bone cannot show here (rig bones keep their length); a
        bend the rig copied does.

`LayeredKals` is the union the highlights and the violations list show: every span carries
its `layer`, frames are keypoint frames of the clip on both layers.
"""
from __future__ import annotations

import dataclasses
from typing import Any, Mapping

import numpy as np

from ...core import kals, roles
from ...core import kinematics as kin
from ...core.skeleton import NUM_JOINTS

LAYERS: tuple[str, ...] = ("source", "rig")
LIMIT_CHOICES: tuple[str, ...] = ("CALIBRATED", "ANATOMICAL")


def thresholds(limits: str = "CALIBRATED", *,
               bone_tolerance: float = kals.DEFAULT_THRESHOLDS.bone_tolerance,
               symmetry_tolerance: float = kals.DEFAULT_THRESHOLDS.symmetry_tolerance,
               torso_margin: float | None = kals.DEFAULT_THRESHOLDS.torso_margin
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

def canonical_transform(rig: Any, bone_map: Mapping[str, str], fitted: np.ndarray | None,
                        source: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(A, origin) with canonical = (world - origin) @ A: the inverse of the solver's placement
    (core.roles.shoulder_frame on the rest upper-arm heads and the world up, in armature space,
    then the armature object's world matrix).

    A rig without both upper arms (a hand rig): a similarity fitted once between the solver's
    fitted world joints and the canonical source joints."""
    if "left_upper_arm" in bone_map and "right_upper_arm" in bone_map:
        try:
            frame = roles.shoulder_frame(rig.bones[bone_map["left_upper_arm"]].head,
                                         rig.bones[bone_map["right_upper_arm"]].head,
                                         rig.direction_to_armature(np.array([0.0, 0.0, 1.0])))
        except ValueError:
            pass  # coinciding shoulders: fit the frame as for a hand rig
        else:
            world = frame.transformed(rig.world_matrix)
            return np.linalg.inv(world.linear).T, world.origin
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
                    frames: np.ndarray, restore: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """(T, 50, 3) world joints of the EVALUATED rig at scene `frames` (float: subframes for a
    retimed take) and the (50,) mask of the joints it has. One depsgraph evaluation per frame
    (`frame_set`); the pose is read in two bulk `foreach_get` calls; the current frame is put
    back afterwards (unless `restore=False`)."""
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
        if restore:  # restore=False: the caller evaluated the current frame itself
            scene.frame_set(current, subframe=subframe)
    return out, mask


# How the rig layer gets the baked rig's joints: "auto" = forward kinematics in numpy from the
# baked channels (`fk_joints`), checked against the depsgraph on one frame of the take and
# replaced by the depsgraph route when the FK model cannot follow the rig (or disagrees);
# "depsgraph" = always step the depsgraph (the reference, and the benchmark's baseline).
RIG_EVALUATION = "auto"
FK_TOLERANCE = 1e-4   # canonical units (shoulder widths): the agreement the FK route must have


def fk_joints(obj: Any, rig: Any, points: Mapping[int, tuple[str, str]], frames: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray]:
    """`evaluate_joints` by forward kinematics: the active action's channels at `frames`
    (app.blender.baked_pose) posed through `Rig.pose` (rest matrices, parents, the copy
    constraints it follows). Raises baked_pose.Unsupported when the action is beyond it."""
    from .baked_pose import baked_basis
    basis = baked_basis(obj, frames)
    joints = np.array(sorted(points), dtype=int)
    names = sorted({points[j][0] for j in joints})
    posed = rig.pose(basis, names=names, frames=len(frames))
    mask = np.zeros(NUM_JOINTS, bool)
    mask[joints] = True
    arm = np.zeros((len(frames), NUM_JOINTS, 3))
    for j in joints:
        bone, end = points[j]
        m = posed[bone]
        arm[:, j] = m[:, :3, 3] if end == "head" else \
            m[:, :3, 3] + m[:, :3, 1] * rig.bones[bone].length
    matrix = np.array(obj.matrix_world, dtype=np.float64)
    return arm @ matrix[:3, :3].T + matrix[:3, 3], mask


@dataclasses.dataclass
class RigEvaluation:
    """Which route gave the rig layer's joints, and why (shown in tests and the benchmark)."""

    route: str            # "fk" | "depsgraph"
    reason: str = ""
    checked_error: float = float("nan")   # FK vs depsgraph on the checked frame, canonical units


LAST_EVALUATION = RigEvaluation("none")


def rig_joints(scene: Any, obj: Any, rig: Any, points: Mapping[int, tuple[str, str]],
               frames: np.ndarray, transform: tuple[np.ndarray, np.ndarray]
               ) -> tuple[np.ndarray, np.ndarray, RigEvaluation]:
    """World joints of the baked rig at `frames`: FK when it follows the rig (checked against
    one depsgraph evaluation in the middle of the take), else `evaluate_joints`."""
    frames = np.asarray(frames, dtype=np.float64)
    if RIG_EVALUATION == "depsgraph" or len(frames) == 0:
        world, mask = evaluate_joints(scene, obj, points, frames)
        return world, mask, RigEvaluation("depsgraph", "asked for")
    from .baked_pose import Unsupported
    # The check frame: the scene's current frame when it lies in the take (one evaluation,
    # which also leaves the scene evaluated there, as the depsgraph route does), else the
    # take's middle frame (and back: two).
    current = scene.frame_current + scene.frame_subframe
    inside = frames[0] - 1e-9 <= current <= frames[-1] + 1e-9
    probe = current if inside else float(frames[len(frames) // 2])
    try:
        world, mask = fk_joints(obj, rig, points, np.append(frames, probe))
    except (Unsupported, KeyError) as exc:
        world, mask = evaluate_joints(scene, obj, points, frames)
        return world, mask, RigEvaluation("depsgraph", f"FK cannot follow: {exc}")
    world, at_probe = world[:-1], world[-1]
    seen, _ = evaluate_joints(scene, obj, points, np.array([probe]), restore=not inside)
    error = float(np.abs(to_canonical(seen[0, mask], transform)
                         - to_canonical(at_probe[mask], transform)).max()) \
        if mask.any() else 0.0
    if not error <= FK_TOLERANCE:
        world, mask = evaluate_joints(scene, obj, points, frames)
        return world, mask, RigEvaluation("depsgraph", f"FK off by {error:.2g} on frame "
                                          f"{probe:g}", error)
    return world, mask, RigEvaluation("fk", f"checked on frame {probe:g}", error)


def to_canonical(world: np.ndarray, transform: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    a, origin = transform
    return (np.asarray(world, float) - origin) @ a


def rig_check(scene: Any, obj: Any, rig: Any, bone_map: Mapping[str, str],
              fitted: np.ndarray | None, source: np.ndarray, frames: np.ndarray,
              limits: kals.KalsThresholds, symmetric: bool | np.ndarray) -> kals.KalsResult:
    """KALS on the baked rig at scene `frames` (one per keypoint frame of the clip)."""
    points = roles.joint_points(bone_map)
    transform = canonical_transform(rig, bone_map, fitted, source)
    global LAST_EVALUATION
    world, mask, LAST_EVALUATION = rig_joints(scene, obj, rig, points, frames, transform)
    rest, rest_mask = rest_joints(obj, points)
    joints = to_canonical(world, transform)
    rest_c = to_canonical(rest[None], transform)
    reference = kin.bone_lengths(rest_c)[0]
    reference[~kin.bone_mask(rest_mask[None])[0]] = np.nan
    frame_mask = np.broadcast_to(mask, (len(frames), NUM_JOINTS))
    return kals.check(joints, frame_mask, reference_lengths=reference, thresholds=limits,
                      symmetric=symmetric)
