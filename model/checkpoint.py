"""The generator checkpoint: one file with everything inference needs.

Contents (only tensors and primitive containers, so `torch.load(weights_only=True)` reads it
without unpickling code):
    format "signgen-generator", version, config (ModelConfig dict), train_config, state_dict
    (EMA weights), tokenizer (model.text.Tokenizer.to_dict()), normalisation stats (also in the
    weights as buffers), skeleton header (joint names, fps), trained_on summary.
The same metadata (without weights) is written as JSON into the ONNX file by
scripts/export_onnx.py, so the onnxruntime backend never needs torch.
"""
from __future__ import annotations

import zipfile
from pathlib import Path
from typing import Any

from ..core.skeleton import FPS, JOINT_NAMES
from .errors import GeneratorError

FORMAT = "signgen-generator"
VERSION = 1


def skeleton_header() -> dict[str, Any]:
    return {"joint_names": list(JOINT_NAMES), "fps": float(FPS), "frame": "canonical"}


def build_payload(model: Any, tokenizer_dict: dict, *, train_config: dict | None = None,
                  trained_on: dict | None = None, state_dict: dict | None = None) -> dict:
    """Everything `save_checkpoint` writes; `state_dict` defaults to the model's own."""
    sd = state_dict if state_dict is not None else model.state_dict()
    return {
        "format": FORMAT,
        "version": VERSION,
        "config": model.cfg.to_dict(),
        "train_config": dict(train_config or {}),
        "state_dict": {k: v.detach().cpu().contiguous() for k, v in sd.items()},
        "tokenizer": tokenizer_dict,
        "normalisation": {"feat_mean": [float(x) for x in sd["feat_mean"].flatten()],
                          "feat_std": [float(x) for x in sd["feat_std"].flatten()],
                          "v_bar": float(sd["v_bar"])},
        "skeleton": skeleton_header(),
        "trained_on": dict(trained_on or {}),
    }


def save_checkpoint(path: str | Path, payload: dict) -> Path:
    import torch
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    torch.save(payload, tmp)
    tmp.replace(path)  # never leave a half-written checkpoint behind
    return path


def load_checkpoint(path: str | Path) -> dict:
    """Read and validate a checkpoint; any problem -> GeneratorError naming the file."""
    import torch
    path = Path(path)
    if not path.is_file():
        raise GeneratorError(f"{path}: checkpoint file not found")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except (RuntimeError, EOFError, OSError, ValueError, zipfile.BadZipFile,
            __import__("pickle").UnpicklingError) as exc:
        raise GeneratorError(f"{path}: not a readable SignGen checkpoint "
                             f"(corrupt, truncated or not a torch file): {exc}") from exc
    return validate_payload(payload, path)


def validate_payload(payload: Any, path: str | Path = "<checkpoint>") -> dict:
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise GeneratorError(f"{path}: not a SignGen generator checkpoint "
                             f"(missing format {FORMAT!r})")
    if payload.get("version") != VERSION:
        raise GeneratorError(f"{path}: checkpoint version {payload.get('version')!r} is not "
                             f"supported (this code reads version {VERSION})")
    for key in ("config", "state_dict", "tokenizer", "skeleton"):
        if key not in payload:
            raise GeneratorError(f"{path}: checkpoint has no {key!r} entry")
    names = payload["skeleton"].get("joint_names")
    if list(names or []) != list(JOINT_NAMES):
        raise GeneratorError(f"{path}: checkpoint skeleton does not match the 50-joint primal "
                             "skeleton of this version")
    return payload


def model_from_payload(payload: dict, path: str | Path = "<checkpoint>") -> Any:
    """Rebuild the SignGenerator (eval mode) from a validated payload."""
    from .config import ModelConfig
    from .generator import SignGenerator
    try:
        cfg = ModelConfig.from_dict(payload["config"])
        from .text import Tokenizer
        vocab = Tokenizer.from_dict(payload["tokenizer"]).vocab_size
        model = SignGenerator(cfg, vocab)
        model.load_state_dict(payload["state_dict"], strict=True)
    except (ValueError, KeyError, TypeError, RuntimeError) as exc:
        raise GeneratorError(f"{path}: checkpoint weights do not fit its config: {exc}") from exc
    return model.eval()
