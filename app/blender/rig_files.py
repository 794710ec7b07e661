"""bpy edge: load a rig into a fresh factory scene (for benchmarks, measurements and tests).

The batch script opens a `.blend` as the scene itself (the user's file stays whole); this
helper instead appends its objects into an empty scene, so every run measures the rig alone.
"""
from __future__ import annotations

from pathlib import Path

import bpy

from ...rigs.rig_model import RigError

# Names that ask for Blender's own Rigify human, generated on the spot.
RIGIFY_SPECS = ("rigify", "blender-rigify-human")


def load_rig_scene(spec: str) -> bpy.types.Object:
    """A fresh scene holding the rig; returns its armature (the one with most bones).

    `spec`: one of RIGIFY_SPECS, or a .glb/.gltf/.fbx file, or a .blend (objects appended).
    """
    bpy.ops.wm.read_factory_settings(use_empty=True)
    if spec in RIGIFY_SPECS:
        import addon_utils
        addon_utils.enable("rigify", default_set=True)
        bpy.ops.object.armature_human_metarig_add()
        metarig = bpy.context.object
        bpy.ops.pose.rigify_generate()
        rig = bpy.context.object
        bpy.data.objects.remove(metarig)
        return rig
    path = Path(spec)
    if not path.is_file():
        raise RigError(f"rig {spec}: no such file")
    suffix = path.suffix.lower()
    if suffix in (".glb", ".gltf"):
        bpy.ops.import_scene.gltf(filepath=str(path))
    elif suffix == ".fbx":
        bpy.ops.import_scene.fbx(filepath=str(path))
    elif suffix == ".blend":
        with bpy.data.libraries.load(str(path), link=False) as (src, dst):
            dst.objects = list(src.objects)
        for obj in dst.objects:
            if obj is not None:
                bpy.context.scene.collection.objects.link(obj)
    else:
        raise RigError(f"rig {spec}: expected .glb, .gltf, .fbx, .blend or 'rigify'")
    arms = [o for o in bpy.data.objects if o.type == "ARMATURE" and o.library is None]
    if not arms:
        raise RigError(f"rig {spec}: no armature in the file")
    return max(arms, key=lambda o: len(o.data.bones))
