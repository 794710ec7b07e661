"""Model and training configuration (dataclasses), with the `thesis` and `bundled` presets.

The config travels inside every checkpoint (as a plain dict), so a checkpoint always rebuilds
the exact network that wrote it. The `use_*` flags switch the parts the thesis ablates.
"""
from __future__ import annotations

import dataclasses
from typing import Any


@dataclasses.dataclass
class ModelConfig:
    name: str = "bundled"
    num_joints: int = 50
    # HLC encoders / decoder
    d_model: int = 128
    enc_layers: int = 2
    dec_layers: int = 2
    heads: int = 4
    ffn: int = 256
    dropout: float = 0.1
    code_dim: int = 32
    k_top: int = 64
    k_btm: int = 128
    down: int = 4             # bottom codes are one per `down` frames; top codes one per 2*down
    vq_decay: float = 0.99
    vq_beta: float = 0.25
    revive_every: int = 50
    # text encoder
    text_d_model: int = 128
    text_layers: int = 2
    text_heads: int = 4
    text_ffn: int = 256
    max_text_tokens: int = 128
    hf_text_encoder: str = ""  # path to a local Hugging Face BERT/RoBERTa folder ("" = own encoder)
    hf_finetune: bool = False  # train the HF encoder's weights too (then the checkpoint holds them)
    # text -> codes predictor
    pred_layers: int = 2
    # RTP
    phase_dim: int = 16
    phase_freqs: int = 8
    alpha_max: float = 3.0
    rtp_layers: int = 2
    # inference
    sample_temperature: float = 0.3  # Gumbel noise scale on code logits (seed controls it)
    # pose representation: parent-relative offsets (model.representation); False = absolute
    # joints (what checkpoints written before the option hold)
    parent_relative: bool = False
    # ablation switches
    use_mi: bool = True
    use_hierarchy: bool = True
    use_rtp: bool = True
    use_kals: bool = True

    @property
    def frame_multiple(self) -> int:
        """Decoded lengths are padded to a multiple of this (the coarsest code rate)."""
        return self.down * (2 if self.use_hierarchy else 1)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "ModelConfig":
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = set(data) - known
        if unknown:
            raise ValueError(f"unknown model config keys: {sorted(unknown)}")
        return cls(**data)


@dataclasses.dataclass
class TrainConfig:
    epochs: int = 100
    # stage boundaries as fractions of `epochs` (thesis: 0-50, 51-70, 71-100)
    stage1_end: float = 0.5
    stage2_end: float = 0.7
    batch_size: int = 8
    lr: float = 1e-4
    min_lr: float = 1e-6
    weight_decay: float = 1e-2
    betas: tuple[float, float] = (0.9, 0.999)
    warmup_steps: int = 3000
    grad_clip: float = 1.0
    ema_decay: float = 0.999
    amp: bool = True           # used on CUDA only
    # loss weights
    lambda_mi: float = 0.1     # HSIC weight, ramped 0 -> lambda_mi over stage 2
    eta_entropy: float = 0.01  # codebook-usage entropy bonus in stage 3
    lambda_rtp: float = 1.0
    lambda_kals: float = 0.1   # warmed up linearly 0 -> lambda_kals over stage 3
    lambda_length: float = 1.0
    lambda_codes: float = 1.0
    kals_bone: float = 1.0
    kals_angle: float = 0.5    # decays (cosine) to kals_final over stage 3
    kals_sym: float = 0.5
    kals_final: float = 0.1
    max_frames: int = 256      # training crops longer sequences to this many frames
    pose_batch_size: int = 16  # pose-only clips (letters, lexicon signs) per stage-1 step
    pose_max_frames: int = 64  # their crop length
    augment: bool = True
    mirror_prob: float = 0.5   # left/right swap augmentation (0 for the tiny bundled corpus)
    seed: int = 0
    log_every: int = 10
    num_threads: int = 2

    def to_dict(self) -> dict[str, Any]:
        data = dataclasses.asdict(self)
        data["betas"] = list(self.betas)
        return data

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "TrainConfig":
        data = dict(data)
        if "betas" in data:
            data["betas"] = tuple(data["betas"])
        return cls(**data)


def thesis_model() -> ModelConfig:
    """The thesis' sizes: d_model 512, 6+6 layers, 8 heads, FFN 2048, K 512/1024, code dim 128."""
    return ModelConfig(name="thesis", d_model=512, enc_layers=6, dec_layers=6, heads=8, ffn=2048,
                       code_dim=128, k_top=512, k_btm=1024, text_d_model=512, text_layers=6,
                       text_heads=8, text_ffn=2048, pred_layers=6, parent_relative=True)


def bundled_model() -> ModelConfig:
    """Tiny model that trains in minutes on 2 CPU cores and ships in a few MB."""
    return ModelConfig(name="bundled", d_model=96, enc_layers=2, dec_layers=2, heads=4, ffn=192,
                       code_dim=32, k_top=64, k_btm=128, text_d_model=96, text_layers=2,
                       text_heads=4, text_ffn=192, pred_layers=3, dropout=0.0,
                       parent_relative=True)


def tiny_model() -> ModelConfig:
    """Smallest config, for fast tests."""
    return ModelConfig(name="tiny", d_model=32, enc_layers=1, dec_layers=1, heads=2, ffn=64,
                       code_dim=8, k_top=8, k_btm=16, text_d_model=32, text_layers=1,
                       text_heads=2, text_ffn=64, pred_layers=1, rtp_layers=1, dropout=0.0,
                       parent_relative=True)


def thesis_train() -> TrainConfig:
    return TrainConfig(epochs=100, batch_size=64, lr=1e-4, warmup_steps=3000)


def bundled_train() -> TrainConfig:
    # tiny corpus (25 sentences), memorised on purpose: larger lr, short warm-up, EMA 0.99
    # (only ~2,800 steps), no dropout, and a longer stage 2 so the text->code predictor
    # learns its codes (stages 0-30 % / 30-85 % / 85-100 % instead of 50 / 70 / 100)
    # lambda_kals 1.0 (spec 0.1): stage 3 is 60 epochs here and the warm-up reaches the full
    # weight only at its end; at 0.1 the KALS terms stayed ~1 % of the loss after the switch to
    # the scale-free bone loss, at 1.0 they are the same order as reconstruction
    return TrainConfig(epochs=400, stage1_end=0.3, stage2_end=0.85, lr=1e-3, min_lr=1e-5, warmup_steps=100,
                       ema_decay=0.99, mirror_prob=0.0, batch_size=4, lambda_kals=1.0)


PRESETS = {"thesis": (thesis_model, thesis_train), "bundled": (bundled_model, bundled_train),
           "tiny": (tiny_model, lambda: TrainConfig(epochs=3, batch_size=4, lr=1e-3,
                                                    warmup_steps=5, ema_decay=0.9))}


def preset(name: str) -> tuple[ModelConfig, TrainConfig]:
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; choose one of {sorted(PRESETS)}")
    model_fn, train_fn = PRESETS[name]
    return model_fn(), train_fn()
