"""Text encoders: a small trainable Transformer (bundled) or a local Hugging Face BERT/RoBERTa.

The thesis uses BERT-wwm-ext / RoBERTa-base (last hidden layer, 768-d, at most 128 tokens).
No weights can be downloaded here, so the default is a character-level Transformer trained
from scratch; `HFTextEncoder` loads a local folder (config + weights + tokenizer files) when
`transformers` is installed, never touching the network (local_files_only=True). Both map
token ids (B, N) and a mask to features (B, N, D). With an HF encoder its own tokenizer makes
the ids: `HFTokenizer` gives it the interface of `model.text.Tokenizer` (encode / oov /
vocab_size / to_dict), and `tokenizer_from_dict` rebuilds either kind from a checkpoint.
"""
from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

import torch
from torch import nn

from .config import ModelConfig
from .layers import Block, positions_like, sinusoidal
from .text import Tokenizer, normalize_text

HF_TOKENIZER_FORMAT = "signgen-hf-tokenizer"
HF_PREFIX = "text_encoder.model."   # state_dict keys of the HF weights inside SignGenerator


class HFEncoderError(OSError):
    """A Hugging Face text encoder folder is missing, unreadable or not a model."""


class HFFolderNotFound(HFEncoderError, FileNotFoundError):
    """The folder itself does not exist."""


