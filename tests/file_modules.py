"""Load a script, or another test file, as a module by its path: scripts/ is not a package and
tests/ is no package either (pytest puts this folder on sys.path, so tests import this)."""
from __future__ import annotations

import importlib.util
from pathlib import Path
from types import ModuleType

ROOT = Path(__file__).resolve().parents[1]


def load_module(path: Path, name: str) -> ModuleType:
    """The module of the Python file `path`, executed afresh under `name`."""
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None, path
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def load_script(filename: str, name: str) -> ModuleType:
    """scripts/`filename` as a module."""
    return load_module(ROOT / "scripts" / filename, name)
