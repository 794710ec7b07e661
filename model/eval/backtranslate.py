"""Back-translation BLEU/ROUGE-L with a tiny pose -> text model fitted on the training split.

The model is retrieval: a generated (or real) pose sequence is translated to the sentence of
the training sequence nearest to it under DTW mean joint error (arms and hands, every second
frame). Trained on the ~25 training sentences of the shared samples, it can only say training
sentences, so BLEU measures how much a test sentence shares with the training sentence whose
signing the pose resembles: a weak signal that rests on very little data, reported as such.
With a full corpus the same interface takes thousands of candidates.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from ...core.sequence import KeypointSequence
from ..text import Tokenizer, resolve_language
from .metrics import bleu, dtw_mje, rouge_l

_JOINTS = np.arange(2, 50)  # shoulders, elbows, wrists and both hands (the signing)
_WORDS = Tokenizer((), mode="word")


def words(text: str, language: str = "auto") -> list[str]:
    """Normalised word tokens (Han characters one by one) for BLEU/ROUGE."""
    return _WORDS.split(text, resolve_language(language, text))


class RetrievalBackTranslator:
    def __init__(self, train: Sequence[KeypointSequence], *, frame_step: int = 2) -> None:
        if not train:
            raise ValueError("back-translation needs training sequences")
        self.frame_step = frame_step
        self.items = [(self._reduce(s.joints), s.text, s.meta.get("language", "auto"))
                      for s in train if s.text]

    def _reduce(self, joints: np.ndarray) -> np.ndarray:
        return np.asarray(joints, dtype=np.float64)[:: self.frame_step, _JOINTS]

    def translate(self, seq: KeypointSequence | np.ndarray, language: str | None = None) -> str:
        joints = seq.joints if isinstance(seq, KeypointSequence) else seq
        query = self._reduce(joints)
        candidates = [it for it in self.items if language is None
                      or resolve_language(it[2]) == resolve_language(language)] or self.items
        costs = [dtw_mje(query, ref) for ref, _, _ in candidates]
        return candidates[int(np.argmin(costs))][1]

    def score(self, generated: Sequence[KeypointSequence | np.ndarray], references: Sequence[str],
              languages: Sequence[str]) -> dict[str, float]:
        """BLEU-1..4 and ROUGE-L (0..100) of the back-translations against the references."""
        hyps = [words(self.translate(g, lang), lang) for g, lang in zip(generated, languages)]
        refs = [words(r, lang) for r, lang in zip(references, languages)]
        out = {k: 100.0 * v for k, v in bleu(hyps, refs).items()}
        out["rouge_l"] = 100.0 * rouge_l(hyps, refs)
        return out
