"""Issue 15.6: messages that must not mislead. A linked rig's message names what works (and
following it works); a bad checkpoint never passes on torch's advice to unpickle it; backend
Auto never swaps a broken chosen .pt for the .onnx beside it."""
from __future__ import annotations

import os
import time
from pathlib import Path

import pytest

from signgen.model.errors import GeneratorError

ROOT = Path(__file__).resolve().parents[1]
BUNDLED = ROOT / "model" / "assets" / "bundled"


class Payload:  # an arbitrary pickled object: a checkpoint that would run code
    pass


def _no_unpickling_advice(message: str) -> None:
    for bad in ("weights_only", "Re-running", "trust the source", "add_safe_globals"):
        assert bad not in message, message


def test_checkpoint_errors_never_advise_unpickling(tmp_path):
    torch = pytest.importorskip("torch")
    from signgen.model.checkpoint import load_checkpoint
    evil = tmp_path / "evil.pt"
    torch.save({"format": "signgen-generator", "payload": Payload()}, evil)
    with pytest.raises(GeneratorError) as info:
        load_checkpoint(evil)
    assert str(info.value).startswith(f"{evil}: refused: the file holds a pickled Python object "
                                      "(") and "Payload" in str(info.value)
    _no_unpickling_advice(str(info.value))
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"garbage, not a checkpoint")
    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes(BUNDLED.with_suffix(".pt").read_bytes()[:5000])
    for path in (junk, truncated):
        with pytest.raises(GeneratorError, match=f"{path.name}: not a readable SignGen checkpoint"
                           ) as info:
            load_checkpoint(path)
        _no_unpickling_advice(str(info.value))
        assert info.value.__cause__ is None  # no torch traceback chained onto the report


def _pair(tmp_path: Path, pt: bytes | None, onnx: bytes | None) -> Path:
    """x.pt and x.onnx side by side; the .onnx written last (as an export is)."""
    x = tmp_path / "x.pt"
    if pt is not None:
        x.write_bytes(pt)
    if onnx is not None:
        x.with_suffix(".onnx").write_bytes(onnx)
        later = time.time() + 5
        os.utime(x.with_suffix(".onnx"), (later, later))
    return x


def test_auto_backend_names_the_broken_pt_the_user_chose(tmp_path):
    pytest.importorskip("onnxruntime")
    from signgen.model.inference import Generator
    x = _pair(tmp_path, b"not a checkpoint", BUNDLED.with_suffix(".onnx").read_bytes())
    with pytest.raises(GeneratorError) as info:
        Generator.load(x, backend="auto")
    assert str(info.value).startswith(f"{x}: not a readable SignGen checkpoint")
    assert ".onnx" not in str(info.value)


def test_auto_backend_uses_the_onnx_export_of_a_sound_pt_and_skips_a_stale_or_broken_one(
        tmp_path):
    pytest.importorskip("onnxruntime")
    pytest.importorskip("torch")
    from signgen.model.inference import Generator
    pt, onnx = BUNDLED.with_suffix(".pt").read_bytes(), BUNDLED.with_suffix(".onnx").read_bytes()
    for sub in ("fine", "broken", "stale"):
        (tmp_path / sub).mkdir()
    x = _pair(tmp_path / "fine", pt, onnx)
    assert Generator.load(x, backend="auto").info["backend"] == "onnx"
    broken = _pair(tmp_path / "broken", pt, b"not onnx")
    gen = Generator.load(broken, backend="auto")
    assert gen.info["backend"] == "torch" and gen.info["checkpoint"] == str(broken)
    stale = _pair(tmp_path / "stale", pt, onnx)
    older = time.time() - 3600
    os.utime(stale.with_suffix(".onnx"), (older, older))  # exported before the .pt changed
    assert Generator.load(stale, backend="auto").info["backend"] == "torch"


@pytest.mark.bpy
def test_a_linked_rig_message_says_what_works_and_it_does(addon, shared_rigs, tmp_path):
    bpy = pytest.importorskip("bpy")
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.import_scene.gltf(filepath=str(shared_rigs / "mpfb_game_engine.glb"))
    name = next(o.name for o in bpy.data.objects if o.type == 'ARMATURE')
    library = tmp_path / "library.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(library), copy=True)

    def link():
        bpy.ops.wm.read_factory_settings(use_empty=True)
        with bpy.data.libraries.load(str(library), link=True) as (_src, dst):
            dst.objects = [name]
        rig = dst.objects[0]
        bpy.context.scene.collection.objects.link(rig)
        return rig

    def sign(rig) -> set:
        bpy.context.view_layer.objects.active = rig
        rig.select_set(True)
        settings = bpy.context.scene.signgen
        settings.sign_language, settings.text = "sgg", "pizza"
        return bpy.ops.signgen.sign()

    advice = "Make Local > Selected Objects and Data"
    for kind in ("linked", "override"):
        rig = link()
        if kind == "override":  # what the old message recommended: refused as well
            rig = rig.override_create(remap_local_usages=True)
        with pytest.raises(RuntimeError, match=advice) as info:
            sign(rig)
        assert "create a library override" not in str(info.value)
        # Following the advice works.
        assert bpy.ops.object.make_local(type='SELECT_OBDATA') == {'FINISHED'}
        rig = bpy.data.objects[name]
        assert rig.library is None and rig.data.library is None
        assert sign(rig) == {'FINISHED'} and rig.animation_data.action is not None
