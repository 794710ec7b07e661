"""A real capture with its hands untracked in about half of the frames, as a phone capture
loses them: a stand-in for the issue's 246-frame phone capture, which ../shared does not have.

    .venv/bin/python scripts/drop_hand_tracking.py IN OUT [--index N] [--share 0.5] [--seed 0]

IN: any keypoint file core.io reads (real MediaPipe DGS clips are the closest to a phone
capture); OUT: .pose or .npz (core.io.save_keypoints). For each hand, frames are marked
untracked (confidence 0 on the hand's 21 points, the arm kept) where a detector loses hands
most: first the frames where that hand moves fastest (motion blur; runs of 2+ frames), then
the hand's first and last frames (hands lowered out of the picture), then runs of 3-30
frames at random, until `share` of the hand's frames are untracked. The points under the mask
keep their values (what a reader must not trust). The last line is one JSON object.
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

from signgen.core.cleaning import _runs as true_runs  # noqa: E402 - (start, end) of True runs
from signgen.core.io import load_keypoints, save_keypoints  # noqa: E402
from signgen.core.sequence import KeypointSequence  # noqa: E402
from signgen.core.skeleton import HAND_SIZE, HAND_START, SIDES  # noqa: E402

FAST_SHARE = 0.4     # of the untracked frames: the fastest ones
ENDS_SHARE = 0.2     # ... the hand's first / last frames
RUN = (3, 30)        # frames: the random runs


def _long_runs(marked: np.ndarray, min_len: int) -> np.ndarray:
    """`marked` without its runs shorter than `min_len` frames."""
    out = marked.copy()
    for start, end in true_runs(marked):
        if end - start + 1 < min_len:
            out[start:end + 1] = False
    return out


def drop_hands(seq: KeypointSequence, share: float = 0.5, seed: int = 0) -> KeypointSequence:
    """A copy of `seq` with each hand untracked in ~`share` of its frames (see the module)."""
    if not 0.0 <= share < 1.0:
        raise ValueError(f"share must be in [0, 1), got {share}")
    rng = np.random.default_rng(seed)
    T = seq.num_frames
    confidence = np.array(seq.confidence, dtype=np.float32)
    for side in SIDES:
        hand = slice(HAND_START[side], HAND_START[side] + HAND_SIZE)
        want = int(round(share * T))
        lost = np.zeros(T, dtype=bool)
        speed = np.zeros(T)
        speed[1:] = np.linalg.norm(np.diff(seq.joints[:, HAND_START[side]], axis=0), axis=-1)
        fast = np.zeros(T, dtype=bool)
        fast[np.argsort(-speed)[:int(FAST_SHARE * want)]] = True
        lost |= _long_runs(fast, 2)
        ends = int(ENDS_SHARE * want / 2)
        lost[:ends] = lost[T - ends:] = True
        while lost.sum() < want:
            length = int(rng.integers(RUN[0], RUN[1] + 1))
            start = int(rng.integers(0, max(1, T - length)))
            lost[start:start + length] = True
        confidence[lost, hand] = 0.0
    meta = dict(seq.meta, dropped_hands={"share": share, "seed": seed})
    return KeypointSequence(joints=seq.joints, confidence=confidence, fps=seq.fps,
                            text=seq.text, gloss=seq.gloss, meta=meta)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("input", type=Path)
    ap.add_argument("output", type=Path)
    ap.add_argument("--index", type=int, default=0)
    ap.add_argument("--share", type=float, default=0.5)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    # read as recorded: core's gap filling would hide what the source itself lost
    seq = load_keypoints(args.input, fill_gaps=False)[args.index]
    out = drop_hands(seq, args.share, args.seed)
    save_keypoints(out, args.output)
    hand = np.concatenate([out.confidence[:, HAND_START[s]:HAND_START[s] + HAND_SIZE] for s in SIDES],
                          axis=1)
    print(json.dumps({"input": str(args.input), "output": str(args.output),
                      "frames": out.num_frames, "share": args.share, "seed": args.seed,
                      "hand_slots_untracked": round(float((hand <= 0).mean()), 3)}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
