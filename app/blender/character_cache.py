"""The default character built once per Blender version and generator code, then appended.

Rigify generation takes ~15 s; the character it gives depends only on Blender (Rigify ships
with it) and on app/blender/default_character.py. `add_default_character` appends the rig and
body from a cached .blend in the user's cache folder (never the repository), keyed by
`bpy.app.version_string` + build hash and a SHA-256 of default_character.py; on a miss (or a
cache file that fails its checksum or loads wrong) it builds the character as before and
writes the cache for next time. Appended data is local, so the rig bakes as a built one.

Cache folder: $SIGNGEN_CACHE_DIR, else the platform's user cache folder + /signgen
(~/.cache/signgen on Linux, %LOCALAPPDATA%\\signgen on Windows, ~/Library/Caches/signgen on
macOS).
"""
from __future__ import annotations

import hashlib
import json
import os
import sys
import tempfile
from pathlib import Path
from typing import Any, Callable

import bpy

from . import default_character as dc

CACHE_FORMAT = 1
_SOURCE = Path(dc.__file__)


def cache_dir() -> Path:
    env = os.environ.get("SIGNGEN_CACHE_DIR", "").strip()
    if env:
        return Path(env)
    if sys.platform == "win32":
        base = Path(os.environ.get("LOCALAPPDATA") or Path.home() / "AppData" / "Local")
    elif sys.platform == "darwin":
        base = Path.home() / "Library" / "Caches"
    else:
        base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "signgen"


def cache_key() -> str:
    """Blender version + build and the generator code: a change to either gives a new file."""
    code = hashlib.sha256(_SOURCE.read_bytes()).hexdigest()
    build = getattr(bpy.app, "build_hash", b"")
    build = build.decode() if isinstance(build, bytes) else str(build)
    raw = f"{CACHE_FORMAT}|{bpy.app.version_string}|{build}|{code}"
    return hashlib.sha256(raw.encode()).hexdigest()[:16]


def cache_path() -> Path:
    version = "-".join(str(v) for v in bpy.app.version)
    return cache_dir() / f"default_character-{version}-{cache_key()}.blend"


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _write(rig: Any, body: Any | None, path: Path) -> None:
    """Save the rig (+ body; their data, widgets and Rigify's UI script follow as
    dependencies) to `path` atomically, with a checksum beside it."""
    path.parent.mkdir(parents=True, exist_ok=True)
    ids = {rig} | ({body} if body is not None else set())
    fd, tmp = tempfile.mkstemp(suffix=".blend", dir=path.parent)
    os.close(fd)
    try:
        bpy.data.libraries.write(tmp, ids, fake_user=False, compress=False)
        meta = {"sha256": _sha256(Path(tmp)), "rig": rig.name,
                "body": body.name if body is not None else "", "key": cache_key(),
                "blender": bpy.app.version_string}
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    path.with_suffix(".json").write_text(json.dumps(meta))


def _append(path: Path, with_body: bool, name: str, context: Any) -> Any:
    """Append the cached character into the active collection; returns the rig."""
    meta = json.loads(path.with_suffix(".json").read_text())
    if meta.get("sha256") != _sha256(path):
        raise ValueError(f"{path}: checksum mismatch (a damaged or foreign cache file)")
    wanted = [meta["rig"]] + ([meta["body"]] if with_body and meta.get("body") else [])
    with bpy.data.libraries.load(str(path), link=False) as (src, dst):
        missing = [n for n in wanted if n not in src.objects]
        if missing:
            raise ValueError(f"{path}: no objects {missing}")
        dst.objects = wanted
    objects = [o for o in dst.objects if o is not None]
    rig = next((o for o in objects if o.type == 'ARMATURE'), None)
    if rig is None or len(objects) != len(wanted):
        for obj in objects:
            bpy.data.objects.remove(obj)
        raise ValueError(f"{path}: the cached character did not load")
    collection = context.collection or context.scene.collection
    for obj in objects:
        collection.objects.link(obj)
    if rig.name != name and name not in bpy.data.objects:
        rig.name = name
    script = rig.get("rig_ui")
    if isinstance(script, bpy.types.Text):
        # Rigify runs its UI script after generating; the checksum above says it is ours.
        # As a module of its own, so bpy can resolve the classes' annotations.
        import types
        module = types.ModuleType(f"signgen_rig_ui_{rig.data.get('rig_id', 'rig')}")
        sys.modules[module.__name__] = module
        exec(compile(script.as_string(), script.name, "exec"), module.__dict__)  # noqa: S102
    for obj in context.scene.objects:
        if obj.visible_get():
            obj.select_set(False)
    rig.select_set(True)
    context.view_layer.objects.active = rig
    return rig


LAST_SOURCE = {"source": "", "path": ""}


def add_default_character(context: Any = None, name: str = dc.CHARACTER_NAME,
                          with_body: bool = True, use_cache: bool = True,
                          progress: Callable[[float], None] | None = None) -> Any:
    """The default character in the scene (see default_character.build_default_character),
    appended from the cache when it holds this Blender's and this code's build."""
    context = context or bpy.context
    step = progress or (lambda _v: None)
    if context.mode != 'OBJECT' and context.active_object is not None:
        bpy.ops.object.mode_set(mode='OBJECT')
    path = cache_path()
    if use_cache and path.is_file() and path.with_suffix(".json").is_file():
        step(0.2)
        try:
            rig = _append(path, with_body, name, context)
            LAST_SOURCE.update(source="cache", path=str(path))
            step(1.0)
            return rig
        except (OSError, ValueError, KeyError, RuntimeError) as exc:
            print(f"SignGen: rebuilding the default character ({exc})", file=sys.stderr)
    step(0.05)
    rig = dc.build_default_character(context, name=name, with_body=True)
    step(0.9)
    body = next((o for o in bpy.data.objects if o.parent == rig and o.type == 'MESH'), None)
    if use_cache:
        try:
            _write(rig, body, path)
        except OSError as exc:  # a read-only home: the character is there, just not cached
            print(f"SignGen: cannot cache the default character in {path}: {exc}",
                  file=sys.stderr)
    if not with_body and body is not None:
        mesh = body.data
        bpy.data.objects.remove(body, do_unlink=True)
        if mesh.users == 0:
            bpy.data.meshes.remove(mesh)
    LAST_SOURCE.update(source="built", path=str(path))
    step(1.0)
    return rig
