"""Show KALS violations on a baked rig, and take every trace of them off again.

`apply_highlights(obj, kals_result, bone_for_joint)` adds, for the rig's current take:
  * a timeline marker "KALS <rule> <joint>" at the first frame of every violating span
    ("KALS <layer> <rule> <joint>" for spans that carry a `layer`, as the pipeline's do);
  * a 0/1 pose-bone custom property `signgen_kals` per violating bone, keyed with constant
    interpolation (Graph Editor / Dope Sheet show exactly when each bone violates);
  * the bone coloured red on exactly those frames (see "colour" below);
  * optionally a small red sphere parented to each violating bone whose viewport and render
    visibility are keyed to the violating frames (for batch renders, where bone colours are
    not drawn);
  * a JSON report with every span (rule, joint, bone, keypoint and scene frames, peak), and,
    when given, the merged rows of core.violations with their severities and a per-rule summary.
`clear_highlights(obj)` restores the rig exactly: markers, custom properties, colours, F-curves,
objects, meshes, materials, actions and the collection it created are removed or put back.

Colour: `PoseBone.color.palette` is not animatable, but the custom colours of a bone colour
set (`color.custom.normal/select/active`) are. A violating bone's palette is switched to
CUSTOM for the take and its three custom colours are keyed (constant interpolation): red on
violating frames, the bone's own look (its custom set, its theme set, or the theme's default
pose-bone colours) on the others. This is plain animation data: it plays back, scrubs and
survives save/reload with or without the add-on, and costs no frame-change handler.

What was changed is recorded as JSON in the object's `signgen_highlight` property.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Mapping

import bmesh
import bpy
import numpy as np

from ...core.skeleton import FPS
from . import actions as act

RECORD_KEY = "signgen_highlight"
PROP = "signgen_kals"
GROUP = "SignGen KALS"
MARKER_PREFIX = "KALS "
RED = (1.0, 0.05, 0.05)
COLOR_FIELDS = ("normal", "select", "active")


class HighlightError(RuntimeError):
    """The highlights cannot be applied or cleared; the message says why."""


def _escape(name: str) -> str:
    return bpy.utils.escape_identifier(name)


def _prop_path(bone: str) -> str:
    return f'pose.bones["{_escape(bone)}"]["{PROP}"]'


def _color_path(bone: str, field: str) -> str:
    return f'pose.bones["{_escape(bone)}"].color.custom.{field}'


# ---------------------------------------------------------------- frames

def take_timing(obj: Any, start_frame: int | None, scene_fps: float | None,
                source_fps: float | None, action: Any = None) -> tuple[int, float, float]:
    """(start frame, scene fps, keypoint fps) of the take: arguments first, then what
    `app.blender.bake.bake_result` stored on the take's action (`action`, else the active one),
    then scene / 25 fps defaults."""
    if action is None:
        action = obj.animation_data.action if obj.animation_data else None
    stored = action if action is not None else {}
    render = bpy.context.scene.render
    start = start_frame if start_frame is not None else int(stored.get("signgen_start_frame", 1))
    fps = scene_fps if scene_fps is not None else float(
        stored.get("signgen_scene_fps", render.fps / render.fps_base))
    src = source_fps if source_fps is not None else float(stored.get("signgen_source_fps", FPS))
    return start, fps, src


def span_scene_frames(start: int, end: int, ratio: float) -> tuple[int, int]:
    """Keypoint span [start, end] (inclusive) -> scene frame offsets [on, off) covering the same
    time, at least one scene frame long (a 1-frame violation never falls between frames)."""
    on = int(round(start * ratio))
    off = max(int(round((end + 1) * ratio)), on + 1)
    return on, off


def flags_to_keys(flags: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """0/1 per frame -> (frame offsets, values) of the constant keys that reproduce it."""
    flags = np.asarray(flags, dtype=np.float32)
    change = np.flatnonzero(np.diff(flags)) + 1
    idx = np.concatenate([[0], change])
    return idx.astype(np.float64), flags[idx]


# ---------------------------------------------------------------- colours

def _theme_colors(palette: str) -> dict[str, tuple[float, float, float]]:
    """The colours a bone with `palette` is drawn with, for the non-violating frames."""
    theme = bpy.context.preferences.themes[0]
    if palette.startswith("THEME"):
        color_set = theme.bone_color_sets[int(palette[5:]) - 1]
        return {f: tuple(getattr(color_set, f)) for f in COLOR_FIELDS}
    view = theme.view_3d  # DEFAULT: the theme's own pose-bone colours
    return {"normal": tuple(view.wire), "select": tuple(view.bone_pose),
            "active": tuple(view.bone_pose_active)}


def _color_state(pose_bone: Any) -> dict:
    color = pose_bone.color
    return {"palette": color.palette,
            "custom": {f: list(getattr(color.custom, f)) for f in COLOR_FIELDS},
            "show_colored_constraints": bool(color.custom.show_colored_constraints)}


# ---------------------------------------------------------------- markers (spheres)

def _red_material(record: dict) -> bpy.types.Material:
    mat = bpy.data.materials.new("SignGen KALS red")
    record["materials"].append(mat.name)
    mat.diffuse_color = (*RED, 1.0)
    tree = getattr(mat, "node_tree", None)
    if tree is None and hasattr(mat, "use_nodes"):
        mat.use_nodes = True
        tree = mat.node_tree
    shader = tree.nodes.get("Principled BSDF") if tree is not None else None
    if shader is not None:
        shader.inputs["Base Color"].default_value = (*RED, 1.0)
        emission = shader.inputs.get("Emission Color") or shader.inputs.get("Emission")
        if emission is not None:
            emission.default_value = (*RED, 1.0)
        strength = shader.inputs.get("Emission Strength")
        if strength is not None:
            strength.default_value = 2.0
    return mat


def _sphere_mesh(name: str, radius: float, record: dict) -> bpy.types.Mesh:
    mesh = bpy.data.meshes.new(name)
    record["meshes"].append(mesh.name)
    bm = bmesh.new()
    bmesh.ops.create_uvsphere(bm, u_segments=12, v_segments=8, radius=radius)
    bm.to_mesh(mesh)
    bm.free()
    return mesh


def _add_sphere(obj: Any, bone: str, frames: np.ndarray, values: np.ndarray,
                collection: Any, material: Any, record: dict) -> None:
    data_bone = obj.data.bones[bone]
    mesh = _sphere_mesh(f"SignGen KALS {bone}", max(0.3 * data_bone.length, 1e-3), record)
    mesh.materials.append(material)
    sphere = bpy.data.objects.new(f"SignGen KALS {bone}", mesh)
    record["objects"].append(sphere.name)
    collection.objects.link(sphere)
    sphere.parent = obj
    sphere.parent_type = "BONE"
    sphere.parent_bone = bone
    sphere.location = (0.0, -data_bone.length, 0.0)  # bone parenting starts at the tail
    action = bpy.data.actions.new(f"SignGen KALS {bone}")
    record["actions"].append(action.name)
    writer = act.ActionWriter(action, sphere)
    hidden = 1.0 - values
    for path in ("hide_viewport", "hide_render"):
        act.write_keys(writer.fcurve(path, 0, group=GROUP), frames, hidden, "CONSTANT")
    act.assign_action(sphere, action, writer.slot)


# ---------------------------------------------------------------- apply / clear

def _slot_for(obj: Any, action: Any) -> Any:
    """The slot of `action` that animates `obj`: the assigned one, the one an NLA strip of
    `obj` uses, the one named after it, or the action's only slot (None on legacy actions)."""
    if not act.has_slotted_actions():
        return None
    anim = obj.animation_data
    if anim is not None:
        if anim.action == action and getattr(anim, "action_slot", None) is not None:
            return anim.action_slot
        for track in anim.nla_tracks:
            for strip in track.strips:
                if strip.action == action and getattr(strip, "action_slot", None) is not None:
                    return strip.action_slot
    named = [s for s in action.slots if s.identifier == "OB" + obj.name]
    if named:
        return named[0]
    return action.slots[0] if len(action.slots) == 1 else None


