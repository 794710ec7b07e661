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
    # On 4.x only, and only for exactly this error on a file that has 5.0's header: an
    # expected failure named as such (the file cannot be opened by that Blender at all).
    if report.failed and call.excinfo is not None and _old_bpy():
        found = _NOT_A_BLEND.search(str(call.excinfo.value))
        if found and _blend_needs_5(Path(found.group(1))):
            report.outcome = "skipped"
            report.wasxfail = f"{Path(found.group(1)).name} {NEEDS_5_REASON}"
    return report


def pytest_sessionstart(session):
    """SIGNGEN_EXPECT_BPY=4.2.23 (set by scripts/bpy_matrix.sh): the bpy imported is that one."""
    want = os.environ.get("SIGNGEN_EXPECT_BPY")
    if want:
        import bpy
        got = ".".join(str(v) for v in bpy.app.version)
        if got != want:
            raise pytest.UsageError(f"SIGNGEN_EXPECT_BPY={want} but bpy is {got}")


# ---- bpy 4.x modules cannot leave the interpreter (see scripts/signgen_batch.py)
_EXIT_STATUS: list[int] = []


def pytest_sessionfinish(session, exitstatus):
    _EXIT_STATUS.append(int(exitstatus))


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config):
    """Once the reports are written: bpy 4.2.23 segfaults and 4.5.17 hangs at interpreter exit
    after Rigify's panels were registered, so a 4.x module leaves here with the run's status."""
    bpy = sys.modules.get("bpy")
    if bpy is not None and not bpy.app.binary_path and tuple(bpy.app.version) < (5, 0, 0):
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(_EXIT_STATUS[-1] if _EXIT_STATUS else 1)


# ---- .blend files saved by Blender 5.0+ (new file header) do not open in 4.x
NEEDS_5_REASON = "is saved by Blender 5.0+ (new .blend header): Blender 4.x cannot read it"
_NOT_A_BLEND = re.compile(r"Failed to read blend file '([^']+\.blend)', not a blend file")


def _blend_needs_5(path: Path) -> bool:
    """A .blend with 5.0's "BLENDER17-01" header (also visible at the start of a zstd frame,
    whose first block these files store raw)."""
    return path.is_file() and b"BLENDER17" in path.read_bytes()[:64]


def _old_bpy() -> bool:
    bpy = sys.modules.get("bpy")
    return bpy is not None and tuple(bpy.app.version) < (5, 0, 0)

