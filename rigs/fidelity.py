"""How faithfully a posed rig reproduces the signer: targets computed from the source
keypoints and the rig's measured proportions ONLY (this module never imports the solver), and
the errors of a posed rig against them. Pure numpy, no bpy.

Everything is in BODY coordinates: origin at the mid-point of the shoulders, axes the body's
left / up / forward, unit = that body's own shoulder width. The source's body frame is taken
per frame from its shoulder keypoints (the canonical axes); the rig's from its shoulders with
the arms down (`rigs.shoulders.relaxed_shoulders`: its rest clavicles lowered to a hanging arm;
the caller converts Blender-evaluated joints with `to_body`).

Sign-space mapping (what "the hand is where the signer's is, in the rig's proportions" means
here): a source point q (body coords) maps to
    x' = x                               lateral, shoulder widths
    y' = y * (h_rig / h_src)  if y > 0   above the shoulder line: in units of the nose height
    y' = y                    otherwise  (so a hand at the chin lands at the rig's chin)
    z' = z * (A_rig / A_src)             depth: in arm lengths (reach is kept)
plus a face anchor: a point near the signer's nose moves with the offset that takes the mapped
nose onto the rig's nose (weight 1 while d <= FACE_NEAR, easing (smoothstep) to 0 at FACE_FAR;
d = distance from the signer's nose to the nearest point of the hand: wrist, MCPs, tips; the
wrist alone where the hand is untracked), so a hand at the mouth lands at the rig's mouth
whatever the two faces' depth and height, and a hand near the contact threshold keeps its
distance to the face exactly.
Then, for the wrist, pulled back towards the rig's shoulder where it lies beyond 0.98 of the
rig's arm or nearer than 0.25 of it (an elbow folded past ~150 deg): a point the rig cannot
reach is no target.

Metrics (`evaluate`), over frames where the source tracks the part only:
  wrist_err_sw    |posed wrist - mapped source wrist|, rig shoulder widths (the source wrist:
                  the hand's own root where the hand is tracked, else the arm's wrist; they
                  differ by 0.10-0.17 sw in PHOENIX14T's lifted data)
  handshape_deg   |rig - source| per finger joint angle (MCP flexion and abduction in the
                  palm frame, PIP, DIP), on the joints the rig has (a 2-bone finger has no DIP)
  thumb_deg       the same for the thumb: CMC flexion (out of the palm plane: opposition),
                  CMC abduction, MCP, IP
  palm_deg        angle between the rig's and the source's palm normals
  wrist_new_*     wrist angles (core.kinematics.wrist_angles: the forearm in the palm frame,
                  as KALS measures it) past core.kals' calibrated limit by more than
                  WRIST_SLACK on the rig where the source's is within it: count of
                  (frame, side, flexion|deviation), share of the measured ones, worst excess
  contacts        hand-hand, hand-face (nose) and hand-chest: precision / recall / F1 with a
                  tolerance band (`CONTACT_BAND`)
  untracked_share the share of (frame, hand) slots the source does not track
  missing_jump_max_deg / tracked_jump_max_deg  the largest turn of a hand or finger bone
                  (relative to its role parent) between neighbouring frames next to an
                  untracked frame / between two tracked frames (the data's own flips)
"""
from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from ..core.kals import calibrated_limits
from ..core.kinematics import ANGLE_NAMES, palm_frame, wrist_angles
from ..core.skeleton import (ARM_JOINTS, FINGER_CHAINS, FINGERS, HAND_SIZE, HAND_START,
                             L_SHOULDER, NOSE, R_SHOULDER, SIDES)
from .presets import role_parent
from .shoulders import DEFAULT_NOSE, relaxed_shoulders

# Palm points (wrist, index/middle/ring/pinky MCP): a hand is tracked when all are seen.
PALM_POINTS = (0, 5, 9, 13, 17)
# Points a hand touches with (wrist, MCPs, thumb and finger tips).
CONTACT_POINTS = (0, 4, 5, 8, 9, 12, 13, 16, 17, 20)
# Contact thresholds in each body's own shoulder widths.
CONTACT_THRESHOLDS = {"hand_hand": 0.12, "hand_face": 0.30, "hand_chest": 0.30}
CONTACT_BAND = 0.05      # a rig distance within threshold +- band counts as agreeing
CHEST = np.array([0.0, -0.5, 0.1])   # body coords: the sternum, half a shoulder width down
REACH = (0.25, 0.98)     # wrist distance from the shoulder, fractions of the arm
FACE_NEAR, FACE_FAR = 0.35, 0.55  # shoulder widths: the face anchor's full / zero weight
WRIST_SLACK = 1.0        # degrees past a wrist limit that count as a new violation


