"""`Generator`: text -> KeypointSequence, through onnxruntime (default) or torch (reference).

    gen = Generator.load(path=None, backend="auto")   # None = model/assets/bundled.pt (+ .onnx)
    seq = gen.generate("guten morgen", language="de", seed=0, speed=1.0)

The onnx backend reads only the .onnx file (weights + the checkpoint's metadata as JSON in its
metadata_props) and needs no torch. Text is normalised (model.text), split into phrases at
punctuation, each phrase generated on its own (length predicted, then codes, then frames) and
the phrases joined with a short cross-fade so the motion stays continuous. Output joints are
in the canonical frame: neck at the origin, shoulder width 1, 25 fps.

A checkpoint trained with a Hugging Face text encoder (scripts/train.py --hf-text-encoder)
runs on the torch backend only (it needs `transformers` and the encoder folder, which
`Generator.load(..., text_encoder_dir=...)` can point elsewhere when it moved); 'auto' picks
torch for it and 'onnx' refuses it with a GeneratorError.
"""
from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from ..core.cleaning import smooth
from ..core.rest_pose import ease_to_rest
from ..core.sequence import KeypointSequence
from ..core.skeleton import L_SHOULDER, NECK, NUM_JOINTS, R_SHOULDER
from ..core.torso import keep_hands_out
from .errors import GeneratorError
from .representation import from_offsets
from .postprocess import kinematic_cleanup
from .text import Tokenizer, normalize_text, split_phrases

ASSETS = Path(__file__).resolve().parent / "assets"
BUNDLED = ASSETS / "bundled.pt"
META_KEY = "signgen_meta"
MIN_FRAMES, MAX_FRAMES = 8, 25 * 20   # per phrase
CROSSFADE = 6                          # frames blended between consecutive phrases
SMOOTHING_WINDOW = 5                   # Savitzky-Golay window of the clean-up (spec: 5)


class _Backend(Protocol):
    name: str
    meta: dict

    def run(self, tokens: np.ndarray, noise: np.ndarray, temperature: float, speed: float
            ) -> tuple[np.ndarray, float, np.ndarray]: ...


def _check_torch_file(pt: Path) -> None:
    """Cheap (no torch) check that `pt` can be a torch checkpoint: it exists and is a zip."""
    import zipfile
    if not pt.is_file():
        raise GeneratorError(f"{pt}: checkpoint file not found")
    if not zipfile.is_zipfile(pt):
        raise GeneratorError(f"{pt}: not a readable SignGen checkpoint (corrupt, truncated or "
                             "not a torch file)")


class OnnxBackend:
    name = "onnx"

    def __init__(self, path: Path) -> None:
        try:
            import onnxruntime as ort
        except ImportError as exc:
            raise GeneratorError("the onnx backend needs the `onnxruntime` package") from exc
        if not path.is_file():
            raise GeneratorError(f"{path}: ONNX model not found (run scripts/export_onnx.py)")
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = 2
        opts.log_severity_level = 3
        try:
            self.session = ort.InferenceSession(str(path), opts,
                                                providers=["CPUExecutionProvider"])
            raw = self.session.get_modelmeta().custom_metadata_map.get(META_KEY)
        except Exception as exc:  # onnxruntime raises its own exception types
            raise GeneratorError(f"{path}: not a readable ONNX model: {exc}") from exc
        if not raw:
            raise GeneratorError(f"{path}: ONNX model has no SignGen metadata ({META_KEY!r}); "
                                 "export it with scripts/export_onnx.py")
        try:
            self.meta = json.loads(raw)
        except json.JSONDecodeError as exc:
            raise GeneratorError(f"{path}: SignGen metadata is not valid JSON: {exc}") from exc
        self.path = path
        # inputs a graph does not use are dropped by the exporter (speed without RTP)
        self.inputs = {i.name for i in self.session.get_inputs()}

    def run(self, tokens: np.ndarray, noise: np.ndarray, temperature: float, speed: float
            ) -> tuple[np.ndarray, float, np.ndarray]:
        feeds = {"tokens": tokens.astype(np.int64), "noise": noise.astype(np.float32),
                 "temperature": np.array([temperature], dtype=np.float32),
                 "speed": np.array([speed], dtype=np.float32)}
        feats, log_len, dphi = self.session.run(
            None, {k: v for k, v in feeds.items() if k in self.inputs})
        return feats[0], float(log_len[0]), dphi[0]