class TextEncoder(nn.Module):
    def __init__(self, cfg: ModelConfig, vocab_size: int) -> None:
        super().__init__()
        self.cfg = cfg
        self.embed = nn.Embedding(vocab_size, cfg.text_d_model)
        self.layers = nn.ModuleList(Block(cfg.text_d_model, cfg.text_heads, cfg.text_ffn,
                                          cfg.dropout) for _ in range(cfg.text_layers))
        self.norm = nn.LayerNorm(cfg.text_d_model)
        self.out_dim = cfg.text_d_model

    def forward(self, tokens: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
        h = self.embed(tokens)
        h = h + sinusoidal(positions_like(h), self.cfg.text_d_model)
        for layer in self.layers:
            h = layer(h, mask)
        return self.norm(h)


def _transformers() -> Any:
    try:
        import transformers  # optional dependency: only HF-encoder models need it
    except ImportError as exc:
        raise ImportError("a Hugging Face text encoder needs the `transformers` package "
                          "(pip install transformers); the bundled model does not") from exc
    return transformers


def check_hf_folder(path: str | Path) -> Path:
    """The folder as an absolute Path, or HFEncoderError saying what is missing."""
    folder = Path(path).expanduser()
    if not folder.is_dir():
        raise HFFolderNotFound(f"{folder}: not a Hugging Face model folder (folder not found)")
    if not (folder / "config.json").is_file():
        raise HFEncoderError(f"{folder}: not a Hugging Face model folder (no config.json)")
    return folder.resolve()


def load_hf_model(path: str | Path) -> Any:
    folder = check_hf_folder(path)
    tf = _transformers()
    try:
        return tf.AutoModel.from_pretrained(str(folder), local_files_only=True)
    except (OSError, ValueError, KeyError) as exc:
        raise HFEncoderError(f"{folder}: cannot load a Hugging Face model from it "
                             f"(weights or config unreadable): {exc}") from exc


def load_hf_tokenizer(path: str | Path) -> Any:
    folder = check_hf_folder(path)
    tf = _transformers()
    try:
        tok = tf.AutoTokenizer.from_pretrained(str(folder), local_files_only=True)
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise HFEncoderError(f"{folder}: cannot load its tokenizer (vocab.txt / "
                             f"tokenizer.json missing or unreadable): {exc}") from exc
    if isinstance(tok, bool) or not callable(tok):
        raise HFEncoderError(f"{folder}: no tokenizer files (vocab.txt / tokenizer.json)")
    return tok


def folder_fingerprint(path: str | Path) -> str:
    """sha256 of config.json plus the names and sizes of the weight files: cheap (no read of
    the weights) but catches a folder swapped for another model after training."""
    folder = check_hf_folder(path)
    h = hashlib.sha256((folder / "config.json").read_bytes())
    for f in sorted(folder.iterdir()):
        if f.suffix in (".safetensors", ".bin", ".pt", ".h5", ".msgpack"):
            h.update(f"{f.name}:{f.stat().st_size}".encode())
    return h.hexdigest()


class HFTokenizer:
    """A Hugging Face tokenizer behind the interface of `model.text.Tokenizer`.

    Text is normalised like the own tokenizer's (numbers spelled out, NFKC) before the HF
    tokenizer sees it; ids are truncated to `max_tokens` ([CLS] ... [SEP] included)."""

    def __init__(self, path: str | Path, max_tokens: int = 128, language: str = "auto") -> None:
        self.path = check_hf_folder(path)
        self.hf = load_hf_tokenizer(self.path)
        self.max_tokens = int(max_tokens)
        self.language = language
        self.unk_id = self.hf.unk_token_id

    @property
    def vocab_size(self) -> int:
        return len(self.hf)

    def __len__(self) -> int:
        return len(self.hf)

    def encode(self, text: str, gloss: str | None = None, *, language: str | None = None,
               add_special: bool = True) -> list[int]:
        if not isinstance(text, str):
            raise TypeError(f"HFTokenizer expects str, got {type(text).__name__}")
        norm = normalize_text(text, language or self.language)
        return list(self.hf(norm, add_special_tokens=add_special, truncation=True,
                            max_length=self.max_tokens)["input_ids"])

    def oov(self, text: str, gloss: str | None = None, *, language: str | None = None
            ) -> list[str]:
        """Characters the HF vocabulary cannot represent (they become its unk token)."""
        if self.unk_id is None:
            return []
        norm = normalize_text(text, language or self.language)
        out: list[str] = []
        for ch in dict.fromkeys(c for c in norm if not c.isspace()):
            if self.unk_id in self.hf(ch, add_special_tokens=False)["input_ids"]:
                out.append(ch)
        return out

    def to_dict(self) -> dict:
        return {"format": HF_TOKENIZER_FORMAT, "version": 1, "path": str(self.path),
                "max_tokens": self.max_tokens, "language": self.language,
                "vocab_size": self.vocab_size}


def tokenizer_from_dict(data: dict, path_override: str | Path | None = None
                        ) -> Tokenizer | HFTokenizer:
    """Either tokenizer from its to_dict(); an HF one re-reads its folder (or path_override)."""
    if isinstance(data, dict) and data.get("format") == HF_TOKENIZER_FORMAT:
        return HFTokenizer(path_override or data["path"], int(data.get("max_tokens", 128)),
                           str(data.get("language", "auto")))
    return Tokenizer.from_dict(data)


class HFTextEncoder(nn.Module):
    """A local Hugging Face encoder (last hidden layer) projected to text_d_model.

    Frozen unless cfg.hf_finetune: then its weights get no gradient and it stays in eval
    mode (no dropout) while the rest trains."""

    def __init__(self, cfg: ModelConfig, path: str) -> None:
        super().__init__()
        self.folder = check_hf_folder(path)
        self.model = load_hf_model(self.folder)
        self.finetune = bool(cfg.hf_finetune)
        self.proj = nn.Linear(self.model.config.hidden_size, cfg.text_d_model)
        self.out_dim = cfg.text_d_model
        self.max_tokens = cfg.max_text_tokens
        self.freeze()

    def freeze(self) -> None:
        """(Re)apply the frozen state; the trainer's stage switch calls it after its own."""
        if not self.finetune:
            for p in self.model.parameters():
                p.requires_grad_(False)
            self.model.eval()

    def train(self, mode: bool = True) -> "HFTextEncoder":
        super().train(mode)
        if not self.finetune:
            self.model.eval()
        return self

    def forward(self, tokens: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
        attn = None if mask is None else mask.long()
        if self.finetune:
            out = self.model(input_ids=tokens, attention_mask=attn)
        else:
            with torch.no_grad():
                out = self.model(input_ids=tokens, attention_mask=attn)
        return self.proj(out.last_hidden_state)


def build_text_encoder(cfg: ModelConfig, vocab_size: int) -> nn.Module:
    if cfg.hf_text_encoder:
        return HFTextEncoder(cfg, cfg.hf_text_encoder)
    return TextEncoder(cfg, vocab_size)
