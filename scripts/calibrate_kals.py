"""Write core/kals_limits.json: anatomical angle limits widened to training-data percentiles.

    .venv/bin/python scripts/calibrate_kals.py [--percentiles 1 99]

Uses the PHOENIX14T training split only: the one 3-D source whose depth is usable (the DGS
Corpus sample's MediaPipe depth is flattened, so its angles are those of a projection, and
How2Sign is 2-D). Dev and test sentences are never used.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
import signgen_bootstrap  # noqa: E402

signgen_bootstrap.load_package()

import numpy as np  # noqa: E402

from signgen.core import kinematics as kin  # noqa: E402
from signgen.core.io.skels import read_skels  # noqa: E402


def training_sequences(data: Path) -> list:
    return read_skels(data / "phoenix14t_pt50" / "train.skels")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=signgen_bootstrap.SHARED / "data")
    parser.add_argument("--percentiles", type=float, nargs=2, default=(1.0, 99.0))
    args = parser.parse_args()
    sequences = training_sequences(args.data)
    angles = np.concatenate([kin.joint_angles(s.joints) for s in sequences])
    valid = np.concatenate([kin.angle_mask(s.mask) for s in sequences])
    refined = kin.refine_limits(angles, valid, tuple(args.percentiles))
    rows = [{"angle": name, "low": round(float(lo), 2), "high": round(float(hi), 2),
             "anatomical": [lim.low, lim.high], "source": lim.source}
            for name, (lo, hi), lim in zip(kin.ANGLE_NAMES, refined, kin.ANATOMICAL_LIMITS)]
    out = ROOT / "core" / "kals_limits.json"
    out.write_text(json.dumps({
        "about": "Anatomical limits widened to the training percentiles; written by "
                 "scripts/calibrate_kals.py",
        "percentiles": list(args.percentiles), "frames": int(angles.shape[0]),
        "sequences": len(sequences), "limits": rows}, indent=1) + "\n", encoding="utf-8")
    print(f"wrote {out} from {len(sequences)} sequences, {angles.shape[0]} frames")


if __name__ == "__main__":
    main()
