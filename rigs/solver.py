"""Retargeting a 50-joint `KeypointSequence` onto a `Rig` (pure numpy, no bpy).

Fit first, then solve: bone DIRECTIONS come from the keypoints, bone LENGTHS from the rig, so
the fitted skeleton has the rig's proportions exactly; the signer's shoulders sit on the rig's
shoulders. Canonical directions map into armature space through the rig's own left/up/forward
axes (taken from its shoulders and the world up of the armature object), so object scale,
rotation and which way the rig faces do not matter. A rig whose spine lies more than 45 deg off
world up (the armature object turned, e.g. a Z-up/Y-up mistake) is posed in its own frame and
the report says it is not upright.

Per bone we build a target orientation in armature space and convert it into what Blender calls
`matrix_basis` (rest-relative, in the parent's posed frame) with a small FK model of the rig
(`rig_model.PoseEvaluator`): arms by analytic two-bone IK with the pole at the source elbow
(upper-arm twist from the elbow's bend plane), forearm twist and wrist from the palm frame,
each finger phalanx by the smallest rotation that turns it onto the data direction in its
parent's posed frame (so its twist is set by the palm), thumb as its own chain, clavicles from
the shoulder keypoints, neck and head from the nose.

Arms (RetargetOptions.arm_mode): "place" (default) puts each wrist where the signer's is
relative to the body in the rig's sign space (`place_target`: shoulder widths, nose heights,
arm lengths, a face anchor; each hand's distance to the face and the sternum kept,
rigs.proximity; hand-to-hand contacts kept) and reaches it by two-bone IK with the signer's
elbow as pole, swivelled where the wrist would bend past the limits the signer respects
(rigs.wrist_limits); "direction" copies the arm directions instead.

Masked keypoints are interpolated between good frames (held at the ends) before solving; a
hand that is untracked (no palm keypoints) is interpolated across short gaps and eased to the
rest hand across long ones in rotation space (rigs.gaps), reported and returned as
`RetargetResult.untracked`: never a wild rotation from missing data.
"""
from __future__ import annotations

import dataclasses
from typing import Mapping

import numpy as np

from ..core.cleaning import smooth3
from ..core.kinematics import palm_frame, wrist_angles
from ..core.roles import joint_points, shoulder_frame
from ..core.rotations import times_constant, times_frames
from ..core.sequence import KeypointSequence
from ..core.skeleton import (ARM_JOINTS, BONES, FINGER_CHAINS, FINGERS, HAND_SIZE, HAND_START, L_SHOULDER,
                             NECK, NOSE, NUM_JOINTS, R_SHOULDER, SIDES)
from . import proximity, shoulders, wrist_limits
from .shoulders import DEFAULT_NOSE
from .gaps import apply_plan, gap_rotations, hands_tracked, plan_gaps
from .ik import (axis_angle_matrix, continuous_quaternions, euler_xyz_to_matrix, frame, matrix_to_euler_xyz,
                 matrix_to_quaternion, quaternion_to_matrix, rotation_angle, rotation_between, scale_rotation,
                 two_bone_ik, unit)
from .presets import ROLES, role_parent
from .rig_model import (PoseEvaluator, Rig, RigError, affine_inverse, cross, inverse3,
                        nearest_rotations)
from .rig_setup import setup_for

_DEG = np.pi / 180.0
# Mapped for detection and for the baker's reference, never rotated: the data has no torso.
_TORSO_ROLES = ("hips", "spine", "chest")   # chest: only with RetargetOptions(torso=True)


ARM_MODES = ("place", "direction", "reach")
_HAND_CONTACT = 0.12   # sw: the signer's hands touch when their nearest points are closer
_CONTACT_POINTS = (0, 4, 5, 8, 9, 12, 13, 16, 17, 20)   # wrist, MCPs, tips of a hand
_FACE_NEAR, _FACE_FAR = 0.35, 0.55   # sw from the signer's nose: a hand placed by the face
#                                     fully / not at all (smoothstep between)


@dataclasses.dataclass
class RetargetOptions:
    """arm_mode: "place" (default: the wrist goes where the signer's is relative to the body,
    mapped into the rig's proportions: lateral and below the shoulders in shoulder widths,
    above them in nose heights, depth in arm lengths; the elbow from the signer's pole),
    "direction" (bone directions copied from the data: best direction accuracy, but the hand
    lands wherever the rig's arm lengths take it) or "reach" (the wrist relative to the
    shoulders scaled by shoulder width only).
    rig_nose: the rig's nose tip (height above its shoulder line, distance in front of it) in
    its shoulder widths, measured from its mesh where the caller can; default the MPFB
    human's (rigs.shoulders.DEFAULT_NOSE). Hands near the signer's face are placed relative to it.
    short_gap_s / ease_s: untracked hands (see rigs.gaps): gaps up to short_gap_s are
    interpolated, longer ones ease to the rest hand over ease_s and back.
    joint_limits: clamp to the rig's own rotation limits (IK limits / Limit Rotation).
    wrist_limit: place / reach mode: keep the rig's wrist angle within the KALS limits the
    signer's angle respects in that frame, and within 15 deg of the signer's where it is past
    one (rigs.wrist_limits: the elbow swivels first, the hand turns only where that is not
    enough).
    keep_contacts: where the signer's hands touch, make the rig's hands touch too."""

    arm_mode: str = "place"
    rig_nose: tuple[float, float] | None = None
    short_gap_s: float = 0.3
    ease_s: float = 0.25
    clavicles: bool = True
    torso: bool = False              # turn the chest with the signer's shoulder line
    max_torso_deg: float = 20.0
    max_clavicle_deg: float = 25.0
    head: bool = True
    max_head_deg: float = 60.0
    fingers: bool = True
    joint_limits: bool = False
    wrist_limit: bool = True
    keep_contacts: bool = False
    hand_contacts: bool = True       # place mode: keep the signer's hand-to-hand contacts
    body_contacts: bool = True       # place mode: keep the hands' distance to face and sternum
    contact_distance: float = 0.15   # canonical units (shoulder widths): wrists closer touch
    max_hand_turn_deg: float | None = None   # e.g. 60: palm turns faster per frame are
    #                                          detector flips, re-filled from good frames
    max_wrist_bend_deg: float | None = None  # e.g. 80: the palm swings back towards the
    #                                          forearm beyond this bend (anatomical guidance)
    palm_roll_smoothing: float | None = None  # e.g. 2: Gaussian sigma (frames) on the palm's
    #                     roll about wrist->middle MCP (forearm twist); the pointing is kept

    def __post_init__(self) -> None:
        if self.arm_mode not in ARM_MODES:
            raise ValueError(f"arm_mode must be one of {ARM_MODES}, got {self.arm_mode!r}")
        if self.rig_nose is not None and not (len(self.rig_nose) == 2 and self.rig_nose[0] > 0):
            raise ValueError(f"rig_nose must be (height > 0, forward), got {self.rig_nose!r}")
        if self.palm_roll_smoothing is not None and not self.palm_roll_smoothing > 0:
            raise ValueError("palm_roll_smoothing must be a positive number of frames or None, "
                             f"got {self.palm_roll_smoothing!r}")


@dataclasses.dataclass
class RetargetResult:
    """rotations: bone -> (T, 4) wxyz pose-bone LOCAL rotation (Blender matrix_basis),
    sign-continuous; locations: bone -> (T, 3) matrix_basis translation, only for bones whose
    parent does not carry them (flat rigs such as the WebXR hand); bone_properties: custom
    properties the baker must set on pose bones (Rigify: IK_FK = 1 so the FK controls drive
    the mesh); fitted_joints: (T, 50, 3) the rig's joints in Blender WORLD space;
    untracked: (T, 2) True where the source does not track the left / right hand (those
    frames are interpolated or eased to the rest hand, rigs.gaps: report them, never score
    them as errors)."""

    rotations: dict[str, np.ndarray]
    root_location: np.ndarray | None
    fps: float
    report: list[str]
    fitted_joints: np.ndarray
    locations: dict[str, np.ndarray] = dataclasses.field(default_factory=dict)
    bone_properties: dict[str, dict[str, float]] = dataclasses.field(default_factory=dict)
    bone_map: dict[str, str] = dataclasses.field(default_factory=dict)
    untracked: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 2), bool))

    @property
    def num_frames(self) -> int:
        return int(self.fitted_joints.shape[0])

    def basis_matrices(self) -> dict[str, np.ndarray]:
        """bone -> (T, 4, 4) the keys as pose-bone matrix_basis (rotation, and the location
        where the result has one): what `Rig.pose` takes to pose the rig by forward kinematics."""
        out = {}
        for name, q in self.rotations.items():
            m = np.tile(np.eye(4), (len(q), 1, 1))
            m[:, :3, :3] = quaternion_to_matrix(q)
            if name in self.locations:
                m[:, :3, 3] = self.locations[name]
            out[name] = m
        return out


