"""The one error type the generator raises to its callers (UI, planner, scripts)."""
from __future__ import annotations


class GeneratorError(RuntimeError):
    """The generator cannot run: bad checkpoint/ONNX file, empty text, missing backend ..."""
