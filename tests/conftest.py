"""Loads the extension root as package `signgen` (as Blender does) and shares data paths."""
from __future__ import annotations

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))  # test helpers (scene_snapshot)
import signgen_bootstrap  # noqa: E402

signgen_bootstrap.load_package()

SHARED = signgen_bootstrap.SHARED
DATA = SHARED / "data"
RIGS = SHARED / "rigs"


@pytest.fixture(scope="session")
def shared_data() -> Path:
    if not DATA.is_dir():
        pytest.fail(f"the shared data folder is missing: {DATA}")
    return DATA


@pytest.fixture(scope="session")
def shared_rigs() -> Path:
    if not RIGS.is_dir():
        pytest.fail(f"the shared rigs folder is missing: {RIGS}")
    return RIGS


@pytest.fixture(scope="module")
def addon():
    """The extension registered on a factory-empty scene for one test module, removed after."""
    import bpy  # only the Blender tests pay for importing Blender
    package = sys.modules[signgen_bootstrap.PACKAGE_NAME]
    bpy.ops.wm.read_factory_settings(use_empty=True)
    if hasattr(bpy.types.Scene, "signgen"):  # another test left it registered
        package.unregister()
    package.register()
    yield package
    package.unregister()
    bpy.ops.wm.read_factory_settings(use_empty=True)
