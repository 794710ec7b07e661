"""The house plan (docs/ARCHITECTURE.md), checked on the source: every import of every module
of the package, read with `ast` (lazy imports inside functions included), goes to its own
floor or one below; core/, model/, planner/ and rigs/ never import Blender; the application
layer never touches the add-on's scene properties; registration names no module by string."""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# Lowest first; a package imports only from its own floor or a lower one.
FLOORS: dict[str, int] = {"core": 1, "model": 2, "planner": 3, "rigs": 4, "app": 5,
                          "operators": 6, "signgen_addon": 7, "": 8}  # "": the root __init__
BPY_FREE = ("core", "model", "planner", "rigs")
BLENDER_MODULES = {"bpy", "bpy_extras", "mathutils", "bmesh", "gpu", "gpu_extras", "addon_utils",
                   "bl_math", "idprop", "aud", "freestyle"}
NOT_PACKAGE = {"tests", "scripts", "bench", ".venv", "build", "dist", ".git", "runs", "out"}


def package_modules() -> list[Path]:
    return sorted(p for p in ROOT.rglob("*.py")
                  if p.relative_to(ROOT).parts[0] not in NOT_PACKAGE
                  and p.name != "signgen_bootstrap.py")


def top_package(path: Path) -> str:
    parts = path.relative_to(ROOT).parts
    return parts[0] if len(parts) > 1 else ""


def imports_of(tree: ast.AST, path: Path) -> list[tuple[int, str, str]]:
    """(line, top package inside the extension or '' , the module name as written) of every
    import; top package None-like '' for the root, 'EXTERNAL:<name>' for other modules."""
    here = list(path.relative_to(ROOT).parent.parts)  # the module's package, from the root
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, f"EXTERNAL:{a.name.split('.')[0]}", a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level == 0:
                name = node.module or ""
                out.append((node.lineno, f"EXTERNAL:{name.split('.')[0]}", name))
                continue
            if node.level - 1 > len(here):
                out.append((node.lineno, "OUTSIDE", "." * node.level + (node.module or "")))
                continue
            base = here[:len(here) - (node.level - 1)]
            target = base + (node.module.split(".") if node.module else [])
            if not target:  # `from .. import x` at the root: x is a top package
                out += [(node.lineno, a.name, a.name) for a in node.names]
            else:
                out.append((node.lineno, target[0], "." * node.level + (node.module or "")))
    return out


def violations(path: Path, source: str | None = None) -> list[str]:
    """What `path` (its text, or `source` in its place) breaks of the house plan."""
    tree = ast.parse(source if source is not None else path.read_text(encoding="utf-8"))
    own = top_package(path)
    rel = path.relative_to(ROOT)
    found = []
    for line, target, name in imports_of(tree, path):
        where = f"{rel}:{line} imports {name}"
        if target == "OUTSIDE":
            found.append(f"{where}: a relative import above the package root")
        elif target.startswith("EXTERNAL:"):
            module = target.split(":", 1)[1]
            if module == "signgen":
                found.append(f"{where}: inside the package, import siblings relatively")
            elif own in BPY_FREE and module in BLENDER_MODULES:
                found.append(f"{where}: {own}/ must not import Blender")
        elif target in FLOORS and FLOORS[target] > FLOORS[own]:
            found.append(f"{where}: {own or 'the root'}/ (floor {FLOORS[own]}) imports "
                         f"{target}/ (floor {FLOORS[target]}), a floor above it")
    for node in ast.walk(tree):
        if isinstance(node, ast.Call):
            func = node.func
            called = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", "")
            if called in ("import_module", "__import__"):
                found.append(f"{rel}:{node.lineno}: imports a module named by a string")
        if own == "app" and isinstance(node, ast.Attribute) and node.attr == "signgen":
            found.append(f"{rel}:{node.lineno}: app/ touches the add-on's scene properties "
                         "(.signgen); return the value and let the operators show it")
    return found


def test_every_module_keeps_to_its_floor():
    modules = package_modules()
    unknown = sorted({top_package(p) for p in modules} - set(FLOORS))
    assert not unknown, f"packages without a floor in docs/ARCHITECTURE.md: {unknown}"
    assert len(modules) > 80  # the whole package was read
    problems = [v for p in modules for v in violations(p)]
    assert not problems, "\n".join(problems)


@pytest.mark.parametrize("module, source, expected", [
    ("core/x.py", "from ..app import take\n", "a floor above it"),
    ("rigs/x.py", "def f():\n    import bpy\n", "must not import Blender"),
    ("planner/x.py", "from mathutils import Vector\n", "must not import Blender"),
    ("app/x.py", "def f(scene):\n    scene.signgen.last_kvr = 1.0\n", "scene properties"),
    ("operators/x.py", "from ..signgen_addon import panels\n", "a floor above it"),
    ("model/x.py", "from signgen.core import kals\n", "relatively"),
    ("signgen_addon/x.py", "import importlib\nimportlib.import_module('x')\n", "by a string"),
])
def test_the_check_catches_each_kind_of_break(module, source, expected):
    problems = violations(ROOT / module, source)
    assert problems and expected in problems[0], problems


def test_allowed_imports_pass():
    assert violations(ROOT / "operators/x.py", "from ..app.take import TakeOptions\nimport bpy\n"
                      "from ..core import kals\n") == []
    assert violations(ROOT / "planner/x.py", "from ..model.inference import Generator\n") == []