def fill_masked(joints: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Linear interpolation of masked joints over time (held before the first / after the
    last good frame). Returns (filled joints, (50,) bool: joint seen at least once)."""
    joints = np.array(joints, dtype=np.float64)
    mask = np.asarray(mask, dtype=bool)
    t = np.arange(len(joints))
    seen = mask.any(axis=0)
    partial = np.flatnonzero(seen & ~mask.all(axis=0))
    if not len(partial):
        return joints, seen
    # np.interp's arithmetic for every partly masked joint and coordinate at once: between
    # the good frames p < t < n, slope * (t - p) + value at p, slope = (n value - p value) /
    # (n - p); good frames keep their value; held before the first / after the last.
    good = mask[:, partial]                                               # (T, P)
    prev = np.maximum.accumulate(np.where(good, t[:, None], -1), axis=0)
    nxt = np.minimum.accumulate(np.where(good, t[:, None], len(t))[::-1], axis=0)[::-1]
    first, last = good.argmax(axis=0), len(t) - 1 - good[::-1].argmax(axis=0)
    p = np.where(prev < 0, first, prev)
    n = np.where(nxt >= len(t), last, nxt)
    cols = partial[None, :]
    vp, vn = joints[p, cols], joints[n, cols]                              # (T, P, 3)
    inside = (~good & (prev >= 0) & (nxt < len(t)))[..., None]
    span = np.where(n > p, n - p, 1)[..., None].astype(np.float64)
    slope = (vn - vp) / span
    value = np.where(inside, slope * (t[:, None, None] - p[..., None]) + vp, vp)
    if not np.isfinite(value).all():     # np.interp's NaN handling: keep its own route
        for j in partial:
            g = mask[:, j]
            for c in range(3):
                joints[:, j, c] = np.interp(t, t[g], joints[g, j, c])
        return joints, seen
    joints[:, partial] = value
    return joints, seen


_BONE_INDEX = tuple(np.array(x) for x in zip(*BONES))   # (parents, children) of BONES


def _collapsed_joints(joints: np.ndarray, tolerance: float = 1e-6) -> np.ndarray:
    """(T, 50) True where a joint sits on its parent (a bone of zero length has no direction:
    2-D footage and detector collapse produce them); such joints are treated as missing."""
    joints = np.asarray(joints, dtype=np.float64)
    collapsed = np.zeros(joints.shape[:2], dtype=bool)
    parents, children = _BONE_INDEX
    seg = joints[:, children] - joints[:, parents]
    # every joint is the child of one bone at most, so one fancy assignment suffices
    collapsed[:, children] = np.einsum("tbi,tbi->tb", seg, seg) < tolerance * tolerance
    return collapsed


def _validate_map(rig: Rig, bone_map: Mapping[str, str]) -> dict[str, str]:
    bad_roles = [r for r in bone_map if r not in ROLES]
    if bad_roles:
        raise RigError(f"unknown roles in the bone map: {bad_roles}")
    missing = [f"{r}={b}" for r, b in bone_map.items() if b not in rig.bones]
    if missing:
        raise RigError(f"rig {rig.name!r} has no bones {missing}")
    if len(set(bone_map.values())) != len(bone_map):
        raise RigError("the bone map gives one bone to two roles")
    return dict(bone_map)


class _Solver:
    def __init__(self, seq: KeypointSequence, rig: Rig, bone_map: dict[str, str],
                 options: RetargetOptions) -> None:
        self.rig, self.map, self.opt = rig, bone_map, options
        self.report: list[str] = []
        self.T = seq.num_frames
        mask = seq.mask & ~_collapsed_joints(seq.joints)
        self.J, self.seen = fill_masked(seq.joints, mask)
        fps = float(seq.fps) if seq.fps and seq.fps > 0 else 25.0
        self.tracked = hands_tracked(mask)
        self._mask = mask                      # what the source tracks (after flips re-fill)
        self.plans = {side: plan_gaps(self.tracked[:, i], int(round(options.short_gap_s * fps)),
                                      max(1, int(round(options.ease_s * fps))))
                      for i, side in enumerate(SIDES)}
        hidden = int((~mask).sum())
        if hidden:
            self.report.append(f"{hidden} masked keypoints interpolated between good frames")
        if options.max_hand_turn_deg is not None:
            for side in SIDES:
                bad = self._hand_flips(side, options.max_hand_turn_deg)
                if bad.any():
                    root = HAND_START[side]
                    mask[bad, root + 1:root + HAND_SIZE] = False
                    self.report.append(f"{side} hand: {int(bad.sum())} frames turned faster than "
                                       f"{options.max_hand_turn_deg:g} deg/frame, re-filled")
            self.J, self.seen = fill_masked(seq.joints, mask)
        # Identity bases for every mapped bone up front: copy constraints resolve to them.
        # (one shared read-only identity: set_roles replaces it for every bone it poses)
        eye = np.broadcast_to(np.eye(4), (self.T, 4, 4))
        self.basis: dict[str, np.ndarray] = {b: eye for b in bone_map.values()}
        # Rig-only values (rest offsets and orientations, chain directions, role parents ...)
        # kept with the rig's content and the map between takes (rigs.rig_setup).
        self.setup = setup_for(rig, bone_map)
        self.fk = PoseEvaluator(rig, self.basis, self.T, shared=self.setup.pose)
        self._rest_rot: dict[str, np.ndarray] = self.setup.rest_rotations
        if not self._rest_rot:
            names = list(bone_map.values())
            rests = nearest_rotations(np.stack([rig.bones[n].matrix[:3, :3] for n in names]))
            self._rest_rot.update(zip(names, rests))
        self._role_parents: dict[str, str | None] = self.setup.role_parents
        self._palms: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self._hands_solved: set[str] = set()         # sides whose fingers are to be solved
        self._hand_turn: dict[str, np.ndarray] = {}  # side -> (T,3,3) wrist-limit turn of the hand
        self.delta: dict[str, np.ndarray] = {}   # role -> (T,3,3) armature-space rotation from rest
        self.head: dict[str, np.ndarray] = {}    # role -> (T,3) posed head, armature space
        self.clamped = 0
        self.clamped_wrists = 0
        self.swivelled = 0          # arm-frames whose elbow swivelled for the wrist limit
        self.wrist_turned = 0       # hand-frames turned onto the wrist limit
        self._sign_space: tuple | None = None
        self._place: dict[str, np.ndarray] | None = None
        self._cache: dict[str, object] = {}   # per side: wrist bounds, predicted hand points
        self._axes()

    def _hand_flips(self, side: str, max_turn_deg: float, hold: int = 6) -> np.ndarray:
        """(T,) frames whose palm frame jumps away from the last good one faster than
        `max_turn_deg` per frame; a new orientation held for `hold` frames is accepted."""
        root = HAND_START[side]
        bad = np.zeros(self.T, dtype=bool)
        if not self.seen[root:root + HAND_SIZE].all():
            return bad
        along, radial, _ = palm_frame(self.J, side)
        frames = frame(along, radial)
        good = 0
        for t in range(1, self.T):
            gap = t - good
            rel = frames[good].T @ frames[t]
            angle = np.degrees(rotation_angle(rel))
            if angle > max_turn_deg * gap and gap <= hold:
                bad[t] = True
            else:
                good = t
        # A new orientation that lasts longer than `hold` frames is a real turn: from then on
        # it is accepted (its first frames are re-filled, i.e. eased in).
        return bad

    # ---- fitting frame ----
    def _body_up(self, up_world: np.ndarray) -> np.ndarray:
        """Up for the fitting frame: the world's, unless the rig's own spine (hips/spine head
        -> shoulders) points more than 45 deg away from it, i.e. the armature OBJECT is turned
        (a Z-up/Y-up export mistake, a character lying down). Then the rig is posed in its own
        frame: up is the armature axis nearest its spine (exactly what world up would be for
        the same armature standing), so the pose relative to the body is right; the report
        says the rig is not upright."""
        rig, m = self.rig, self.map
        low = next((m[r] for r in ("hips", "spine") if r in m), None)
        if low is None or not ("left_upper_arm" in m and "right_upper_arm" in m):
            return up_world
        top = (rig.bones[m["left_upper_arm"]].head + rig.bones[m["right_upper_arm"]].head) / 2
        spine = top - rig.bones[low].head
        if np.linalg.norm(spine) < 1e-9:
            return up_world
        spine = spine / np.linalg.norm(spine)
        tilt = float(np.degrees(np.arccos(np.clip(np.dot(spine, up_world), -1.0, 1.0))))
        if tilt <= 45.0:
            return up_world
        axis = int(np.argmax(np.abs(spine)))
        own = np.zeros(3)
        own[axis] = np.sign(spine[axis])
        self.report.append(f"rig is not upright: its spine points {tilt:.0f} deg away from world "
                           "up (the armature object is rotated); posed in the rig's own frame. "
                           "Clear the armature object's rotation (Object > Clear > Rotation) if "
                           "the character should stand")
        return own

    def _axes(self) -> None:
        rig, m = self.rig, self.map
        up_world = self._body_up(rig.direction_to_armature(np.array([0.0, 0.0, 1.0])))
        sw = np.linalg.norm(self.J[:, L_SHOULDER] - self.J[:, R_SHOULDER], axis=-1)
        data_width = float(np.median(sw)) if self.seen[L_SHOULDER] and self.seen[R_SHOULDER] else 1.0
        self.data_width = max(data_width, 1e-6)
        if "left_upper_arm" in m and "right_upper_arm" in m:
            # the canonical frame (core.roles: the one definition) on the rig's shoulders with
            # the arms down (rigs.shoulders: a T-pose rest raises them)
            self._drops, heads = self.setup.get(("relaxed", up_world.tobytes(), self.opt.clavicles),
                                                lambda: self._relaxed(up_world))
            self.shoulder_heads = heads
            try:
                placed = shoulder_frame(heads["left"], heads["right"], up_world)
            except ValueError as exc:
                raise RigError(f"rig {rig.name!r}: {exc}") from exc
            self.M = placed.rotation                       # canonical direction -> armature
            self.width, self.centre = placed.scale, placed.origin
            self.scale = self.width / max(data_width, 1e-6)   # data length -> armature length
        else:
            self._drops, self.shoulder_heads = {}, {}
            left = rig.direction_to_armature(np.array([1.0, 0.0, 0.0]))
            hand = next((m[f"{s}_hand"] for s in SIDES if f"{s}_hand" in m), None)
            self.centre = rig.bones[hand].head if hand else np.zeros(3)
            self.scale = self._hand_only_scale()
            self.width = self.scale * data_width
            up = unit(up_world - np.dot(up_world, left) * left)
            self.M = np.stack([left, up, np.cross(left, up)], axis=-1)
        left, up, forward = (np.array(v) for v in self.M.T)
        # (50, T, 3) every keypoint in armature axes, joint-major so segments are contiguous.
        flat = self.J.reshape(-1, 3) @ self.M.T                 # 2-D: one BLAS call
        self.JM = np.ascontiguousarray(flat.reshape(self.J.shape).transpose(1, 0, 2))
        self.left, self.up, self.forward = left, up, forward

    def _relaxed(self, up_world: np.ndarray) -> tuple[dict, dict]:
        """(side -> clavicle drop rotation, side -> upper-arm head) with the arms down: the
        rest heads where clavicles are not posed (nothing would lower them)."""
        if not self.opt.clavicles:
            return {}, {s: self.rig.bones[self.map[f"{s}_upper_arm"]].head for s in SIDES}
        return (shoulders.clavicle_drops(self.rig, self.map, up_world),
                shoulders.relaxed_shoulders(self.rig, self.map, up_world))

    def _hand_only_scale(self) -> float:
        """Data length -> armature length for a rig without arms: from the palm length."""
        for side in SIDES:
            hand, mid = self.map.get(f"{side}_hand"), self.map.get(f"{side}_middle_1")
            root = HAND_START[side]
            if hand and mid and self.seen[root] and self.seen[root + 9]:
                rig_palm = np.linalg.norm(self.rig.bones[mid].head - self.rig.bones[hand].head)
                data = np.linalg.norm(self.J[:, root + 9] - self.J[:, root], axis=-1)
                return float(rig_palm / max(np.median(data), 1e-6))
        return 1.0

    def dirs(self, a: int, b: int) -> np.ndarray:
        """(T, 3) unit armature-space direction of the data segment joint a -> joint b."""
        return unit(self.JM[b] - self.JM[a])

    def vec(self, a: int, b: int) -> np.ndarray:
        return (self.JM[b] - self.JM[a]) * self.scale

    # ---- generic bone assignment ----
    def set_role(self, role: str, delta: np.ndarray, head: np.ndarray | None = None) -> None:
        """Pose `role` so its armature-space orientation is delta @ rest (and its head at
        `head`, if given), converting to matrix_basis through the posed parents."""
        self.set_roles([role], delta[None], None if head is None else head[None])

    def set_roles(self, roles: list[str], delta: np.ndarray, head: np.ndarray | None) -> None:
        """`set_role` for R roles at once: delta (R, T, 3, 3), head (R, T, 3) or None. No role
        may move another of the batch (e.g. the same phalanx of different fingers)."""
        names = [self.map[r] for r in roles]
        rest, rest_t, limited = self._role_rests(tuple(names))
        local = self.fk.unposed_many(names)                                  # posed parents
        rotation = times_constant(delta, rest)                               # target rotation
        basis = _basis_to(local, rotation, head)
        clamped = False
        if self.opt.joint_limits:
            for i, limits in limited:
                basis[i] = self._clamp(basis[i], limits)
                clamped = True
        if clamped:
            # What the bones really do after clamping (children follow the clamped pose).
            posed = local @ basis
            done = times_constant(posed[..., :3, :3], rest_t)
        else:
            # local @ basis is the target itself (to rounding): skip the products.
            posed = _pose(rotation, local[..., :3, 3] if head is None else head)
            done = delta
        self._commit(roles, names, basis, posed, done)

    def _commit(self, roles: list[str], names: list[str], basis: np.ndarray, posed: np.ndarray,
                delta: np.ndarray) -> None:
        """Record a batch of posed roles: each bone's basis (its dependents' cached poses
        dropped first, all of them before any new pose is remembered), posed matrix,
        armature-space delta from rest and head."""
        for i, name in enumerate(names):
            self.basis[name] = basis[i]
            self.fk.invalidate(name)
        for i, (role, name) in enumerate(zip(roles, names)):
            self.fk.remember(name, posed[i])
            self.delta[role] = delta[i]
            self.head[role] = posed[i, :, :3, 3]

    def _role_rests(self, names: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray, list]:
        """For a batch of bones (kept in the rig setup): rest rotations (R, 1, 3, 3), their
        transposes (contiguous), and (index, rotation limits) of the bones that have any."""
        def measure() -> tuple[np.ndarray, np.ndarray, list]:
            rest = np.array([self.rest_rotation(n) for n in names])[:, None]
            limited = [(i, self.rig.bones[n].rotation_limits) for i, n in enumerate(names)
                       if self.rig.bones[n].rotation_limits]
            return rest, np.ascontiguousarray(np.swapaxes(rest, -1, -2)), limited
        return self.setup.get(("role_rests", names), measure)

    def rest_rotation(self, name: str) -> np.ndarray:
        """The bone's orthonormalised rest orientation (cached: it costs an SVD)."""
        rot = self._rest_rot.get(name)
        if rot is None:
            rot = self._rest_rot[name] = self.rig.bones[name].rotation
        return rot

    def _clamp(self, basis: np.ndarray, limits: dict[str, tuple[float, float]]) -> np.ndarray:
        e = matrix_to_euler_xyz(basis[:, :3, :3])
        before = e.copy()
        for i, axis in enumerate("xyz"):
            if axis in limits:
                lo, hi = limits[axis]
                e[:, i] = np.clip(e[:, i], lo, hi)
        changed = np.abs(e - before).max(axis=1) > 1e-6
        self.clamped += int(changed.sum())
        out = basis.copy()
        out[:, :3, :3] = euler_xyz_to_matrix(e)
        return out

    def rest_head(self, role: str) -> np.ndarray:
        return self.rig.bones[self.map[role]].head

    def chain_head(self, role: str) -> np.ndarray | None:
        """Head carried rigidly by the posed role parent (None: keep what the hierarchy gives)."""
        parent = self.role_parent(role)
        if parent is None or parent not in self.delta:
            return None
        offset = self.rest_head(role) - self.rest_head(parent)
        return self.head[parent] + np.einsum("tij,j->ti", self.delta[parent], offset)

    def next_bone(self, roles: list[str]) -> str | None:
        return next((self.map[r] for r in roles if r in self.map), None)

    # ---- body parts ----
    def solve_head_and_clavicles(self) -> None:
        """Neck, head (from the nose) and clavicles (from the shoulder keypoints), each turned
        from its median direction and clamped; the neck and both clavicles in one batch, then
        the head (one at a time where the rig hangs one of them from another)."""
        m = self.map
        head_on = self.opt.head and self.seen[NOSE] and self.seen[NECK]
        if not head_on and ("neck" in m or "head" in m):
            self.report.append("neck/head not animated (no nose keypoint)")
        parts = [("head", NOSE, self.opt.max_head_deg)] if head_on and ("neck" in m or "head" in m) else []
        parts += [(f"{side}_shoulder", ARM_JOINTS[side][0], self.opt.max_clavicle_deg)
                  for side in SIDES if f"{side}_shoulder" in m and self.opt.clavicles
                  and self.seen[ARM_JOINTS[side][0]]]
        drops = {f"{side}_shoulder": d for side, d in self._drops.items()}
        if not parts and not drops:
            return
        deltas: dict[str, np.ndarray] = {}
        if parts:
            joints = np.array([j for _, j, _ in parts])
            v = unit(self.JM[joints] - self.JM[NECK])                       # (P, T, 3)
            ref = unit(np.median(self.J[:, joints] - self.J[:, NECK:NECK + 1], axis=0) @ self.M.T)
            turn = rotation_between(np.broadcast_to(ref[:, None], v.shape), v)
            limit = np.array([deg for _, _, deg in parts])[:, None] * _DEG
            deltas = dict(zip((role for role, _, _ in parts), scale_rotation(turn, 1.0, limit)))
        # the rest clavicle lowered to a hanging arm's first, then the signer's own motion
        for role, drop in drops.items():
            deltas[role] = deltas[role] @ drop if role in deltas else \
                np.broadcast_to(drop, (self.T, 3, 3)).copy()
        if "head" in deltas:
            d = deltas.pop("head")
            if "neck" in m:
                deltas = {"neck": scale_rotation(d, 0.5 if "head" in m else 1.0), **deltas}
            head = d if "head" in m else None
        else:
            head = None
        roles = list(deltas)
        owner = {m[r]: r for r in roles}
        if head is not None:
            owner[m["head"]] = "neck" if "neck" in deltas else "head"
        if len(owner) > 1 and self._coupled(owner):
            # The unbatched order: neck, head, then the clavicles.
            order = [("neck", deltas["neck"])] if "neck" in deltas else []
            order += [("head", head)] if head is not None else []
            order += [(r, deltas[r]) for r in roles if r != "neck"]
            for role, delta in order:
                self.set_role(role, delta)
            return
        if roles:
            self.set_roles(roles, np.array([deltas[r] for r in roles]), None)
        if head is not None:
            self.set_role("head", head)

    def solve_torso(self) -> None:
        """Chest turned (yaw and roll) with the shoulder line, relative to its median."""
        if not (self.opt.torso and "chest" in self.map and self.seen[L_SHOULDER]
                and self.seen[R_SHOULDER]):
            return
        v = self.dirs(R_SHOULDER, L_SHOULDER)
        ref = unit(np.median(self.J[:, L_SHOULDER] - self.J[:, R_SHOULDER], axis=0) @ self.M.T)
        d = rotation_between(np.broadcast_to(ref, v.shape), v)
        self.set_role("chest", scale_rotation(d, 1.0, self.opt.max_torso_deg * _DEG))

    def _coupled(self, owner: dict[str, object], down: bool = False) -> bool:
        """True when one of the bones (bone -> group) moves with a bone of another group:
        checked up its pose ancestors, or (`down`, cheaper for bones near the leaves such as
        fingers) down everything that follows it. (Rig-only: kept in the rig setup.)"""
        return self.setup.get(("coupled", tuple(owner.items()), down),
                              lambda: self._find_coupling(owner, down))

    def _find_coupling(self, owner: dict[str, object], down: bool) -> bool:
        for bone, group in owner.items():
            if down:
                todo, seen = [bone], {bone}
                while todo:
                    for dep in self.fk.dependents(todo.pop()):
                        if owner.get(dep, group) != group:
                            return True
                        if dep not in seen:
                            seen.add(dep)
                            todo.append(dep)
            elif any(owner.get(a, group) != group for a in self.rig.pose_ancestors(bone)):
                return True
        return False

    def rest_palm(self, side: str) -> tuple[np.ndarray, np.ndarray] | None:
        """Rig's rest (along, radial) of the `side` hand from its finger roots, or None."""
        return self.setup.get(("rest_palm", side), lambda: self._rest_palm(side))

    def _rest_palm(self, side: str) -> tuple[np.ndarray, np.ndarray] | None:
        m = self.map
        hand = m.get(f"{side}_hand")
        mid, idx, pinky = (m.get(f"{side}_{f}_1") for f in ("middle", "index", "pinky"))
        if not (hand and mid and idx and pinky):
            return None
        b = self.rig.bones
        along = unit(b[mid].head - b[hand].head)
        return along, b[idx].head - b[pinky].head

    def palm(self, side: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """`palm_frame` of the (cleaned) data, canonical axes; cached per side. With
        `palm_roll_smoothing` the radial axis is smoothed over time (see `smooth_palm_roll`)."""
        if side not in self._palms:
            along, radial, palmar = palm_frame(self.J, side)
            plan = self.plans[side]
            if plan.untracked.any() and not plan.untracked.all():
                # Untracked frames: the palm turns smoothly between the tracked ones instead
                # of following interpolated points (which can collapse and flip it).
                q = apply_plan(matrix_to_quaternion(frame(along, radial)), plan, neutral=False)
                m = quaternion_to_matrix(q)
                along, radial = m[..., 0], m[..., 1]
                palmar = cross(radial, along) if side == "right" else cross(along, radial)
            if self.opt.palm_roll_smoothing is not None and self.T > 1:
                radial = smooth_palm_roll(along, radial, self.opt.palm_roll_smoothing)
                palmar = cross(radial, along) if side == "right" else cross(along, radial)
            self._palms[side] = (along, radial, palmar)
        return self._palms[side]

    def hand_seen(self, side: str) -> bool:
        root = HAND_START[side]
        return bool(self.seen[root:root + HAND_SIZE].all())

    def solve_arms(self, wrist_targets: dict[str, np.ndarray] | None = None) -> None:
        """Both arms and hands, each stage (upper arms, forearms, hands) batched over the
        sides (one side at a time where the rig hangs one arm from the other)."""
        m = self.map
        sides = []
        for side in SIDES:
            if f"{side}_upper_arm" not in m:
                continue
            if f"{side}_forearm" not in m or not self.seen[list(ARM_JOINTS[side])].all():
                self.report.append(f"{side} arm not animated (arm bones or keypoints missing)")
                continue
            sides.append(side)
        owner = {m[f"{side}_{p}"]: side for side in sides for p in ("upper_arm", "forearm", "hand")
                 if f"{side}_{p}" in m}
        groups = [[side] for side in sides] if self._coupled(owner) else [sides]
        for group in groups:
            if group:
                self._solve_arm_group(group, wrist_targets)
                self.solve_hands([side for side in group if f"{side}_hand" in m])

    def _arm_constants(self, side: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, float]:
        """The rig's rest upper-arm and forearm directions, bend-plane normal and lengths
        (rig-only: the rig's forward axis comes from its shoulders; kept in the rig setup)."""
        return self.setup.get(("arm", side, self.forward.tobytes()),
                              lambda: self._measure_arm(side))

    def _measure_arm(self, side: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, float]:
        m, rig = self.map, self.rig
        ua, fa, hand_bone = m[f"{side}_upper_arm"], m[f"{side}_forearm"], m.get(f"{side}_hand")
        e0 = rig.effective_direction(ua, toward=fa)
        f0 = rig.effective_direction(fa, toward=hand_bone)
        l1 = float(np.linalg.norm(rig.effective_end(ua, fa) - rig.bones[ua].head))
        l2 = float(np.linalg.norm(rig.effective_end(fa, hand_bone) - rig.bones[fa].head))
        c0 = cross(e0, f0)
        hinge = cross(e0, self.forward)
        n0 = unit(c0) if (np.linalg.norm(c0) > np.sin(5 * _DEG) and np.dot(c0, hinge) > 0) else unit(hinge)
        return e0, f0, n0, l1, l2

    def place_target(self, joint: int, consts: list[tuple]) -> np.ndarray:
        """(T, 3) armature-space target of keypoint `joint` in "place" mode: its position
        relative to the signer's mid-shoulders, in the signer's shoulder widths, mapped into
        the rig's sign space (lateral and below the shoulder line in shoulder widths, above it
        in nose heights, depth in arm lengths; near the signer's face, moved with the offset
        that puts the signer's nose on the rig's), put on the rig's rest mid-shoulders."""
        J = self.J
        mid = (J[:, L_SHOULDER] + J[:, R_SHOULDER]) / 2
        side = next(s for s in SIDES if ARM_JOINTS[s][2] == joint)
        root = HAND_START[side]
        # Where the hand is tracked its own root is the wrist to place (PHOENIX's lifted hands
        # sit 0.10-0.17 shoulder widths off the arm's wrist keypoint).
        wrist = np.where(self.tracked[:, SIDES.index(side), None], J[:, root], J[:, joint])
        body = (np.stack([wrist, J[:, NOSE]], axis=1) - mid[:, None]) / self.data_width  # (T, 2, 3)
        if self._sign_space is None:
            s_j, e_j, w_j = (np.array(j) for j in zip(*ARM_JOINTS.values()))     # both sides
            lengths = (np.linalg.norm(J[:, e_j] - J[:, s_j], axis=-1)
                       + np.linalg.norm(J[:, w_j] - J[:, e_j], axis=-1)) / self.data_width
            arms = np.median(lengths, axis=0)
            src_nose = (float(np.median(J[:, NOSE, 1] - mid[:, 1])) / self.data_width
                        if self.seen[NOSE] else DEFAULT_NOSE[0])
            rig_arm = float(np.mean([c[3] + c[4] for c in consts])) / self.width
            up, ahead = self.opt.rig_nose or DEFAULT_NOSE
            self._sign_space = (up / max(src_nose, 0.1), rig_arm / max(float(np.mean(arms)), 1e-6),
                                np.array([0.0, up, ahead]))
        up_scale, depth_scale, rig_nose = self._sign_space
        mapped = body * np.array([1.0, 1.0, depth_scale])
        mapped[..., 1] = np.where(mapped[..., 1] > 0, mapped[..., 1] * up_scale, mapped[..., 1])
        q = mapped[:, 0]
        if self.seen[NOSE]:
            # how near the hand is to the face: its nearest point (wrist, MCPs, tips), the
            # wrist alone where the hand is untracked
            pts = J[:, [root + k for k in (0, 4, 5, 8, 9, 12, 13, 16, 17, 20)]]
            near = np.linalg.norm(pts - J[:, NOSE:NOSE + 1], axis=-1).min(axis=1) / self.data_width
            wrist = np.linalg.norm(body[:, 0] - body[:, 1], axis=-1)
            d = np.where(self.tracked[:, SIDES.index(side)], near, wrist)[:, None]
            x = np.clip((d - _FACE_NEAR) / (_FACE_FAR - _FACE_NEAR), 0.0, 1.0)
            q = q + (1.0 - x * x * (3 - 2 * x)) * (rig_nose - mapped[:, 1])
        return self.centre + (q @ self.M.T) * self.width

    def _solve_arm_group(self, sides: list[str], wrist_targets: dict[str, np.ndarray] | None
                         ) -> None:
        """Upper arms and forearms of `sides`, arrays stacked (S, T, ...) over the sides."""
        m = self.map
        consts = [self._arm_constants(side) for side in sides]
        e0, f0, n0 = (np.array([c[i] for c in consts])[:, None] for i in range(3))   # (S, 1, 3)
        ua_roles = [f"{side}_upper_arm" for side in sides]
        fa_roles = [f"{side}_forearm" for side in sides]
        # Shoulder: where the (posed) hierarchy puts the upper arm.
        shoulder = []
        for role in ua_roles:
            head = self.chain_head(role)
            shoulder.append(self.fk.unposed(m[role])[:, :3, 3] if head is None else head)
        shoulder = np.array(shoulder)
        joints = np.array([ARM_JOINTS[side] for side in sides])            # (S, 3)
        s_j, e_j, w_j = joints.T
        source_u = unit(self.JM[e_j] - self.JM[s_j])
        source_f = unit(self.JM[w_j] - self.JM[e_j])
        if self.opt.arm_mode != "direction" or wrist_targets is not None:
            u, f = [], []
            for i, side in enumerate(sides):
                sh = shoulder[i]
                if wrist_targets is not None:
                    target = wrist_targets[side]
                elif self.opt.arm_mode == "place":
                    target = self.place_targets()[side]
                else:
                    target = sh + self.vec(s_j[i], w_j[i])
                pole = sh + self.vec(s_j[i], e_j[i])
                # place: targets are clamped from the rest shoulder (place_targets); the IK
                # only stops folds past ~157 deg (0.2) where the posed shoulder moved
                fold = 0.2 if self.opt.arm_mode == "place" else 0.3
                elbow, wrist = two_bone_ik(sh, target, pole, consts[i][3], consts[i][4], min_reach=fold)
                if self._limits_wrist(side):
                    palm, bounds = self.arm_palm(side), self.wrist_bounds(side)[0]
                    if wrist_limits.bends_too_far(elbow, wrist, palm, bounds).any():
                        # the elbow whose forearm runs along the signer's: same circle,
                        # other pole
                        ideal, _ = two_bone_ik(sh, target, wrist - consts[i][4] * source_f[i],
                                               consts[i][3], consts[i][4], min_reach=fold)
                        elbow, share = wrist_limits.swivel_elbow(sh, elbow, wrist, ideal, palm,
                                                                 bounds)
                        self.swivelled += int((share > 0).sum())
                u.append(unit(elbow - sh))
                f.append(unit(wrist - elbow))
            u, f = np.array(u), np.array(f)
        else:
            u, f = source_u, source_f
        # Upper-arm twist from the elbow's bend plane; near a straight arm fall back smoothly
        # to "the elbow bends forward" so the twist never spins.
        # |u x f| = sin(bend): small for straight AND folded arms, the two cases where the
        # bend plane is ill-defined. Fall back to the signer's own bend plane (differs from
        # ours in reach mode, where the rig's arm may be straight), then to "bends forward".
        forward_bend = unit(cross(u, self.forward) + 0.2 * cross(u, -self.up))
        source_bend = cross(source_u, source_f)
        fallback = unit(_bend_weight(source_bend) * unit(source_bend)
                        + (1 - _bend_weight(source_bend)) * forward_bend)
        bend = cross(u, f)
        w = _bend_weight(bend)
        n = unit(w * unit(bend) + (1 - w) * fallback)
        d_ua = times_constant(frame(u, n), np.swapaxes(frame(e0, n0), -1, -2))
        self.set_roles(ua_roles, d_ua, shoulder)
        # Forearm: direction from the data, twist from the palm (radial side), else the hinge.
        m_data, m0 = [], []
        for i, side in enumerate(sides):
            palm = self.rest_palm(side)
            if self.hand_seen(side) and (palm is not None or f"{side}_hand" in m):
                m_data.append(twist_reference(f[i], *self.arm_palm(side)[:2]))
                # without finger roots: a palms-down rest, thumb forward
                m0.append(palm[1] if palm is not None else self.forward)
            else:
                m_data.append(n[i])
                m0.append(n0[i, 0])
        m0 = np.array(m0)[:, None]
        d_fa = times_constant(frame(f, np.array(m_data)), np.swapaxes(frame(f0, m0), -1, -2))
        self.set_roles(fa_roles, d_fa, np.array([self.chain_head(r) for r in fa_roles]))

    def _limits_wrist(self, side: str) -> bool:
        """Whether the wrist limit applies to `side`: the IK places the wrist (place / reach
        mode, or kept contacts) and the hand is posed from the data."""
        return (self.opt.wrist_limit and f"{side}_hand" in self.map and self.hand_seen(side)
                and (self.opt.arm_mode != "direction" or self.opt.keep_contacts))

    def arm_palm(self, side: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The palm frame the hand gets (`palm`), in armature axes."""
        return tuple(v @ self.M.T for v in self.palm(side))   # type: ignore[return-value]

    def wrist_bounds(self, side: str) -> tuple[np.ndarray, np.ndarray]:
        """((T, 2, 2) the wrist limits the rig keeps (rigs.wrist_limits.allowed): the KALS
        limits the source's own angle respects, else the source's angle plus a slack (elbow ->
        arm wrist keypoint in the palm frame, as the source layer's KALS check measures it);
        (T, 3) that forearm direction in the source's palm coordinates), cached."""
        key = f"bounds_{side}"
        if key not in self._cache:
            _, e_j, w_j = ARM_JOINTS[side]
            root = HAND_START[side]
            fore = self.J[:, w_j] - self.J[:, e_j]
            palm = palm_frame(self.J, side)
            src = wrist_angles(fore, *palm)
            measured = self._mask[:, [root, root + 5, root + 9, root + 17, e_j, w_j]].all(axis=1)
            local = np.stack([np.sum(fore * axis, -1) for axis in palm], axis=-1)
            self._cache[key] = (wrist_limits.allowed(src, measured,
                                                     wrist_limits.default_limits(side)), local)
        return self._cache[key]

    def solve_hands(self, sides: list[str]) -> None:
        """The hands of `sides` (batched) from the palm frame; a hand never seen follows its
        forearm."""
        roles, deltas, heads = [], [], []
        palms: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        limited: list[str] = []
        clamps: list[tuple] = []
        for side in sides:
            role = f"{side}_hand"
            if role not in self.map:
                continue
            if not self.hand_seen(side):
                parent = self.role_parent(role)
                if parent in self.delta:
                    self.set_role(role, self.delta[parent], self.chain_head(role))
                self.report.append(f"{side} hand keypoints never seen: the hand follows the forearm")
                continue
            along, radial, _ = self.palm(side)
            along, radial = along @ self.M.T, radial @ self.M.T
            if self.opt.max_wrist_bend_deg is not None:
                along, radial = self._clamp_wrist(side, along, radial)
            palms[side] = (along, radial)
            fa = f"{side}_forearm"
            if self._limits_wrist(side) and fa in self.head and self.chain_head(role) is not None:
                palmar = cross(radial, along) if side == "right" else cross(along, radial)
                limited.append(side)
                clamps.append((self.chain_head(role) - self.head[fa], along, radial, palmar,
                               *self.wrist_bounds(side)))
        # the wrist limit of all the hands in one pass (rigs.wrist_limits.clamp_hands)
        for side, (along, radial, turn) in zip(limited, wrist_limits.clamp_hands(clamps)
                                               if clamps else []):
            palms[side] = (along, radial)
            if turn is not None:       # the fingers turn with the hand (solve_fingers)
                self._hand_turn[side] = turn
                self.wrist_turned += int((np.abs(turn - np.eye(3)) > 1e-9).any(axis=(1, 2)).sum())
        for side in sides:
            role = f"{side}_hand"
            if side not in palms:
                continue
            along, radial = palms[side]
            palm = self.rest_palm(side)
            if palm is None:
                a0 = self.rig.effective_direction(self.map[role])
                r0 = self.forward
            else:
                a0, r0 = palm
            roles.append(role)
            deltas.append(times_constant(frame(along, radial), frame(a0, r0).T))
            heads.append(self.chain_head(role))
            if self.opt.fingers:
                self._hands_solved.add(side)   # its fingers follow in solve_fingers
        if not roles:
            return
        if any(h is None for h in heads):      # a hand without a posed parent role
            for role, d, h in zip(roles, deltas, heads):
                self.set_role(role, d, h)
        else:
            self.set_roles(roles, np.array(deltas), np.array(heads))

    def _clamp_wrist(self, side: str, along: np.ndarray, radial: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray]:
        """Swing the palm back towards the forearm where the data bends the wrist more than
        `max_wrist_bend_deg` (real wrists: ~80 deg flexion; lifted 3-D hands show 120+)."""
        _, e_j, w_j = ARM_JOINTS[side]
        if not (self.seen[e_j] and self.seen[w_j]):
            return along, radial
        f = self.dirs(e_j, w_j)
        limit = self.opt.max_wrist_bend_deg * _DEG
        bend = np.arccos(np.clip(np.sum(along * f, -1), -1.0, 1.0))
        excess = np.maximum(bend - limit, 0.0)
        if not excess.any():
            return along, radial
        axis = unit(cross(along, f))
        back = axis_angle_matrix(axis, excess)
        self.clamped_wrists += int((excess > 0).sum())
        return (np.einsum("tij,tj->ti", back, along), np.einsum("tij,tj->ti", back, radial))

    def solve_fingers(self) -> None:
        """Every finger of the solved hands, phalanx level by level, all fingers of both hands
        batched (one finger at a time where the rig hangs one finger from another)."""
        fingers = [(side, f) for side in SIDES if side in self._hands_solved for f in FINGERS]
        owner = {self.map[f"{side}_{f}_{k}"]: (side, f) for side, f in fingers for k in range(5)
                 if f"{side}_{f}_{k}" in self.map}
        groups = [[sf] for sf in fingers] if self._coupled(owner, down=True) else [fingers]
        for group in groups:
            if self._chain_poseable(group):
                # Every level's rotation follows from its parent's alone (the posed parent
                # IS the target when nothing is clamped), so the levels are planned first and
                # all phalanges posed in one batch.
                levels = [self._plan_phalanges(group, k) for k in range(5)]
                self._set_chain([level for level in levels if level is not None])
                continue
            for k in range(5):
                level = self._plan_phalanges(group, k, provisional=False)
                if level is not None:
                    self.set_roles(*level)

    def _chain_poseable(self, fingers: list[tuple[str, str]]) -> bool:
        """Whether `_set_chain` can pose these fingers' phalanges: each bone hangs directly
        from its role parent's bone (inheriting its rotation, no copy constraint) and no
        bone is clamped to joint limits (rig-only: kept in the rig setup)."""
        def measure() -> bool:
            for side, finger in fingers:
                for k in range(5):
                    role = f"{side}_{finger}_{k}"
                    if role not in self.map:
                        continue
                    parent = self.role_parent(role)
                    bone = self.rig.bones[self.map[role]]
                    if (parent is None or bone.parent != self.map[parent]
                            or not bone.inherit_rotation or bone.copy_rotations):
                        return False
                    if self.opt.joint_limits and bone.rotation_limits:
                        return False
            return True
        return self.setup.get(("chain_poseable", tuple(fingers), self.opt.joint_limits), measure)

    def _set_chain(self, levels: list[tuple[list[str], np.ndarray, np.ndarray]]) -> None:
        """`set_roles` of several parent-before-child levels (roles, delta, head) in one
        batch, for bones `_chain_poseable` accepts: a bone's posed parent is its parent's
        target (rotation delta @ rest, head as given), or the bone already posed outside the
        batch; basis = inv(parent posed @ rest offset) @ target."""
        if not levels:
            return
        roles = [r for level in levels for r in level[0]]
        names = [self.map[r] for r in roles]
        delta = np.concatenate([level[1] for level in levels])               # (R, T, 3, 3)
        head = np.concatenate([level[2] for level in levels])                # (R, T, 3)
        rest, _, _ = self._role_rests(tuple(names))
        rotation = times_constant(delta, rest)
        posed = _pose(rotation, head)
        row = {name: i for i, name in enumerate(names)}
        parents = [self.rig.bones[n].parent for n in names]
        parent_posed = np.array([posed[row[p]] if p in row else self.fk.matrix(p) for p in parents])
        rels = np.array([self.fk.rest_offset(n) for n in names])[:, None]
        local = times_constant(parent_posed, rels)
        self._commit(roles, names, _basis_to(local, rotation, head), posed, delta)

    def _plan_phalanges(self, fingers: list[tuple[str, str]], k: int, provisional: bool = True
                        ) -> tuple[list[str], np.ndarray, np.ndarray] | None:
        """Phalanx k (0 metacarpal .. 4 tip bone) of `fingers` ((side, finger) pairs): the
        smallest rotation that takes the bone, carried by its posed parent, onto the data
        direction; (roles, delta, head) for `set_roles` / `_set_chain`. `provisional`: the
        deltas and heads are recorded at once (what posing would record unclamped), so the
        next level can be planned before any is posed."""
        plans = [self._phalanx_plan(side, finger, k) for side, finger in fingers]
        plans = [p for p in plans if p is not None and p[1] in self.delta]
        if not plans:
            return None
        roles, parents, rest_dirs, pairs, offsets = zip(*plans)
        d_prev = np.stack([self.delta[p] for p in parents])                  # (R, T, 3, 3)
        if k == 4:
            d = d_prev
        else:
            a, b = np.array(pairs).T
            target = unit(self.JM[b] - self.JM[a])
            if self._hand_turn:     # a hand turned onto the wrist limit carries its fingers
                for side, turn in self._hand_turn.items():   # all fingers of a hand at once
                    rows = [i for i, role in enumerate(roles) if role.split("_", 1)[0] == side]
                    if rows:
                        target[rows] = np.einsum("tij,rtj->rti", turn, target[rows])
            inherited = times_constant(d_prev, np.array(rest_dirs)[:, None, :, None])[..., 0]
            d = times_frames(rotation_between(inherited, target), d_prev)
        offsets = np.array(offsets)
        heads = (np.stack([self.head[p] for p in parents])
                 + times_constant(d_prev, offsets[:, None, :, None])[..., 0])
        if provisional:
            for i, role in enumerate(roles):
                self.delta[role] = d[i]
                self.head[role] = heads[i]
        return list(roles), d, heads

    def _phalanx_plan(self, side: str, finger: str, k: int) -> tuple | None:
        """Rig-only part of phalanx k of one finger (kept in the rig setup): (role, parent
        role, rest direction, keypoint pair a -> b, rest head offset from the parent); rest
        direction and pair None for the tip bone; None without the bone or a parent role."""
        return self.setup.get(("phalanx", side, finger, k),
                              lambda: self._measure_phalanx(side, finger, k))

    def _measure_phalanx(self, side: str, finger: str, k: int) -> tuple | None:
        root = HAND_START[side]
        chain = [root] + [root + j for j in FINGER_CHAINS[finger]]   # wrist + 4 points
        names = [f"{side}_{finger}_{j}" for j in range(5)]
        role = names[k]
        if role not in self.map:
            return None
        parent = self.role_parent(role)
        if parent is None:
            return None
        offset = self.rest_head(role) - self.rest_head(parent)
        if k == 4:   # tip bone: no data direction, follows its parent
            return role, parent, None, None, offset
        toward = self.next_bone(names[k + 1:])
        rest_dir = self.rest_direction(self.map[role], toward)
        # The last phalanx of a shorter finger (2 bones) spans the rest of it, to the tip.
        last = k >= 1 and not any(r in self.map for r in names[k + 1:4])
        return role, parent, rest_dir, (chain[k], chain[4] if last else chain[k + 1]), offset

    def rest_direction(self, name: str, toward: str | None = None) -> np.ndarray:
        """`Rig.effective_direction`, kept in the rig setup."""
        return self.setup.get(("direction", name, toward),
                              lambda: self.rig.effective_direction(name, toward=toward))

    def role_parent(self, role: str) -> str | None:
        if role not in self._role_parents:
            self._role_parents[role] = role_parent(role, self.map)
        return self._role_parents[role]

    # ---- contacts ----
    def contact_targets(self) -> dict[str, np.ndarray] | None:
        """Wrist targets that make the rig's hands touch where the signer's do."""
        lw, rw = ARM_JOINTS["left"][2], ARM_JOINTS["right"][2]
        if not (self.seen[lw] and self.seen[rw]):
            return None
        gap = np.linalg.norm(self.J[:, lw] - self.J[:, rw], axis=-1)
        near = self.opt.contact_distance
        weight = np.clip((2 * near - gap) / near, 0.0, 1.0)[:, None]
        if not weight.any():
            return None
        fitted = {}
        for side in SIDES:
            s_j, e_j, w_j = ARM_JOINTS[side]
            ua = self.map.get(f"{side}_upper_arm")
            if ua is None:
                return None
            fitted[side] = self.head.get(f"{side}_hand")
        if any(v is None for v in fitted.values()):
            return None
        mid = (fitted["left"] + fitted["right"]) / 2
        data_mid = (self.J[:, lw] + self.J[:, rw]) / 2
        out = {}
        for side in SIDES:
            touching = mid + ((self.J[:, ARM_JOINTS[side][2]] - data_mid) @ self.M.T) * self.scale
            out[side] = (1 - weight) * fitted[side] + weight * touching
        self.report.append(f"hand contact kept in {int((weight[:, 0] > 0).sum())} frames")
        return out

    # ---- untracked hands ----
    def apply_gap_policy(self) -> None:
        """Hand and finger bones in frames where the hand is untracked: interpolated across
        short gaps, eased to the rest hand in long ones (rigs.gaps); poses re-evaluated, both
        hands at once, level by level (hands, then each phalanx level)."""
        changed: list[str] = []
        for side in SIDES:
            plan = self.plans[side]
            n = int(plan.untracked.sum())
            if not n:
                continue
            if plan.untracked.all():
                self.report.append(f"{side} hand untracked in all {self.T} frames")
                continue
            self.report.append(f"{side} hand untracked in {n} of {self.T} frames: "
                               f"{plan.short_gaps} short gaps interpolated, {plan.long_gaps} "
                               "eased to the rest hand")
            roles = [r for r in self.map if r in self.delta and r.startswith(f"{side}_")
                     and r.split("_")[1] in ("hand",) + FINGERS]
            if not roles:
                continue
            names = [self.map[r] for r in roles]
            basis = np.stack([self.basis[b] for b in names])                 # (B, T, 4, 4)
            flat = bool(np.abs(basis[..., :3, 3]).max() > 1e-5 * max(self.width, 1e-6))
            new = basis.copy()
            if flat:
                new[..., :3, :3] = self._flat_gap_rotations(roles, names, basis, plan)
            else:   # only the gap frames change: only their bridges are converted
                bridge = matrix_to_quaternion(basis[:, plan.bridge, :3, :3])
                new[:, plan.untracked, :3, :3] = quaternion_to_matrix(
                    gap_rotations(bridge, plan, neutral=True))
            if flat:   # flat rigs carry locations too: interpolate them the same way
                gap = plan.untracked
                loc = basis[..., :3, 3]                                      # (B, T, 3)
                a, b = loc[:, plan.prev[gap]], loc[:, plan.next[gap]]
                new_loc = new[..., :3, 3]                                    # a view
                new_loc[:, gap] = a + plan.alpha[gap][None, :, None] * (b - a)
            for name, m in zip(names, new):
                self.basis[name] = m
            changed += roles
        if not changed:
            return
        for role in changed:
            self.fk.invalidate(self.map[role])
        levels = [[r for r in changed if r.endswith("_hand")]]
        levels += [[r for r in changed if not r.endswith("_hand") and r.endswith(f"_{k}")]
                   for k in range(5)]
        for level in levels:
            if not level:
                continue
            if len(level) > 1 and self._coupled({self.map[r]: r for r in level}, down=True):
                # a rig hanging one of these bones from another: one bone at a time
                for role in level:
                    name = self.map[role]
                    posed = self.fk.unposed(name) @ self.basis[name]
                    self.fk.remember(name, posed)
                    self.delta[role] = posed[:, :3, :3] @ self.rest_rotation(name).T
                    self.head[role] = posed[:, :3, 3]
                continue
            names = [self.map[r] for r in level]
            posed = times_frames(self.fk.unposed_many(names), np.stack([self.basis[n] for n in names]))
            rest_t = np.stack([self.rest_rotation(n).T for n in names])[:, None]   # (R, 1, 3, 3)
            delta = times_constant(posed[..., :3, :3], rest_t)
            for i, (role, name) in enumerate(zip(level, names)):
                self.fk.remember(name, posed[i])
                self.delta[role] = delta[i]
                self.head[role] = posed[i, :, :3, 3]

    def _flat_gap_rotations(self, roles: list[str], names: list[str], basis: np.ndarray,
                            plan) -> np.ndarray:
        """(B, T, 3, 3) gap-interpolated basis rotations of a flat rig's hand bones (all roots,
        e.g. WebXR): each bone is interpolated RELATIVE TO ITS ROLE PARENT (finger -> hand),
        then the chain is recomposed, so a finger cannot swing round its parent the way two
        independently interpolated world rotations can."""
        rest = np.stack([self.rest_rotation(n) for n in names])[:, None]          # (B, 1, 3, 3)
        world = rest @ basis[..., :3, :3]                                          # armature
        index = {r: i for i, r in enumerate(roles)}
        parent = [index.get(self.role_parent(r)) for r in roles]
        rel = np.array([world[i] if p is None else np.swapaxes(world[p], -1, -2) @ world[i]
                        for i, p in enumerate(parent)])
        rel = quaternion_to_matrix(apply_plan(matrix_to_quaternion(rel), plan, neutral=False))
        new_world = np.empty_like(world)
        done: set[int] = set()
        while len(done) < len(roles):                      # parents first
            for i, p in enumerate(parent):
                if i not in done and (p is None or p in done):
                    new_world[i] = rel[i] if p is None else new_world[p] @ rel[i]
                    done.add(i)
        return np.swapaxes(rest, -1, -2) @ new_world

    def _hand_offsets_at(self, side: str, frames: np.ndarray) -> np.ndarray | None:
        """`_hand_offsets` of `frames`, from one prediction of every frame per side (the
        face / sternum and the hand-to-hand corrections both ask)."""
        key = f"offsets_{side}"
        if key not in self._cache:
            self._cache[key] = self._hand_offsets(side, np.arange(self.T))
        every = self._cache[key]
        return None if every is None else every[frames]

    def _hand_offsets(self, side: str, frames: np.ndarray) -> np.ndarray | None:
        """(F, 10, 3) where the rig's hand puts its wrist/MCP/tip points (_CONTACT_POINTS)
        relative to its wrist in `frames`, armature space, predicted before solving: the rig's
        palm turned by the hand's delta (as solve_hands sets it), each phalanx at the rig's
        length along the data direction (as _plan_phalanges aims it). NaN for points
        without bones."""
        m, rig = self.map, self.rig
        hand, palm = m.get(f"{side}_hand"), self.rest_palm(side)
        if hand is None or palm is None or not self.hand_seen(side):
            return None
        root = HAND_START[side]
        bases, base_pts, seg_a, seg_b, seg_len, seg_finger = self._hand_segments(side)
        gather, rows, cols, ends = self._hand_walk(side)
        along, radial, _ = self.palm(side)
        delta = times_constant(frame(along[frames] @ self.M.T, radial[frames] @ self.M.T), frame(*palm).T)
        base = np.einsum("tij,bj->tbi", delta, bases)                         # (F, B, 3)
        jm = self.JM[:, frames]
        steps = unit(jm[seg_b] - jm[seg_a]) * seg_len[:, None, None]          # (S, F, 3)
        out = np.full((len(frames), HAND_SIZE, 3), np.nan)
        out[:, 0] = 0.0
        out[:, np.array(base_pts) - root] = base
        # every finger walked at once: base, then its phalanx steps summed in order (cumsum
        # adds one step after the other, as a walk does; short fingers padded with zero steps)
        steps = np.concatenate([steps, np.zeros((1,) + steps.shape[1:])])
        walk = np.concatenate([base.transpose(1, 0, 2)[:, None], steps[gather]], axis=1)
        points = np.cumsum(walk, axis=1)[:, 1:]                              # (B, L, F, 3)
        out[:, ends - root] = points[rows, cols].transpose(1, 0, 2)
        return out[:, list(_CONTACT_POINTS)]

    def _hand_walk(self, side: str) -> tuple:
        """`_hand_segments` laid out per finger (cached): (B, L) segment indices in walking
        order (the zero step S past the end), and for every segment its (finger, position)
        and end keypoint."""
        def measure() -> tuple:
            segs = self._hand_segments(side)
            seg_b, seg_finger = segs[3], segs[5]
            n_fingers, n = len(segs[1]), len(seg_b)
            per = [[s for s in range(n) if seg_finger[s] == f] for f in range(n_fingers)]
            width = max((len(p) for p in per), default=0)
            gather = np.full((n_fingers, width), n, dtype=np.intp)
            rows, cols = np.zeros(n, np.intp), np.zeros(n, np.intp)
            for f, p in enumerate(per):
                gather[f, :len(p)] = p
                rows[p], cols[p] = f, np.arange(len(p))
            return gather, rows, cols, np.array(seg_b, dtype=np.intp)
        return self.setup.get(("hand_walk", side), measure)

    def _hand_segments(self, side: str) -> tuple:
        """The rig's hand as `_hand_offsets` walks it (cached): finger-base offsets from the
        hand head (B, 3), their keypoints, and per phalanx its keypoints a -> b, rest length
        and finger."""
        return self.setup.get(("hand_segments", side), lambda: self._measure_hand(side))

    def _measure_hand(self, side: str) -> tuple:
        m, rig = self.map, self.rig
        root, h0 = HAND_START[side], rig.bones[m[f"{side}_hand"]].head
        bases, base_pts, seg_a, seg_b, seg_len, seg_finger = [], [], [], [], [], []
        for f, finger in enumerate(FINGERS):
            have = [f"{side}_{finger}_{k}" for k in (1, 2, 3) if f"{side}_{finger}_{k}" in m]
            if not have:
                continue
            chain = [root + k for k in FINGER_CHAINS[finger]]
            bases.append(rig.bones[m[have[0]]].head - h0)
            base_pts.append(chain[0])
            for i, role in enumerate(have):
                bone, last = m[role], i + 1 == len(have)
                end = (rig.effective_end(bone, m.get(f"{side}_{finger}_4")) if last
                       else rig.bones[m[have[i + 1]]].head)
                seg_a.append(chain[i])
                seg_b.append(chain[3] if last else chain[i + 1])
                seg_len.append(np.linalg.norm(end - rig.bones[bone].head))
                seg_finger.append(len(bases) - 1)
        return (np.array(bases).reshape(-1, 3), base_pts, seg_a, seg_b, np.array(seg_len),
                seg_finger)

    def _contact_shift(self, targets: dict[str, np.ndarray]) -> np.ndarray | None:
        """(T, 3) armature shift for the left wrist (the right gets minus it) that keeps
        hand-to-hand contacts as the signer's. The rig's hands differ in proportion (MPFB: palm
        0.30 sw against the signers' ~0.24), so with the wrists placed the nearest points of
        the two hands can be apart where the signer's touch, or touch where the signer's do
        not: where the signer's touch (nearest wrist/MCP/tip points < _HAND_CONTACT sw) and the
        rig's would be further apart, both wrists move towards each other by half the
        difference; where they do not touch and the rig's would, apart; smoothed over ~2
        frames. None when nothing needs moving."""
        both = self.tracked.all(axis=1)
        if not (both.any() and all(s in targets for s in SIDES)):
            return None
        idx = {s: [HAND_START[s] + k for k in _CONTACT_POINTS] for s in SIDES}
        gap = self.J[:, idx["left"], None] - self.J[:, None, idx["right"]]
        d_src = np.sqrt(np.sum(gap * gap, axis=-1).reshape(self.T, -1).min(axis=1)) / self.data_width
        # every frame both hands are seen: a bigger hand than the signer's touches the other
        # from further apart than any fixed margin of the signer's distance
        frames = np.flatnonzero(both)
        offsets = {s: self._hand_offsets_at(s, frames) for s in SIDES}
        if any(o is None for o in offsets.values()):
            return None
        left = targets["left"][frames, None] + offsets["left"]
        right = targets["right"][frames, None] + offsets["right"]
        pairs = np.linalg.norm(left[:, :, None] - right[:, None], axis=-1).reshape(len(frames), -1)
        pairs = np.where(np.isfinite(pairs), pairs, np.inf)
        k = pairs.argmin(axis=1)
        t = np.arange(len(frames))
        d_rig = pairs[t, k] / self.width
        n = len(_CONTACT_POINTS)
        along = unit(right[t, k % n] - left[t, k // n])
        d_near = d_src[frames]
        goal = np.where(d_near < _HAND_CONTACT, np.minimum(d_rig, d_near),        # pull in
                        np.maximum(d_rig, np.minimum(d_near, _HAND_CONTACT)))     # push out
        move = np.where(np.isfinite(d_rig), d_rig - goal, 0.0) * self.width
        moved = np.abs(move) > 1e-6 * self.width
        if not moved.any():
            return None
        shift = np.zeros((self.T, 3))
        shift[frames] = along * move[:, None] / 2
        shift = smooth3(shift)
        self.report.append(f"hand-to-hand contact kept in {int(moved.sum())} frames")
        return shift

    def _body_proximity(self, targets: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Wrist targets moved so that each tracked hand's nearest point keeps the signer's
        distance to the face and the sternum (rigs.proximity), the rig's hand predicted as in
        `_hand_offsets`; smoothed over ~2 frames."""
        J, dw = self.J, self.data_width
        mid = (J[:, L_SHOULDER] + J[:, R_SHOULDER]) / 2
        src_nose = (J[:, NOSE] - mid) / dw if self.seen[NOSE] else None
        up, ahead = self.opt.rig_nose or DEFAULT_NOSE
        rig_nose = self._posed_nose(np.array([0.0, up, ahead])) if src_nose is not None else None
        out = dict(targets)
        hands = []         # (side, frames, signer's points, nose, rig points, distances)
        for i, side in enumerate(SIDES):
            if side not in targets:
                continue
            src = (J[:, [HAND_START[side] + k for k in _CONTACT_POINTS]] - mid[:, None]) / dw
            d_sternum, d_face = proximity.source_distances(src, src_nose)
            # every tracked frame: beyond FAR no distance is kept, but no new contact is made
            frames = np.flatnonzero(self.tracked[:, i])
            offsets = self._hand_offsets_at(side, frames) if len(frames) else None
            if offsets is None:
                continue
            rig = ((targets[side][frames, None] + offsets - self.centre) @ self.M) / self.width
            hands.append((side, frames, src[frames], None if src_nose is None else src_nose[frames],
                          rig, d_sternum[frames], None if d_face is None else d_face[frames]))
        if not hands:
            return out
        # both hands in one call: every frame's shift is its own (rows never mix)
        cat = [None if any(h[k] is None for h in hands) else np.concatenate([h[k] for h in hands])
               for k in range(2, 7)]
        nose = None if rig_nose is None else np.concatenate([rig_nose[h[1]] for h in hands])
        moved_all = proximity.keep_distances(cat[0], cat[1], cat[2], nose, (cat[3], cat[4]))
        ends = np.cumsum([len(h[1]) for h in hands])
        for (side, frames, *_), moved in zip(hands, np.split(moved_all, ends[:-1])):
            count = int((np.abs(moved).max(axis=1) > 1e-9).sum())
            if not count:
                continue
            shift = np.zeros((self.T, 3))
            shift[frames] = (moved @ self.M.T) * self.width
            shift = smooth3(shift)
            out[side] = targets[side] + shift
            self.report.append(f"{side} hand moved to keep its distance to face and sternum "
                               f"(or off them) in {count} frames")
        return out

    def _posed_nose(self, rest: np.ndarray) -> np.ndarray:
        """(T, 3) the rig's nose (`rest`: rig body coordinates at rest) carried by the posed
        head (or neck) bone, rig body coordinates: the face the hands must keep their
        distance to is where the head turned it."""
        anchor = next((self.map[r] for r in ("head", "neck") if r in self.delta), None)
        if anchor is None:
            return np.broadcast_to(rest, (self.T, 3))
        point = self.centre + (rest @ self.M.T) * self.width                  # armature space
        local = affine_inverse(self.rig.bones[anchor].matrix) @ np.append(point, 1.0)
        posed = (self.fk.matrix(anchor) @ local)[:, :3]
        return ((posed - self.centre) @ self.M) / self.width

    def place_targets(self) -> dict[str, np.ndarray]:
        """side -> (T, 3) wrist targets of place mode (`place_target`, then the hand-to-hand
        contact shift), for every side with an arm; computed once."""
        if self._place is None:
            sides = [s for s in SIDES if f"{s}_upper_arm" in self.map and f"{s}_forearm" in self.map]
            consts = [self._arm_constants(s) for s in sides]
            targets = {s: self.place_target(ARM_JOINTS[s][2], consts) for s in sides}
            # What the rig can reach, from its shoulder with the arms down (the signer's own
            # shoulder motion moves the posed one a little): 0.25 (an elbow folded ~150 deg)
            # to 0.98 of its arm.
            for s, (_, _, _, l1, l2) in zip(sides, consts):
                sh = self.shoulder_heads[s]
                d = targets[s] - sh
                dist = np.linalg.norm(d, axis=-1, keepdims=True)
                reach = np.clip(dist, 0.25 * (l1 + l2), 0.98 * (l1 + l2))
                targets[s] = sh + d * (reach / np.maximum(dist, 1e-12))
            if self.opt.body_contacts:
                targets = self._body_proximity(targets)
            if self.opt.hand_contacts:
                shift = self._contact_shift(targets)
                if shift is not None:
                    targets = {"left": targets["left"] + shift, "right": targets["right"] - shift}
            self._place = targets
        return self._place

    # ---- output ----
    def fitted_joints(self) -> np.ndarray:
        """(T, 50, 3) armature-space joints of the posed rig: at the bone ends core.roles
        names for them (the points the rig layer's KALS check measures), data-shaped where the
        rig has no bone (the neck, the nose, hand points of a rig without fingers)."""
        out = np.empty((self.T, NUM_JOINTS, 3))
        anchor, joint = self.centre, NECK
        if not any(f"{s}_upper_arm" in self.map for s in SIDES):
            # A hand-only rig: the rest of the signer hangs off its (posed) wrist.
            side = next((s for s in SIDES if f"{s}_hand" in self.map), None)
            if side is not None:
                anchor = self.fk.matrix(self.map[f"{side}_hand"])[:, :3, 3]
                joint = HAND_START[side]
        anchor = np.broadcast_to(anchor, (self.T, 3))[:, None, :]
        jm = self.JM.transpose(1, 0, 2)                     # (T, 50, 3) armature axes
        out[:] = anchor + (jm - jm[:, joint:joint + 1]) * self.scale
        points = self.setup.get(("joint_points",), lambda: joint_points(self.map))

        def ends(joints: list[int]) -> None:
            """out[:, joints] = the bone ends `points` names for them (one product for the
            tails)."""
            heads = [j for j in joints if points[j][1] == "head"]
            tails = [j for j in joints if points[j][1] != "head"]
            for j in heads:
                out[:, j] = self.fk.matrix(points[j][0])[:, :3, 3]
            if tails:
                posed = np.stack([self.fk.matrix(points[j][0]) for j in tails])   # (P, T, 4, 4)
                local = np.stack([self.setup.get(("tail", points[j][0]),
                                                 lambda b=points[j][0]: self._local_tail(b))
                                  for j in tails])                                # (P, 4)
                out[:, tails] = times_constant(posed, local[:, None, :, None])[..., :3, 0].transpose(1, 0, 2)

        for side in SIDES:
            root = HAND_START[side]
            ends([j for j in ARM_JOINTS[side] + (root,) if j in points])
            # Hand points without bones: the data's hand shape on the wrist.
            hand = slice(root + 1, root + HAND_SIZE)
            out[:, hand] = out[:, root:root + 1] + (jm[:, hand] - jm[:, root:root + 1]) * self.scale
            ends([j for j in range(root + 1, root + HAND_SIZE) if j in points])
        return out

    def _local_tail(self, bone: str) -> np.ndarray:
        """The bone's rest tail in its own frame (closed form)."""
        rest = self.rig.bones[bone]
        return affine_inverse(rest.matrix) @ np.append(rest.tail, 1.0)

    def run(self) -> RetargetResult:
        self.solve_torso()
        self.solve_head_and_clavicles()
        self.solve_arms()
        self.solve_hands([side for side in SIDES                 # hand-only rigs
                          if f"{side}_upper_arm" not in self.map and f"{side}_hand" in self.map])
        self.solve_fingers()
        if self.opt.keep_contacts:
            targets = self.contact_targets()
            if targets is not None:
                self.solve_arms(wrist_targets=targets)
                self.solve_fingers()
        self.apply_gap_policy()
        if self.clamped:
            self.report.append(f"joint limits clamped {self.clamped} bone-frames")
        if self.swivelled or self.wrist_turned:
            self.report.append(f"wrist limit: elbow swivelled in {self.swivelled} arm-frames, "
                               f"hand turned onto the limit in {self.wrist_turned}")
        if self.clamped_wrists:
            self.report.append(f"wrist bend limited to {self.opt.max_wrist_bend_deg:g} deg in "
                               f"{self.clamped_wrists} hand-frames")
        # All bones at once: (B, T, ...) quaternions, sign continuity, locations, turn check.
        names = [name for role, name in self.map.items() if role in self.delta]
        rotations: dict[str, np.ndarray] = {}
        locations: dict[str, np.ndarray] = {}
        if names:
            basis = np.stack([self.basis[n] for n in names])
            quats = continuous_quaternions(matrix_to_quaternion(basis[..., :3, :3]))
            tol = 1e-5 * max(self.width, 1e-6)
            moved = np.abs(basis[..., :3, 3]).max(axis=(1, 2)) > tol
            for i, name in enumerate(names):
                rotations[name] = quats[i]
                if moved[i]:
                    locations[name] = basis[i, :, :3, 3].copy()
            if self.T > 1:
                # turn between frames = 2 acos|q_t . q_t+1| (unit quaternions)
                dots = np.abs(np.einsum("btk,btk->bt", quats[:, 1:], quats[:, :-1]))
                turn = np.degrees(2.0 * np.arccos(np.clip(dots, 0.0, 1.0))).max(axis=-1)
                big = [n for n, t in zip(names, turn) if t > 90]
            else:
                big = []
        else:
            big = []
        unposed = [r for r in self.map if r not in self.delta and r not in _TORSO_ROLES]
        if unposed:
            self.report.append(f"roles mapped but not animated: {', '.join(unposed)}")
        if big:
            self.report.append(f"fast turns (> 90 deg between frames) on: {', '.join(big)}")
        fitted = self.rig.to_world(self.fitted_joints())
        return RetargetResult(rotations=rotations, root_location=None, fps=0.0,
                              report=self.report, fitted_joints=fitted, locations=locations,
                              bone_map=dict(self.map), untracked=~self.tracked)


def _pose(rotation: np.ndarray, head: np.ndarray) -> np.ndarray:
    """(..., 4, 4) posed matrices of (..., 3, 3) rotations and (..., 3) heads."""
    posed = np.zeros(rotation.shape[:-2] + (4, 4))
    posed[..., :3, :3] = rotation
    posed[..., :3, 3] = head
    posed[..., 3, 3] = 1.0
    return posed


def _basis_to(local: np.ndarray, rotation: np.ndarray, head: np.ndarray | None) -> np.ndarray:
    """(..., 4, 4) matrix_basis that takes bones posed by their parents at `local` to the
    armature-space `rotation` (and `head`; None: the head stays where the parent puts it):
    inv(local) @ target."""
    inv = inverse3(local[..., :3, :3])
    basis = np.zeros(local.shape)
    basis[..., :3, :3] = times_frames(inv, rotation)
    if head is not None:
        basis[..., :3, 3] = np.einsum("...ij,...j->...i", inv, head - local[..., :3, 3])
    basis[..., 3, 3] = 1.0
    return basis


def twist_reference(forearm: np.ndarray, along: np.ndarray, radial: np.ndarray) -> np.ndarray:
    """(T, 3) what the forearm's roll follows (its secondary axis, made orthogonal to it by
    `frame`): the palm's radial axis carried onto the forearm by the smallest turn from the
    palm's along axis to the forearm. For a wrist only flexed or only deviated that is the
    radial axis made orthogonal to the forearm (the reference before); unlike that one it
    stays defined, and continuous, where the forearm comes near the radial axis (a wrist
    deviated ~90 deg: the orthogonal part vanishes and the twist flipped from frame to frame,
    136-168 deg between two frames of a generated take), and is singular only for a forearm
    pointing back along the fingers (a wrist bent 180 deg)."""
    return np.einsum("...ij,...j->...i", rotation_between(along, forearm), radial)


def smooth_palm_roll(along: np.ndarray, radial: np.ndarray, sigma: float) -> np.ndarray:
    """(T, 3) radial axes whose roll about `along` is smoothed in time.

    The palm frames become sign-continuous quaternions, are averaged with a Gaussian of
    `sigma` frames (edges held) and renormalised; the smoothed radial axis is then made
    orthogonal to the data's own `along` again, so the palm still points exactly where the
    data does and only its roll (what drives the forearm twist) is filtered. A detector flip
    of the radial axis lasting a frame or two is outvoted by its neighbours."""
    q = continuous_quaternions(matrix_to_quaternion(frame(along, radial)))
    half = max(1, int(np.ceil(3 * sigma)))
    kernel = np.exp(-0.5 * (np.arange(-half, half + 1) / sigma) ** 2)
    kernel /= kernel.sum()
    padded = np.pad(q, ((half, half), (0, 0)), mode="edge")
    windows = np.lib.stride_tricks.sliding_window_view(padded, len(kernel), axis=0)
    smoothed = quaternion_to_matrix(unit(windows @ kernel))[..., :, 1]
    return unit(smoothed - np.sum(smoothed * along, axis=-1, keepdims=True) * along)


def _bend_weight(bend: np.ndarray) -> np.ndarray:
    """(..., T, 1) trust in a bend plane from |u x f| = sin(angle): 0 below 10 deg, 1 above 30."""
    angle = np.degrees(np.arcsin(np.clip(np.linalg.norm(bend, axis=-1), 0.0, 1.0)))
    return np.clip((angle - 10.0) / 20.0, 0.0, 1.0)[..., None]


def quaternion_pairs(q: np.ndarray) -> np.ndarray:
    """(..., T-1, 3, 3) relative rotations between neighbouring wxyz quaternions (T, 4)."""
    m = quaternion_to_matrix(q)
    return np.swapaxes(m[..., :-1, :, :], -1, -2) @ m[..., 1:, :, :]


def retarget(seq: KeypointSequence, rig: Rig, bone_map: Mapping[str, str], *,
             options: RetargetOptions | None = None,
             bone_properties: Mapping[str, Mapping[str, float]] | None = None) -> RetargetResult:
    """Retarget `seq` onto `rig` with `bone_map` (role -> bone name, e.g. Detection.mapped).

    bone_properties: custom pose-bone properties the baker should set (a preset's
    `set_properties`, e.g. Rigify's IK_FK switch); passed through to the result."""
    if not isinstance(seq, KeypointSequence):
        raise TypeError("retarget expects a core.sequence.KeypointSequence")
    mapping = _validate_map(rig, bone_map)
    if not mapping:
        raise RigError(f"rig {rig.name!r}: the bone map is empty, nothing to animate")
    result = _Solver(seq, rig, mapping, options or RetargetOptions()).run()
    result.fps = float(seq.fps)
    result.bone_properties = {b: dict(p) for b, p in (bone_properties or {}).items()
                              if b in rig.bones}
    return result
