"""Measure how faithfully the retargeter puts real signing onto real rigs, in Blender.

    .venv/bin/python scripts/measure_retarget_accuracy.py [--rig FILE|rigify ...]
        [--keypoints FILE ...] [--frames 40] [--sequences 2] [--bake] [--json OUT]
        [--plot DIR]

For every rig (default: every .glb/.blend in ../shared/rigs and Blender's own generated
Rigify human) and every keypoint file (default: PHOENIX14T dev .skels and two DGS .pose
files), it detects the preset, retargets, applies the rotations to the pose bones frame by
frame (or bakes them with app.blender.bake with --bake), lets Blender evaluate the rig (constraints
included) and compares with the source.

Sign fidelity (rigs.fidelity: targets built from the source keypoints and the rig's measured
proportions, never from the solver; the rig's joints are the Blender-evaluated bone heads,
its nose the most forward vertex of its head on the mesh), over tracked frames only:
  * fid_wrist_err_sw_*: wrist location error in rig shoulder widths,
  * fid_handshape_deg_* / fid_thumb_deg_*: per-joint finger / thumb angle error,
  * fid_palm_deg_*: palm-normal error, fid_contact_*: contact precision / recall / F1,
  * fid_wrist_new_*: wrist angles past the KALS limit where the source's is within it,
  * fid_untracked_share and missing_jump_max_deg (largest turn next to an untracked frame).
What the old figures measured, still printed beside them and labelled "direction":
  * bone direction error (degrees) of every mapped arm and finger bone: the posed bone's
    head -> next joint in world space against the keypoint segment, mapped canonical ->
    Blender (core.skeleton.canonical_to_blender) and turned by the armature object's rotation;
  * palm orientation error (degrees): the posed hand's palm frame (wrist -> middle root,
    pinky root -> index root) against the keypoints' palm frame: the forearm/wrist twist;
  * wrist error: the posed wrist against shoulder + the source arm directions at the rig's
    bone lengths, relative to the arm length (upper arm + forearm).
  Both are ~0 by construction in direction mode (they compare with what that solver builds)
  and are no measure of where the hands land.
The last line printed is one JSON object with the numbers per rig.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any, Callable

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
import signgen_bootstrap  # noqa: E402

signgen_bootstrap.load_package()

import bpy  # noqa: E402

from signgen.core import roles  # noqa: E402
from signgen.core.io import detect_format, load_keypoints  # noqa: E402
from signgen.core.sequence import KeypointSequence  # noqa: E402
from signgen.core.skeleton import (ARM_JOINTS, HAND_START, SIDES,  # noqa: E402
                                   canonical_to_blender)
from signgen.app.blender.blender_rig import rig_from_armature  # noqa: E402
from signgen.app.blender.rig_measures import mesh_nose  # noqa: E402
from signgen.rigs import fidelity  # noqa: E402
from signgen.rigs.presets import detect_preset  # noqa: E402
from signgen.app.blender.rig_files import load_rig_scene  # noqa: E402
from signgen.rigs.rig_model import RigError  # noqa: E402
from signgen.rigs.solver import ARM_MODES, RetargetOptions, RetargetResult, retarget  # noqa: E402

RIGS = signgen_bootstrap.SHARED / "rigs"
DATA = signgen_bootstrap.SHARED / "data"
DEFAULT_KEYPOINTS = [DATA / "phoenix14t_pt50" / "dev.skels"]


def load_sequences(path: Path) -> list[KeypointSequence]:
    """Any keypoint file core.io reads (load_keypoints). A MediaPipe landmark JSON
    (asl_signs_mediapipe) is read without core's gap filling: its missing hands are what the
    retargeter's untracked-hand policy (rigs.gaps) and the untracked metrics are about."""
    landmarks = detect_format(path) == "mediapipe_json"
    return load_keypoints(path, fill_gaps=not landmarks)


def default_rigs() -> list[str]:
    return sorted(str(p) for p in RIGS.glob("*.glb")) + sorted(
        str(p) for p in RIGS.glob("*.blend")) + ["rigify"]


