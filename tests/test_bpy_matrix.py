"""The bpy tests on the other Blender versions the manifest promises, each in its own venv made
by scripts/bpy_matrix.sh (cached outside the repository): 4.2 LTS (actions before slots), 4.5
LTS (slotted actions, legacy `action.fcurves` still there) and 5.3 (the current Blender, Python
3.13, in the Debian 13 root). 5.0.1 (channelbag-only actions) is this .venv: the rest of this
suite runs its bpy tests.

They run the NAMED list in tests/bpy_matrix_files.txt, the bpy test files that exercise
version-dependent Blender API (why each: docs/blender_versions.md), not every bpy file: CI has
90 minutes. A version that cannot be installed FAILS here with the reason; so does a run that
misses a listed file (an empty or partial selection never passes) or skips without a reason.
"""
from __future__ import annotations

import subprocess
import warnings
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MATRIX = ROOT / "scripts" / "bpy_matrix.sh"
VERSIONS = ("4.2.23", "4.5.17", "5.3.1")

pytestmark = [pytest.mark.matrix]


def matrix_files() -> set[str]:
    """The named list (tests/bpy_matrix_files.txt) the matrix runs, as module names."""
    lines = (ROOT / "tests" / "bpy_matrix_files.txt").read_text(encoding="utf-8").splitlines()
    return {Path(n.strip()).stem for n in lines if n.strip() and not n.lstrip().startswith("#")}


def _uses_bpy(path: Path) -> bool:
    conftest = sys.modules.get("conftest") or next(
        m for name, m in sys.modules.items() if name.endswith("conftest") and hasattr(m,
                                                                                      "uses_bpy"))
    return conftest.uses_bpy(path)


def test_the_named_list_names_bpy_test_files():
    """A renamed or deleted file, or one that no longer uses bpy, fails here (cheap, no venv)."""
    names = matrix_files()
    assert len(names) >= 10, names
    for name in names:
        path = ROOT / "tests" / f"{name}.py"
        assert path.is_file(), f"tests/bpy_matrix_files.txt names {name}.py, which is gone"
        assert _uses_bpy(path), f"{name}.py (in tests/bpy_matrix_files.txt) does not use bpy"


def _run_matrix(version: str, targets: list[str], folder: Path):
    """pytest inside bpy `version` on `targets`: (process, junit test cases or None)."""
    folder.mkdir(parents=True, exist_ok=True)
    junit = folder / "junit.xml"
    junit.unlink(missing_ok=True)
    # Its own basetemp: a nested pytest must not prune this session's numbered temp folders.
    proc = subprocess.run(["bash", str(MATRIX), "test", version, "-q", "-rfE",
                           f"--junitxml={junit}", f"--basetemp={folder / 'tmp'}", *targets],
                          capture_output=True, text=True, timeout=1800)
    if not junit.is_file():
        return proc, None
    suite = ET.parse(junit).getroot()
    suite = suite if suite.tag == "testsuite" else suite.find("testsuite")
    return proc, suite.findall("testcase")


def _collect(version: str, name: str, folder: Path) -> list[str]:
    """The bpy test ids of one listed file, as bpy `version` collects them."""
    proc = subprocess.run(["bash", str(MATRIX), "test", version, "--collect-only", "-q",
                           f"--basetemp={folder / 'collect'}", f"tests/{name}.py"],
                          capture_output=True, text=True, timeout=600)
    nodes = [line.strip() for line in proc.stdout.splitlines() if "::" in line]
    assert nodes, f"bpy {version}: collected nothing in {name}\n{proc.stdout[-2000:]}" \
                  f"\n{proc.stderr[-2000:]}"
    return nodes


@pytest.mark.slow
@pytest.mark.parametrize("version", VERSIONS)
def test_bpy_tests_pass_on(version, tmp_path):
    setup = subprocess.run(["bash", str(MATRIX), "setup", version], capture_output=True,
                           text=True, timeout=2400)
    if setup.returncode != 0:
        pytest.fail(f"bpy {version} cannot be installed (scripts/bpy_matrix.sh setup "
                    f"{version}, exit {setup.returncode}): {setup.stderr[-3000:]}",
                    pytrace=False)
    # One pytest process per listed file: bpy 4.2.23's module segfaults now and then inside its
    # own glTF/Rigify code (seen at different tests in different runs, never in our Python), more
    # often the more rigs one process has built. A file whose process dies by a SIGNAL is run
    # again one test per process (each test once more if its process dies too); a test that
    # FAILS is never retried. Every crash is reported below and in the warnings summary.
    cases, failed, tails, crashes = [], [], [], []
    for name in sorted(matrix_files()):
        proc, file_cases = _run_matrix(version, [f"tests/{name}.py"], tmp_path / name)
        if proc.returncode < 0 or file_cases is None:
            crashes.append(f"{name}: whole-file run died (exit {proc.returncode})")
            file_cases = []
            for node in _collect(version, name, tmp_path / name):
                for attempt in (1, 2):
                    proc, one = _run_matrix(version, [node], tmp_path / name / f"t{attempt}")
                    if proc.returncode >= 0 and one is not None:
                        break
                    crashes.append(f"{node}: died (exit {proc.returncode}), attempt {attempt}")
                if one is None:
                    failed.append(f"{node}: crashed twice")
                    tails.append(f"--- {node}\n{proc.stdout[-2000:]}\n{proc.stderr[-1500:]}")
                    continue
                file_cases += one
        cases += file_cases
        failed += [f"{c.get('classname')}::{c.get('name')}" for c in file_cases
                   if c.find("failure") is not None or c.find("error") is not None]
        if proc.returncode > 0 and not failed:
            failed.append(f"{name}: exit {proc.returncode}")
            tails.append(f"--- {name}\n{proc.stdout[-3000:]}\n{proc.stderr[-1500:]}")
    if crashes:
        print(f"bpy {version} crashes (rerun): {crashes}")
        warnings.warn(f"bpy {version}: {len(crashes)} process crash(es) rerun: {crashes[:5]}")
    assert not failed, (f"bpy {version}: {len(failed)} failed of {len(cases)}: {failed[:20]}\n"
                        + "\n".join(tails)[-8000:])
    files = {c.get("classname").split(".")[-1] for c in cases}
    # Every listed file ran (an empty or partial selection never passes), and nothing else.
    assert files == matrix_files(), f"bpy {version} ran {sorted(files)}, " \
        f"missing {sorted(matrix_files() - files)}"
    # Expected failures: only a shared .blend saved by 5.0 that 4.x cannot open (conftest).
    skipped = [f"{c.get('name')}: {c.find('skipped').get('message')}" for c in cases
               if c.find("skipped") is not None]
    other = [s for s in skipped if "Blender 4.x cannot read it" not in s]
    assert len(other) <= 2, f"bpy {version} skipped {other}"
    if version.startswith("5."):
        assert len(other) == len(skipped), skipped