@dataclasses.dataclass
class BodyMeasures:
    """One body's proportions in its own shoulder widths: arm = upper arm + forearm (mean of
    the sides), nose_height = nose above the shoulder line, nose = the nose (body coords)."""

    arm: float
    nose_height: float
    nose: np.ndarray | None = None


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def to_body(points: np.ndarray, centre: np.ndarray, left: np.ndarray, up: np.ndarray,
            width: float) -> np.ndarray:
    """(..., 3) points in body coordinates of a body at `centre` with `left`/`up` axes
    (forward = left x up) and shoulder width `width` (all in the points' space)."""
    left = _unit(np.asarray(left, float))
    up = _unit(np.asarray(up, float) - np.dot(up, left) * left)
    axes = np.stack([left, up, np.cross(left, up)], axis=-1)
    return (np.asarray(points, float) - centre) @ axes / width


def source_body(joints: np.ndarray) -> np.ndarray:
    """(T, 50, 3) canonical joints in the source's body coordinates (per-frame mid-shoulder
    origin, unit = the median shoulder width)."""
    joints = np.asarray(joints, float)
    mid = (joints[:, L_SHOULDER] + joints[:, R_SHOULDER]) / 2
    width = np.median(np.linalg.norm(joints[:, L_SHOULDER] - joints[:, R_SHOULDER], axis=-1))
    return (joints - mid[:, None]) / max(float(width), 1e-9)


def source_measures(body: np.ndarray, mask: np.ndarray) -> BodyMeasures:
    """Arm length and nose height (shoulder widths) of the source over its tracked frames."""
    arms = []
    for side in SIDES:
        s, e, w = ARM_JOINTS[side]
        ok = mask[:, [s, e, w]].all(axis=1)
        if ok.any():
            arms.append(np.median(np.linalg.norm(body[ok, e] - body[ok, s], axis=-1)
                                  + np.linalg.norm(body[ok, w] - body[ok, e], axis=-1)))
    ok = mask[:, NOSE]
    nose = float(np.median(body[ok, NOSE, 1])) if ok.any() else 0.55
    return BodyMeasures(arm=float(np.mean(arms)) if arms else 1.45, nose_height=max(nose, 0.1),
                        nose=body[:, NOSE] if ok.any() else None)


def _affine(q: np.ndarray, src: BodyMeasures, rig: BodyMeasures) -> np.ndarray:
    out = np.array(q, dtype=float)
    up = out[..., 1]
    out[..., 1] = np.where(up > 0, up * rig.nose_height / src.nose_height, up)
    out[..., 2] *= rig.arm / src.arm
    return out


def map_points(q: np.ndarray, src: BodyMeasures, rig: BodyMeasures,
               face_distance: np.ndarray | None = None) -> np.ndarray:
    """(T, 3) source body coordinates -> the rig's (see the module docstring);
    face_distance: (T,) what decides the face anchor's weight (default |q - nose|)."""
    out = _affine(q, src, rig)
    if src.nose is not None and rig.nose is not None:
        d = (np.linalg.norm(np.asarray(q, float) - src.nose, axis=-1, keepdims=True)
             if face_distance is None else np.asarray(face_distance, float)[:, None])
        x = np.clip((d - FACE_NEAR) / (FACE_FAR - FACE_NEAR), 0.0, 1.0)
        weight = 1.0 - x * x * (3 - 2 * x)
        out = out + weight * (rig.nose - _affine(src.nose, src, rig))
    return out