def default_keypoints() -> list[Path]:
    files = list(DEFAULT_KEYPOINTS)
    files += sorted((DATA / "dgs_corpus_sample" / "test").glob("*.pose"))[:1]
    return files


# ---------------------------------------------------------------- loading rigs in bpy

def load_rig(spec: str) -> Any:
    """Load a rig into a fresh factory scene and return its armature object."""
    try:
        return load_rig_scene(spec)
    except RigError as exc:
        raise SystemExit(str(exc)) from exc


# ---------------------------------------------------------------- applying and evaluating

def apply_and_evaluate(obj: Any, result: RetargetResult, bake: bool = False
                       ) -> dict[str, np.ndarray]:
    """(T, 4, 4) evaluated world matrices (obj.matrix_world @ pose_bone.matrix) of every
    bone the result poses, plus 'DEF-' partners of Rigify controls when present."""
    for bone, props in result.bone_properties.items():
        for key, value in props.items():
            obj.pose.bones[bone][key] = value
    names = list(result.rotations)
    T = result.num_frames
    out = {n: np.empty((T, 4, 4)) for n in names}
    extra = [n for n in obj.pose.bones.keys() if n.startswith("DEF-")]
    out.update({n: np.empty((T, 4, 4)) for n in extra})
    world = np.array(obj.matrix_world)
    pbs = obj.pose.bones
    for n in names:
        pbs[n].rotation_mode = "QUATERNION"
    if bake:
        from signgen.app.blender.bake import bake_result
        bpy.context.scene.render.fps = int(round(result.fps))
        bpy.context.scene.render.fps_base = 1.0
        bake_result(obj, result, action_name="measure", start_frame=1)
    for t in range(T):
        if bake:
            bpy.context.scene.frame_set(t + 1)
        else:
            for n in names:
                pbs[n].rotation_quaternion = result.rotations[n][t]
                if n in result.locations:
                    pbs[n].location = result.locations[n][t]
            bpy.context.view_layer.update()
        for n in out:
            out[n][t] = world @ np.array(pbs[n].matrix)
    return out


def fidelity_metrics(obj: Any, rig: Any, bone_map: dict[str, str], seq: KeypointSequence,
                     result: RetargetResult, posed: dict[str, np.ndarray]) -> dict[str, Any]:
    """rigs.fidelity on the Blender-evaluated pose: metrics prefixed fid_ (see the module
    docstring), plus missing_jump_max_deg."""
    if not any(f"{s}_hand" in bone_map for s in SIDES):
        return {}
    world = np.array(obj.matrix_world)
    pbs = obj.pose.bones
    full = dict(posed)
    for bone in bone_map.values():         # mapped but unposed bones still carry joints
        if bone not in full:
            full[bone] = np.broadcast_to(world @ np.array(pbs[bone].matrix), (seq.num_frames, 4, 4))
    report = fidelity.fidelity_report(seq.joints, seq.mask, full, rig, bone_map,
                                      mesh_nose(obj, bone_map))
    out = {f"fid_{k}": v for k, v in report.items()}
    out["missing_jump_max_deg"] = out.pop("fid_missing_jump_max_deg")
    # the solver's own account of the untracked frames must agree with the source's
    out["solver_untracked_share"] = float(result.untracked.mean()) if result.untracked.size else 0.0
    return out


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def _frame(along: np.ndarray, across: np.ndarray) -> np.ndarray:
    """(T, 3, 3) palm frame: along, across made orthogonal, their cross product."""
    a = _unit(along)
    r = _unit(across - np.sum(across * a, -1, keepdims=True) * a)
    return np.stack([a, r, np.cross(a, r)], axis=-1)