class TorchBackend:
    name = "torch"

    def __init__(self, path: Path, text_encoder_dir: str | Path | None = None) -> None:
        try:
            import torch
        except ImportError as exc:
            raise GeneratorError("the torch backend needs PyTorch") from exc
        from .checkpoint import load_checkpoint, model_from_payload
        payload = load_checkpoint(path)
        self.model = model_from_payload(payload, path, hf_text_encoder=text_encoder_dir)
        self.meta = {k: v for k, v in payload.items() if k != "state_dict"}
        if self.model.cfg.hf_text_encoder:  # the folder actually used (text_encoder_dir)
            self.meta["tokenizer"] = dict(self.meta["tokenizer"],
                                          path=self.model.cfg.hf_text_encoder)
        self.path = path
        self._torch = torch

    def run(self, tokens: np.ndarray, noise: np.ndarray, temperature: float, speed: float
            ) -> tuple[np.ndarray, float, np.ndarray]:
        torch = self._torch
        with torch.no_grad():
            feats, log_len, dphi = self.model.generate(
                torch.from_numpy(tokens.astype(np.int64)), torch.from_numpy(noise.astype(np.float32)),
                torch.tensor([temperature]), torch.tensor([speed]))
        return feats[0].numpy(), float(log_len[0]), dphi[0].numpy()