def apply_highlights(obj: Any, kals_result: Any, bone_for_joint: Mapping[str, str], *,
                     start_frame: int | None = None, scene_fps: float | None = None,
                     source_fps: float | None = None, markers: bool = True,
                     spheres: bool = False, report_path: str | Path | None = None,
                     action: Any = None, violations: list | None = None) -> dict:
    """Highlight `kals_result.spans` on armature `obj` (joint name -> bone via `bone_for_joint`);
    returns the report dict (also written to `report_path` as JSON when given).

    Frames: keypoint frame i is scene frame `start + i * scene_fps / source_fps`, with the
    timing of the take `app.blender.bake.bake_result` made unless given. The keyed highlight curves go
    into `action` (the take, e.g. when it plays from an NLA strip) or else the rig's active
    action (a new "SignGen KALS" action when it has none). Earlier highlights on `obj` are
    cleared first.

    `violations`: core.violations rows of the same spans (merged, with severities); the report
    then holds them as "violations" (scene frames, worst first) and a per-rule "summary"."""
    if obj is None or getattr(obj, "type", None) != "ARMATURE":
        raise HighlightError(f"{getattr(obj, 'name', obj)!r} is not an armature object")
    if obj.library is not None or obj.override_library is not None:
        raise HighlightError(f"rig {obj.name!r} is linked or a library override: make it local "
                             "to highlight violations on it")
    for joint, bone in bone_for_joint.items():
        if obj.pose.bones.get(bone) is None:
            raise HighlightError(f"rig {obj.name!r} has no bone {bone!r} (mapped from joint "
                                 f"{joint!r})")
    clear_highlights(obj)
    start, fps, src = take_timing(obj, start_frame, scene_fps, source_fps, action)
    ratio = fps / src
    spans = list(getattr(kals_result, "spans", []))
    num_frames = int(np.asarray(kals_result.joint_flags).shape[0])
    num_scene = max(span_scene_frames(0, num_frames - 1, ratio)[1], 1)
    scene = bpy.context.scene

    record: dict[str, Any] = {"markers": [], "bones": {}, "objects": [], "meshes": [],
                              "materials": [], "actions": [], "collection": None,
                              "action": None, "slot": None, "created_action": False,
                              "created_anim_data": obj.animation_data is None}
    per_bone: dict[str, np.ndarray] = {}
    entries, unmapped = [], set()
    for span in spans:
        on, off = span_scene_frames(span.start, span.end, ratio)
        bone = bone_for_joint.get(span.joint)
        if bone is None:
            unmapped.add(span.joint)
        else:
            flags = per_bone.setdefault(bone, np.zeros(num_scene, dtype=np.float32))
            flags[on:min(off, num_scene)] = 1.0
        entry = span.to_dict()
        entry.update(bone=bone, scene_start=start + on, scene_end=start + off - 1)
        entries.append(entry)
        if markers:
            layer = getattr(span, "layer", "")  # layered spans: "KALS <layer> <rule> <joint>"
            name = f"{MARKER_PREFIX}{layer + ' ' if layer else ''}{span.rule} {span.joint}"
            scene.timeline_markers.new(name, frame=start + on)
            record["markers"].append([name, start + on])

    if per_bone:
        anim = obj.animation_data or obj.animation_data_create()
        if action is not None:
            slot = _slot_for(obj, action)
            if act.has_slotted_actions() and slot is None:
                raise HighlightError(f"action {action.name!r} has no slot for rig {obj.name!r}")
            writer = act.ActionWriter(action, obj, slot=slot)
        elif anim.action is None:
            action = bpy.data.actions.new(f"SignGen KALS {obj.name}")
            writer = act.ActionWriter(action, obj)
            act.assign_action(obj, action, writer.slot)
            record["created_action"] = True
        else:
            action = anim.action
            slot = getattr(anim, "action_slot", None)
            if act.has_slotted_actions() and slot is None:
                raise HighlightError(f"rig {obj.name!r}: its action {action.name!r} has no slot "
                                     "assigned; assign one in the Action editor first")
            writer = act.ActionWriter(action, obj, slot=slot)
        record["action"] = action.name
        record["slot"] = writer.slot.identifier if writer.slot is not None else None
        for bone, flags in per_bone.items():
            pose_bone = obj.pose.bones[bone]
            record["bones"][bone] = _color_state(pose_bone)
            frames, values = flags_to_keys(flags)
            frames = frames + start
            pose_bone[PROP] = int(flags[0])
            pose_bone.id_properties_ui(PROP).update(min=0, max=1, description=(
                "1 on frames where SignGen's KALS check flags this bone"))
            act.write_keys(writer.fcurve(_prop_path(bone), 0, group=GROUP), frames, values,
                           "CONSTANT")
            own = _theme_colors(record["bones"][bone]["palette"]) \
                if record["bones"][bone]["palette"] != "CUSTOM" else \
                {f: tuple(v) for f, v in record["bones"][bone]["custom"].items()}
            pose_bone.color.palette = "CUSTOM"
            for field in COLOR_FIELDS:
                base = np.asarray(own[field], dtype=np.float64)
                for k in range(3):
                    channel = np.where(values > 0.5, RED[k], base[k])
                    act.write_keys(writer.fcurve(_color_path(bone, field), k, group=GROUP),
                                   frames, channel, "CONSTANT")
        if spheres:
            collection = bpy.data.collections.new("SignGen KALS markers")
            record["collection"] = collection.name
            scene.collection.children.link(collection)
            material = _red_material(record)
            for bone, flags in per_bone.items():
                frames, values = flags_to_keys(flags)
                _add_sphere(obj, bone, frames + start, values, collection, material, record)

    obj[RECORD_KEY] = json.dumps(record)
    report = {"rig": obj.name, "action": record["action"], "start_frame": start,
              "scene_fps": fps, "source_fps": src, "num_frames": num_frames,
              "kvr": float(getattr(kals_result, "kvr", float("nan"))),
              "num_spans": len(entries), "violating_bones": sorted(per_bone),
              "unmapped_joints": sorted(unmapped), "spans": entries}
    if violations is not None:
        from ...core import violations as viol
        report["violations"] = viol.records(violations, start, ratio)
        report["summary"] = [s.to_dict() for s in viol.summarize(violations)]
    if report_path is not None:
        Path(report_path).write_text(json.dumps(report, indent=2), encoding="utf-8")
    return report


