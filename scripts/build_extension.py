"""Build the installable SignGen extension zip (Blender 4.2+ extension format).

    python scripts/build_extension.py                 # dist/signgen-<version>.zip, no wheels
    python scripts/build_extension.py --wheels        # + onnxruntime wheels (cp311, cp313) for
                                                      #   Linux/Windows/macOS
    python scripts/build_extension.py --wheels --split-platforms   # one zip per platform

Steps: validate blender_manifest.toml (required fields, id/version syntax, that its [build]
patterns keep tests, benchmarks and training data out); copy the source into build/stage/
(never the repository itself, so wheels never land in the tree); with --wheels, `pip download`
the onnxruntime wheels and their pure-Python dependencies into build/stage/wheels/ and list them
in the staged manifest; then run Blender's own extension builder (`blender_ext.py build`, which
ships with bpy/Blender and validates the manifest again) on the stage.
"""
from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ONNXRUNTIME = "onnxruntime==1.32.0"
# Blender 4.2 - 5.0 embed Python 3.11, Blender 5.1+ Python 3.13 (and Debian 13's 4.3.2 uses the
# system's 3.13): one onnxruntime wheel per Python and platform; Blender's installer picks the
# wheels matching the running Python.
PYTHON_VERSIONS = ("3.11", "3.13")
# pip platform tags of the wheels Blender's platforms need (one per platform).
PLATFORMS = {
    "linux-x64": "manylinux_2_28_x86_64",
    "windows-x64": "win_amd64",
    "macos-arm64": "macosx_14_0_arm64",  # onnxruntime 1.32 needs macOS 14+
}
# onnxruntime's runtime dependencies Blender does not bundle (numpy it does), and pose-format
# for `.pose` import (it needs only numpy to read and write; checked with tqdm/scipy blocked);
# all pure Python.
PURE_DEPENDENCIES = ("flatbuffers==25.12.19", "protobuf==7.37.0", "packaging==26.4",
                     "pose-format==0.15.0")
# Paths the zip must never contain, checked against the manifest's [build] patterns.
MUST_EXCLUDE = ("/tests/", "/bench/", "/.venv/", "/.git/", "/runs/", "/build/", "/dist/")
REQUIRED_FIELDS = ("schema_version", "id", "version", "name", "tagline", "maintainer", "type",
                   "blender_version_min", "license")
# Copying the stage skips these outright (big, and excluded from the zip anyway).
_STAGE_SKIP = {".git", ".venv", "build", "dist", "runs", "out", "__pycache__", ".pytest_cache",
               "tests", "bench"}


class BuildError(RuntimeError):
    pass


def validate_manifest(path: Path) -> dict:
    """Parse and check the manifest; returns it. Raises BuildError naming every problem."""
    try:
        manifest = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise BuildError(f"{path}: cannot read the manifest: {exc}") from exc
    problems = [f"missing field '{f}'" for f in REQUIRED_FIELDS if f not in manifest]
    if manifest.get("type") not in (None, "add-on"):
        problems.append(f"type is {manifest.get('type')!r}, expected 'add-on'")
    if "id" in manifest and not re.fullmatch(r"[A-Za-z][A-Za-z0-9_]*", manifest["id"]):
        problems.append(f"id {manifest['id']!r} is not a Python identifier")
    for key in ("version", "blender_version_min"):
        if key in manifest and not re.fullmatch(r"\d+\.\d+\.\d+", str(manifest[key])):
            problems.append(f"{key} {manifest[key]!r} is not MAJOR.MINOR.PATCH")
    if manifest.get("id") and (ROOT / "__init__.py").is_file() is False:
        problems.append("no __init__.py next to the manifest")
    patterns = manifest.get("build", {}).get("paths_exclude_pattern", [])
    for needed in MUST_EXCLUDE:
        if needed not in patterns:
            problems.append(f"[build] paths_exclude_pattern lacks {needed!r}")
    if "wheels" in manifest:
        problems.append("the repository manifest must not list wheels (they are added to the "
                        "staged copy by --wheels)")
    if problems:
        raise BuildError(f"{path}: " + "; ".join(problems))
    return manifest


def find_blender_ext() -> Path:
    """Blender's extension command-line tool, from the bpy module or a Blender install."""
    try:
        import importlib.util
        spec = importlib.util.find_spec("bpy")
    except (ImportError, ValueError):
        spec = None
    candidates = []
    if spec is not None and spec.origin:
        candidates += sorted(Path(spec.origin).parent.glob(
            "*/scripts/addons_core/bl_pkg/cli/blender_ext.py"))
    blender = shutil.which("blender")
    if blender:
        candidates += sorted(Path(blender).resolve().parent.glob(
            "*/scripts/addons_core/bl_pkg/cli/blender_ext.py"))
    if not candidates:
        raise BuildError("cannot find Blender's blender_ext.py (install bpy or put blender on "
                         "PATH)")
    return candidates[-1]


def stage_source(stage: Path) -> None:
    if stage.exists():
        shutil.rmtree(stage)

    def ignore(folder: str, names: list[str]) -> set[str]:
        top = Path(folder).resolve() == ROOT
        return {n for n in names if n in _STAGE_SKIP and (top or n in ("__pycache__",))
                or n.endswith((".pyc", ".zip"))}

    shutil.copytree(ROOT, stage, ignore=ignore)