def measure(obj: Any, seq: KeypointSequence, frames: int = 40, bake: bool = False,
            options: RetargetOptions | None = None,
            tamper: Callable[[RetargetResult], None] | None = None) -> dict[str, Any]:
    """Errors of one sequence (first `frames` frames) on one armature object.
    `tamper` may change the result before it is applied (tests check the check)."""
    seq = seq.slice_frames(0, min(frames, seq.num_frames))
    rig = rig_from_armature(obj)
    detection = detect_preset(rig)
    if detection.preset is None:
        raise SystemExit(detection.message)
    result = retarget(seq, rig, detection.mapped, options=options,
                      bone_properties=detection.preset.set_properties)
    if tamper is not None:
        tamper(result)
    posed = apply_and_evaluate(obj, result, bake=bake)
    mw = np.array(obj.matrix_world)
    u, _, vt = np.linalg.svd(mw[:3, :3])
    obj_rot = u @ vt                     # the object's rotation without its scale
    src = canonical_to_blender(seq.joints.astype(np.float64)) @ obj_rot.T
    mask = seq.mask
    m = detection.mapped

    def posed_point(bone: str, rest_point: np.ndarray) -> np.ndarray:
        rest = rig.bones[bone].matrix
        local = np.linalg.inv(rest) @ np.append(rest_point, 1.0)
        return (posed[bone] @ local)[:, :3]

    errors: dict[str, list[np.ndarray]] = {"arm": [], "finger": []}
    per_bone = {}
    for role, nxt, a, b in roles.measured_segments(m):
        kind = "arm" if role.endswith(("_upper_arm", "_forearm")) else "finger"
        bone = m[role]
        if bone not in posed:      # not animated (e.g. a hand never seen): no direction
            continue
        end_rest = rig.effective_end(bone, m[nxt] if nxt else None)
        head = posed[bone][:, :3, 3]
        end = posed_point(bone, end_rest)
        want = _unit(src[:, b] - src[:, a])
        got = _unit(end - head)
        ang = np.degrees(np.arccos(np.clip(np.sum(want * got, -1), -1, 1)))
        ok = mask[:, a] & mask[:, b]
        if ok.any():
            errors[kind].append(ang[ok])
            per_bone[role] = float(np.median(ang[ok]))
    wrist_err = []
    for side in SIDES:
        ua, fa, hand = (f"{side}_{p}" for p in ("upper_arm", "forearm", "hand"))
        if ua not in m or fa not in m or m[ua] not in posed or m[fa] not in posed:
            continue
        s, e, w = ARM_JOINTS[side]
        l1 = np.linalg.norm(rig.effective_end(m[ua], m[fa]) - rig.bones[m[ua]].head)
        l2 = np.linalg.norm(rig.effective_end(m[fa], m.get(hand)) - rig.bones[m[fa]].head)
        scale = np.linalg.norm(mw[:3, :3] @ np.array([1.0, 0, 0]))  # uniform object scale
        shoulder = posed[m[ua]][:, :3, 3]
        wrist = posed_point(m[fa], rig.effective_end(m[fa], m.get(hand)))
        expect = shoulder + scale * (l1 * _unit(src[:, e] - src[:, s]) + l2 * _unit(src[:, w] - src[:, e]))
        ok = mask[:, s] & mask[:, e] & mask[:, w]
        wrist_err.append(np.linalg.norm(wrist - expect, axis=-1)[ok] / (scale * (l1 + l2)))
    palm_err = []
    for side in SIDES:
        palm_roles = [f"{side}_hand", f"{side}_middle_1", f"{side}_index_1", f"{side}_pinky_1"]
        if not all(r in m and m[r] in posed for r in palm_roles):
            continue
        h, mid, idx, pky = (posed[m[r]][:, :3, 3] for r in palm_roles)
        got = _frame(mid - h, idx - pky)
        root = HAND_START[side]
        want = _frame(src[:, root + 9] - src[:, root], src[:, root + 5] - src[:, root + 17])
        rel = np.swapaxes(got, -1, -2) @ want
        ang = np.degrees(np.arccos(np.clip((np.trace(rel, axis1=-2, axis2=-1) - 1) / 2, -1, 1)))
        ok = mask[:, [root, root + 5, root + 9, root + 17]].all(axis=1)
        palm_err.append(ang[ok])
    summary: dict[str, Any] = {"preset": detection.preset.name, "score": round(detection.score, 3),
                               "frames": seq.num_frames, "report": result.report}
    for kind, vals in errors.items():
        if vals:
            v = np.concatenate(vals)
            summary[f"{kind}_median_deg"] = round(float(np.median(v)), 4)
            summary[f"{kind}_p95_deg"] = round(float(np.percentile(v, 95)), 4)
            summary[f"{kind}_n"] = int(v.size)
    if wrist_err:
        v = np.concatenate(wrist_err)
        summary["wrist_median_rel"] = round(float(np.median(v)), 4)
        summary["wrist_p95_rel"] = round(float(np.percentile(v, 95)), 4)
    if palm_err:
        v = np.concatenate(palm_err)
        summary["palm_median_deg"] = round(float(np.median(v)), 4)
        summary["palm_p95_deg"] = round(float(np.percentile(v, 95)), 4)
    all_dirs = [x for vals in errors.values() for x in vals]
    if all_dirs:
        v = np.concatenate(all_dirs)
        summary["median_deg"] = round(float(np.median(v)), 4)
        summary["p95_deg"] = round(float(np.percentile(v, 95)), 4)
    summary["per_bone_median_deg"] = {k: round(v, 2) for k, v in per_bone.items()}
    summary.update(fidelity_metrics(obj, rig, m, seq, result, posed))
    summary["fk_model_max_deg"] = fk_consistency(rig, result, posed, mw)
    deform = {n: posed[n] for n in posed if n.startswith("DEF-")}
    if deform and detection.preset.set_properties:
        summary["deform_check"] = deform_check(rig, posed, m)
    return summary