def wrist_targets(body: np.ndarray, src: BodyMeasures, rig: BodyMeasures,
                  rig_shoulders: dict[str, np.ndarray], hands: np.ndarray | None = None
                  ) -> dict[str, np.ndarray]:
    """side -> (T, 3) where the rig's wrist should be (rig body coords); `rig_shoulders`:
    side -> (3,) the rig's upper-arm head in rig body coords; `hands`: (T, 2) tracked."""
    out = {}
    for i, side in enumerate(SIDES):
        w = ARM_JOINTS[side][2]
        wrist = body[:, w]
        if hands is not None:   # the hand's own wrist where it is tracked: where the hand is
            wrist = np.where(hands[:, i:i + 1], body[:, HAND_START[side]], wrist)
        face = None
        if src.nose is not None:
            pts = body[:, [HAND_START[side] + k for k in CONTACT_POINTS]]
            near = np.linalg.norm(pts - src.nose[:, None], axis=-1).min(axis=1)
            face = np.linalg.norm(wrist - src.nose, axis=-1)
            if hands is not None:
                face = np.where(hands[:, i], near, face)
        target = map_points(wrist, src, rig, face)
        sh = np.asarray(rig_shoulders[side], float)
        d = target - sh
        dist = np.linalg.norm(d, axis=-1, keepdims=True)
        reach = np.clip(dist, REACH[0] * rig.arm, REACH[1] * rig.arm)
        out[side] = sh + d * (reach / np.maximum(dist, 1e-12))
    return out


def tracked_hands(mask: np.ndarray) -> np.ndarray:
    """(T, 2) True where the source sees the palm of the left / right hand."""
    return np.stack([mask[:, [HAND_START[s] + k for k in PALM_POINTS]].all(axis=1)
                     for s in SIDES], axis=-1)


