"""A tiny trained pose -> text model for back-translation BLEU/ROUGE-L.

Encoder: the 48 signing joints (shoulders .. fingertips, 144 coordinates), every FRAME_STEP-th
frame, standardised with the training statistics, a linear projection and a bidirectional
GRU. Decoder: an autoregressive word GRU with dot-product attention over the encoder states,
trained with teacher-forced cross-entropy on the training split's (pose, sentence) pairs and
decoded greedily (deterministic: eval mode, no sampling). Words are the same normalised tokens
that BLEU/ROUGE use (`backtranslate.words`), so the vocabulary is exactly the training words.

On the shared samples this rests on ~21-25 training sentences: the model can only say training
words, mostly memorises its training sentences, and on unseen test sentences BLEU measures how
many common words (und, ich, es, ...) it guesses from the motion. A weak signal, reported as
such; with a full corpus the same code trains on thousands of pairs.
"""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np
import torch
from torch import nn

from ...core.sequence import KeypointSequence
from .backtranslate import words
from .fgd import fingerprint, load_or_train
from .metrics import bleu, rouge_l

FRAME_STEP = 3           # 25 fps -> ~8 fps: enough for sign rhythm, short GRU inputs
MIN_FRAMES = 4           # fewer input frames than this: nothing to read, "" by design
_JOINTS = np.arange(2, 50)  # shoulders, elbows, wrists and both hands (the signing)
IN_DIM = len(_JOINTS) * 3
PAD, BOS, EOS, UNK = 0, 1, 2, 3
_SPECIALS = ("<pad>", "<bos>", "<eos>", "<unk>")
FORMAT = "signgen-pose-to-text"


def pose_features(seq: KeypointSequence | np.ndarray, frame_step: int = FRAME_STEP) -> np.ndarray:
    """(T // frame_step, 144) float32 of the signing joints; non-finite values become 0."""
    joints = seq.joints if isinstance(seq, KeypointSequence) else np.asarray(seq)
    joints = np.asarray(joints, dtype=np.float32)
    if joints.ndim != 3 or joints.shape[1:] != (50, 3):
        raise ValueError(f"pose-to-text expects (frames, 50, 3) joints, got shape {joints.shape}")
    feats = joints[::frame_step, _JOINTS].reshape(-1, IN_DIM)
    return np.nan_to_num(feats, nan=0.0, posinf=0.0, neginf=0.0)


