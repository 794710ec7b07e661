"""Finger bends recovered from a video against exact ground truth: does mirroring the depth
of backwards-bent finger segments (core.finger_depth) bring them nearer the truth?

    .venv/bin/python scripts/measure_finger_depth.py [--rig FILE] [--keypoints FILE]
        [--sequence 0] [--start 0] [--frames 60] [--out DIR] [--json OUT]

1. SignGen's own CC0 character (default ../shared/rigs/mpfb_game_engine.glb) is retargeted
   onto real keypoints (default: DGS test_3, loaded as the add-on loads it) and rendered
   frame by frame through scripts/measure_video_route.py's camera into an .mp4.
2. MediaPipe Holistic reads the video back (core.io.video.read_video, no normalising, no
   mirroring): the detector's own 3-D hand points.
3. Ground truth = the posed rig's own finger joints in 3-D (bone heads, tips at the last
   bone's end). Compared: the signed PIP / DIP bends of index..pinky (core.finger_depth.
   signed_bends: an angle between segments, the same in any units and axes, so MediaPipe's
   depth unit does not matter), over the frames where the detector found the hand:
     * raw       the detector's points as they are,
     * mirrored  after core.finger_depth.plausible_finger_depth (what the add-on loads),
     * control   every PIP / DIP segment mirrored in depth, bent or not (must be far worse,
                 or the measure could not tell a wrong depth from a right one).
   Per variant: the median and 95th percentile of |bend - true bend| (degrees), the share of
   joint-frames bent the wrong way (the truth bends one way by > 15 deg, the import the
   other way by > 15 deg) and of joint-frames bent backwards by > 30 deg; and over the
   joint-frames mirroring changed, the error before and after and how many came nearer.
   --out keeps, per clip, the frames, the video and `bends_input.npz` (truth, detected, mask).
The last line printed is one JSON object.
"""
from __future__ import annotations

import argparse
import functools
import json
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
import signgen_bootstrap  # noqa: E402

signgen_bootstrap.load_package()

from signgen.app.blender.rig_files import load_rig_scene  # noqa: E402
from signgen.core.finger_depth import (BACKWARDS_DEG, LONG_FINGERS,  # noqa: E402
                                       plausible_finger_depth, signed_bends)
from signgen.core.io import load_keypoints  # noqa: E402
from signgen.core.io.video import read_video  # noqa: E402
from signgen.core.skeleton import FINGER_CHAINS, HAND_START, SIDES  # noqa: E402
from signgen.rigs.fidelity import tracked_hands  # noqa: E402

DATA = signgen_bootstrap.SHARED / "data"
DEFAULT_KEYPOINTS = DATA / "dgs_corpus_sample" / "test" / "test_3_original.pose"
WRONG_WAY_DEG = 15.0


@functools.cache
def _video_route() -> Any:
    """scripts/measure_video_route.py (its rig posing, camera and render), loaded once."""
    return signgen_bootstrap.load_script("measure_video_route.py", "measure_video_route")


def all_segments_mirrored(joints: np.ndarray) -> np.ndarray:
    """The control: every PIP -> DIP and DIP -> tip segment's depth negated, the finger
    carried (what mirroring does, without looking at the bend)."""
    out = np.array(joints, dtype=np.float64, copy=True)
    for side in SIDES:
        root = HAND_START[side]
        for finger in LONG_FINGERS:
            chain = [root + k for k in FINGER_CHAINS[finger]]
            for i in (1, 2):
                v = out[:, chain[i + 1]] - out[:, chain[i]]
                shift = np.zeros_like(v)
                shift[:, 2] = -2.0 * v[:, 2]
                out[:, chain[i + 1]:chain[3] + 1] += shift[:, None]
    return out


def tracked_bends(truth: np.ndarray, got: np.ndarray, tracked: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray]:
    """(N,) true and recovered signed bends (degrees), pooled over the tracked hand-frames of
    both hands."""
    t_all, g_all = [], []
    for i, side in enumerate(SIDES):
        ok = tracked[:, i]
        t_all.append(signed_bends(truth, side)[ok].ravel())
        g_all.append(signed_bends(got, side)[ok].ravel())
    return np.concatenate(t_all), np.concatenate(g_all)


def summary(t_b: np.ndarray, g_b: np.ndarray) -> dict[str, Any]:
    d = np.abs(g_b - t_b)
    if not d.size:
        return {"joint_frames": 0}
    wrong = ((t_b > WRONG_WAY_DEG) & (g_b < -WRONG_WAY_DEG)) | (
        (t_b < -WRONG_WAY_DEG) & (g_b > WRONG_WAY_DEG))
    return {"joint_frames": int(d.size), "bend_err_deg_median": round(float(np.median(d)), 2),
            "bend_err_deg_p95": round(float(np.percentile(d, 95)), 2),
            "bend_err_deg_mean": round(float(d.mean()), 2),
            "wrong_way_share": round(float(wrong.mean()), 4),
            "backwards_share": round(float((g_b < -BACKWARDS_DEG).mean()), 4)}