class Generator:
    def __init__(self, backend: _Backend, checkpoint: Path) -> None:
        self.backend = backend
        self.checkpoint = checkpoint
        meta = backend.meta
        if (meta.get("config") or {}).get("hf_text_encoder") and backend.name != "torch":
            raise GeneratorError(f"{checkpoint}: this model uses a Hugging Face text encoder "
                                 "and runs on the torch backend only (backend='torch')")
        try:
            self.tokenizer = _tokenizer_from_dict(meta["tokenizer"])
            cfg = meta["config"]
            norm = meta["normalisation"]
            self.mean = np.asarray(norm["feat_mean"], dtype=np.float32)
            self.std = np.asarray(norm["feat_std"], dtype=np.float32)
            self.down = int(cfg["down"])
            self.multiple = self.down * (2 if cfg["use_hierarchy"] else 1)
            self.k_max = max(int(cfg["k_btm"]), int(cfg["k_top"]) if cfg["use_hierarchy"] else 0)
            self.temperature = float(cfg.get("sample_temperature", 0.0))
            self.max_tokens = int(cfg.get("max_text_tokens", 128))
            self.config_name = str(cfg.get("name", "?"))
            self.parent_relative = bool(cfg.get("parent_relative", False))
        except (ImportError, OSError) as exc:
            raise GeneratorError(f"{checkpoint}: cannot load its text tokenizer: {exc}") from exc
        except (KeyError, TypeError, ValueError) as exc:
            raise GeneratorError(f"{checkpoint}: incomplete SignGen metadata: {exc}") from exc
        if self.mean.shape != (NUM_JOINTS * 3,) or self.std.shape != (NUM_JOINTS * 3,):
            raise GeneratorError(f"{checkpoint}: normalisation statistics have the wrong size")

    @classmethod
    def load(cls, path: str | Path | None = None, backend: str = "auto",
             text_encoder_dir: str | Path | None = None) -> "Generator":
        """path: a .pt checkpoint or its .onnx export (None = the bundled model);
        backend: 'auto' (onnx when onnxruntime and the .onnx exist, else torch), 'onnx', 'torch';
        text_encoder_dir: the Hugging Face encoder folder of an HF-encoder checkpoint, when it
        is no longer where training recorded it (torch backend only)."""
        if backend not in ("auto", "onnx", "torch"):
            raise GeneratorError(f"unknown backend {backend!r}; use 'auto', 'onnx' or 'torch'")
        chosen_pt = path is not None and Path(path).suffix.lower() == ".pt"
        path = Path(path) if path is not None else BUNDLED
        pt = path.with_suffix(".pt")
        onnx = path.with_suffix(".onnx")
        if backend == "auto":
            try:
                import onnxruntime  # noqa: F401
                has_ort = True
            except ImportError:
                has_ort = False
            if chosen_pt:
                # The user chose the .pt: an .onnx beside it stands in only for a sound .pt it
                # was exported from (not older than it), and any error names the .pt.
                _check_torch_file(pt)
                use_onnx = has_ort and onnx.is_file() and \
                    onnx.stat().st_mtime >= pt.stat().st_mtime
                if use_onnx:
                    try:
                        ort_backend = OnnxBackend(onnx)
                    except GeneratorError:
                        use_onnx = False  # a broken export: the chosen .pt still works
                if use_onnx and not (ort_backend.meta.get("config") or {}).get("hf_text_encoder"):
                    return cls(ort_backend, onnx)
                return cls(TorchBackend(pt, text_encoder_dir), pt)
            backend = "onnx" if (has_ort and onnx.is_file()) else "torch"
            if backend == "onnx":
                ort_backend = OnnxBackend(onnx)
                if not (ort_backend.meta.get("config") or {}).get("hf_text_encoder"):
                    return cls(ort_backend, onnx)
                backend = "torch"  # an HF-encoder model runs on torch only
        if backend == "onnx":
            if not onnx.is_file() and pt.is_file() and _uses_hf_encoder(pt):
                raise GeneratorError(f"{pt}: this model uses a Hugging Face text encoder, "
                                     "which is not exported to ONNX; use backend='torch'")
            return cls(OnnxBackend(onnx), onnx)
        if path.suffix == ".onnx" and not pt.is_file():
            raise GeneratorError(f"{pt}: the torch backend needs the .pt checkpoint")
        return cls(TorchBackend(pt, text_encoder_dir), pt)

    @property
    def model(self) -> Any:
        """The torch SignGenerator behind the torch backend (None for onnx), for evaluation."""
        return getattr(self.backend, "model", None)

    @property
    def info(self) -> dict[str, Any]:
        meta = self.backend.meta
        return {"backend": self.backend.name, "checkpoint": str(self.checkpoint),
                "config": self.config_name, "vocabulary_size": self.tokenizer.vocab_size,
                "trained_on": meta.get("trained_on", {}),
                "format_version": meta.get("version")}

    # --- text ----------------------------------------------------------------------------
    def phrases(self, text: str, language: str) -> list[str]:
        """Normalised phrases, each short enough for the text encoder."""
        norm = normalize_text(text, language)
        limit = self.max_tokens - 2
        out: list[str] = []
        for phrase in split_phrases(norm):
            while len(phrase) > limit:  # split over-long phrases at the last space that fits
                cut = phrase.rfind(" ", 0, limit)
                cut = cut if cut > 0 else limit
                out.append(phrase[:cut].strip())
                phrase = phrase[cut:].strip()
            if phrase:
                out.append(phrase)
        return out

    # --- generation ----------------------------------------------------------------------
    def _phrase(self, phrase: str, language: str, seed: int, index: int, speed: float
                ) -> tuple[np.ndarray, np.ndarray]:
        tokens = np.asarray([self.tokenizer.encode(phrase, language=language)], dtype=np.int64)
        rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, index])
        probe_steps = self.multiple // self.down
        _, log_len, _ = self.backend.run(tokens, np.full((1, probe_steps, 4, self.k_max), 0.5,
                                                         np.float32), 0.0, speed)
        frames = int(np.clip(round(math.exp(min(log_len, 10.0)) / speed), MIN_FRAMES, MAX_FRAMES))
        steps = int(math.ceil(frames / self.multiple)) * probe_steps
        noise = rng.random((1, steps, 4, self.k_max), dtype=np.float32)
        feats, _, dphi = self.backend.run(tokens, noise, self.temperature, speed)
        return feats[:frames], dphi[:frames]

    def to_canonical(self, feats: np.ndarray) -> np.ndarray:
        """Denormalise (T, 150) features to joints: neck at origin, shoulder width 1."""
        joints = (feats * self.std + self.mean).reshape(-1, NUM_JOINTS, 3)
        if self.parent_relative:
            joints = from_offsets(joints)
        return canonical_scale(joints)

    def generate(self, text: str, *, language: str = "de", seed: int = 0, speed: float = 1.0,
                 cleanup: bool = True, rest: bool = True) -> KeypointSequence:
        """cleanup: Savitzky-Golay smoothing (window 5, as the training data was smoothed),
        then project onto constant bone lengths and the elbow/finger angle limits, and swing
        arms whose hands enter the torso forward (model.postprocess); False returns the
        network's raw joints.
        rest: start and end in the neutral rest pose (hands lowered, fingers relaxed), eased
        in and out no faster than the take's own 99th-percentile speed (core.rest_pose);
        meta["rest_frames"] = [lead, tail] frames added. False: the network's frames only
        (the planner joins generated phrases to its other signs itself)."""
        if not isinstance(text, str):
            raise GeneratorError(f"text must be a string, got {type(text).__name__}")
        if not text.strip():
            raise GeneratorError("empty text: type a sentence to sign")
        if not (isinstance(speed, (int, float)) and 0.25 <= float(speed) <= 4.0):
            raise GeneratorError(f"speed must be between 0.25 and 4, got {speed!r}")
        t0 = time.perf_counter()
        phrases = self.phrases(text, language)
        if not phrases:
            raise GeneratorError(f"nothing to sign in {text!r} (only punctuation or spaces)")
        parts, dphis, oov = [], [], []
        for i, phrase in enumerate(phrases):
            feats, dphi = self._phrase(phrase, language, seed, i, float(speed))
            parts.append(self.to_canonical(feats))
            dphis.append(dphi)
            oov += [c for c in self.tokenizer.oov(phrase, language=language) if c not in oov]
        joints, bounds = join_phrases(parts, CROSSFADE)
        if cleanup:
            smoothed = smooth(KeypointSequence(joints), window=SMOOTHING_WINDOW).joints
            joints = keep_hands_out(canonical_scale(kinematic_cleanup(smoothed))).astype(np.float32)
        dphi_all = np.concatenate(dphis)[: joints.shape[0]]
        lead = tail = 0
        if rest:
            # re-scaled after: the eased frames move the take's median shoulder width a little
            joints, ends = ease_to_rest(joints)
            joints = canonical_scale(joints)
            lead, tail = ends.lead, ends.tail
            bounds = [(a + lead, b + lead) for a, b in bounds]
            dphi_all = np.concatenate([np.zeros(lead), dphi_all, np.zeros(tail)])
        meta = {"source": "signgen-generator", "format": "generated", "generator": self.info,
                "phrases": phrases, "phrase_bounds": bounds, "oov": oov,
                "unknown_characters": len(oov), "seed": int(seed), "speed": float(speed),
                "language": language, "backend": self.backend.name,
                "kinematic_cleanup": bool(cleanup), "rest_frames": [lead, tail],
                "phase_speed": dphi_all.round(4).tolist(),
                "generation_ms": round((time.perf_counter() - t0) * 1000.0, 2)}
        return KeypointSequence(joints, fps=25.0, text=text, meta=meta)