def has_highlights(obj: Any) -> bool:
    return obj is not None and RECORD_KEY in obj.keys()


def highlighted_bones(obj: Any) -> list[str]:
    if not has_highlights(obj):
        return []
    return list(json.loads(obj[RECORD_KEY])["bones"])


def clear_highlights(obj: Any) -> None:
    """Remove everything `apply_highlights` added to `obj` and the scene, restoring colours."""
    if not has_highlights(obj):
        return
    record = json.loads(obj[RECORD_KEY])
    scene = bpy.context.scene
    for name, frame in record["markers"]:
        for marker in scene.timeline_markers:
            if marker.name == name and marker.frame == frame:
                scene.timeline_markers.remove(marker)
                break
    action = bpy.data.actions.get(record["action"]) if record["action"] else None
    if action is not None:
        slot = None
        if act.has_slotted_actions() and record["slot"]:
            slot = next((s for s in action.slots if s.identifier == record["slot"]), None)
        if slot is not None or not act.has_slotted_actions():
            writer = act.ActionWriter(action, slot=slot) if slot is not None else \
                act.ActionWriter(action, obj)
            paths = set()
            for bone in record["bones"]:
                paths.add(_prop_path(bone))
                paths.update(_color_path(bone, f) for f in COLOR_FIELDS)
            for curve in list(writer.fcurves):
                if curve.data_path in paths:
                    writer.remove_fcurve(curve)
            writer.remove_group(GROUP)
        if record["created_action"]:
            anim = obj.animation_data
            if anim is not None and anim.action == action:
                anim.action = None
            bpy.data.actions.remove(action)
    for bone, state in record["bones"].items():
        pose_bone = obj.pose.bones.get(bone)
        if pose_bone is None:
            continue
        if PROP in pose_bone.keys():
            del pose_bone[PROP]
        pose_bone.color.palette = state["palette"]
        for field in COLOR_FIELDS:
            setattr(pose_bone.color.custom, field, state["custom"][field])
        pose_bone.color.custom.show_colored_constraints = state["show_colored_constraints"]
    for name in record["objects"]:
        if (o := bpy.data.objects.get(name)) is not None:
            bpy.data.objects.remove(o)
    for name in record["actions"]:
        if (a := bpy.data.actions.get(name)) is not None:
            bpy.data.actions.remove(a)
    for name in record["meshes"]:
        if (m := bpy.data.meshes.get(name)) is not None:
            bpy.data.meshes.remove(m)
    for name in record["materials"]:
        if (m := bpy.data.materials.get(name)) is not None:
            bpy.data.materials.remove(m)
    if record["collection"] and (c := bpy.data.collections.get(record["collection"])):
        bpy.data.collections.remove(c)
    if record["created_anim_data"] and obj.animation_data is not None \
            and obj.animation_data.action is None and not obj.animation_data.nla_tracks \
            and not obj.animation_data.drivers:
        obj.animation_data_clear()
    del obj[RECORD_KEY]