def fk_consistency(rig: Any, result: RetargetResult, posed: dict[str, np.ndarray],
                   world: np.ndarray) -> float:
    """Largest angle (degrees, any posed bone incl. neck/head, any frame) between the bone's
    Y axis as Blender evaluated it and as the solver's FK model predicted it."""
    model = rig.pose(result.basis_matrices(), names=list(result.rotations),
                     frames=result.num_frames)
    worst = 0.0
    for n in result.rotations:
        a = _unit(model[n][:, :3, 1] @ world[:3, :3].T)
        b = _unit(posed[n][:, :3, 1])
        worst = max(worst, float(np.degrees(np.arccos(np.clip(np.sum(a * b, -1), -1, 1))).max()))
    return round(worst, 4)


def deform_check(rig: Any, posed: dict[str, np.ndarray], m: dict[str, str]) -> dict[str, float]:
    """Rigify: do the deform bones (what moves the mesh) follow the keyed FK controls?
    Angle between each control and its DEF- partner's direction, and their head distance."""
    angles, dists = [], []
    for role, bone in m.items():
        base = bone.replace("_fk", "")
        partner = f"DEF-{base}"
        if partner not in posed or bone not in posed:
            continue
        a = _unit(posed[bone][:, :3, 1])
        b = _unit(posed[partner][:, :3, 1])
        angles.append(np.degrees(np.arccos(np.clip(np.sum(a * b, -1), -1, 1))))
        dists.append(np.linalg.norm(posed[bone][:, :3, 3] - posed[partner][:, :3, 3], axis=-1))
    if not angles:
        return {}
    return {"bones": len(angles), "median_deg": round(float(np.median(np.concatenate(angles))), 3),
            "max_head_distance": round(float(np.max(np.concatenate(dists))), 5)}


