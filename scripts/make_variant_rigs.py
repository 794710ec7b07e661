"""Characters SignGen was never tuned on, made from the CC0 MPFB human: other proportions,
naming conventions, rest poses, bone rolls, importer-invented tails, object scales, facings
and finger counts. ../shared holds no Mixamo / Ready Player Me / 3ds Max Biped character, so
these stand in for them (they are the MPFB skeleton edited, not those companies' rigs).

    .venv/bin/python scripts/make_variant_rigs.py OUT_DIR [--only NAME ...] [--format fbx|blend]

writes OUT_DIR/NAME.fbx (default: through Blender's FBX exporter, so reading them back goes
through the FBX importer a user's download goes through) for every variant in VARIANTS, and
prints one JSON line naming the files. The meshes are dropped (an edited skeleton no longer
fits its skin), so the rig's nose is the solver's default, as on Blender's own Rigify.

Variants (armature space edits in edit mode, each applied to a subtree about its root head):
  rpm_tpose_bighands   Ready Player Me-style names (Mixamo's without a prefix), T rest pose,
                       hands x1.25, arms x0.92, finger tip bones (`*4`) added
  biped_longarms       3ds Max Biped names ('Bip01 L UpperArm', 'Bip01 L Finger11'), arms
                       x1.15, neck x0.75, every roll turned 90 deg, leaf tails pointing back
  mixamo_short_2bone   Mixamo names, 2-bone fingers (the third phalanges removed), arms x0.88,
                       hands x0.85, armature object at scale 0.01 (bones x100), facing +Y
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
import signgen_bootstrap  # noqa: E402

signgen_bootstrap.load_package()

import bpy  # noqa: E402
import mathutils  # noqa: E402

from signgen.app.blender.rig_files import load_rig_scene  # noqa: E402
from signgen.rigs.presets import PRESET_DIR, load_preset  # noqa: E402

BASE = signgen_bootstrap.SHARED / "rigs" / "mpfb_mixamo.glb"
PREFIX = "mixamorig:"
FINGERS = ("Thumb", "Index", "Middle", "Ring", "Pinky")

VARIANTS: dict[str, dict[str, Any]] = {
    "rpm_tpose_bighands": {"names": "plain", "tpose": True, "hand_scale": 1.25,
                           "arm_scale": 0.92, "tips": True},
    "biped_longarms": {"names": "biped", "arm_scale": 1.15, "neck_scale": 0.75,
                       "roll_deg": 90.0, "leaf_tails": True},
    "mixamo_short_2bone": {"names": "mixamo", "two_bone_fingers": True, "arm_scale": 0.88,
                           "hand_scale": 0.85, "object_scale": 0.01, "facing_deg": 180.0},
}


def _subtree(bone: Any) -> list[Any]:
    return [bone] + list(bone.children_recursive)


def _about(pivot: mathutils.Vector, linear: mathutils.Matrix) -> mathutils.Matrix:
    return (mathutils.Matrix.Translation(pivot) @ linear.to_4x4()
            @ mathutils.Matrix.Translation(-pivot))


def _transform_subtree(bone: Any, linear: mathutils.Matrix) -> None:
    """`linear` (3x3) applied to the bone and everything under it, about the bone's head
    (EditBone.transform keeps the rolls consistent with the turned axes)."""
    matrix = _about(bone.head.copy(), linear)
    for b in _subtree(bone):
        b.transform(matrix, scale=False, roll=True)


def _names(kind: str) -> dict[str, str]:
    """Mixamo bone name (no prefix) -> the variant's name, through the presets' roles."""
    if kind in ("plain", "mixamo"):
        return {}
    mixamo = load_preset(PRESET_DIR / "mixamo.json").bone_map
    biped = load_preset(PRESET_DIR / "biped.json").bone_map
    out = {}
    for role, names in mixamo.items():
        if role in biped:
            src = names if isinstance(names, str) else names[0]
            dst = biped[role] if isinstance(biped[role], str) else biped[role][0]
            out[src] = dst
    return out


def build(name: str) -> bpy.types.Object:
    """The variant `name` of VARIANTS in a fresh scene (its armature object)."""
    spec = VARIANTS[name]
    obj = load_rig_scene(str(BASE))
    for other in list(bpy.data.objects):
        if other.type == "MESH":
            bpy.data.objects.remove(other)
    bpy.context.view_layer.objects.active = obj
    obj.select_set(True)
    bpy.ops.object.mode_set(mode="EDIT")
    bones = obj.data.edit_bones
    for b in bones:
        b.use_connect = False

    def bone(stem: str) -> Any:
        return bones[PREFIX + stem]

    for side in ("Left", "Right"):
        arm = bone(f"{side}Arm")
        if spec.get("tpose"):
            # the upper arm turned up until it is horizontal
            d = bone(f"{side}ForeArm").head - arm.head
            level = mathutils.Vector((d.x, d.y, 0.0))
            _transform_subtree(arm, mathutils.Matrix.Rotation(d.angle(level), 3,
                                                              d.cross(level).normalized()))
        if "arm_scale" in spec:
            _transform_subtree(arm, mathutils.Matrix.Diagonal([spec["arm_scale"]] * 3))
        if "hand_scale" in spec:
            _transform_subtree(bone(f"{side}Hand"), mathutils.Matrix.Diagonal([spec["hand_scale"]] * 3))
        for finger in FINGERS:
            third = bones.get(f"{PREFIX}{side}Hand{finger}3")
            if third is None:
                continue
            if spec.get("two_bone_fingers"):
                bones.remove(third)
            elif spec.get("tips"):
                tip = bones.new(f"{PREFIX}{side}Hand{finger}4")
                tip.head = third.tail.copy()
                tip.tail = third.tail + 0.6 * (third.tail - third.head)
                tip.roll = third.roll
                tip.parent = third
    if "neck_scale" in spec:
        _transform_subtree(bone("Neck"), mathutils.Matrix.Diagonal([spec["neck_scale"]] * 3))
    if "roll_deg" in spec:
        for b in bones:
            b.roll += math.radians(spec["roll_deg"])
    if spec.get("leaf_tails"):
        # what an FBX importer without bone orientation does to bones without a child
        for b in bones:
            if not b.children:
                b.tail = b.head + mathutils.Vector((0.0, 0.02, 0.0))
    if "object_scale" in spec:
        grow = 1.0 / spec["object_scale"]
        for b in bones:
            b.transform(mathutils.Matrix.Diagonal([grow] * 3).to_4x4(), scale=False, roll=True)
    bpy.ops.object.mode_set(mode="OBJECT")
    if "object_scale" in spec:
        obj.scale = [spec["object_scale"]] * 3
    if "facing_deg" in spec:
        obj.rotation_mode = "XYZ"   # the glTF importer leaves quaternions
        obj.rotation_euler.z += math.radians(spec["facing_deg"])
    renames = _names(spec["names"])
    for b in obj.data.bones:
        stem = b.name[len(PREFIX):] if b.name.startswith(PREFIX) else b.name
        if spec["names"] == "plain":
            b.name = stem
        elif spec["names"] == "biped":
            b.name = "Bip01 " + renames.get(stem, stem)
    obj.name = obj.data.name = name
    bpy.context.view_layer.update()
    return obj


def write(obj: bpy.types.Object, path: Path, fmt: str) -> None:
    bpy.ops.object.select_all(action="DESELECT")
    obj.select_set(True)
    bpy.context.view_layer.objects.active = obj
    if fmt == "fbx":
        bpy.ops.export_scene.fbx(filepath=str(path), use_selection=True,
                                 object_types={"ARMATURE"}, add_leaf_bones=False,
                                 bake_anim=False)
    else:
        bpy.ops.wm.save_as_mainfile(filepath=str(path), copy=True)


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("--only", action="append", choices=sorted(VARIANTS))
    ap.add_argument("--format", default="fbx", choices=("fbx", "blend"))
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    files = {}
    for name in args.only or VARIANTS:
        path = args.out / f"{name}.{args.format}"
        write(build(name), path, args.format)
        files[name] = str(path)
    print(json.dumps({"variants": files}))
    return files


if __name__ == "__main__":
    main()
