#!/usr/bin/env python3
"""Inspect a keypoint file and write it back as .pose and .bvh.

    python scripts/signgen_inspect.py FILE [--out DIR] [--max-gap N] [--no-normalise]

FILE: a PT `.skels` file or split prefix, a `.pose`, a `.npz`, a `.bvh`, or an OpenPose
JSON folder. Prints format, sequences, frames, fps, duration, text, joints with missing data,
long gaps and bone-length stability; writes <id>.pose and <id>.bvh into DIR
(default ./out/inspect). Exit status 2 when the file cannot be loaded.
"""
from __future__ import annotations

import argparse
import os
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
import signgen_bootstrap  # noqa: E402

signgen_bootstrap.load_package()

import numpy as np  # noqa: E402

from signgen.core.io import detect_format, load_keypoints, save_keypoints  # noqa: E402
from signgen.core.kinematics import bone_lengths, bone_mask  # noqa: E402
from signgen.core.sequence import KeypointError, KeypointSequence  # noqa: E402
from signgen.core.skeleton import BONE_NAMES, BONES, JOINT_NAMES  # noqa: E402

ARM_BONES = ("right_shoulder->right_elbow", "right_elbow->right_wrist",
             "left_shoulder->left_elbow", "left_elbow->left_wrist",
             "neck->right_shoulder", "neck->left_shoulder")


def bone_stability(seq: KeypointSequence) -> dict[str, float]:
    """Relative std (std / mean) of bone lengths over frames where both ends were seen:
    each arm bone, and the mean over each hand's 20 bones."""
    lengths = bone_lengths(seq.joints)
    seen = bone_mask(seq.mask)
    rel = np.full(len(BONES), np.nan)
    for b in range(len(BONES)):
        values = lengths[seen[:, b], b]
        if values.size >= 2 and values.mean() > 0:
            rel[b] = values.std() / values.mean()
    out = {name: float(rel[BONE_NAMES.index(name)]) for name in ARM_BONES}
    for side in ("left", "right"):
        hand = [b for b, n in enumerate(BONE_NAMES) if n.startswith(f"{side}_hand_")]
        values = rel[hand]
        out[f"{side} hand (mean of {len(hand)})"] = (float(np.nanmean(values))
                                                    if np.isfinite(values).any() else float("nan"))
    return out


def _group_gaps(unfilled: list) -> list[str]:
    """'left_hand (21 joints): frames 0-12 (edge)' lines, one per run shared by a body part."""
    groups: dict[tuple, list[str]] = {}
    for joint, start, end, reason in unfilled:
        part = re.sub(r"_hand_.*", "_hand", joint)
        groups.setdefault((part, start, end, reason), []).append(joint)
    lines = []
    for (part, start, end, reason), joints in sorted(groups.items(), key=lambda kv: kv[0][1]):
        label = part if len(joints) > 1 else joints[0]
        count = f" ({len(joints)} joints)" if len(joints) > 1 else ""
        lines.append(f"{label}{count}: frames {start}-{end} ({end - start + 1} frames, {reason})")
    return lines


def describe(seq: KeypointSequence, index: int) -> list[str]:
    meta = seq.meta
    lines = [f"--- sequence {index}: {meta.get('id', '')}",
             f"frames {seq.num_frames}, fps {seq.fps:g}"
             f"{' (assumed)' if meta.get('fps_assumed') else ''}, duration {seq.duration_s:.2f} s"
             f"{', 2-D only (z = 0)' if meta.get('is_2d') else ''}"]
    for key in ("dataset", "split", "layout", "layout_detail", "nose_from"):
        if meta.get(key):
            lines.append(f"{key}: {meta[key]}")
    if seq.text:
        lines.append(f"text: {seq.text}")
    if seq.gloss:
        lines.append(f"gloss: {seq.gloss}")
    missing = 1.0 - seq.mask.mean(axis=0)
    partial = [(JOINT_NAMES[j], missing[j]) for j in range(len(JOINT_NAMES)) if missing[j] > 0]
    if partial:
        lines.append(f"joints with missing data after gap filling: {len(partial)} of 50")
        by_part: dict[str, list[float]] = {}
        for name, frac in partial:
            by_part.setdefault(re.sub(r"_hand_.*", "_hand", name), []).append(frac)
        for part, fracs in by_part.items():
            lines.append(f"  {part}: {len(fracs)} joints, missing in up to {100 * max(fracs):.0f}% "
                         "of frames")
    else:
        lines.append("joints with missing data: none")
    gaps = meta.get("gaps", {})
    if gaps:
        lines.append(f"gaps: {gaps['filled']} filled (<= {gaps['max_gap_frames']} frames), "
                     f"{len(gaps['unfilled'])} joint runs left missing")
        lines += ["  " + g for g in _group_gaps(gaps["unfilled"])[:12]]
    lines.append("bone-length stability (relative std over frames):")
    for name, value in bone_stability(seq).items():
        lines.append(f"  {name}: {'n/a' if not np.isfinite(value) else f'{100 * value:.1f} %'}")
    return lines


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", name).strip("_") or "sequence"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("file", type=Path)
    parser.add_argument("--out", type=Path, default=Path("out/inspect"))
    parser.add_argument("--max-gap", type=int, default=10, help="longest gap to interpolate")
    parser.add_argument("--no-normalise", action="store_true")
    args = parser.parse_args(argv)
    try:
        fmt = detect_format(args.file)
        sequences = load_keypoints(args.file, normalise=not args.no_normalise,
                                   max_gap_frames=args.max_gap)
    except KeypointError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"file: {args.file}\nformat: {fmt}\nsequences: {len(sequences)}")
    args.out.mkdir(parents=True, exist_ok=True)
    for index, seq in enumerate(sequences):
        print("\n".join(describe(seq, index)))
        stem = _safe(str(seq.meta.get("id") or f"{args.file.stem}_{index}"))
        written = [save_keypoints(seq, args.out / f"{stem}{suffix}")
                   for suffix in (".pose", ".bvh")]
        print("wrote " + ", ".join(str(p) for p in written))
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except BrokenPipeError:  # output piped into `head`: stop quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        sys.exit(1)
