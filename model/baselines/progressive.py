"""Progressive-Transformers-style baseline (Saunders et al. 2020), small, trained here.

Text (character tokens) -> Transformer encoder; an autoregressive Transformer decoder reads
the frames so far, each with its counter t/T appended (the "counter decoding" of PT), and
regresses the next frame and its counter; generation stops when the counter reaches 1.
Frames are the 150 canonical coordinates standardised by the training mean/std. Training
adds Gaussian noise to the decoder inputs (PT's remedy for drift at inference).
A checkpoint holds only tensors and JSON-safe values (torch.load(weights_only=True)).
"""
from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path
from typing import Sequence

import numpy as np
import torch
from torch import nn

from ...core.sequence import KeypointSequence
from ...core.skeleton import NUM_JOINTS
from ..text import Tokenizer

FEAT = NUM_JOINTS * 3


@dataclasses.dataclass
class PTConfig:
    d_model: int = 64
    heads: int = 4
    layers: int = 2
    ffn: int = 128
    dropout: float = 0.1
    max_frames: int = 300
    max_tokens: int = 160
    input_noise: float = 0.1  # std of the noise on decoder inputs (standardised units)


def _positions(length: int, dim: int) -> torch.Tensor:
    pos = torch.arange(length, dtype=torch.float32)[:, None]
    div = torch.exp(torch.arange(0, dim, 2, dtype=torch.float32) * (-math.log(10000.0) / dim))
    pe = torch.zeros(length, dim)
    pe[:, 0::2] = torch.sin(pos * div)
    pe[:, 1::2] = torch.cos(pos * div)
    return pe


