"""How often real hand data bends a finger backwards: the monocular-depth question.

    .venv/bin/python scripts/measure_finger_bends.py [--threshold 30] [--flip 60]

For the PIP and DIP joints of the four fingers, over the tracked frames of each hand
(rigs.fidelity.tracked_hands): the bend between the two segments, signed about the palm's
flexion axis (core.kinematics.palm_frame's radial axis, mirrored for the left hand: positive
= curling towards the palm). Reported per data set in ../shared (PHOENIX14T dev, the DGS test
clips, the ASL landmark signs): the share of joint-frames bent backwards by more than
--threshold degrees (a hand bends its PIP / DIP backwards by a few degrees at most), and how
often the signed bend changes sign by more than --flip degrees between two tracked frames.
A detector that gets a finger segment's depth the wrong way round shows up as both. The
MediaPipe sets are counted twice: as the detector gave them (`finger_depth=False`) and as
SignGen loads them (core.finger_depth chooses each segment's depth, the detector's or its
mirror image, that keeps the joints in range and steady). The last line is one JSON object.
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

from signgen.core.io import load_keypoints  # noqa: E402
from signgen.core.finger_depth import signed_bends  # noqa: E402
from signgen.core.skeleton import SIDES  # noqa: E402
from signgen.rigs.fidelity import tracked_hands  # noqa: E402

DATA = signgen_bootstrap.SHARED / "data"


def measure(sequences: list, threshold: float, flip: float) -> dict:
    frames = backwards = pairs = flips = 0
    for seq in sequences:
        tracked = tracked_hands(seq.mask)
        for i, side in enumerate(SIDES):
            ok = tracked[:, i]
            bends = signed_bends(seq.joints, side)
            frames += int(ok.sum()) * bends.shape[1]
            backwards += int((bends[ok] < -threshold).sum())
            both = (ok[1:] & ok[:-1])[:, None]
            changed = (np.sign(bends[1:]) != np.sign(bends[:-1])) & (np.abs(np.diff(bends, axis=0)) > flip)
            pairs += int(both.sum()) * bends.shape[1]
            flips += int((both & changed).sum())
    return {"sequences": len(sequences), "joint_frames": frames,
            "backwards_share": round(backwards / max(frames, 1), 4),
            "sign_flips": flips, "joint_frame_pairs": pairs}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--threshold", type=float, default=30.0)
    ap.add_argument("--flip", type=float, default=60.0)
    args = ap.parse_args(argv)

    def mediapipe(on: bool) -> dict[str, list]:
        return {"dgs_test": [load_keypoints(p, finger_depth=on)[0] for p in
                             sorted((DATA / "dgs_corpus_sample" / "test").glob("*.pose"))],
                "asl_signs": [load_keypoints(p, fill_gaps=False, finger_depth=on)[0] for p in
                              sorted((DATA / "asl_signs_mediapipe" / "signs").glob("*.json"))]}
    sets = {"phoenix14t_dev": load_keypoints(DATA / "phoenix14t_pt50" / "dev.skels"),
            **{f"{k}_detector": v for k, v in mediapipe(False).items()},
            **{f"{k}_loaded": v for k, v in mediapipe(True).items()}}
    out = {}
    for name, seqs in sets.items():
        out[name] = measure(seqs, args.threshold, args.flip)
        r = out[name]
        print(f"{name}: {r['sequences']} sequences, {100 * r['backwards_share']:.1f} % of "
              f"{r['joint_frames']} PIP/DIP joint-frames bent backwards > {args.threshold:g} deg, "
              f"{r['sign_flips']} sign flips > {args.flip:g} deg between frames")
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