VARIANTS = ("raw", "mirrored", "control_all_mirrored")


def measure(rig: str, keypoints: str, sequence: int, frames: int, start: int,
            out: Path | None) -> tuple[dict[str, Any], dict[str, tuple]]:
    """One clip: its report, and per variant the (true, recovered) bends for pooling."""
    route = _video_route()
    source = load_keypoints(keypoints)[sequence]
    source = source.slice_frames(start, min(start + frames, source.num_frames))
    frames = source.num_frames
    obj = load_rig_scene(rig)
    posed = route.Posed(obj)
    result = posed.retarget(source)
    with tempfile.TemporaryDirectory(prefix="signgen_finger_depth_") as tmp:
        folder = Path(out) if out is not None else Path(tmp)
        folder.mkdir(parents=True, exist_ok=True)
        video, _, _ = route.render_video(posed, result, frames, folder)
        raw = read_video(video, normalise=False, finger_depth=False)[0]
    truth = np.zeros((frames, raw.joints.shape[1], 3))
    for t in range(frames):
        posed.apply(result, t)
        truth[t] = posed.joints_world()[0]
    detected = raw.joints.astype(np.float64)
    tracked = tracked_hands(raw.mask)
    mirrored, count = plausible_finger_depth(detected, raw.mask)
    bends = {name: tracked_bends(truth, got, tracked) for name, got in
             zip(VARIANTS, (detected, mirrored, all_segments_mirrored(detected)))}
    t_b = bends["raw"][0]
    report = {"keypoints": f"{Path(keypoints).name}[{sequence}]", "frames": frames,
              "hand_frames_tracked": int(tracked.sum()), "segments_mirrored": count,
              # how often the rendered hand itself bends backwards (the source's, retargeted)
              "truth_backwards_share": round(float((t_b < -BACKWARDS_DEG).mean()), 4)
              if t_b.size else None}
    report.update({name: summary(*b) for name, b in bends.items()})
    report["changed"] = changed_summary(t_b, bends["raw"][1], bends["mirrored"][1])
    if out is not None:
        np.savez_compressed(folder / "bends_input.npz", truth=truth, detected=detected,
                            mask=raw.mask)
    return report, bends


def changed_summary(t_b: np.ndarray, raw_b: np.ndarray, fixed_b: np.ndarray) -> dict[str, Any]:
    """Over the joint-frames the choice changed: the error before and after, and how many
    came nearer the truth than the detector's."""
    changed = np.abs(fixed_b - raw_b) > 1e-6
    before, after = np.abs(raw_b - t_b)[changed], np.abs(fixed_b - t_b)[changed]
    if not before.size:
        return {"joint_frames": 0}
    return {"joint_frames": int(before.size),
            "err_deg_median_raw": round(float(np.median(before)), 2),
            "err_deg_median_mirrored": round(float(np.median(after)), 2),
            "nearer_truth_share": round(float((after < before).mean()), 4)}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--rig", default=str(signgen_bootstrap.SHARED / "rigs" / "mpfb_game_engine.glb"))
    p.add_argument("--keypoints", nargs="+", default=[str(DEFAULT_KEYPOINTS)],
                   help="one or more clips (each rendered and read back; results pooled)")
    p.add_argument("--sequence", type=int, default=0)
    p.add_argument("--start", type=int, default=0)
    p.add_argument("--frames", type=int, default=60)
    p.add_argument("--out", default="", help="keep the frames and the video here")
    p.add_argument("--json", default="", help="also write the report here")
    args = p.parse_args(argv)
    clips, pooled = [], {name: ([], []) for name in VARIANTS}
    for k, keypoints in enumerate(args.keypoints):
        out = Path(args.out) / f"clip_{k}" if args.out else None
        report, bends = measure(args.rig, keypoints, args.sequence, args.frames, args.start, out)
        clips.append(report)
        print(json.dumps(report), flush=True)
        for name, (t_b, g_b) in bends.items():
            pooled[name][0].append(t_b)
            pooled[name][1].append(g_b)
    pooled = {name: (np.concatenate(t), np.concatenate(g)) for name, (t, g) in pooled.items()}
    report = {"rig": Path(args.rig).name, "clips": len(clips),
              "segments_mirrored": sum(c["segments_mirrored"] for c in clips),
              **{name: summary(*b) for name, b in pooled.items()},
              "changed": changed_summary(*pooled["raw"], pooled["mirrored"][1]),
              "per_clip": clips}
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=2))
    print(json.dumps(report))
    return 0


if __name__ == "__main__":
    sys.exit(main())