class PTNet(nn.Module):
    def __init__(self, cfg: PTConfig, vocab: int) -> None:
        super().__init__()
        self.cfg = cfg
        d = cfg.d_model
        self.embed = nn.Embedding(vocab, d, padding_idx=0)
        self.encoder = nn.TransformerEncoder(
            nn.TransformerEncoderLayer(d, cfg.heads, cfg.ffn, cfg.dropout, batch_first=True),
            cfg.layers, enable_nested_tensor=False)
        self.frame_in = nn.Linear(FEAT + 1, d)
        self.decoder = nn.TransformerDecoder(
            nn.TransformerDecoderLayer(d, cfg.heads, cfg.ffn, cfg.dropout, batch_first=True),
            cfg.layers)
        self.frame_out = nn.Linear(d, FEAT + 1)
        self.register_buffer("pe", _positions(max(cfg.max_frames, cfg.max_tokens) + 1, d),
                             persistent=False)

    def encode(self, tokens: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        pad = tokens == 0
        h = self.embed(tokens) + self.pe[: tokens.shape[1]]
        return self.encoder(h, src_key_padding_mask=pad), pad

    def decode(self, frames: torch.Tensor, memory: torch.Tensor, memory_pad: torch.Tensor,
               frame_pad: torch.Tensor | None = None) -> torch.Tensor:
        """frames (B, T, 151) -> predictions of frames 1..T (B, T, 151)."""
        t = frames.shape[1]
        h = self.frame_in(frames) + self.pe[:t]
        causal = torch.triu(torch.ones(t, t, dtype=torch.bool), diagonal=1)
        h = self.decoder(h, memory, tgt_mask=causal, tgt_key_padding_mask=frame_pad,
                         memory_key_padding_mask=memory_pad)
        return self.frame_out(h)


class ProgressiveTransformerBaseline:
    name = "progressive_transformers"

    def __init__(self, net: PTNet, tokenizer: Tokenizer, mean: np.ndarray, std: np.ndarray,
                 start: np.ndarray) -> None:
        self.net = net.eval()
        self.tokenizer = tokenizer
        self.mean = torch.as_tensor(mean, dtype=torch.float32)
        self.std = torch.as_tensor(std, dtype=torch.float32)
        self.start = torch.as_tensor(start, dtype=torch.float32)  # standardised first frame

    # ------------------------------------------------------------------ training
    @classmethod
    def train(cls, seqs: Sequence[KeypointSequence], *, steps: int = 400, batch: int = 8,
              lr: float = 1e-3, seed: int = 0, cfg: PTConfig | None = None,
              log_every: int = 0) -> "ProgressiveTransformerBaseline":
        cfg = cfg or PTConfig()
        seqs = [s for s in seqs if s.text.strip()]
        if not seqs:
            raise ValueError("the PT baseline needs training sequences with text")
        torch.manual_seed(seed)
        tok = Tokenizer.build([s.text for s in seqs], mode="char")
        flat = np.concatenate([s.joints.reshape(s.num_frames, -1) for s in seqs])
        mean, std = flat.mean(0), flat.std(0) + 1e-3
        start = np.mean([(s.joints[0].reshape(-1) - mean) / std for s in seqs], axis=0)
        net = PTNet(cfg, len(tok))
        model = cls(net, tok, mean, std, start)
        data = [model._example(s) for s in seqs]
        opt = torch.optim.AdamW(net.parameters(), lr=lr, weight_decay=1e-4)
        gen = torch.Generator().manual_seed(seed)
        net.train()
        for step in range(steps):
            picks = torch.randint(0, len(data), (min(batch, len(data)),), generator=gen)
            loss = model._loss([data[i] for i in picks], gen)
            opt.zero_grad()
            loss.backward()
            nn.utils.clip_grad_norm_(net.parameters(), 1.0)
            opt.step()
            if log_every and step % log_every == 0:
                print(f"pt step {step} loss {loss.item():.4f}")
        model.final_loss = float(loss.detach()) if steps > 0 else float("nan")
        net.eval()
        return model

    def _example(self, s: KeypointSequence) -> tuple[torch.Tensor, torch.Tensor]:
        """(token ids, (T, 151) standardised frames with their counter t/(T-1))."""
        cfg = self.net.cfg
        flat = s.joints.reshape(s.num_frames, -1)[: cfg.max_frames]
        frames = (torch.from_numpy(flat.astype(np.float32)) - self.mean) / self.std
        t = frames.shape[0]
        counter = torch.linspace(0.0, 1.0, t)[:, None] if t > 1 else torch.ones(1, 1)
        ids = torch.tensor(self.tokenizer.encode(s.text)[: cfg.max_tokens])
        return ids, torch.cat([frames, counter], -1)

    def _loss(self, items: list[tuple[torch.Tensor, torch.Tensor]],
              gen: torch.Generator | None) -> torch.Tensor:
        """Teacher-forced MSE of frames + counter (inputs noised when `gen` is given)."""
        ids = nn.utils.rnn.pad_sequence([i for i, _ in items], batch_first=True)
        target = nn.utils.rnn.pad_sequence([f for _, f in items], batch_first=True)
        lengths = torch.tensor([f.shape[0] for _, f in items])
        first = torch.cat([self.start, torch.zeros(1)])[None, None].expand(len(items), 1, -1)
        inputs = torch.cat([first, target[:, :-1]], 1)
        if gen is not None:
            noise = self.net.cfg.input_noise * torch.randn(inputs.shape, generator=gen)
            noise[..., -1] = 0.0
            inputs = inputs + noise
        memory, mem_pad = self.net.encode(ids)
        valid = torch.arange(target.shape[1])[None] < lengths[:, None]
        pred = self.net.decode(inputs, memory, mem_pad, ~valid)
        err = (pred - target) ** 2
        return ((err[..., :FEAT].mean(-1) * valid).sum() + (err[..., FEAT] * valid).sum()) \
            / valid.sum()

    @torch.no_grad()
    def teacher_forced_loss(self, seqs: Sequence[KeypointSequence]) -> float:
        self.net.eval()
        return float(self._loss([self._example(s) for s in seqs if s.text.strip()], None))

    # ------------------------------------------------------------------ inference
    @torch.no_grad()
    def _run(self, text: str, language: str, max_frames: int, seed: int) -> torch.Tensor:
        if not text or not text.strip():
            raise ValueError("empty text: nothing to sign")
        torch.manual_seed(seed)
        ids = torch.tensor([self.tokenizer.encode(text, language=language)
                            [: self.net.cfg.max_tokens]])
        memory, mem_pad = self.net.encode(ids)
        frames = torch.cat([self.start, torch.zeros(1)])[None, None]
        produced = []
        for _ in range(max_frames):
            nxt = self.net.decode(frames, memory, mem_pad)[:, -1:]
            produced.append(nxt[0, 0])
            if float(nxt[0, 0, -1]) >= 1.0:
                break
            frames = torch.cat([frames, nxt], 1)
        return torch.stack(produced)

    def generate(self, text: str, *, language: str = "auto", seed: int = 0,
                 speed: float = 1.0) -> KeypointSequence:
        out = self._run(text, language, self.net.cfg.max_frames, seed)
        joints = (out[:, :FEAT] * self.std + self.mean).numpy().reshape(-1, NUM_JOINTS, 3)
        seq = KeypointSequence(joints=joints, text=text,
                               meta={"generator": self.name,
                                     "counter": out[:, -1].numpy().tolist()})
        if abs(speed - 1.0) > 1e-9:
            from .retrieval import time_scale
            seq = time_scale(seq, speed)
        return seq

    def first_frame_latency(self, text: str, language: str = "auto") -> float:
        """Seconds from text to the first decoded frame (autoregressive: one step)."""
        start = time.perf_counter()
        self._run(text, language, 1, 0)
        return time.perf_counter() - start

    # ------------------------------------------------------------------ checkpoint
    def save(self, path: str | Path) -> None:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        torch.save({"format": "signgen-pt-baseline", "config": dataclasses.asdict(self.net.cfg),
                    "tokenizer": self.tokenizer.to_dict(), "state_dict": self.net.state_dict(),
                    "mean": self.mean, "std": self.std, "start": self.start}, path)

    @classmethod
    def load(cls, path: str | Path) -> "ProgressiveTransformerBaseline":
        data = torch.load(Path(path), map_location="cpu", weights_only=True)
        if not isinstance(data, dict) or data.get("format") != "signgen-pt-baseline":
            raise ValueError(f"{path}: not a SignGen Progressive Transformers baseline checkpoint")
        tok = Tokenizer.from_dict(data["tokenizer"])
        net = PTNet(PTConfig(**data["config"]), len(tok))
        net.load_state_dict(data["state_dict"])
        return cls(net, tok, data["mean"].numpy(), data["std"].numpy(), data["start"].numpy())
