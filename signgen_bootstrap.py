"""Import the repository root as the package `signgen`, the way Blender imports the extension.

Used by tests/conftest.py and by the scripts in scripts/ and bench/, so that they run exactly the
code that ships, with its relative imports, from plain Python or from `blender -b --python`.
"""
from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

PACKAGE_NAME = "signgen"
ROOT = Path(__file__).resolve().parent
SHARED = ROOT.parent / "shared"


def load_package(name: str = PACKAGE_NAME) -> ModuleType:
    """Load (once) and return the extension root as package `name`."""
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(
        name, ROOT / "__init__.py", submodule_search_locations=[str(ROOT)])
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def load_module(path: Path, name: str) -> ModuleType:
    """The module of the Python file `path`, executed afresh under `name`."""
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None, path
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def load_script(filename: str, name: str | None = None) -> ModuleType:
    """scripts/`filename` as a module, executed afresh (scripts/ is no package): how scripts,
    benchmarks and tests use each other's functions."""
    path = ROOT / "scripts" / filename
    return load_module(path, name or f"signgen_script_{path.stem}")
