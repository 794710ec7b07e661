"""Text encoders: a small trainable Transformer (bundled) or a local Hugging Face BERT/RoBERTa.

The thesis uses BERT-wwm-ext / RoBERTa-base. No weights can be downloaded here, so the default
is a character-level Transformer trained from scratch; `HFTextEncoder` loads a local folder
(config + weights) when `transformers` is installed. Both map token ids (B, N) and a mask to
features (B, N, D).
"""
from __future__ import annotations

from pathlib import Path

import torch
from torch import nn

from .config import ModelConfig
from .layers import Block, positions_like, sinusoidal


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


class HFTextEncoder(nn.Module):
    """A local Hugging Face encoder (last hidden layer) projected to text_d_model.

    Its own tokenizer must be used for the ids; loading never touches the network
    (local_files_only=True).
    """

    def __init__(self, cfg: ModelConfig, path: str) -> None:
        super().__init__()
        folder = Path(path)
        if not folder.is_dir() or not (folder / "config.json").is_file():
            raise FileNotFoundError(f"{folder}: not a Hugging Face model folder (no config.json)")
        try:
            from transformers import AutoModel, AutoTokenizer  # optional dependency
        except ImportError as exc:
            raise ImportError(f"loading the text encoder {folder} needs the `transformers` "
                              "package (pip install transformers); the bundled model does "
                              "not") from exc
        self.model = AutoModel.from_pretrained(str(folder), local_files_only=True)
        self.tokenizer = AutoTokenizer.from_pretrained(str(folder), local_files_only=True)
        self.proj = nn.Linear(self.model.config.hidden_size, cfg.text_d_model)
        self.out_dim = cfg.text_d_model
        self.max_tokens = cfg.max_text_tokens

    def tokenize(self, texts: list[str]) -> tuple[torch.Tensor, torch.Tensor]:
        enc = self.tokenizer(texts, padding=True, truncation=True, max_length=self.max_tokens,
                             return_tensors="pt")
        return enc["input_ids"], enc["attention_mask"].bool()

    def forward(self, tokens: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
        out = self.model(input_ids=tokens, attention_mask=None if mask is None else mask.long())
        return self.proj(out.last_hidden_state)


def build_text_encoder(cfg: ModelConfig, vocab_size: int) -> nn.Module:
    if cfg.hf_text_encoder:
        return HFTextEncoder(cfg, cfg.hf_text_encoder)
    return TextEncoder(cfg, vocab_size)
