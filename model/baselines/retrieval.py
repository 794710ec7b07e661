"""Nearest-neighbour retrieval baseline: the training sequence whose sentence is most similar.

Similarity = cosine of character-trigram TF-IDF vectors of the normalised sentences (works for
Chinese, German and English alike); candidates are restricted to the request's language when
the training split has any in it. The retrieved motion is real signing, so it scores well on
smoothness and kinematic validity, and poorly on anything that needs the new sentence.
"""
from __future__ import annotations

import collections
import math
from typing import Sequence

import numpy as np

from ...core.sequence import KeypointSequence
from ..text import normalize_text, resolve_language


def _trigrams(text: str) -> collections.Counter:
    padded = f"  {text} "
    return collections.Counter(padded[i:i + 3] for i in range(len(padded) - 2))


def time_scale(seq: KeypointSequence, speed: float) -> KeypointSequence:
    """Play `seq` `speed` times faster (linear interpolation in time; at least 2 frames)."""
    if speed <= 0:
        raise ValueError(f"speed must be positive, got {speed}")
    if abs(speed - 1.0) < 1e-9 or seq.num_frames < 2:
        return seq.copy()
    frames = max(2, int(round((seq.num_frames - 1) / speed)) + 1)
    pos = np.linspace(0, seq.num_frames - 1, frames)
    low = np.floor(pos).astype(int)
    high = np.minimum(low + 1, seq.num_frames - 1)
    w = (pos - low)[:, None, None]
    joints = (1 - w) * seq.joints[low] + w * seq.joints[high]
    conf = np.minimum(seq.confidence[low], seq.confidence[high])
    return seq.copy(joints=joints.astype(np.float32), confidence=conf)


class RetrievalBaseline:
    name = "nearest_neighbour"

    def __init__(self, train: Sequence[KeypointSequence]) -> None:
        self.items = [s for s in train if s.text.strip()]
        if not self.items:
            raise ValueError("the retrieval baseline needs training sequences with text")
        self.languages = [resolve_language(s.meta.get("language"), s.text) for s in self.items]
        grams = [_trigrams(normalize_text(s.text, lang))
                 for s, lang in zip(self.items, self.languages)]
        df: collections.Counter = collections.Counter()
        for g in grams:
            df.update(set(g))
        n = len(grams)
        self.idf = {k: math.log((1 + n) / (1 + v)) + 1.0 for k, v in df.items()}
        self.vectors = [self._vector(g) for g in grams]

    def _vector(self, grams: collections.Counter) -> dict[str, float]:
        unseen = math.log(1 + len(self.items)) + 1.0
        vec = {k: c * self.idf.get(k, unseen) for k, c in grams.items()}
        norm = math.sqrt(sum(v * v for v in vec.values())) or 1.0
        return {k: v / norm for k, v in vec.items()}

    def similarities(self, text: str, language: str | None = None) -> np.ndarray:
        lang = resolve_language(language, text)
        query = self._vector(_trigrams(normalize_text(text, lang)))
        sims = np.array([sum(w * vec.get(k, 0.0) for k, w in query.items())
                         for vec in self.vectors])
        if lang in self.languages:
            sims = np.where(np.array(self.languages) == lang, sims, -1.0)
        return sims

    def generate(self, text: str, *, language: str = "auto", seed: int = 0,
                 speed: float = 1.0) -> KeypointSequence:
        if not text or not text.strip():
            raise ValueError("empty text: nothing to sign")
        best = int(np.argmax(self.similarities(text, language)))
        source = self.items[best]
        out = time_scale(source, speed)
        out.text = text
        out.gloss = ""
        out.meta = {"generator": self.name, "retrieved_id": source.meta.get("id"),
                    "retrieved_text": source.text, "source": "retrieval"}
        return out
