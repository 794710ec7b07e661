"""Loads the extension root as package `signgen` (as Blender does) and shares data paths."""
from __future__ import annotations

import functools
import os
import re
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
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


# ---- bpy: marked, selectable, and never silently skipped
# A test file "uses bpy" when it imports it (also inside a function or a subprocess script) or
# importorskips it; all of its tests get the `bpy` marker, which the version matrix selects.
_USES_BPY = re.compile(r"^\s*(import bpy\b|from bpy\b)|importorskip\(\s*[\"']bpy[\"']", re.M)
# Tests that run other Blenders (the real binary, the matrix venvs) are not bpy-module tests.
_OTHER_BLENDERS = ("real_blender", "matrix")


@functools.lru_cache(maxsize=None)
def uses_bpy(path: Path) -> bool:
    return bool(_USES_BPY.search(path.read_text(encoding="utf-8")))


def pytest_ignore_collect(collection_path: Path, config):
    """SIGNGEN_BPY_ONLY=1 (the matrix venvs, which have no torch): only files that use bpy."""
    if os.environ.get("SIGNGEN_BPY_ONLY") and collection_path.suffix == ".py" \
            and collection_path.name.startswith("test_") and not uses_bpy(collection_path):
        return True
    return None


def pytest_collection_modifyitems(config, items):
    for item in items:
        if any(item.get_closest_marker(m) for m in _OTHER_BLENDERS):
            continue
        if uses_bpy(Path(str(item.fspath))) or "addon" in item.fixturenames:
            item.add_marker(pytest.mark.bpy)


def _bpy_skip(text: str) -> bool:
    return "could not import 'bpy'" in text


def _bpy_failure(text: str) -> str:
    return ("bpy cannot be imported, so this Blender test cannot run (a broken or missing bpy "
            f"install fails the run, it is never skipped): {text}")


@pytest.hookimpl(wrapper=True)
def pytest_make_collect_report(collector):
    """A module-level `pytest.importorskip("bpy")` that skips becomes a collection error."""
    report = yield
    if report.skipped and _bpy_skip(str(report.longrepr)):
        report.outcome = "failed"
        report.longrepr = _bpy_failure(str(report.longrepr))
    return report


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item, call):
    """The same for an `importorskip("bpy")` inside a test."""
    report = yield
    if report.skipped and call.excinfo is not None and _bpy_skip(str(call.excinfo.value)):
        report.outcome = "failed"
        report.longrepr = _bpy_failure(str(call.excinfo.value))
    return report


def pytest_sessionstart(session):
    """SIGNGEN_EXPECT_BPY=4.2.23 (set by scripts/bpy_matrix.sh): the bpy imported is that one."""
    want = os.environ.get("SIGNGEN_EXPECT_BPY")
    if want:
        import bpy
        got = ".".join(str(v) for v in bpy.app.version)
        if got != want:
            raise pytest.UsageError(f"SIGNGEN_EXPECT_BPY={want} but bpy is {got}")
