"""Keypoints for a take: generated from a sentence (planner + generator), read from a file,
and the clip kept on the scene so later steps (Retarget & Bake, Export) can use it."""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import bpy
import numpy as np

from ..core.io import load_keypoints
from ..core.io.mediapipe_json import looks_like_landmark_json
from ..core.sequence import KeypointError, KeypointSequence
from ..model.inference import Generator, GeneratorError
from ..planner import planner
from .errors import SignGenError

_GENERATORS: dict[tuple[str, str], Any] = {}


def get_generator(checkpoint: str = "", backend: str = "auto") -> Any:
    """The generator for a checkpoint/backend, loaded once per session."""
    key = (checkpoint or "", backend or "auto")
    if key in _GENERATORS:
        return _GENERATORS[key]
    if checkpoint and not os.path.isfile(checkpoint):
        raise SignGenError(f"Checkpoint not found: {checkpoint} (fix the path in the add-on "
                           "preferences, or clear it to use the bundled model)")
    try:
        _GENERATORS[key] = Generator.load(path=checkpoint or None, backend=backend or "auto")
    except GeneratorError as exc:
        raise SignGenError(f"Cannot load the generator: {exc}") from exc
    except FileNotFoundError as exc:
        raise SignGenError(f"Checkpoint not found: {checkpoint or exc}") from exc
    except Exception as exc:  # noqa: BLE001 - corrupt files raise anything; say which file
        raise SignGenError(f"Checkpoint {checkpoint or '(bundled)'} is unusable: "
                           f"{type(exc).__name__}: {exc}") from exc
    return _GENERATORS[key]


def clear_generators() -> None:
    """Drop the loaded generators (they hold model weights), e.g. when the add-on goes."""
    _GENERATORS.clear()


def generate_keypoints(text: str, *, sign_language: str = "gsg", seed: int = 0,
                       speed: float = 1.0, checkpoint: str = "", backend: str = "auto",
                       lexicon_dirs: tuple[str, ...] = (), spoken_language: str = "auto"
                       ) -> tuple[KeypointSequence, list[tuple[str, str]]]:
    """Keypoints for `text` by the lexicon planner (lexicon signs, fingerspelling, generated
    phrases). `spoken_language` is the language the text is written in ('auto': the sign
    language's). Returns the sequence and the planner's (word, kind) list."""
    from . import warmup
    warmup.wait()  # the model and lexicons the warm-up thread is loading: not twice
    text = (text or "").strip()
    if not text:
        raise SignGenError("The sentence is empty: type a sentence (or pick a Text datablock "
                           "that holds one)")
    if checkpoint:
        generator = get_generator(checkpoint, backend)  # the user named one: it must load
    else:
        # The planner signs lexicon words and fingerspelling without the neural generator and
        # loads the bundled one itself when a phrase needs it; its error then says why, once.
        try:
            generator = get_generator("", backend)
        except SignGenError:
            generator = None
    try:
        planned = planner.plan_and_generate(
            text, sign_language=sign_language, generator=generator,
            lexicon_dirs=list(lexicon_dirs) or None, seed=seed, speed=speed,
            spoken_language=spoken_language)
    except Exception as exc:  # noqa: BLE001 - GeneratorError, PlanError ..., shown in words
        raise SignGenError(f"Generation failed: {exc}") from exc
    seq, words = planned.sequence, [tuple(w) for w in planned.words]
    seq.meta.setdefault("source", "generator")
    seq.meta["sign_language"] = sign_language
    seq.meta["spoken_language"] = spoken_language
    if not seq.text:
        seq.text = text
    return seq, words


def load_keypoint_file(path: str, index: int = 0) -> tuple[KeypointSequence, int]:
    """Clip `index` of a keypoint file/folder (.pose, .skels, OpenPose folder, .npz, MediaPipe
    landmark .json, a video) and the number of clips the file holds."""
    if not path or not os.path.exists(path):
        raise SignGenError(f"Keypoint file not found: {path or '(none given)'}")
    if os.path.isfile(path) and path.lower().endswith(".json"):
        if not looks_like_landmark_json(Path(path)):  # a landmark .json is a clip of its own
            path = os.path.dirname(path)  # one frame of an OpenPose clip: the clip is its folder
    try:
        clips = load_keypoints(path)
    except KeypointError as exc:
        raise SignGenError(str(exc)) from exc
    except (OSError, ValueError) as exc:
        raise SignGenError(f"{path}: {exc}") from exc
    if not clips:
        raise SignGenError(f"{path}: no keypoint sequence found")
    if not 0 <= index < len(clips):
        raise SignGenError(f"{path} holds {len(clips)} clips; clip {index} does not exist")
    return clips[index], len(clips)


# ---------------------------------------------------------------------------- the stored clip

STORE_KEY = "signgen_keypoints"


def store_sequence(scene: bpy.types.Scene, seq: KeypointSequence) -> None:
    """Keep the clip on the scene (an ID property: saved with the .blend and undone with it),
    so Retarget & Bake and Export can use what Generate or Import produced."""
    scene[STORE_KEY] = {
        "joints": seq.joints.astype(np.float32).ravel().tolist(),
        "confidence": seq.confidence.astype(np.float32).ravel().tolist(),
        "frames": seq.num_frames, "fps": float(seq.fps), "text": seq.text, "gloss": seq.gloss,
        "source": str(seq.meta.get("source", "")), "format": str(seq.meta.get("format", "")),
    }


def has_stored_sequence(scene: bpy.types.Scene) -> bool:
    return STORE_KEY in scene


def stored_sequence(scene: bpy.types.Scene) -> KeypointSequence | None:
    data = scene.get(STORE_KEY)
    if data is None:
        return None
    try:  # an ID property anyone (a script, an old file) may have edited: check it
        frames = int(data["frames"])
        joints = np.asarray(data["joints"].to_list() if hasattr(data["joints"], "to_list")
                            else data["joints"], dtype=np.float32).reshape(frames, -1, 3)
        conf = np.asarray(data["confidence"].to_list() if hasattr(data["confidence"], "to_list")
                          else data["confidence"], dtype=np.float32).reshape(frames, -1)
        return KeypointSequence(joints=joints, confidence=conf, fps=float(data["fps"]),
                                text=str(data.get("text", "")), gloss=str(data.get("gloss", "")),
                                meta={"source": str(data.get("source", "")),
                                      "format": str(data.get("format", ""))})
    except (KeyError, TypeError, ValueError, KeypointError) as exc:
        raise SignGenError(f"The stored keypoint clip is damaged ({exc}): Generate or Import "
                           "keypoints again") from exc


def clear_stored_sequence(scene: bpy.types.Scene) -> None:
    if STORE_KEY in scene:
        del scene[STORE_KEY]
