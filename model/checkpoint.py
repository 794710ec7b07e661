"""The generator checkpoint: one file with everything inference needs.

Contents (only tensors and primitive containers, so `torch.load(weights_only=True)` reads it
without unpickling code):
    format "signgen-generator", version, config (ModelConfig dict), train_config, state_dict
    (EMA weights), tokenizer (model.text.Tokenizer.to_dict()), normalisation stats (also in the
    weights as buffers), skeleton header (joint names, fps), trained_on summary.
The same metadata (without weights) is written as JSON into the ONNX file by
scripts/export_onnx.py, so the onnxruntime backend never needs torch.

A model with a Hugging Face text encoder (config.hf_text_encoder) records the folder (absolute
path) and a fingerprint under "hf_text_encoder"; its tokenizer entry is an HFTokenizer dict.
A frozen HF encoder's weights are NOT stored (they are the folder's, reloaded from it: a
BERT-base would add ~420 MB); a fine-tuned one's are, since the folder no longer holds them.
"""
from __future__ import annotations

import pickle
import re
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
    cfg = model.cfg
    hf: dict | None = None
    if cfg.hf_text_encoder:
        from .text_encoder import HF_PREFIX, folder_fingerprint
        hf = {"path": cfg.hf_text_encoder, "fingerprint": folder_fingerprint(cfg.hf_text_encoder),
              "weights_in_checkpoint": bool(cfg.hf_finetune)}
        if not cfg.hf_finetune:
            sd = {k: v for k, v in sd.items() if not k.startswith(HF_PREFIX)}
    payload = {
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
    if hf is not None:
        payload["hf_text_encoder"] = hf
    return payload


def save_checkpoint(path: str | Path, payload: dict) -> Path:
    import torch
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    torch.save(payload, tmp)
    tmp.replace(path)  # never leave a half-written checkpoint behind
    return path


def read_weights_only(path: str | Path, map_location: Any = "cpu") -> Any:
    """`torch.load(weights_only=True)` with errors in SignGen's words: GeneratorError naming the
    file. torch's own message for a file holding pickled objects advises re-running with
    `weights_only=False`; never pass that on (it would run whatever code the file holds)."""
    import torch
    path = Path(path)
    if not path.is_file():
        raise GeneratorError(f"{path}: checkpoint file not found")
    try:
        return torch.load(path, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError as exc:
        found = re.search(r"GLOBAL ([\w.]+)", str(exc))
        if found is None:  # not a pickle of anything: garbage or a foreign format
            raise GeneratorError(f"{path}: not a readable SignGen checkpoint (corrupt, truncated "
                                 "or not a torch file)") from None
        raise GeneratorError(
            f"{path}: refused: the file holds a pickled Python object ({found.group(1)}), not "
            "only weights. SignGen never unpickles code from a checkpoint file; use one written "
            "by scripts/train.py") from None
    except (RuntimeError, EOFError, OSError, ValueError, zipfile.BadZipFile,
            AttributeError, TypeError, KeyError) as exc:
        raise GeneratorError(f"{path}: not a readable SignGen checkpoint (corrupt, truncated or "
                             f"not a torch file): {_first_safe_line(exc)}") from None


def _first_safe_line(exc: BaseException) -> str:
    """The gist of a torch error: its first line, never torch's 'weights_only=False' advice."""
    text = str(exc).split("\n", 1)[0].strip()
    if "weights_only" in text or "Re-running" in text or "trust" in text:
        return type(exc).__name__
    return text[:160] or type(exc).__name__


def load_checkpoint(path: str | Path) -> dict:
    """Read and validate a checkpoint; any problem -> GeneratorError naming the file."""
    return validate_payload(read_weights_only(path), Path(path))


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


def model_from_payload(payload: dict, path: str | Path = "<checkpoint>",
                       hf_text_encoder: str | Path | None = None) -> Any:
    """Rebuild the SignGenerator (eval mode) from a validated payload.

    hf_text_encoder: where the HF encoder folder is now, when it moved since training
    (default: the folder the checkpoint recorded)."""
    from .config import ModelConfig
    from .generator import SignGenerator
    from .text_encoder import HF_PREFIX, HFEncoderError, folder_fingerprint
    try:
        cfg = ModelConfig.from_dict(payload["config"])
    except (ValueError, KeyError, TypeError) as exc:
        raise GeneratorError(f"{path}: checkpoint weights do not fit its config: {exc}") from exc
    if cfg.hf_text_encoder:
        if hf_text_encoder is not None:
            cfg.hf_text_encoder = str(hf_text_encoder)
        try:
            found = folder_fingerprint(cfg.hf_text_encoder)
        except HFEncoderError as exc:
            raise GeneratorError(f"{path}: its Hugging Face text encoder is unavailable: {exc}"
                                 ) from exc
        want = (payload.get("hf_text_encoder") or {}).get("fingerprint")
        if want and want != found and not cfg.hf_finetune:
            raise GeneratorError(f"{path}: the text encoder folder {cfg.hf_text_encoder} is not "
                                 "the model it was trained with (config/weights differ)")
    try:
        if cfg.hf_text_encoder:
            vocab = 0  # the HF encoder has its own embedding
        else:
            from .text import Tokenizer
            vocab = Tokenizer.from_dict(payload["tokenizer"]).vocab_size
        model = SignGenerator(cfg, vocab)
        state = payload["state_dict"]
        if cfg.hf_text_encoder and not cfg.hf_finetune:
            # frozen HF weights come from the folder, not the checkpoint
            missing, unexpected = model.load_state_dict(state, strict=False)
            missing = [k for k in missing if not k.startswith(HF_PREFIX)]
            if missing or unexpected:
                raise RuntimeError(f"missing keys {missing[:5]}, unexpected {unexpected[:5]}")
        else:
            model.load_state_dict(state, strict=True)
    except (HFEncoderError, ImportError) as exc:
        raise GeneratorError(f"{path}: cannot load its Hugging Face text encoder: {exc}") from exc
    except (ValueError, KeyError, TypeError, RuntimeError) as exc:
        raise GeneratorError(f"{path}: checkpoint weights do not fit its config: {exc}") from exc
    return model.eval()