def palm_axes(hand: np.ndarray, side: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(along, radial, palmar) of (T, 21, 3) hand points (wrist->middle MCP; pinky->index
    MCP made orthogonal; out of the palm, either hand)."""
    along = _unit(hand[:, 9] - hand[:, 0])
    across = hand[:, 5] - hand[:, 17]
    radial = _unit(across - np.sum(across * along, -1, keepdims=True) * along)
    palmar = np.cross(radial, along) if side == "right" else np.cross(along, radial)
    return along, radial, palmar


def hand_angles(hand: np.ndarray, side: str, available: np.ndarray
                ) -> dict[str, np.ndarray]:
    """Per-joint angles (degrees, (T,)) of (T, 21, 3) hand points, on the `available` (21,)
    points only (a rig's 2-bone finger has no DIP: its last segment runs PIP -> tip)."""
    along, radial, palmar = palm_axes(hand, side)
    out: dict[str, np.ndarray] = {}
    for finger in FINGERS:
        chain = [k for k in FINGER_CHAINS[finger] if available[k]]
        if len(chain) < 2:
            continue
        seg = [_unit(hand[:, b] - hand[:, a]) for a, b in zip(chain[:-1], chain[1:])]
        first = seg[0]
        a, r, p = (np.sum(first * x, -1) for x in (along, radial, palmar))
        if finger == "thumb":
            # CMC: the metacarpal out of the palm plane (opposition) and away from `along`.
            out["thumb_cmc_flex"] = np.degrees(np.arcsin(np.clip(p, -1, 1)))
            out["thumb_cmc_abd"] = np.degrees(np.arctan2(r, a))
            names = ["thumb_mcp", "thumb_ip"]
        else:
            out[f"{finger}_mcp_flex"] = np.degrees(np.arctan2(p, a))
            out[f"{finger}_mcp_abd"] = np.degrees(np.arctan2(r, a))
            names = [f"{finger}_pip", f"{finger}_dip"]
        for name, (u, v) in zip(names, zip(seg[:-1], seg[1:])):
            out[name] = np.degrees(np.arccos(np.clip(np.sum(u * v, -1), -1, 1)))
    return out


def _angle_diff(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.abs((a - b + 180.0) % 360.0 - 180.0)


def wrist_limit_scores(src: np.ndarray, mask: np.ndarray, rig: np.ndarray) -> dict[str, Any]:
    """New wrist-limit violations of the rig ((T, 50, 3) posed joints, NaN where it has no
    bone) against the source ((T, 50, 3) joints + mask): see the module docstring."""
    lim = calibrated_limits()
    new, total, worst = 0, 0, 0.0
    for side in SIDES:
        _, e, w = ARM_JOINTS[side]
        root = HAND_START[side]
        pts = [e, w, root, root + 5, root + 9, root + 17]
        ok = mask[:, pts].all(axis=1) & np.isfinite(rig[:, pts]).all(axis=(1, 2))
        if not ok.any():
            continue
        rows = [ANGLE_NAMES.index(f"{side}_wrist_flexion"), ANGLE_NAMES.index(f"{side}_wrist_deviation")]
        lo, hi = lim[rows, 0], lim[rows, 1]
        a_src = wrist_angles(src[ok, w] - src[ok, e], *palm_frame(src[ok], side))
        a_rig = wrist_angles(rig[ok, w] - rig[ok, e], *palm_frame(rig[ok], side))
        inside = (a_src >= lo) & (a_src <= hi)
        past = np.maximum(a_rig - hi, 0.0) + np.maximum(lo - a_rig, 0.0)
        bad = inside & (past > WRIST_SLACK)
        new += int(bad.sum())
        total += int(inside.size)
        worst = max(worst, float(np.where(inside, past, 0.0).max()))
    if not total:
        return {}
    return {"wrist_new_violations": new, "wrist_new_share": new / total,
            "wrist_new_excess_max_deg": worst}


def contact_distances(body: np.ndarray) -> dict[str, np.ndarray]:
    """name -> (T,) distance (shoulder widths) of each contact pair in body coordinates:
    hand_hand, {side}_hand_face (to the nose), {side}_hand_chest."""
    pts = {s: body[:, [HAND_START[s] + k for k in CONTACT_POINTS]] for s in SIDES}
    gap = np.linalg.norm(pts["left"][:, :, None] - pts["right"][:, None], axis=-1)
    out = {"hand_hand": np.nanmin(gap.reshape(len(body), -1), axis=1)}
    for s in SIDES:
        out[f"{s}_hand_face"] = np.nanmin(np.linalg.norm(pts[s] - body[:, None, NOSE], axis=-1), axis=1)
        out[f"{s}_hand_chest"] = np.nanmin(np.linalg.norm(pts[s] - CHEST, axis=-1), axis=1)
    return out


def _threshold(name: str) -> float:
    return CONTACT_THRESHOLDS["hand_hand" if name == "hand_hand" else name.split("_", 1)[1]]


def contact_scores(src: dict[str, np.ndarray], rig: dict[str, np.ndarray],
                   valid: dict[str, np.ndarray]) -> dict[str, Any]:
    """Precision / recall / F1 of the rig's contacts against the source's. A source contact
    (d < threshold) is kept when the rig's distance is < threshold + band; a rig contact
    (d < threshold - band) where the source has none is a new one."""
    tp = fn = fp = 0
    for name, d_src in src.items():
        ok = valid[name] & np.isfinite(d_src) & np.isfinite(rig[name])
        th = _threshold(name)
        s_on = d_src[ok] < th
        tp += int((s_on & (rig[name][ok] < th + CONTACT_BAND)).sum())
        fn += int((s_on & ~(rig[name][ok] < th + CONTACT_BAND)).sum())
        fp += int((~s_on & (rig[name][ok] < th - CONTACT_BAND)).sum())
    precision = tp / (tp + fp) if tp + fp else 1.0
    recall = tp / (tp + fn) if tp + fn else 1.0
    f1 = 2 * precision * recall / (precision + recall) if precision + recall else 0.0
    return {"contact_precision": precision, "contact_recall": recall, "contact_f1": f1,
            "contact_source_frames": tp + fn, "contact_new_frames": fp}


def _stats(prefix: str, values: list[np.ndarray]) -> dict[str, float]:
    v = np.concatenate(values) if values else np.zeros(0)
    v = v[np.isfinite(v)]
    if not v.size:
        return {}
    return {f"{prefix}_median": float(np.median(v)), f"{prefix}_p95": float(np.percentile(v, 95)),
            f"{prefix}_n": int(v.size)}


def evaluate(src_joints: np.ndarray, src_mask: np.ndarray, posed: np.ndarray,
             rig: BodyMeasures | None, rig_shoulders: dict[str, np.ndarray] | None
             ) -> dict[str, Any]:
    """Errors of `posed` ((T, 50, 3) the rig's joints in rig body coordinates, NaN for joints
    the rig has no bone for; joint NOSE = the rig's posed nose) against the targets built from
    the source (canonical joints + mask). Returns flat metric names -> numbers."""
    body = source_body(src_joints)
    mask = np.asarray(src_mask, bool)
    src = source_measures(body, mask)
    hands = tracked_hands(mask)
    out: dict[str, Any] = {"untracked_share": float(1.0 - hands.mean()) if hands.size else 0.0,
                           "source_arm_sw": src.arm, "source_nose_sw": src.nose_height}
    wrist_errs = []
    body_frame = rig is not None    # hand-only rigs: hand shape and palm only
    targets = wrist_targets(body, src, rig, rig_shoulders, hands) if body_frame else {}
    for side in (SIDES if body_frame else ()):
        s, e, w = ARM_JOINTS[side]
        ok = mask[:, [s, e, w]].all(axis=1) & np.isfinite(posed[:, w]).all(axis=1)
        wrist_errs.append(np.linalg.norm(posed[ok, w] - targets[side][ok], axis=-1))
    out.update(_stats("wrist_err_sw", wrist_errs))
    shape, thumb, palm = [], [], []
    per_joint: dict[str, list[np.ndarray]] = {}
    for i, side in enumerate(SIDES):
        hs = slice(HAND_START[side], HAND_START[side] + HAND_SIZE)
        rig_hand, src_hand = posed[:, hs], body[:, hs]
        available = np.isfinite(rig_hand).all(axis=(0, 2))
        if not all(available[k] for k in PALM_POINTS):
            continue
        ok = hands[:, i]
        a_src = hand_angles(src_hand[ok], side, available)
        a_rig = hand_angles(rig_hand[ok], side, available)
        for name, v in a_src.items():
            err = _angle_diff(a_rig[name], v)
            per_joint.setdefault(name.split("_", 1)[1] if not name.startswith("thumb") else name,
                                 []).append(err)
            (thumb if name.startswith("thumb") else shape).append(err)
        n_src = palm_axes(src_hand[ok], side)[2]
        n_rig = palm_axes(rig_hand[ok], side)[2]
        palm.append(np.degrees(np.arccos(np.clip(np.sum(n_src * n_rig, -1), -1, 1))))
    out.update(wrist_limit_scores(body, mask, posed))
    out.update(_stats("handshape_deg", shape))
    out.update(_stats("thumb_deg", thumb))
    out.update(_stats("palm_deg", palm))
    out["per_joint_median_deg"] = {k: round(float(np.median(np.concatenate(v))), 2)
                                   for k, v in per_joint.items() if np.concatenate(v).size}
    if not body_frame:
        return out
    d_src, d_rig = contact_distances(body), contact_distances(posed)
    valid = {"hand_hand": hands.all(axis=1)}
    for i, side in enumerate(SIDES):
        valid[f"{side}_hand_face"] = hands[:, i] & mask[:, NOSE]
        valid[f"{side}_hand_chest"] = hands[:, i]
    out.update(contact_scores(d_src, d_rig, valid))
    return out


def max_turn_near_gaps(local: dict[str, np.ndarray], untracked: np.ndarray,
                       bones_by_side: dict[str, list[str]]) -> tuple[float, float]:
    """(near gaps, tracked) largest rotation (degrees) between neighbouring frames of a
    hand's bones: where either frame is untracked for that hand ((T, 2) left/right mask),
    the jump missing data can cause; and between two tracked frames, the data's own (a
    detector flip between tracked frames is not missing data). `local`: bone -> (T, 3, 3)
    rotation relative to its role parent (`local_rotations`)."""
    near_gap, tracked = 0.0, 0.0
    for i, side in enumerate(SIDES):
        near = untracked[1:, i] | untracked[:-1, i]
        for bone in bones_by_side.get(side, []):
            r = np.asarray(local[bone], float)
            rel = np.swapaxes(r[:-1], -1, -2) @ r[1:]
            cos = (np.trace(rel, axis1=-2, axis2=-1) - 1) / 2
            turn = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
            if near.any():
                near_gap = max(near_gap, float(turn[near].max()))
            if (~near).any():
                tracked = max(tracked, float(turn[~near].max()))
    return near_gap, tracked


def local_rotations(posed: dict[str, np.ndarray], parents: dict[str, str | None]
                    ) -> dict[str, np.ndarray]:
    """bone -> (T, 3, 3) posed rotation relative to its posed parent (world rotation where
    the parent is not in `posed`), scale removed."""
    def rot(m: np.ndarray) -> np.ndarray:
        r = m[:, :3, :3]
        return r / np.linalg.norm(r, axis=-2, keepdims=True)

    out = {}
    for bone, m in posed.items():
        parent = parents.get(bone)
        r = rot(m)
        out[bone] = np.swapaxes(rot(posed[parent]), -1, -2) @ r if parent in posed else r
    return out


def hand_bones(bone_map: dict[str, str]) -> dict[str, list[str]]:
    """side -> the bones of its hand and fingers (roles {side}_hand, {side}_{finger}_k)."""
    return {s: [b for r, b in bone_map.items() if r.startswith(f"{s}_")
                and r.split("_")[1] in ("hand",) + FINGERS] for s in SIDES}


def fidelity_report(seq_joints: np.ndarray, seq_mask: np.ndarray, posed: dict[str, np.ndarray],
                    rig: Any, bone_map: dict[str, str], nose_world: np.ndarray | None = None
                    ) -> dict[str, Any]:
    """`evaluate` on posed WORLD matrices (bone -> (T, 4, 4), every mapped bone) of `rig`,
    plus missing_jump_max_deg over the source's untracked frames."""
    body = rig_body(rig, bone_map, nose_world)
    joints = body.body(rig_joints(posed, rig, bone_map, body.nose_rest))
    out = evaluate(seq_joints, seq_mask, joints, body.measures, body.shoulders)
    # each hand bone relative to its ROLE parent (finger -> hand -> forearm), whatever
    # helper bones the rig puts between them (Rigify's MCH/ORG)
    parents = {b: bone_map.get(role_parent(r, bone_map) or "") for r, b in bone_map.items()}
    untracked = ~tracked_hands(np.asarray(seq_mask, bool))
    near_gap, tracked = max_turn_near_gaps(local_rotations(posed, parents), untracked,
                                           hand_bones(bone_map))
    out["missing_jump_max_deg"], out["tracked_jump_max_deg"] = near_gap, tracked
    if body.measures is not None:
        out["rig_nose_sw"] = [round(float(x), 3) for x in body.measures.nose]
        out["rig_arm_sw"] = round(body.measures.arm, 3)
    return out


def rig_joints(posed: dict[str, np.ndarray], rig: Any, bone_map: dict[str, str],
               nose_rest: np.ndarray | None = None) -> np.ndarray:
    """(T, 50, 3) the posed rig's joints in the space of `posed` (bone -> (T, 4, 4) posed
    matrices, e.g. Blender-evaluated world @ pose_bone.matrix), NaN where the rig has no bone:
    shoulders/elbows/wrists = upper-arm/forearm/hand heads; finger points = phalanx heads
    (thumb: CMC = thumb_1 head), the tip = the last bone's effective end; NOSE = `nose_rest`
    (armature space) carried by the head bone (or the neck). `rig` is a rigs.rig_model.Rig."""
    T = len(next(iter(posed.values())))
    out = np.full((T, 50, 3), np.nan)

    def carry(bone: str, point: np.ndarray) -> np.ndarray:
        local = np.linalg.inv(rig.bones[bone].matrix) @ np.append(point, 1.0)
        return (posed[bone] @ local)[:, :3]

    def head(role: str) -> np.ndarray | None:
        bone = bone_map.get(role)
        return None if bone is None or bone not in posed else posed[bone][:, :3, 3]

    for side in SIDES:
        s, e, w = ARM_JOINTS[side]
        for joint, role in ((s, "upper_arm"), (e, "forearm"), (w, "hand")):
            h = head(f"{side}_{role}")
            if h is not None:
                out[:, joint] = h
        root = HAND_START[side]
        if head(f"{side}_hand") is not None:
            out[:, root] = out[:, w] = head(f"{side}_hand")
        for finger in FINGERS:
            chain = FINGER_CHAINS[finger]
            roles = [f"{side}_{finger}_{k}" for k in range(1, 4)]
            have = [r for r in roles if head(r) is not None]
            for k, role in enumerate(roles):
                if head(role) is not None:
                    out[:, root + chain[k]] = head(role)
            if have:
                last = bone_map[have[-1]]
                tip = bone_map.get(f"{side}_{finger}_4")
                out[:, root + chain[3]] = carry(last, rig.effective_end(last, tip))
    anchor = next((bone_map[r] for r in ("head", "neck") if bone_map.get(r) in posed), None)
    if anchor is not None and nose_rest is not None:
        out[:, NOSE] = carry(anchor, np.asarray(nose_rest, float))
    return out




@dataclasses.dataclass
class RigBody:
    """The rig's body frame in WORLD space and its measures (see `rig_body`)."""

    centre: np.ndarray
    left: np.ndarray
    up: np.ndarray
    width: float
    measures: BodyMeasures | None         # None: a hand-only rig
    shoulders: dict[str, np.ndarray] | None   # side -> upper-arm head, rig body coords
    nose_rest: np.ndarray | None          # armature space

    def body(self, points: np.ndarray) -> np.ndarray:
        return to_body(points, self.centre, self.left, self.up, self.width)


def rig_body(rig: Any, bone_map: dict[str, str], nose_world: np.ndarray | None = None
             ) -> RigBody:
    """Body frame and measures of a rig at rest: centre = mid-point of the upper-arm heads
    with the arms down (rigs.shoulders),
    left = right -> left head, up = world Z, width = their distance, arm = upper arm + forearm
    (head -> next joint), nose = `nose_world` (e.g. measured on the mesh) or DEFAULT_NOSE."""
    w = rig.world_matrix

    def world(p: np.ndarray) -> np.ndarray:
        return w[:3, :3] @ p + w[:3, 3]

    if not all(f"{s}_upper_arm" in bone_map for s in SIDES):
        # A hand-only rig has no body frame: the object's own axes (its X = the signer's
        # left, world Z up), so only frame-free hand shapes and the palm normal are compared.
        u, _, vt = np.linalg.svd(w[:3, :3])
        hand = next(bone_map[f"{s}_hand"] for s in SIDES if f"{s}_hand" in bone_map)
        return RigBody(centre=world(rig.bones[hand].head), left=(u @ vt) @ np.array([1.0, 0, 0]),
                       up=np.array([0.0, 0.0, 1.0]), width=1.0, measures=None, shoulders=None,
                       nose_rest=None)
    # the shoulders with the arms down (rigs.shoulders): a T-pose rig's rest ones are raised
    heads = {s: world(p) for s, p in relaxed_shoulders(
        rig, bone_map, rig.direction_to_armature(np.array([0.0, 0.0, 1.0]))).items()}
    centre = (heads["left"] + heads["right"]) / 2
    left = heads["left"] - heads["right"]
    width = float(np.linalg.norm(left))
    up = np.array([0.0, 0.0, 1.0])
    arms = []
    for s in SIDES:
        ua, fa, hand = (bone_map.get(f"{s}_{p}") for p in ("upper_arm", "forearm", "hand"))
        if ua and fa:
            # bone lengths at rest: the lowered shoulder (heads) is not joined to the rest elbow
            shoulder = world(rig.bones[ua].head)
            elbow, wrist = world(rig.effective_end(ua, fa)), world(rig.effective_end(fa, hand))
            arms.append(np.linalg.norm(elbow - shoulder) + np.linalg.norm(wrist - elbow))
    if nose_world is None:
        l_ = _unit(left)
        u_ = _unit(up - np.dot(up, l_) * l_)
        nose_world = centre + width * (DEFAULT_NOSE[0] * u_ + DEFAULT_NOSE[1] * np.cross(l_, u_))
    nose_world = np.asarray(nose_world, float)
    nose_body = to_body(nose_world, centre, left, up, width)
    inv = np.linalg.inv(w)
    return RigBody(centre=centre, left=left, up=up, width=width,
                   measures=BodyMeasures(arm=float(np.mean(arms)) / width if arms else 1.45,
                                         nose_height=float(nose_body[1]), nose=nose_body),
                   shoulders={s: to_body(heads[s], centre, left, up, width) for s in SIDES},
                   nose_rest=inv[:3, :3] @ nose_world + inv[:3, 3])