class PoseToTextNet(nn.Module):
    def __init__(self, vocab_size: int, hidden: int = 64, embed: int = 64) -> None:
        super().__init__()
        self.inp = nn.Sequential(nn.Linear(IN_DIM, hidden), nn.GELU())
        self.encoder = nn.GRU(hidden, hidden, batch_first=True, bidirectional=True)
        self.embed = nn.Embedding(vocab_size, embed, padding_idx=PAD)
        self.decoder = nn.GRU(embed, 2 * hidden, batch_first=True)
        self.out = nn.Linear(4 * hidden, vocab_size)

    def encode(self, x: torch.Tensor, x_mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """x (B, T, 144), x_mask (B, T) True on real frames -> memory (B, T, 2H), h0 (1, B, 2H)."""
        memory, _ = self.encoder(self.inp(x))
        memory = memory * x_mask.unsqueeze(-1)
        h0 = memory.sum(1) / x_mask.sum(1, keepdim=True).clamp(min=1)
        return memory, h0.unsqueeze(0)

    def step_logits(self, tokens: torch.Tensor, h: torch.Tensor, memory: torch.Tensor,
                    x_mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """tokens (B, L) -> logits (B, L, V) and the last hidden state."""
        dec, h = self.decoder(self.embed(tokens), h)
        scores = dec @ memory.transpose(1, 2) / memory.shape[-1] ** 0.5
        scores = scores.masked_fill(~x_mask.unsqueeze(1), float("-inf"))
        context = torch.softmax(scores, -1) @ memory
        return self.out(torch.cat([dec, context], -1)), h


def _batch(feats: Sequence[np.ndarray]) -> tuple[torch.Tensor, torch.Tensor]:
    longest = max(len(f) for f in feats)
    x = torch.zeros(len(feats), longest, IN_DIM)
    mask = torch.zeros(len(feats), longest, dtype=torch.bool)
    for i, f in enumerate(feats):
        x[i, : len(f)] = torch.from_numpy(f)
        mask[i, : len(f)] = True
    return x, mask


class PoseToText:
    """Trained pose -> sentence translator (word vocabulary of the training split)."""

    def __init__(self, net: PoseToTextNet, vocab: list[str], mean: np.ndarray, std: np.ndarray,
                 *, max_len: int, data_fingerprint: str = "", hidden: int = 64) -> None:
        self.net = net.eval()
        self.vocab = list(vocab)
        self.index = {w: i for i, w in enumerate(self.vocab)}
        self.mean = mean.astype(np.float32)
        self.std = std.astype(np.float32)
        self.max_len = max_len
        self.data_fingerprint = data_fingerprint
        self.hidden = hidden
        self.final_loss = float("nan")

    # -- training -------------------------------------------------------------------------
    @classmethod
    def train(cls, seqs: Sequence[KeypointSequence], *, steps: int = 300, seed: int = 0,
              lr: float = 3e-3, hidden: int = 64) -> "PoseToText":
        pairs = [(s, words(s.text, s.meta.get("language", "auto"))) for s in seqs if s.text]
        pairs = [(s, w) for s, w in pairs if w and s.num_frames >= MIN_FRAMES]
        if not pairs:
            raise ValueError("pose-to-text needs training sequences with text and >= "
                             f"{MIN_FRAMES} frames")
        torch.manual_seed(seed)
        rng = np.random.default_rng(seed)
        counts: dict[str, int] = {}
        for _, ws in pairs:
            for w in ws:
                counts[w] = counts.get(w, 0) + 1
        vocab = list(_SPECIALS) + sorted(counts, key=lambda w: (-counts[w], w))
        index = {w: i for i, w in enumerate(vocab)}
        full = np.concatenate([pose_features(s, 1) for s, _ in pairs])
        mean, std = full.mean(0), full.std(0) + 1e-3
        raw = [(np.asarray(s.joints, dtype=np.float32), [index[w] for w in ws]) for s, ws in pairs]
        targets = [[BOS] + ids + [EOS] for _, ids in raw]
        longest = max(len(t) for t in targets)
        y = torch.full((len(targets), longest), PAD, dtype=torch.long)
        for i, t in enumerate(targets):
            y[i, : len(t)] = torch.tensor(t)
        net = PoseToTextNet(len(vocab), hidden=hidden)
        opt = torch.optim.AdamW(net.parameters(), lr=lr, weight_decay=1e-4)
        loss_fn = nn.CrossEntropyLoss(ignore_index=PAD)
        net.train()
        for _ in range(steps):
            # augmentation: a random sub-sampling phase per sequence and small joint noise
            feats = []
            for joints, _ in raw:
                phase = int(rng.integers(0, FRAME_STEP))
                f = pose_features(joints[phase:] if len(joints) - phase >= MIN_FRAMES else joints)
                f = (f - mean) / std + rng.normal(0.0, 0.05, f.shape).astype(np.float32)
                feats.append(f)
            x, x_mask = _batch(feats)
            memory, h0 = net.encode(x, x_mask)
            logits, _ = net.step_logits(y[:, :-1], h0, memory, x_mask)
            loss = loss_fn(logits.reshape(-1, logits.shape[-1]), y[:, 1:].reshape(-1))
            opt.zero_grad()
            loss.backward()
            nn.utils.clip_grad_norm_(net.parameters(), 1.0)
            opt.step()
        out = cls(net, vocab, mean, std, max_len=longest + 4, data_fingerprint=fingerprint(seqs),
                  hidden=hidden)
        out.final_loss = float(loss.detach())
        return out

    # -- inference ------------------------------------------------------------------------
    def translate_words(self, seq: KeypointSequence | np.ndarray) -> list[str]:
        """Greedy decoding; a pose shorter than MIN_FRAMES frames translates to [] by design."""
        joints = seq.joints if isinstance(seq, KeypointSequence) else np.asarray(seq)
        feats = pose_features(joints)  # raises on a wrong shape, naming it
        if len(joints) < MIN_FRAMES or len(feats) == 0:
            return []
        x, x_mask = _batch([(feats - self.mean) / self.std])
        out: list[str] = []
        with torch.no_grad():
            memory, h = self.net.encode(x, x_mask)
            token = torch.tensor([[BOS]])
            for _ in range(self.max_len):
                logits, h = self.net.step_logits(token, h, memory, x_mask)
                nxt = int(logits[0, -1].argmax())
                if nxt == EOS:
                    break
                out.append(self.vocab[nxt])
                token = torch.tensor([[nxt]])
        return out

    def translate(self, seq: KeypointSequence | np.ndarray, language: str | None = None) -> str:
        """The back-translated sentence (normalised words joined by spaces). `language` is
        accepted for RetrievalBackTranslator's interface; one model covers all training
        languages."""
        return " ".join(self.translate_words(seq))

    def score(self, generated: Sequence[KeypointSequence | np.ndarray], references: Sequence[str],
              languages: Sequence[str]) -> dict[str, float]:
        """BLEU-1..4 and ROUGE-L (0..100) of the back-translations against the references."""
        hyps = [self.translate_words(g) for g in generated]
        refs = [words(r, lang) for r, lang in zip(references, languages)]
        out = {k: 100.0 * v for k, v in bleu(hyps, refs).items()}
        out["rouge_l"] = 100.0 * rouge_l(hyps, refs)
        return out

    # -- persistence ----------------------------------------------------------------------
    def save(self, path: str | Path) -> None:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        torch.save({"format": FORMAT, "state_dict": self.net.state_dict(), "vocab": self.vocab,
                    "mean": torch.from_numpy(self.mean), "std": torch.from_numpy(self.std),
                    "max_len": self.max_len, "hidden": self.hidden,
                    "fingerprint": self.data_fingerprint}, path)

    @classmethod
    def load(cls, path: str | Path) -> "PoseToText":
        data = torch.load(Path(path), map_location="cpu", weights_only=True)
        if not isinstance(data, dict) or data.get("format") != FORMAT:
            raise ValueError(f"{path}: not a SignGen pose-to-text file")
        net = PoseToTextNet(len(data["vocab"]), hidden=int(data["hidden"]))
        net.load_state_dict(data["state_dict"])
        return cls(net, list(data["vocab"]), data["mean"].numpy(), data["std"].numpy(),
                   max_len=int(data["max_len"]), data_fingerprint=str(data["fingerprint"]),
                   hidden=int(data["hidden"]))

    @staticmethod
    def cache_path(seqs: Sequence[KeypointSequence], cache_dir: str | Path, steps: int) -> Path:
        return Path(cache_dir) / f"pose_to_text_{fingerprint(seqs)}_{steps}.pt"

    @classmethod
    def cached(cls, seqs: Sequence[KeypointSequence], cache_dir: str | Path, *, steps: int = 300,
               **train_kwargs: object) -> "PoseToText":
        """Load the model trained on these sequences from cache_dir, else train and save it."""
        return load_or_train(cls, seqs, cls.cache_path(seqs, cache_dir, steps), steps=steps,
                             **train_kwargs)
