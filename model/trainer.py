"""Three-stage training of the generator (kept apart from the model code).

Stage 1 (epochs [0, stage1_end)): HLC only (reconstruction + commitment; RTP, MI, KALS off).
Stage 2 ([stage1_end, stage2_end)): HLC frozen (weights and codebooks), trained: text encoder,
    length and code predictors, RTP (+ the decoder's AdaIN projections, which belong to RTP);
    lambda_MI ramps 0 -> lambda_mi (the spec's schedule; with the HLC frozen HSIC has no
    trainable path, so it acts from stage 3 on: see docs/model.md).
Stage 3 (rest): everything trainable, HSIC at lambda_mi, entropy bonus eta, KALS warmed up
    linearly 0 -> lambda_kals, its angle/symmetry weights cosine-decaying to kals_final.
AdamW, linear warm-up + cosine decay, global grad clip, AMP (fp16 + GradScaler) on CUDA only,
EMA weights (what the checkpoint ships), resume, JSONL loss log, PNG of the loss curves per
stage, DDP when torch.distributed is initialised (torchrun: gloo on CPU, NCCL on GPU).
"""
from __future__ import annotations

import copy
import dataclasses
import json
import math
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch
from torch import nn
import torch.distributed as dist

from ..core import kinematics as kin
from ..core.sequence import KeypointSequence
from ..core.skeleton import NUM_JOINTS
from ..core import kals
from . import augment, kals_torch, representation
from .checkpoint import build_payload, save_checkpoint
from .config import ModelConfig, TrainConfig
from .generator import SignGenerator
from .layers import downsample_mask
from .losses import hsic, masked_mse
from .predictor import code_loss
from .rtp import rhythm_loss, rhythm_target
from .text import Tokenizer
from .text_encoder import HFTokenizer


# ------------------------------------------------------------------------------ data


@dataclasses.dataclass
class Sample:
    joints: np.ndarray      # (T, 50, 3) canonical
    mask: np.ndarray        # (T, 50) bool
    tokens: list[int]
    text: str
    symmetric: np.ndarray   # (T,) bool: the per-frame indicator 1_sym(t) of L_sym
    reference: np.ndarray   # (B,) per-sequence median bone lengths (NaN = never seen)
    is_2d: bool = False     # 2D footage (z = 0): its z is not a target
    seq: KeypointSequence | None = None  # the source, for model.augment


def symmetric_indicator(seq: KeypointSequence) -> np.ndarray:
    """(T,) 1_sym(t): the frames of a listed symmetric sign (DGS gloss timings when they fit
    the pose, else the glosses/words spread evenly; core.kals.symmetric_frames)."""
    from .data import gloss_timings
    timings = gloss_timings(seq)
    spans = [(g.gloss, g.start_s, g.end_s) for g in timings] if timings else None
    return kals.symmetric_frames(seq.text, seq.num_frames, seq.gloss, spans, seq.fps)


def _sample(s: KeypointSequence, tokens: list[int]) -> Sample:
    mask = s.mask.copy()
    is_2d = bool(s.meta.get("is_2d", False))
    reference = kin.reference_bone_lengths(s.joints, mask).astype(np.float32)
    if is_2d:  # projected lengths are not the 3-D bones: no KALS bone target (NaN = ignored)
        reference[:] = np.nan
    return Sample(s.joints.astype(np.float32), mask, tokens, s.text,
                  symmetric_indicator(s) if s.text.strip() else np.zeros(s.num_frames, bool),
                  reference, is_2d, s)


def prepare_samples(seqs: list[KeypointSequence], tokenizer: Tokenizer | HFTokenizer
                    ) -> list[Sample]:
    """Text-paired samples (every stage); sequences without text are skipped."""
    return [_sample(s, tokenizer.encode(s.text)) for s in seqs if s.text.strip()]


def prepare_pose_samples(seqs: list[KeypointSequence]) -> list[Sample]:
    """Pose-only samples (fingerspelled letters, lexicon signs): stage 1 (the HLC) only."""
    return [_sample(s, []) for s in seqs]


