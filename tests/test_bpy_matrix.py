"""The bpy tests on the other Blender versions the manifest promises, each in its own venv made
by scripts/bpy_matrix.sh (cached outside the repository): 4.2 LTS (actions before slots), 4.5
LTS (slotted actions, legacy `action.fcurves` still there) and 5.3 (the current Blender, Python
3.13, in the Debian 13 root). 5.0.1 (channelbag-only actions) is this .venv: the rest of this
suite runs its bpy tests.

A version that cannot be installed FAILS here with the reason; so does a run that collects
fewer bpy test files than this repository has (an empty or partial selection never passes).
"""
from __future__ import annotations

import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MATRIX = ROOT / "scripts" / "bpy_matrix.sh"
VERSIONS = ("4.2.23", "4.5.17", "5.3.1")

pytestmark = [pytest.mark.matrix, pytest.mark.slow]


def _bpy_test_files() -> set[str]:
    conftest = sys.modules.get("conftest") or next(
        m for name, m in sys.modules.items() if name.endswith("conftest") and hasattr(m,
                                                                                      "uses_bpy"))
    return {p.stem for p in (ROOT / "tests").glob("test_*.py")
            if conftest.uses_bpy(p) and p.stem not in ("test_real_blender", "test_bpy_matrix")}


@pytest.mark.parametrize("version", VERSIONS)
def test_bpy_tests_pass_on(version, tmp_path):
    setup = subprocess.run(["bash", str(MATRIX), "setup", version], capture_output=True,
                           text=True, timeout=2400)
    if setup.returncode != 0:
        pytest.fail(f"bpy {version} cannot be installed (scripts/bpy_matrix.sh setup "
                    f"{version}, exit {setup.returncode}): {setup.stderr[-3000:]}",
                    pytrace=False)
    junit = tmp_path / "junit.xml"
    # Its own basetemp: a nested pytest must not prune this session's numbered temp folders.
    proc = subprocess.run(["bash", str(MATRIX), "test", version, "-q", "-rfE",
                           f"--junitxml={junit}", f"--basetemp={tmp_path / 'tmp'}"],
                          capture_output=True, text=True, timeout=3600)
    assert junit.is_file(), f"bpy {version}: no test report\n{proc.stdout[-3000:]}" \
                            f"\n{proc.stderr[-3000:]}"
    suite = ET.parse(junit).getroot()
    suite = suite if suite.tag == "testsuite" else suite.find("testsuite")
    cases = suite.findall("testcase")
    failed = [f"{c.get('classname')}::{c.get('name')}" for c in cases
              if c.find("failure") is not None or c.find("error") is not None]
    assert proc.returncode == 0 and not failed, (
        f"bpy {version}: {len(failed)} of {len(cases)} failed: {failed[:20]}\n"
        f"{proc.stdout[-6000:]}\n{proc.stderr[-2000:]}")
    files = {c.get("classname").split(".")[-1] for c in cases}
    assert files == _bpy_test_files(), f"bpy {version} ran {sorted(files)}"
    # Expected failures: only a shared .blend saved by 5.0 that 4.x cannot open (conftest).
    skipped = [f"{c.get('name')}: {c.find('skipped').get('message')}" for c in cases
               if c.find("skipped") is not None]
    other = [s for s in skipped if "Blender 4.x cannot read it" not in s]
    assert len(other) <= 2, f"bpy {version} skipped {other}"
    if version.startswith("5."):
        assert len(other) == len(skipped), skipped