def download_wheels(folder: Path, platforms: dict[str, str]) -> list[Path]:
    """onnxruntime for each Python and platform + its pure-Python dependencies, wheels only."""
    folder.mkdir(parents=True, exist_ok=True)
    pip = [sys.executable, "-m", "pip", "download", "--only-binary=:all:", "--no-deps",
           "-d", str(folder)]
    for version in PYTHON_VERSIONS:
        for tag in platforms.values():
            run(pip + ["--python-version", version, "--platform", tag, ONNXRUNTIME])
    # py3-none-any only, the same wheel for every Python
    run(pip + ["--python-version", PYTHON_VERSIONS[0], "--platform", "any"]
        + list(PURE_DEPENDENCIES))
    wheels = sorted(folder.glob("*.whl"))
    for version in PYTHON_VERSIONS:
        cp = "cp" + version.replace(".", "")
        found = {tag for tag in platforms.values()
                 if any(w.name.startswith("onnxruntime-") and f"-{cp}-" in w.name
                        and w.name.endswith(f"{tag}.whl") for w in wheels)}
        if found != set(platforms.values()):
            raise BuildError(f"onnxruntime {cp} wheels missing in {folder} for "
                             f"{sorted(set(platforms.values()) - found)}")
    return wheels


def fit_permissions(manifest_path: Path, manifest: dict) -> list[str]:
    """Blender refuses permission reasons over 64 characters or ending in a period; shorten
    them in the staged manifest (the repository's stays as written) and say so."""
    text = manifest_path.read_text(encoding="utf-8")
    notes = []
    for key, reason in manifest.get("permissions", {}).items():
        fixed = str(reason).rstrip(".")
        if len(fixed) > 64:
            fixed = fixed[:64].rsplit(" ", 1)[0].rstrip(" ,;")
        if fixed != reason:
            text = text.replace(f'"{reason}"', f'"{fixed}"', 1)
            notes.append(f"permissions.{key}: shortened to {fixed!r} (Blender allows 64 "
                         "characters, no final period); please shorten it in the manifest")
    manifest_path.write_text(text, encoding="utf-8")
    return notes


def add_wheels_to_manifest(manifest_path: Path, wheels: list[Path], stage: Path) -> None:
    text = manifest_path.read_text(encoding="utf-8")
    listed = ",\n".join(f'  "./{w.relative_to(stage).as_posix()}"' for w in wheels)
    block = f"wheels = [\n{listed},\n]\n"
    if not re.search(r"^platforms\s*=", text, flags=re.M):  # the wheels' platforms, for Blender
        block += "platforms = [" + ", ".join(f'"{p}"' for p in PLATFORMS) + "]\n"
    # Top-level keys must come before the first [table].
    first_table = re.search(r"^\[", text, flags=re.M)
    cut = first_table.start() if first_table else len(text)
    manifest_path.write_text(text[:cut] + block + "\n" + text[cut:], encoding="utf-8")


def run(cmd: list[str]) -> str:
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise BuildError(f"{' '.join(cmd[:4])} ... failed ({proc.returncode}):\n"
                         f"{proc.stdout[-2000:]}\n{proc.stderr[-2000:]}")
    return proc.stdout


def build(out_dir: Path, *, wheels: bool = False, split_platforms: bool = False,
          build_dir: Path | None = None) -> list[Path]:
    """Build the zip(s) into `out_dir`; returns their paths."""
    manifest = validate_manifest(ROOT / "blender_manifest.toml")
    build_dir = build_dir or ROOT / "build"
    stage = build_dir / "stage" / manifest["id"]
    stage_source(stage)
    for note in fit_permissions(stage / "blender_manifest.toml", manifest):
        print(f"build_extension: warning: {note}", file=sys.stderr)
    if wheels:
        found = download_wheels(build_dir / "wheels", PLATFORMS)
        (stage / "wheels").mkdir()
        staged = [Path(shutil.copy2(w, stage / "wheels" / w.name)) for w in found]
        add_wheels_to_manifest(stage / "blender_manifest.toml", staged, stage)
    out_dir.mkdir(parents=True, exist_ok=True)
    before = set(out_dir.glob("*.zip"))
    cmd = [sys.executable, str(find_blender_ext()), "build", "--source-dir", str(stage)]
    if split_platforms and wheels:
        cmd += ["--output-dir", str(out_dir), "--split-platforms"]
    else:
        # One zip: name it ourselves (blender_ext would refuse to overwrite an old one silently).
        target = out_dir / f"{manifest['id']}-{manifest['version']}.zip"
        if target.exists():
            target.unlink()
        cmd += ["--output-filepath", str(target)]
    print(run(cmd).strip())
    zips = sorted(set(out_dir.glob("*.zip")) - before) or sorted(out_dir.glob(
        f"{manifest['id']}-{manifest['version']}*.zip"))
    if not zips:
        raise BuildError(f"Blender's builder wrote no zip into {out_dir}")
    return zips


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", default=str(ROOT / "dist"), help="output folder (default dist/)")
    p.add_argument("--wheels", action="store_true", help="bundle onnxruntime wheels")
    p.add_argument("--split-platforms", action="store_true",
                   help="with --wheels: one zip per platform")
    p.add_argument("--build-dir", default=str(ROOT / "build"), help="staging folder")
    args = p.parse_args(argv)
    try:
        zips = build(Path(args.out), wheels=args.wheels, split_platforms=args.split_platforms,
                     build_dir=Path(args.build_dir))
    except BuildError as exc:
        print(f"build_extension: {exc}", file=sys.stderr)
        return 1
    for z in zips:
        print(f"{z}  {os.path.getsize(z) / 1e6:.2f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
