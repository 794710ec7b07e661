"""Train the SignGen generator.

    .venv/bin/python scripts/train.py --preset bundled --out model/assets/bundled.pt
        [--epochs N] [--resume] [--state-dir runs/bundled] [--splits train] [--device cpu]
        [--hf-text-encoder DIR [--hf-finetune]] [--sources phoenix14t,...]
        [--save-epochs 0,50,100]

--save-epochs: also write the EMA weights as a generator checkpoint after each listed epoch
(0 = before the first step) to <state-dir>/<out stem>_e<epoch>.pt, e.g. for a curve of a metric
against training steps (scripts/kvr_curve.py); the report lists them under "snapshots".

--hf-text-encoder DIR: use a local Hugging Face BERT/RoBERTa folder (config.json, weights,
tokenizer files; never downloaded) as the text encoder and its tokenizer; frozen unless
--hf-finetune. The checkpoint records DIR; a frozen encoder's weights stay in DIR.

Multi-process (DDP): torchrun --nproc_per_node 2 scripts/train.py ... (gloo on CPU, NCCL on
GPU). Writes the checkpoint (EMA weights), and under --state-dir a resume state, a JSONL loss
log and a PNG of the loss curves per stage.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import signgen_bootstrap  # noqa: E402

signgen_bootstrap.load_package()

import torch  # noqa: E402
import torch.distributed as dist  # noqa: E402

from signgen.model.config import preset  # noqa: E402
from signgen.model.generator import SignGenerator  # noqa: E402
from signgen.model.text import Tokenizer  # noqa: E402
from signgen.model.trainer import Trainer  # noqa: E402


SOURCES = ("phoenix14t", "dgs_corpus", "how2sign")


def load_training_corpus(shared: Path | None, sources: tuple[str, ...] = SOURCES
                         ) -> tuple[dict, dict]:
    """model.data.load_corpus over `sources`; when a reader is missing (How2Sign's), the run
    goes on without it (named in the summary) rather than stopping."""
    from signgen.model.data import describe, load_corpus
    try:
        corpus = load_corpus(shared, sources=sources)
        skipped: list[str] = []
    except (ImportError, ModuleNotFoundError) as exc:
        kept = tuple(s for s in sources if s != "how2sign")
        if not kept or kept == sources:
            raise
        print(f"warning: corpus failed ({exc}); using {', '.join(kept)} only", file=sys.stderr)
        corpus = load_corpus(shared, sources=kept)
        skipped = ["how2sign"]
    return corpus, {"corpus": describe(corpus), "skipped_sources": skipped,
                    "sources": list(sources)}


def parse_epochs(text: str | None) -> list[int]:
    """'0,50,100' -> [0, 50, 100] (sorted, unique, >= 0); None/'' -> []."""
    if not text:
        return []
    try:
        epochs = sorted({int(x) for x in text.split(",") if x.strip()})
    except ValueError:
        raise SystemExit(f"--save-epochs expects comma-separated integers, got {text!r}")
    if epochs and epochs[0] < 0:
        raise SystemExit(f"--save-epochs: epochs must be >= 0, got {epochs[0]}")
    return epochs


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--preset", default="bundled", help="bundled | thesis | tiny")
    ap.add_argument("--out", default="model/assets/bundled.pt")
    ap.add_argument("--epochs", type=int, default=None)
    ap.add_argument("--batch-size", type=int, default=None)
    ap.add_argument("--resume", action="store_true")
    ap.add_argument("--stage-ends", default=None,
                    help="fractions of the epochs where stages 1 and 2 end, e.g. 0.5,0.7")
    ap.add_argument("--state-dir", default=None, help="default runs/<out stem>")
    ap.add_argument("--splits", default="train", help="comma list of corpus splits to train on")
    ap.add_argument("--shared", default=None, help="shared data root (default ../shared/data)")
    ap.add_argument("--device", default=None)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--max-sequences", type=int, default=None, help="for smoke runs")
    ap.add_argument("--sources", default=",".join(SOURCES),
                    help="comma list of corpora to train on (e.g. phoenix14t alone)")
    ap.add_argument("--save-epochs", default=None, metavar="E1,E2,...",
                    help="also save a checkpoint after these epochs (0 = before training) "
                         "to <state-dir>/<out stem>_e<epoch>.pt")
    ap.add_argument("--no-progress", action="store_true")
    ap.add_argument("--hf-text-encoder", default=None, metavar="DIR",
                    help="local Hugging Face BERT/RoBERTa folder as text encoder (no download)")
    ap.add_argument("--hf-finetune", action="store_true",
                    help="also train the HF encoder's weights (stored in the checkpoint)")
    for flag in ("mi", "hierarchy", "rtp", "kals"):
        ap.add_argument(f"--no-{flag}", action="store_true", help=f"ablation: use_{flag}=False")
    ap.add_argument("--no-pose-clips", action="store_true",
                    help="stage 1 on the sentences only (default: also every fingerspelled "
                         "letter and lexicon sign in the shared data, + mirror images, "
                         "model.pose_clips; every 10th clip held out)")
    ap.add_argument("--seed", type=int, default=None)
    ap.add_argument("--lambda-kals", type=float, default=None, help="KALS weight after warm-up")
    args = ap.parse_args(argv)

    torch.set_num_threads(args.threads)
    distributed = int(os.environ.get("WORLD_SIZE", "1")) > 1
    device = args.device or ("cuda" if torch.cuda.is_available() else "cpu")
    if distributed:
        dist.init_process_group("nccl" if device.startswith("cuda") else "gloo")
        if device.startswith("cuda"):
            device = f"cuda:{int(os.environ.get('LOCAL_RANK', 0))}"
            torch.cuda.set_device(device)
    mcfg, tcfg = preset(args.preset)
    for flag in ("mi", "hierarchy", "rtp", "kals"):
        if getattr(args, f"no_{flag}"):
            setattr(mcfg, f"use_{flag}", False)
    if args.epochs:
        tcfg.epochs = args.epochs
    if args.lambda_kals is not None:
        tcfg.lambda_kals = args.lambda_kals
    if args.seed is not None:
        tcfg.seed = args.seed
        torch.manual_seed(args.seed)  # the network's initial weights
    if args.batch_size:
        tcfg.batch_size = args.batch_size
    if args.stage_ends:
        tcfg.stage1_end, tcfg.stage2_end = (float(x) for x in args.stage_ends.split(","))
    tcfg.num_threads = args.threads
    if args.hf_finetune and not args.hf_text_encoder:
        ap.error("--hf-finetune needs --hf-text-encoder DIR")
    hf_tokenizer = None
    if args.hf_text_encoder:
        from signgen.model.text_encoder import HFEncoderError, HFTokenizer
        try:  # fail before the corpus is read when the folder is wrong
            hf_tokenizer = HFTokenizer(args.hf_text_encoder, mcfg.max_text_tokens)
        except (HFEncoderError, ImportError) as exc:
            print(f"error: --hf-text-encoder: {exc}", file=sys.stderr)
            return 2
        mcfg.hf_text_encoder = str(hf_tokenizer.path)
        mcfg.hf_finetune = bool(args.hf_finetune)

    save_epochs = parse_epochs(args.save_epochs)
    sources = tuple(x.strip() for x in args.sources.split(",") if x.strip())
    if not sources:
        ap.error("--sources needs at least one corpus")
    corpus, summary = load_training_corpus(Path(args.shared) if args.shared else None, sources)
    splits = [s.strip() for s in args.splits.split(",") if s.strip()]
    train = [s for split in splits for s in corpus[split]]
    if args.max_sequences:
        train = train[: args.max_sequences]
    dev = corpus.get("dev", []) if "dev" not in splits else []
    summary.update(splits=splits, preset=args.preset)
    poses = []
    if not args.no_pose_clips:
        from signgen.model.pose_clips import load_pose_clips
        clips = load_pose_clips(Path(args.shared) if args.shared else None)
        poses = clips.train
        summary["pose_clips"] = clips.describe()
    tokenizer = hf_tokenizer or Tokenizer.build([s.text for s in train], mode="char")
    try:
        model = SignGenerator(mcfg, tokenizer.vocab_size)
    except OSError as exc:  # HFEncoderError: the folder's weights are unreadable
        print(f"error: {exc}", file=sys.stderr)
        return 2
    out = Path(args.out)
    state_dir = Path(args.state_dir) if args.state_dir else Path("runs") / out.stem
    trainer = Trainer(model, tokenizer, tcfg, train, out, dev=dev, state_dir=state_dir,
                      device=device, trained_on=summary, progress=not args.no_progress,
                      poses=poses)
    if args.resume and trainer.load_resume():
        print(f"resumed from {trainer.resume_path} at epoch {trainer.epoch}", file=sys.stderr)
    elif trainer.rank == 0 and trainer.log_path.exists():
        trainer.log_path.unlink()  # a fresh run starts a fresh log
    snapshots: list[str] = []

    def snapshot(epoch: int) -> None:
        if trainer.rank == 0 and epoch in save_epochs:
            snap = trainer.save_checkpoint(state_dir / f"{out.stem}_e{epoch:04d}.pt")
            snapshots.append(str(snap))

    if trainer.epoch == 0:
        snapshot(0)  # the initial weights (EMA = model before any step)
    t0 = time.perf_counter()
    path = trainer.train(on_epoch=lambda record: snapshot(int(record["epoch"])))
    wall = time.perf_counter() - t0
    if trainer.rank == 0:
        report = {"checkpoint": str(path), "epochs": trainer.epoch, "steps": trainer.step,
                  "wall_time_s": round(wall, 1), "train_sequences": len(trainer.samples),
                  "params": sum(p.numel() for p in model.parameters()),
                  "trainable_params": sum(p.numel() for p in model.parameters()
                                          if p.requires_grad),
                  "size_mb": round(path.stat().st_size / 2 ** 20, 2),
                  "augment": {"drawn": trainer.augment_counter.drawn,
                              "kept": trainer.augment_counter.kept,
                              "kept_share": round(trainer.augment_counter.kept_share, 4)},
                  "dev": trainer.evaluate(), "final": trainer.history[-1],
                  "snapshots": snapshots}
        print(json.dumps(report))
    if distributed:
        dist.destroy_process_group()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