def plot_pose(obj: Any, result: RetargetResult, frame: int, path: Path) -> None:
    """Front and side point plot of the meshes this armature deforms and the fitted joints
    at `frame`, for eyeballing (the rotations must already be applied, see
    apply_and_evaluate; this poses `frame` again and lets Blender evaluate the meshes)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from signgen.core.skeleton import BONES
    for n, q in result.rotations.items():
        obj.pose.bones[n].rotation_quaternion = q[frame]
        if n in result.locations:
            obj.pose.bones[n].location = result.locations[n][frame]
    bpy.context.view_layer.update()
    depsgraph = bpy.context.evaluated_depsgraph_get()
    points = []
    for mesh in bpy.data.objects:
        if mesh.type != "MESH" or not any(m.type == "ARMATURE" and m.object is obj
                                          for m in mesh.modifiers):
            continue
        evaluated = mesh.evaluated_get(depsgraph)
        data = evaluated.to_mesh()
        co = np.array([v.co for v in data.vertices])
        world = np.array(evaluated.matrix_world)
        points.append(co @ world[:3, :3].T + world[:3, 3])
        evaluated.to_mesh_clear()
    joints = result.fitted_joints[frame]
    fig, axes = plt.subplots(1, 2, figsize=(10, 6))
    for ax, (a, b, title) in zip(axes, ((0, 2, "front (x, z)"), (1, 2, "side (y, z)"))):
        for p in points:
            ax.scatter(p[::3, a], p[::3, b], s=0.05, c="0.6")
        for parent, child in BONES:
            ax.plot(joints[[parent, child], a], joints[[parent, child], b], "r-", lw=1)
        ax.set_aspect("equal")
        ax.set_title(f"{obj.name} frame {frame} {title}")
    axes[1].invert_xaxis()
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def _f(r: dict[str, Any], key: str) -> str:
    if f"{key}_median" not in r:
        return "-"
    return f"{r[key + '_median']:.3g}/{r[key + '_p95']:.3g}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rig", action="append", help="rig file (.glb/.blend) or 'rigify'")
    ap.add_argument("--keypoints", action="append", type=Path, help="keypoint file")
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--sequences", type=int, default=2, help="sequences per keypoint file")
    ap.add_argument("--bake", action="store_true", help="bake with app.blender.bake and frame_set")
    ap.add_argument("--arm-mode", default="place", choices=ARM_MODES)
    ap.add_argument("--no-wrist-limit", action="store_true",
                    help="RetargetOptions(wrist_limit=False): the rig's wrist may bend past the "
                    "limits the source respects (what place mode did before rigs.wrist_limits)")
    ap.add_argument("--no-body-contacts", action="store_true",
                    help="RetargetOptions(body_contacts=False): face / sternum distances not kept")
    ap.add_argument("--json", type=Path, help="also write the results here")
    ap.add_argument("--plot", type=Path, help="folder for a front/side plot per rig and sequence")
    args = ap.parse_args(argv)
    seqs: list[KeypointSequence] = []
    for path in args.keypoints or default_keypoints():
        seqs += load_sequences(path)[: args.sequences]
    results: dict[str, Any] = {}
    for spec in args.rig or default_rigs():
        per_seq = []
        for seq in seqs:
            obj = load_rig(spec)
            kept: list[RetargetResult] = []
            r = measure(obj, seq, frames=args.frames, bake=args.bake,
                        options=RetargetOptions(arm_mode=args.arm_mode,
                                                wrist_limit=not args.no_wrist_limit,
                                                body_contacts=not args.no_body_contacts),
                        tamper=kept.append)
            if args.plot:
                args.plot.mkdir(parents=True, exist_ok=True)
                name = f"{Path(spec).stem}_{len(per_seq)}.png"
                plot_pose(obj, kept[0], kept[0].num_frames // 2, args.plot / name)
            r["sequence"] = str(seq.meta.get("id") or seq.meta.get("source"))
            per_seq.append(r)
            print(f"{Path(spec).name:28s} {r['sequence'][-24:]:24s} direction: "
                  f"arm {r.get('arm_median_deg', '-')}/{r.get('arm_p95_deg', '-')} "
                  f"finger {r.get('finger_median_deg', '-')}/{r.get('finger_p95_deg', '-')} "
                  f"| fidelity: wrist {_f(r, 'fid_wrist_err_sw')} sw, shape {_f(r, 'fid_handshape_deg')}, "
                  f"thumb {_f(r, 'fid_thumb_deg')}, palm {_f(r, 'fid_palm_deg')} deg, contact F1 "
                  f"{r.get('fid_contact_f1', float('nan')):.2f}, new wrist violations "
                  f"{r.get('fid_wrist_new_violations', '-')} (worst "
                  f"{r.get('fid_wrist_new_excess_max_deg', float('nan')):.1f} deg), untracked "
                  f"{r.get('fid_untracked_share', float('nan')):.2f}, missing-data jump "
                  f"{r.get('missing_jump_max_deg', float('nan')):.0f} deg", flush=True)
        results[Path(spec).name] = per_seq
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))
    print(json.dumps({k: [{x: v[x] for x in v if x not in ("per_bone_median_deg", "report")}
                          for v in vals] for k, vals in results.items()}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