@dataclasses.dataclass
class CorpusStats:
    feat_mean: np.ndarray   # (150,)
    feat_std: np.ndarray    # (150,)
    mean_pose: np.ndarray   # (50, 3) mean canonical joints (fills undetected joints)
    v_bar: float            # mean per-frame joint speed (canonical units / frame)
    angle_limits: np.ndarray  # (A, 2) anatomical limits widened to the data's 1-99 %


def corpus_stats(samples: list[Sample], std_floor: float = 0.05,
                 parent_relative: bool = False) -> CorpusStats:
    """Feature mean/std in the network's representation (parent-relative offsets: floor 0.01,
    a finger bone's offset varies by ~0.02-0.05), v_bar, refined angle limits."""
    def rep(s: Sample) -> tuple[np.ndarray, np.ndarray]:
        if parent_relative:
            return representation.to_offsets(s.joints), representation.offset_mask(s.mask)
        return s.joints, s.mask
    feats = np.concatenate([rep(s)[0].reshape(-1, NUM_JOINTS * 3) for s in samples])
    valid = np.concatenate([(rep(s)[1][..., None] & np.array([True, True, not s.is_2d])
                             ).reshape(-1, NUM_JOINTS * 3) for s in samples])
    count = valid.sum(0).clip(min=1)
    mean = (feats * valid).sum(0) / count
    var = (((feats - mean) ** 2) * valid).sum(0) / count
    std = np.maximum(np.sqrt(var), std_floor)
    speeds = []
    for s in samples:
        v = np.linalg.norm(np.diff(s.joints, axis=0), axis=-1)
        both = s.mask[1:] & s.mask[:-1]
        speeds.append((v * both).sum() / max(both.sum(), 1))
    angles = np.concatenate([kin.joint_angles(s.joints) for s in samples])
    amask = np.concatenate([kin.angle_mask(s.mask) for s in samples])
    limits = kin.refine_limits(angles, amask)
    joints = np.concatenate([s.joints for s in samples])
    seen = np.concatenate([s.mask for s in samples])[..., None]
    mean_pose = (joints * seen).sum(0) / np.maximum(seen.sum(0), 1)
    return CorpusStats(mean.astype(np.float32), std.astype(np.float32),
                       mean_pose.astype(np.float32), float(np.mean(speeds)),
                       limits.astype(np.float32))


@dataclasses.dataclass
class AugmentCounter:
    """How many augmented samples were drawn and how many passed the KALS QC (and reached
    training; a rejected draw trains on the original sample instead)."""
    drawn: int = 0
    kept: int = 0

    @property
    def kept_share(self) -> float:
        return self.kept / self.drawn if self.drawn else 0.0


