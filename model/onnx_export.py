"""Export a checkpoint to ONNX (legacy TorchScript exporter, opset 17, dynamic time axes).

The graph is `generator.ExportWrapper`: inputs tokens (1, N) int64, noise (1, S, 4, Kmax)
float32 (uniform; its axis 1 sets the number of code steps S), temperature (1,), speed (1,);
outputs features (1, S*down, 150), log_length (1,), dphi (1, S*down). The checkpoint's
metadata (config, tokenizer, normalisation, skeleton, trained_on) is stored as JSON in the
model's metadata_props under `signgen_meta`, so onnxruntime inference needs no torch.
"""
from __future__ import annotations

import hashlib
import json
from pathlib import Path

import torch

from .checkpoint import load_checkpoint, model_from_payload
from .generator import ExportWrapper
from .inference import META_KEY

OPSET = 17


def export_onnx(checkpoint: str | Path, out: str | Path | None = None) -> Path:
    checkpoint = Path(checkpoint)
    out = Path(out) if out is not None else checkpoint.with_suffix(".onnx")
    payload = load_checkpoint(checkpoint)
    model = model_from_payload(payload, checkpoint)
    wrapper = ExportWrapper(model).eval()
    tokens = torch.randint(5, 20, (1, 11))
    noise = torch.rand(1, 6, 4, model.k_max)
    args = (tokens, noise, torch.tensor([0.3]), torch.tensor([1.0]))
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".onnx.tmp")
    with torch.no_grad():
        torch.onnx.export(
            wrapper, args, str(tmp), dynamo=False, opset_version=OPSET,
            input_names=["tokens", "noise", "temperature", "speed"],
            output_names=["features", "log_length", "dphi"],
            dynamic_axes={"tokens": {1: "tokens"}, "noise": {1: "steps"},
                          "features": {1: "frames"}, "dphi": {1: "frames"}})
    import onnx
    proto = onnx.load(str(tmp))
    meta = {k: v for k, v in payload.items() if k != "state_dict"}
    meta["checkpoint_sha256"] = hashlib.sha256(checkpoint.read_bytes()).hexdigest()
    entry = proto.metadata_props.add()
    entry.key, entry.value = META_KEY, json.dumps(meta)
    onnx.checker.check_model(proto)
    onnx.save(proto, str(tmp))
    tmp.replace(out)
    return out
