"""DDP smoke test: scripts/train.py under torchrun with 2 CPU processes (gloo)."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_two_process_training_keeps_ranks_in_sync(tmp_path) -> None:
    out = tmp_path / "ddp.pt"
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
           str(ROOT / "scripts" / "train.py"), "--preset", "tiny", "--epochs", "3",
           "--batch-size", "2", "--max-sequences", "6", "--threads", "1", "--device", "cpu",
           "--out", str(out), "--state-dir", str(tmp_path / "state"), "--no-progress"]
    env = dict(os.environ, OMP_NUM_THREADS="1")
    proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    payload = torch.load(out, weights_only=True)
    info = payload["trained_on"]
    assert info["world_size"] == 2
    assert info["ranks_in_sync"] is True
    # 6 sequences over 2 ranks, batch 2: 2 steps per epoch on each rank; the 2 stage-1
    # epochs (stage1_end 0.5 of 3) interleave as many pose-clip batches (model.pose_clips)
    assert info["epochs"] == 3
    assert info["steps"] == 2 * 3 + 2 * 2