def _tokenizer_from_dict(data: dict) -> Any:
    """The own Tokenizer, or (torch backend only) a Hugging Face one from its folder."""
    if isinstance(data, dict) and data.get("format") == "signgen-hf-tokenizer":
        from .text_encoder import tokenizer_from_dict  # HFEncoderError is an OSError
        return tokenizer_from_dict(data)
    return Tokenizer.from_dict(data)


def _uses_hf_encoder(pt: Path) -> bool:
    """Whether a .pt checkpoint was trained with a Hugging Face text encoder (reads it)."""
    from .checkpoint import load_checkpoint
    try:
        return bool(load_checkpoint(pt)["config"].get("hf_text_encoder"))
    except (GeneratorError, ImportError, AttributeError):
        return False


def canonical_scale(joints: np.ndarray) -> np.ndarray:
    """Neck at the origin in every frame, median shoulder width 1."""
    joints = joints - joints[:, NECK:NECK + 1]
    width = float(np.median(np.linalg.norm(joints[:, L_SHOULDER] - joints[:, R_SHOULDER],
                                           axis=-1)))
    return (joints / max(width, 1e-6)).astype(np.float32)


def join_phrases(parts: list[np.ndarray], fade: int = CROSSFADE
                 ) -> tuple[np.ndarray, list[tuple[int, int]]]:
    """Concatenate (T_i, 50, 3) phrases; consecutive phrases overlap by `fade` frames blended
    linearly (smoothstep weights), so position and velocity stay continuous at the joins.
    Returns the joints and each phrase's (start, end) frame range in the result."""
    out = parts[0]
    bounds = [(0, parts[0].shape[0])]
    for nxt in parts[1:]:
        k = min(fade, out.shape[0] // 2, nxt.shape[0] // 2)
        if k < 1:
            start = out.shape[0]
            out = np.concatenate([out, nxt])
        else:
            x = (np.arange(k, dtype=np.float32) + 1) / (k + 1)
            w = (x * x * (3 - 2 * x))[:, None, None]
            blend = (1 - w) * out[-k:] + w * nxt[:k]
            start = out.shape[0] - k
            out = np.concatenate([out[:-k], blend, nxt[k:]])
        bounds.append((start, start + nxt.shape[0]))
    return out.astype(np.float32), bounds


__all__ = ["Generator", "GeneratorError", "join_phrases", "BUNDLED"]