def augmented(s: Sample, rng: np.random.Generator, tcfg: TrainConfig, limits: np.ndarray,
              counter: AugmentCounter | None = None
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One model.augment sample (time shift, rotation, mirror, hand noise) passed through its
    KALS QC (against the same sample before the noise); the original when QC drops it.
    Returns joints, mask and the per-frame symmetry indicator (shifted with the frames)."""
    config = augment.AugmentConfig(mirror_probability=tcfg.mirror_prob)
    seq = s.seq if s.seq is not None else KeypointSequence(s.joints, s.mask.astype(np.float32))
    noisy, clean = augment.augment_pair(seq, rng, config)
    qc = augment.quality_check(clean, noisy, limits, bone_tolerance=config.bone_tolerance,
                               max_angle_violation_fraction=config.max_angle_violation_fraction)
    if counter is not None:
        counter.drawn += 1
        counter.kept += int(qc.ok)
    if not qc.ok:
        return s.joints, s.mask, s.symmetric
    shift = int(clean.meta.get("augment_shift", 0))
    sym = s.symmetric
    if shift > 0:
        sym = np.concatenate([np.repeat(sym[:1], shift), sym])
    elif shift < 0:
        sym = sym[min(-shift, sym.size - 1):]
    return noisy.joints.astype(np.float32), noisy.mask, sym


def collate(items: list[Sample], mcfg: ModelConfig, tcfg: TrainConfig, stats: CorpusStats,
            rng: np.random.Generator | None, counter: AugmentCounter | None = None,
            max_frames: int | None = None) -> dict[str, torch.Tensor]:
    """Pad a batch; rng None = no augmentation/cropping randomness (evaluation)."""
    mult = mcfg.frame_multiple
    max_frames = max_frames or tcfg.max_frames
    crops = []
    for s in items:
        joints, mask, sym = (augmented(s, rng, tcfg, stats.angle_limits, counter)
                             if (rng is not None and tcfg.augment)
                             else (s.joints, s.mask, s.symmetric))
        t = joints.shape[0]
        start = 0
        if t > max_frames:
            start = int(rng.integers(0, t - max_frames + 1)) if rng is not None else 0
        crops.append((joints[start:start + max_frames], mask[start:start + max_frames],
                      sym[start:start + max_frames]))
    t_max = max(c[0].shape[0] for c in crops)
    t_pad = int(math.ceil(t_max / mult) * mult)
    n_max = max(1, max(len(s.tokens) for s in items))
    b = len(items)
    mean = stats.mean_pose
    joints = np.broadcast_to(mean, (b, t_pad, NUM_JOINTS, 3)).copy()
    jmask = np.zeros((b, t_pad, NUM_JOINTS), dtype=bool)
    fmask = np.zeros((b, t_pad), dtype=bool)
    lengths = np.zeros(b, dtype=np.float32)
    tokens = np.zeros((b, n_max), dtype=np.int64)
    tmask = np.zeros((b, n_max), dtype=bool)
    sym = np.zeros((b, t_pad), dtype=bool)
    for i, ((j, m, g), s) in enumerate(zip(crops, items)):
        t = j.shape[0]
        joints[i, :t] = np.where(m[..., None], j, mean)  # missing joints -> the mean pose
        jmask[i, :t] = m
        fmask[i, :t] = True
        sym[i, :t] = g[:t]
        lengths[i] = s.joints.shape[0]
        tokens[i, :len(s.tokens)] = s.tokens
        tmask[i, :len(s.tokens)] = True
    return {"joints": torch.from_numpy(joints), "joint_mask": torch.from_numpy(jmask),
            "frame_mask": torch.from_numpy(fmask), "lengths": torch.from_numpy(lengths),
            "crop_frames": torch.tensor([c[0].shape[0] for c in crops], dtype=torch.float32),
            "tokens": torch.from_numpy(tokens), "text_mask": torch.from_numpy(tmask),
            "symmetric": torch.from_numpy(sym),
            "coord_weight": torch.tensor([[1.0, 1.0, 0.0 if s.is_2d else 1.0] for s in items]),
            "reference": torch.from_numpy(np.stack([s.reference for s in items]))}


# ------------------------------------------------------------------------------ schedule


def stage_of(epoch: int, tcfg: TrainConfig) -> int:
    if epoch < round(tcfg.stage1_end * tcfg.epochs):
        return 1
    if epoch < round(tcfg.stage2_end * tcfg.epochs):
        return 2
    return 3


def stage_progress(epoch: int, tcfg: TrainConfig) -> float:
    """(0, 1] through the current stage: 1/n in its first epoch, 1 in its last."""
    b1, b2 = round(tcfg.stage1_end * tcfg.epochs), round(tcfg.stage2_end * tcfg.epochs)
    lo, hi = {1: (0, b1), 2: (b1, b2), 3: (b2, tcfg.epochs)}[stage_of(epoch, tcfg)]
    return (epoch - lo + 1) / max(hi - lo, 1)


def loss_weights(epoch: int, tcfg: TrainConfig, mcfg: ModelConfig) -> dict[str, float]:
    stage, p = stage_of(epoch, tcfg), stage_progress(epoch, tcfg)
    w = {"mi": 0.0, "entropy": 0.0, "rtp": 0.0, "kals": 0.0, "codes": 0.0, "length": 0.0,
         "kals_angle": tcfg.kals_angle, "kals_sym": tcfg.kals_sym}
    if stage >= 2:
        w.update(rtp=tcfg.lambda_rtp if mcfg.use_rtp else 0.0, codes=tcfg.lambda_codes,
                 length=tcfg.lambda_length)
        w["mi"] = tcfg.lambda_mi * (p if stage == 2 else 1.0) if mcfg.use_mi else 0.0
    if stage == 3:
        w["entropy"] = tcfg.eta_entropy
        if mcfg.use_kals:
            w["kals"] = tcfg.lambda_kals * p
            cos = 0.5 * (1 + math.cos(math.pi * p))
            w["kals_angle"] = tcfg.kals_final + (tcfg.kals_angle - tcfg.kals_final) * cos
            w["kals_sym"] = tcfg.kals_final + (tcfg.kals_sym - tcfg.kals_final) * cos
    return w


def learning_rate(step: int, total: int, tcfg: TrainConfig) -> float:
    if step < tcfg.warmup_steps:
        return tcfg.lr * (step + 1) / tcfg.warmup_steps
    p = (step - tcfg.warmup_steps) / max(total - tcfg.warmup_steps, 1)
    return tcfg.min_lr + 0.5 * (tcfg.lr - tcfg.min_lr) * (1 + math.cos(math.pi * min(p, 1.0)))


# ------------------------------------------------------------------------------ losses


class TrainStep(nn.Module):
    """Computes every loss of one batch (the module DDP wraps)."""

    def __init__(self, model: SignGenerator) -> None:
        super().__init__()
        self.model = model

    def forward(self, batch: dict[str, torch.Tensor], stage: int, w: dict[str, float]
                ) -> tuple[torch.Tensor, dict[str, float]]:
        m, cfg = self.model, self.model.cfg
        joints, jmask, fmask = batch["joints"], batch["joint_mask"], batch["frame_mask"]
        feats = m.normalise(joints)
        text = tmask = None
        if stage >= 2:
            tmask = batch["text_mask"]
            text = m.encode_text(batch["tokens"], tmask)
        rec = m.reconstruct(feats, fmask, text, tmask, use_phase=stage >= 2)
        rec_mask = (jmask & jmask[..., m.parent_index]) if cfg.parent_relative else jmask
        l_rec = masked_mse(rec.features.unflatten(-1, (NUM_JOINTS, 3)),
                           feats.unflatten(-1, (NUM_JOINTS, 3)), rec_mask, batch["coord_weight"])
        vqs = [rec.shape.btm, rec.motion.btm] + ([rec.shape.top, rec.motion.top]
                                                 if cfg.use_hierarchy else [])
        l_commit = sum(v.commit_loss for v in vqs)
        total = l_rec + l_commit
        log = {"rec": float(l_rec), "commit": float(l_commit),
               "perplexity_btm": float(rec.shape.btm.perplexity + rec.motion.btm.perplexity) / 2}
        step_mask = downsample_mask(fmask, cfg.down)
        if w["mi"] > 0 or stage == 3:
            valid = step_mask.reshape(-1)
            a = rec.shape.pre_quant.reshape(-1, cfg.code_dim)[valid]
            b = rec.motion.pre_quant.reshape(-1, cfg.code_dim)[valid]
            l_mi = hsic(a, b)
            log["hsic"] = float(l_mi)
            if w["mi"] > 0 and stage == 3:
                total = total + w["mi"] * l_mi
        if w["entropy"] > 0:
            ent = sum(v.entropy for v in vqs) / len(vqs)
            total = total - w["entropy"] * ent
            log["entropy"] = float(ent)
        if stage >= 2:
            if rec.phase is not None and w["rtp"] > 0:
                target = rhythm_target(joints, float(m.v_bar), jmask)
                l_rtp = rhythm_loss(rec.phase.dphi, target, fmask)
                total = total + w["rtp"] * l_rtp
                log["rtp"] = float(l_rtp)
            steps = torch.ceil(batch["crop_frames"] / cfg.down)
            logits = m.codes(text, tmask, rec.shape.btm.indices, step_mask, steps)
            l_codes, acc = code_loss(logits, {k: v.detach() for k, v in
                                              m.code_targets(rec.shape, rec.motion).items()},
                                     step_mask)
            l_len = (m.length(text, tmask) - torch.log(batch["lengths"])).abs().mean()
            total = total + w["codes"] * l_codes + w["length"] * l_len
            log.update(codes=float(l_codes), length=float(l_len),
                       code_acc=float(np.mean(list(acc.values()))))
        if w["kals"] > 0:
            out = m.denormalise(rec.features)
            parts = kals_torch.kals_loss(out, batch["reference"], m.angle_limits,
                                         batch["symmetric"], fmask, w_bone=1.0,
                                         w_angle=w["kals_angle"], w_sym=w["kals_sym"])
            total = total + w["kals"] * parts["total"]
            log.update(kals=float(parts["total"]), kals_bone=float(parts["bone"]),
                       kals_angle=float(parts["angle"]))
        log["total"] = float(total)
        return total, log


# ------------------------------------------------------------------------------ trainer


def _set_stage(model: SignGenerator, stage: int) -> None:
    for name, p in model.named_parameters():
        in_hlc = name.startswith("hlc.")
        if stage == 1:
            p.requires_grad_(in_hlc and ".adain." not in name)
        elif stage == 2:
            p.requires_grad_(not in_hlc or ".adain." in name)
        else:
            p.requires_grad_(True)
    for vq in model.hlc.codebooks():
        vq.update_codebook = stage != 2
    freeze = getattr(model.text_encoder, "freeze", None)
    if freeze is not None:  # a frozen Hugging Face encoder stays frozen in every stage
        freeze()


class EMA:
    """Exponential moving average of the weights; buffers (codebooks, stats) are copied."""

    def __init__(self, model: nn.Module, decay: float) -> None:
        self.decay = decay
        self.shadow = {k: v.detach().clone() for k, v in model.state_dict().items()}
        self.params = {k for k, _ in model.named_parameters()}

    @torch.no_grad()
    def update(self, model: nn.Module) -> None:
        for k, v in model.state_dict().items():
            if k in self.params and v.dtype.is_floating_point:
                self.shadow[k].mul_(self.decay).add_(v.detach(), alpha=1 - self.decay)
            else:
                self.shadow[k].copy_(v)


class Trainer:
    def __init__(self, model: SignGenerator, tokenizer: Tokenizer | HFTokenizer, tcfg: TrainConfig,
                 train: list[KeypointSequence], out_path: str | Path, *,
                 dev: list[KeypointSequence] | None = None, state_dir: str | Path | None = None,
                 device: str | torch.device = "cpu", trained_on: dict | None = None,
                 progress: bool = True, poses: list[KeypointSequence] | None = None) -> None:
        """poses: pose-only clips (fingerspelled letters, lexicon signs and their mirror
        images) that train the HLC tokenizer in stage 1 beside the text-paired sequences:
        each stage-1 step on a text batch is followed by one on `pose_batch_size` of them."""
        self.device = torch.device(device)
        self.rank = dist.get_rank() if dist.is_initialized() else 0
        self.world = dist.get_world_size() if dist.is_initialized() else 1
        self.tcfg, self.tokenizer = tcfg, tokenizer
        self.out_path = Path(out_path)
        self.state_dir = Path(state_dir) if state_dir else self.out_path.parent
        self.samples = prepare_samples(train, tokenizer)
        if not self.samples:
            raise ValueError("no training sequence with text")
        self.dev = prepare_samples(dev or [], tokenizer)
        self.poses = prepare_pose_samples(poses or [])
        rel = model.cfg.parent_relative
        self.stats = corpus_stats(self.samples, std_floor=0.01 if rel else 0.05,
                                  parent_relative=rel)
        if self.poses:  # coordinates normalised over every pose the HLC sees; v_bar and
            union = corpus_stats(self.samples + self.poses,  # limits stay the text data's
                                 std_floor=0.01 if rel else 0.05, parent_relative=rel)
            self.stats = dataclasses.replace(self.stats, feat_mean=union.feat_mean,
                                             feat_std=union.feat_std)
        self.augment_counter = AugmentCounter()
        self.model = model.to(self.device)
        with torch.no_grad():
            model.feat_mean.copy_(torch.from_numpy(self.stats.feat_mean))
            model.feat_std.copy_(torch.from_numpy(self.stats.feat_std))
            model.v_bar.fill_(self.stats.v_bar)
            model.angle_limits.copy_(torch.from_numpy(self.stats.angle_limits))
        self.step_module = TrainStep(self.model)
        self.opt = torch.optim.AdamW(self.model.parameters(), lr=tcfg.lr, betas=tcfg.betas,
                                     weight_decay=tcfg.weight_decay)
        self.amp = tcfg.amp and self.device.type == "cuda"
        self.scaler = torch.amp.GradScaler("cuda", init_scale=2.0 ** 16, enabled=self.amp)
        self.ema = EMA(self.model, tcfg.ema_decay)
        self.epoch, self.step = 0, 0
        self.elapsed = 0.0
        self.history: list[dict[str, Any]] = []
        self.trained_on = dict(trained_on or {})
        self.progress = progress and self.rank == 0
        self.per_rank = int(math.ceil(len(self.samples) / self.world))
        self.steps_per_epoch = int(math.ceil(self.per_rank / tcfg.batch_size))
        stage1_epochs = round(tcfg.stage1_end * tcfg.epochs)
        extra = self.steps_per_epoch * stage1_epochs if self.poses else 0
        self.total_steps = self.steps_per_epoch * tcfg.epochs + extra

    # --- state ---------------------------------------------------------------------------
    @property
    def log_path(self) -> Path:
        return self.state_dir / (self.out_path.stem + "_log.jsonl")

    @property
    def resume_path(self) -> Path:
        return self.state_dir / (self.out_path.stem + "_resume.pt")

    def save_resume(self) -> None:
        if self.rank:
            return
        state = {"format": "signgen-train-state", "epoch": self.epoch, "step": self.step,
                 "elapsed": self.elapsed, "model": self.model.state_dict(),
                 "ema": self.ema.shadow, "optimizer": self.opt.state_dict(),
                 "scaler": self.scaler.state_dict(),
                 "history": json.dumps(self.history)}
        self.resume_path.parent.mkdir(parents=True, exist_ok=True)
        torch.save(state, self.resume_path)

    def load_resume(self) -> bool:
        if not self.resume_path.is_file():
            return False
        from .checkpoint import read_weights_only  # errors named, never torch's advice
        state = read_weights_only(self.resume_path, map_location=self.device)
        self.model.load_state_dict(state["model"])
        self.ema.shadow = {k: v.to(self.device) for k, v in state["ema"].items()}
        self.opt.load_state_dict(state["optimizer"])
        self.scaler.load_state_dict(state["scaler"])
        self.epoch, self.step = int(state["epoch"]), int(state["step"])
        self.elapsed = float(state["elapsed"])
        self.history = json.loads(state["history"])
        return True

    def save_checkpoint(self, path: str | Path | None = None) -> Path | None:
        """The EMA weights as a generator checkpoint at `path` (default out_path); a
        snapshot mid-run (e.g. scripts/train.py --save-epochs) passes its own path."""
        if self.rank:
            return None
        trained_on = dict(self.trained_on, epochs=self.epoch, steps=self.step,
                          train_sequences=len(self.samples),
                          train_frames=int(sum(s.joints.shape[0] for s in self.samples)),
                          stage1_pose_clips=len(self.poses),
                          stage1_pose_frames=int(sum(s.joints.shape[0] for s in self.poses)),
                          augment_drawn=self.augment_counter.drawn,
                          augment_kept=self.augment_counter.kept,
                          augment_kept_share=round(self.augment_counter.kept_share, 4),
                          wall_time_s=round(self.elapsed, 1), world_size=self.world)
        payload = build_payload(self.model, self.tokenizer.to_dict(),
                                train_config=self.tcfg.to_dict(), trained_on=trained_on,
                                state_dict=self.ema.shadow)
        return save_checkpoint(self.out_path if path is None else path, payload)

    # --- loop ----------------------------------------------------------------------------
    def _wrapped(self) -> nn.Module:
        if self.world > 1:
            from torch.nn.parallel import DistributedDataParallel as DDP
            ids = [self.device.index] if self.device.type == "cuda" else None
            return DDP(self.step_module, device_ids=ids, find_unused_parameters=True)
        return self.step_module

    def _epoch_batches(self, rng: np.random.Generator) -> list[list[Sample]]:
        perm = np.random.default_rng(self.tcfg.seed + self.epoch).permutation(len(self.samples))
        perm = np.resize(perm, self.per_rank * self.world)  # equal steps on every rank
        mine = perm[self.rank::self.world]
        bs = self.tcfg.batch_size
        return [[self.samples[i] for i in mine[k:k + bs]] for k in range(0, len(mine), bs)]

    def _pose_batch(self, rng: np.random.Generator) -> list[Sample]:
        idx = rng.choice(len(self.poses), size=min(self.tcfg.pose_batch_size, len(self.poses)),
                         replace=False)
        return [self.poses[i] for i in idx]

    def train(self, epochs: int | None = None,
              on_epoch: Callable[[dict[str, Any]], None] | None = None) -> Path | None:
        """Train until `epochs` (default tcfg.epochs); returns the checkpoint path (rank 0)."""
        from tqdm import tqdm
        tcfg = self.tcfg
        end = tcfg.epochs if epochs is None else min(epochs, tcfg.epochs)
        torch.manual_seed(tcfg.seed + self.rank)
        rng = np.random.default_rng(tcfg.seed * 1000 + self.rank + self.epoch)
        stage, wrapped = None, None
        bar = tqdm(range(self.epoch, end), disable=not self.progress, desc="train",
                   initial=self.epoch, total=end)
        for _ in bar:
            t0 = time.perf_counter()
            if stage_of(self.epoch, tcfg) != stage:
                stage = stage_of(self.epoch, tcfg)
                _set_stage(self.model, stage)
                wrapped = self._wrapped()
            w = loss_weights(self.epoch, tcfg, self.model.cfg)
            self.model.train()
            if stage == 2:  # frozen HLC: no dropout, so the code targets are its real codes
                self.model.hlc.eval()
            sums: dict[str, float] = {}
            n = 0
            plan = [(items, None) for items in self._epoch_batches(rng)]
            if stage == 1 and self.poses:  # interleave pose-only batches (HLC only)
                plan = [b for pair in zip(plan, [(self._pose_batch(rng), tcfg.pose_max_frames)
                                                 for _ in plan]) for b in pair]
            for items, crop in plan:
                batch = {k: v.to(self.device) for k, v in
                         collate(items, self.model.cfg, tcfg, self.stats, rng,
                                 self.augment_counter, crop).items()}
                lr = learning_rate(self.step, self.total_steps, tcfg)
                for g in self.opt.param_groups:
                    g["lr"] = lr
                with torch.autocast("cuda", dtype=torch.float16, enabled=self.amp):
                    loss, log = wrapped(batch, stage, w)
                self.opt.zero_grad(set_to_none=True)
                self.scaler.scale(loss).backward()
                self.scaler.unscale_(self.opt)
                params = [p for p in self.model.parameters() if p.requires_grad]
                gnorm = torch.nn.utils.clip_grad_norm_(params, tcfg.grad_clip)
                self.scaler.step(self.opt)
                self.scaler.update()
                self.ema.update(self.model)
                self.step += 1
                n += 1
                log["grad_norm"] = float(gnorm)
                for k, v in log.items():
                    sums[k] = sums.get(k, 0.0) + v
            self.epoch += 1
            self.elapsed += time.perf_counter() - t0
            record = {"epoch": self.epoch, "step": self.step, "stage": stage, "lr": lr,
                      "time_s": round(self.elapsed, 2),
                      "augment_kept_share": round(self.augment_counter.kept_share, 4),
                      **{k: v / max(n, 1) for k, v in sums.items()},
                      **{f"w_{k}": v for k, v in w.items()}}
            self.history.append(record)
            if self.rank == 0:
                self.log_path.parent.mkdir(parents=True, exist_ok=True)
                with self.log_path.open("a", encoding="utf-8") as fh:
                    fh.write(json.dumps(record) + "\n")
            bar.set_postfix(stage=stage, rec=f"{record.get('rec', 0):.3f}",
                            codes=f"{record.get('codes', 0):.2f}")
            if on_epoch:
                on_epoch(record)
            if self.epoch % 25 == 0 or self.epoch == end:
                self.save_resume()
        if self.world > 1:
            self.trained_on["ranks_in_sync"] = self.ranks_in_sync()
        path = self.save_checkpoint()
        if self.rank == 0:
            plot_losses(self.history, self.state_dir / (self.out_path.stem + "_losses.png"))
        return path

    @torch.no_grad()
    def ranks_in_sync(self) -> bool:
        """True when every rank holds the same weights and codebooks (DDP kept them equal)."""
        flat = torch.cat([v.detach().float().flatten().cpu()
                          for v in self.model.state_dict().values()])
        mine = torch.stack([flat.sum(), (flat * flat).sum(), flat.abs().max()]).double()
        gathered = [torch.zeros_like(mine) for _ in range(self.world)]
        dist.all_gather(gathered, mine.to(self.device) if self.device.type == "cuda" else mine)
        return all(torch.allclose(g.cpu(), gathered[0].cpu(), rtol=1e-6, atol=1e-6)
                   for g in gathered)

    @torch.no_grad()
    def evaluate(self, samples: list[Sample] | None = None) -> dict[str, float]:
        """Teacher-forced losses of the EMA weights on `samples` (default the dev set)."""
        samples = self.dev if samples is None else samples
        if not samples:
            return {}
        model = copy.deepcopy(self.model)
        model.load_state_dict(self.ema.shadow)
        model.eval()
        step = TrainStep(model)
        w = loss_weights(self.tcfg.epochs - 1, self.tcfg, model.cfg)
        batch = {k: v.to(self.device) for k, v in
                 collate(samples, model.cfg, dataclasses.replace(self.tcfg, max_frames=10 ** 6),
                         self.stats, None).items()}
        _, log = step(batch, 3, w)
        return log


def plot_losses(history: list[dict[str, Any]], path: str | Path) -> Path:
    """One panel per stage with the main loss terms against the epoch."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    path = Path(path)
    stages = sorted({int(r["stage"]) for r in history})
    fig, axes = plt.subplots(1, max(len(stages), 1), figsize=(5 * max(len(stages), 1), 3.6),
                             squeeze=False)
    keys = ("rec", "commit", "rtp", "codes", "length", "hsic", "kals")
    for ax, stage in zip(axes[0], stages):
        rows = [r for r in history if r["stage"] == stage]
        for k in keys:
            if any(k in r for r in rows):
                ax.plot([r["epoch"] for r in rows if k in r], [r[k] for r in rows if k in r],
                        label=k)
        ax.set_yscale("log")
        ax.set_title(f"stage {stage}")
        ax.set_xlabel("epoch")
        ax.legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


