"""Sign fidelity on many real sequences, fast: rigs read once in Blender, then the pure solver
and the pure FK model (rigs.rig_model, which matches Blender to < 0.5 deg) instead of
Blender's evaluation per frame (scripts/measure_retarget_accuracy.py does that).

    .venv/bin/python scripts/measure_fidelity_wide.py [--rig FILE|rigify ...]
        [--data all|doc] [--frames 200] [--no-wrist-limit] [--no-body-contacts]
        [--drop-hands SHARE [--seed S]] [--max-hand-turn DEG] [--json OUT]

--data all: every PHOENIX14T dev sentence, every DGS test clip (.pose) and every ASL sign of
asl_signs_mediapipe (read without gap filling); doc: the 11 sequences of docs/retargeting.md's
Blender table. --drop-hands SHARE: each sequence with its hands untracked in ~SHARE of its
frames first (scripts/drop_hand_tracking.py, seed S), read as core.io reads a file (gaps up to
10 frames filled; the ASL signs without filling, as above). Per rig, worst over sequences (rigs.fidelity, tracked frames only): wrist error
median / p95 (shoulder widths), palm-normal median / p95 (degrees), contact F1 min and pooled
(every contact frame of every sequence together) with the sequences below 0.95, lost / new
contact frames per kind (hand-hand, hand-face, hand-chest); and the KALS wrist check on both
layers: frames the source flags, frames the rig flags (the rig's joints as the rig-layer check
takes them: core.roles.joint_points of the posed rig, in the canonical frame), the rig's
wrist angle-frames past a limit by > 1 deg where the source is within it ("new"), and the
most the rig bends past the source where the source is past a limit ("worse"). Last line: JSON.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
import signgen_bootstrap  # noqa: E402

signgen_bootstrap.load_package()

from signgen.app.blender.blender_rig import rig_from_armature  # noqa: E402
from signgen.app.blender.kals_layers import canonical_transform, to_canonical  # noqa: E402
from signgen.app.blender.rig_files import load_rig_scene  # noqa: E402
from signgen.app.blender.rig_measures import mesh_nose, rig_nose  # noqa: E402
from signgen.core import kals, roles  # noqa: E402
from signgen.core import kinematics as kin  # noqa: E402
from signgen.core.cleaning import fill_gaps  # noqa: E402
from signgen.core.io import load_keypoints  # noqa: E402
from signgen.core.skeleton import NOSE, NUM_JOINTS, SIDES  # noqa: E402
from signgen.rigs import fidelity as fd  # noqa: E402
from signgen.rigs.presets import detect_preset  # noqa: E402
from signgen.rigs.solver import RetargetOptions, retarget  # noqa: E402

DATA = signgen_bootstrap.SHARED / "data"
RIGS = signgen_bootstrap.SHARED / "rigs"
DEFAULT_RIGS = [str(RIGS / f) for f in ("mpfb_game_engine.glb", "mpfb_game_engine_tpose.glb",
                                        "mpfb_mixamo.glb", "mpfb_rigify.blend")] + ["rigify"]
WRIST = [kin.ANGLE_NAMES.index(f"{s}_wrist_{k}") for s in SIDES for k in ("flexion", "deviation")]
DOC_ASL = ("hello", "mother", "house", "when", "car", "g")


def sequences(which: str, drop: float = 0.0, seed: int = 0) -> list:
    """(name, sequence) pairs; `drop` > 0: hands untracked in ~that share of the frames
    (drop_hand_tracking.drop_hands on the file as read, then core's gap filling as on load)."""
    drop_hands = signgen_bootstrap.load_script("drop_hand_tracking.py").drop_hands if drop else None

    def load(path: Path, fill: bool = True) -> list:
        if not drop:
            return load_keypoints(path, fill_gaps=fill)
        dropped = [drop_hands(s, drop, seed) for s in load_keypoints(path, fill_gaps=False)]
        return [fill_gaps(s, max_gap_frames=10)[0] if fill else s for s in dropped]

    phoenix = load(DATA / "phoenix14t_pt50" / "dev.skels")
    dgs = sorted((DATA / "dgs_corpus_sample" / "test").glob("*.pose"))
    signs = DATA / "asl_signs_mediapipe" / "signs"
    if which == "doc":
        out = [(f"phoenix dev {i}", s) for i, s in enumerate(phoenix[:3])]
        out += [(p.stem, load(p)[0]) for p in dgs if p.stem in ("test_10_original", "test_12_original")]
        return out + [(n, load(signs / f"{n}.json", fill=False)[0]) for n in DOC_ASL]
    out = [(f"phoenix dev {i}", s) for i, s in enumerate(phoenix)]
    out += [(p.stem, load(p)[0]) for p in dgs]
    return out + [(p.stem, load(p, fill=False)[0]) for p in sorted(signs.glob("*.json"))]


def posed_world(rig, result) -> dict:
    posed = rig.pose(result.basis_matrices(), frames=result.num_frames)
    return {n: rig.world_matrix @ m for n, m in posed.items()}


def rig_layer_angles(rig, bone_map, posed, result, seq) -> np.ndarray:
    """(T, A) joint angles of the posed rig as the rig-layer KALS check measures them."""
    out = np.zeros((seq.num_frames, NUM_JOINTS, 3))
    for j, (bone, end) in roles.joint_points(bone_map).items():
        b = rig.bones[bone]
        point = b.head if end == "head" else b.tail
        out[:, j] = (posed[bone] @ (np.linalg.inv(b.matrix) @ np.append(point, 1.0)))[:, :3]
    return kin.joint_angles(to_canonical(out, canonical_transform(rig, bone_map, result.fitted_joints,
                                                                  seq.joints)))


def contact_counts(seq, posed_body) -> dict[str, np.ndarray]:
    """kind -> [kept, lost, new] contact frames (rigs.fidelity's definition)."""
    body, mask = fd.source_body(seq.joints), seq.mask
    hands = fd.tracked_hands(mask)
    d_src, d_rig = fd.contact_distances(body), fd.contact_distances(posed_body)
    out: dict[str, np.ndarray] = {}
    for name in d_src:
        side = name.split("_")[0]
        valid = hands.all(axis=1) if name == "hand_hand" else \
            hands[:, SIDES.index(side)] & (mask[:, NOSE] if "face" in name else True)
        ok = valid & np.isfinite(d_src[name]) & np.isfinite(d_rig[name])
        th = fd._threshold(name)
        on, rig_d = d_src[name][ok] < th, d_rig[name][ok]
        kind = "hand_hand" if name == "hand_hand" else name.split("_", 1)[1]
        out.setdefault(kind, np.zeros(3, int))
        out[kind] += [int((on & (rig_d < th + fd.CONTACT_BAND)).sum()),
                      int((on & ~(rig_d < th + fd.CONTACT_BAND)).sum()),
                      int((~on & (rig_d < th - fd.CONTACT_BAND)).sum())]
    return out


def one(rig, bone_map, nose, options, seq) -> dict:
    result = retarget(seq, rig, bone_map, options=options)
    posed = posed_world(rig, result)
    r = fd.fidelity_report(seq.joints, seq.mask, posed, rig, bone_map, nose)
    body = fd.rig_body(rig, bone_map, nose)
    r["contacts"] = {k: v.tolist() for k, v in
                     contact_counts(seq, body.body(fd.rig_joints(posed, rig, bone_map, body.nose_rest))).items()}
    lim = kals.calibrated_limits()[WRIST]
    src = kin.joint_angles(seq.joints)[:, WRIST]
    rig_a = rig_layer_angles(rig, bone_map, posed, result, seq)[:, WRIST]
    measured = kin.angle_mask(seq.mask)[:, WRIST]
    past = lambda a: np.maximum(a - lim[:, 1], 0.0) + np.maximum(lim[:, 0] - a, 0.0)  # noqa: E731
    s_x, r_x = np.where(measured, past(src), 0.0), past(rig_a)
    r["kals_wrist_source_frames"] = int((s_x > 0).any(axis=1).sum())
    r["kals_wrist_rig_frames"] = int((np.where(measured, r_x, 0.0) > 0).any(axis=1).sum())
    new = measured & (s_x == 0) & (r_x > 1.0)
    r["kals_wrist_new"] = int(new.sum())
    r["kals_wrist_new_max_deg"] = float(np.where(measured & (s_x == 0), r_x, 0.0).max())
    r["kals_wrist_worse_max_deg"] = float(np.where(measured & (s_x > 0), r_x - s_x, 0.0).max())
    return r


def summary(rows: list[dict]) -> dict:
    g = lambda k: np.array([x.get(k, np.nan) for x in rows], float)  # noqa: E731
    kinds: dict[str, np.ndarray] = {}
    for x in rows:
        for k, v in x["contacts"].items():
            kinds[k] = kinds.get(k, np.zeros(3, int)) + np.array(v)
    tp, fn, fp = sum(kinds.values()) if kinds else np.zeros(3)
    f1 = g("contact_f1")
    return {"sequences": len(rows),
            "wrist_err_sw_median_max": float(np.nanmax(g("wrist_err_sw_median"))),
            "wrist_err_sw_p95_max": float(np.nanmax(g("wrist_err_sw_p95"))),
            "palm_deg_median_max": float(np.nanmax(g("palm_deg_median"))),
            "palm_deg_p95_max": float(np.nanmax(g("palm_deg_p95"))),
            "handshape_deg_p95_max": float(np.nanmax(g("handshape_deg_p95"))),
            "contact_f1_min": float(np.nanmin(f1)),
            "contact_f1_pooled": float(2 * tp / (2 * tp + fn + fp)) if tp + fn + fp else 1.0,
            "contact_f1_below_0.95": int((f1 < 0.95).sum()),
            "contacts_kept_lost_new": {k: v.tolist() for k, v in kinds.items()},
            "kals_wrist_source_frames": int(g("kals_wrist_source_frames").sum()),
            "kals_wrist_rig_frames": int(g("kals_wrist_rig_frames").sum()),
            "kals_wrist_new": int(g("kals_wrist_new").sum()),
            "kals_wrist_new_max_deg": float(np.nanmax(g("kals_wrist_new_max_deg"))),
            "kals_wrist_worse_max_deg": float(np.nanmax(g("kals_wrist_worse_max_deg"))),
            "missing_jump_max_deg": float(np.nanmax(g("missing_jump_max_deg"))),
            "untracked_share_mean": float(np.nanmean(g("untracked_share"))),
            "tracked_jump_max_deg": float(np.nanmax(g("tracked_jump_max_deg"))),
            "sequences_tracked_jump_over_90": int((g("tracked_jump_max_deg") > 90).sum())}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rig", action="append", help="rig file or 'rigify' (default: the MPFB "
                    "rigs with fingers and Blender's Rigify human)")
    ap.add_argument("--data", default="all", choices=("all", "doc"))
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--no-wrist-limit", action="store_true")
    ap.add_argument("--no-body-contacts", action="store_true")
    ap.add_argument("--drop-hands", type=float, default=0.0, metavar="SHARE",
                    help="untrack each hand in ~SHARE of the frames first (a phone capture)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--max-hand-turn", type=float, default=None, metavar="DEG",
                    help="RetargetOptions.max_hand_turn_deg (re-fill palm flips; off by default)")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)
    seqs = [(n, s.slice_frames(0, min(args.frames, s.num_frames)))
            for n, s in sequences(args.data, args.drop_hands, args.seed)]
    out: dict = {}
    for spec in args.rig or DEFAULT_RIGS:
        obj = load_rig_scene(spec)
        rig = rig_from_armature(obj)
        bone_map = dict(detect_preset(rig).mapped)
        nose = mesh_nose(obj, bone_map)
        options = RetargetOptions(rig_nose=rig_nose(obj, rig, bone_map),
                                  wrist_limit=not args.no_wrist_limit,
                                  body_contacts=not args.no_body_contacts,
                                  max_hand_turn_deg=args.max_hand_turn)
        rows = []
        for name, seq in seqs:
            r = one(rig, bone_map, nose, options, seq)
            r["sequence"] = name
            rows.append(r)
        s = summary(rows)
        out[Path(spec).name] = {"summary": s, "sequences": rows}
        print(f"{Path(spec).name}: {s['sequences']} sequences, wrist median/p95 max "
              f"{s['wrist_err_sw_median_max']:.3f}/{s['wrist_err_sw_p95_max']:.3f} sw, palm "
              f"{s['palm_deg_median_max']:.1f}/{s['palm_deg_p95_max']:.1f} deg, contact F1 min "
              f"{s['contact_f1_min']:.2f} pooled {s['contact_f1_pooled']:.3f} "
              f"({s['contact_f1_below_0.95']} below 0.95; kept/lost/new {s['contacts_kept_lost_new']}), "
              f"KALS wrist frames source {s['kals_wrist_source_frames']} rig "
              f"{s['kals_wrist_rig_frames']}, new {s['kals_wrist_new']} (worst "
              f"{s['kals_wrist_new_max_deg']:.1f} deg), worse than the source by <= "
              f"{s['kals_wrist_worse_max_deg']:.1f} deg; untracked {s['untracked_share_mean']:.2f}, "
              f"missing-data jump <= {s['missing_jump_max_deg']:.0f} deg", flush=True)
    if args.json:
        args.json.write_text(json.dumps(out, indent=1, default=float))
    print(json.dumps({k: v["summary"] for k, v in out.items()}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
