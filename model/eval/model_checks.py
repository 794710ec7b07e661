"""Checks that need the generator's internals (model.generator.SignGenerator and its HLC):
HSIC between the shape and motion latents, and the channel-swap check; plus timing of any
object with `generate(text, ...)`.

Channel swap (spec "HLC"): decode [z_s of A ; z_m of B]. The result should keep A's bone
geometry (its per-bone median lengths within 5 % of A's) and follow B's motion (its speed
profile correlates with B's more than with A's).
"""
from __future__ import annotations

import time
from typing import Any, Sequence

import numpy as np

from ...core import kinematics as kin
from ...core.sequence import KeypointSequence
from .metrics import hsic, pearson


def torch_model(generator: Any) -> Any:
    """The SignGenerator behind an inference Generator (or the module itself), else None."""
    for candidate in (generator, getattr(generator, "model", None), getattr(generator, "net", None),
                      getattr(generator, "module", None), getattr(generator, "_model", None)):
        if candidate is not None and hasattr(candidate, "hlc") and hasattr(candidate, "normalise"):
            return candidate
    return None


def _features(model: Any, joints: np.ndarray, frames: int) -> Any:
    import torch

    x = torch.from_numpy(np.asarray(joints[:frames], dtype=np.float32))[None]
    return model.normalise(x)


def _usable_frames(model: Any, *lengths: int) -> int:
    multiple = int(model.cfg.frame_multiple) if hasattr(model.cfg, "frame_multiple") else 1
    multiple = multiple() if callable(multiple) else multiple
    frames = (min(lengths) // multiple) * multiple
    if frames <= 0:
        raise ValueError(f"sequences too short for the model (need >= {multiple} frames)")
    return frames


def latent_hsic(model: Any, seqs: Sequence[KeypointSequence]) -> float:
    """HSIC(Z_s, Z_m) over the encoder outputs (before quantisation) of real sequences."""
    import torch

    zs, zm = [], []
    model.eval()
    with torch.no_grad():
        for s in seqs:
            frames = _usable_frames(model, s.num_frames)
            shape, motion = model.hlc.encode(_features(model, s.joints, frames))
            zs.append(shape.pre_quant[0].numpy())
            zm.append(motion.pre_quant[0].numpy())
    return hsic(np.concatenate(zs), np.concatenate(zm))


def channel_swap(model: Any, a: KeypointSequence, b: KeypointSequence,
                 bone_tolerance: float = 0.05) -> dict[str, float]:
    """Decode A's shape code with B's motion code and measure whose geometry and motion the
    result has."""
    import torch

    model.eval()
    frames = _usable_frames(model, a.num_frames, b.num_frames)
    with torch.no_grad():
        shape_a, _ = model.hlc.encode(_features(model, a.joints, frames))
        _, motion_b = model.hlc.encode(_features(model, b.joints, frames))
        out = model.hlc.decode(shape_a.latent, motion_b.latent, None)
        joints = model.denormalise(out)[0].numpy().astype(np.float64)
    ref_a = kin.reference_bone_lengths(a.joints[:frames])
    ref_b = kin.reference_bone_lengths(b.joints[:frames])
    ref_out = kin.reference_bone_lengths(joints)
    err_a = np.abs(ref_out / ref_a - 1.0)
    err_b = np.abs(ref_out / ref_b - 1.0)
    speed_out = kin.speed(joints)
    return {"bones_within_tol_of_A": float(np.mean(err_a <= bone_tolerance)),
            "bones_within_tol_of_B": float(np.mean(err_b <= bone_tolerance)),
            "median_bone_error_vs_A": float(np.median(err_a)),
            "median_bone_error_vs_B": float(np.median(err_b)),
            "speed_corr_with_B": pearson(speed_out, kin.speed(b.joints[:frames])),
            "speed_corr_with_A": pearson(speed_out, kin.speed(a.joints[:frames])),
            "frames": float(frames)}


def channel_swap_summary(model: Any, seqs: Sequence[KeypointSequence], pairs: int = 8
                         ) -> dict[str, float]:
    """Mean of `channel_swap` over consecutive pairs of sequences (A = i, B = i + 1)."""
    results = [channel_swap(model, seqs[i], seqs[(i + 1) % len(seqs)])
               for i in range(min(pairs, len(seqs)))]
    return {k: float(np.mean([r[k] for r in results])) for k in results[0]} if results else {}


def time_generation(generator: Any, texts: Sequence[str], languages: Sequence[str],
                    warmup: int = 1) -> tuple[list[KeypointSequence], dict[str, float]]:
    """Generate every text once; fps = frames produced per second of generation, latency =
    mean time from text to the first frame (the whole call for one-shot generators; a
    generator with `first_frame_latency(text, language)` reports its own, e.g. autoregressive)."""
    for text, lang in list(zip(texts, languages))[:warmup]:
        generator.generate(text, language=lang, seed=0)
    outputs, seconds = [], []
    for text, lang in zip(texts, languages):
        start = time.perf_counter()
        outputs.append(generator.generate(text, language=lang, seed=0))
        seconds.append(time.perf_counter() - start)
    frames = sum(s.num_frames for s in outputs)
    if hasattr(generator, "first_frame_latency"):
        latency = float(np.mean([generator.first_frame_latency(t, lang)
                                 for t, lang in zip(texts, languages)]))
    else:
        latency = float(np.mean(seconds))
    return outputs, {"fps": frames / max(sum(seconds), 1e-9), "latency_ms": 1000.0 * latency}
