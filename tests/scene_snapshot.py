"""A comparable snapshot of everything a SignGen operator may change in a .blend, for tests
that check a refused operator changed NOTHING (issue 15): exact values, no tolerances.

    before = snapshot(); <refused operator>; assert_unchanged(before)

Covered: every object (type, parent, data, library, matrix_world/matrix_basis, pose bones'
transforms and custom properties, active action + slot, NLA tracks and strips), every action
(name, fake user, custom properties, every F-curve's path/index/keys/interpolation), meshes,
collections, the scene (frame range, current frame, fps, markers, the stored keypoint clip and
the SignGen settings a take writes).
"""
from __future__ import annotations

from typing import Any

import bpy


def _matrix(m: Any) -> tuple:
    return tuple(tuple(float(v) for v in row) for row in m)


def _idprops(owner: Any) -> tuple:
    out = []
    for key in sorted(owner.keys()):
        value = owner[key]
        value = value.to_dict() if hasattr(value, "to_dict") else (
            value.to_list() if hasattr(value, "to_list") else value)
        out.append((key, repr(value)))
    return tuple(out)


def _fcurves(action: Any) -> tuple:
    curves = []
    if hasattr(action, "layers") and "layers" in action.bl_rna.properties:
        for layer in action.layers:
            for strip in layer.strips:
                for bag in getattr(strip, "channelbags", ()):
                    curves += [(bag.slot.identifier if bag.slot else "", c) for c in bag.fcurves]
    else:  # Blender 4.2/4.3
        curves = [("", c) for c in action.fcurves]
    out = []
    for slot, c in curves:
        keys = tuple((tuple(k.co), k.interpolation, tuple(k.handle_left), tuple(k.handle_right))
                     for k in c.keyframe_points)
        out.append((slot, c.data_path, c.array_index, c.group.name if c.group else "",
                    c.mute, keys))
    return tuple(sorted(out, key=lambda x: x[:3]))


def _animation(obj: Any) -> tuple:
    anim = obj.animation_data
    if anim is None:
        return ()
    slot = getattr(anim, "action_slot", None)
    tracks = tuple(
        (t.name, t.mute, t.is_solo, t.lock,
         tuple((s.name, s.action.name if s.action else None, s.frame_start, s.frame_end,
                s.blend_type, s.influence, s.mute, s.extrapolation) for s in t.strips))
        for t in anim.nla_tracks)
    return (anim.action.name if anim.action else None, slot.identifier if slot else None,
            getattr(anim, "use_tweak_mode", False), tracks)


def _object(obj: Any) -> tuple:
    pose = ()
    if obj.type == 'ARMATURE' and obj.pose is not None:
        pose = tuple((b.name, _matrix(b.matrix_basis), b.rotation_mode, _idprops(b),
                      tuple(c.name for c in b.constraints)) for b in obj.pose.bones)
    return (obj.name, obj.type, obj.parent.name if obj.parent else None,
            obj.data.name if obj.data else None, obj.library.filepath if obj.library else None,
            obj.mode, _matrix(obj.matrix_world), _matrix(obj.matrix_basis), _idprops(obj),
            tuple(m.name for m in getattr(obj, "modifiers", ())), _animation(obj), pose,
            tuple(c.name for c in obj.users_collection))


def snapshot() -> dict[str, Any]:
    scene = bpy.context.scene
    settings = getattr(scene, "signgen", None)
    stored = scene.get("signgen_keypoints")
    return {
        "objects": tuple(_object(o) for o in sorted(bpy.data.objects, key=lambda o: o.name)),
        "actions": tuple((a.name, a.use_fake_user, _idprops(a), _fcurves(a),
                          tuple(s.identifier for s in getattr(a, "slots", ())))
                         for a in sorted(bpy.data.actions, key=lambda a: a.name)),
        "meshes": tuple(sorted((m.name, len(m.vertices)) for m in bpy.data.meshes)),
        "collections": tuple(sorted((c.name, tuple(sorted(o.name for o in c.objects)))
                                    for c in bpy.data.collections)),
        "scene": (scene.name, scene.frame_start, scene.frame_end, scene.frame_current,
                  scene.render.fps, scene.render.fps_base,
                  tuple((m.name, m.frame) for m in scene.timeline_markers)),
        "stored_clip": repr(stored.to_dict()) if stored is not None else None,
        "settings": None if settings is None else (
            settings.last_action, settings.keypoints_label, settings.plan_words,
            settings.detected_preset, settings.detection_message,
            tuple((v.rule, v.joint, v.bone, v.rig, v.frame_start, v.frame_end, v.peak)
                  for v in settings.violations)),
    }


def assert_unchanged(before: dict[str, Any]) -> None:
    """Fail naming the parts of the snapshot that differ."""
    after = snapshot()
    changed = [key for key in before if before[key] != after[key]]
    assert not changed, f"the scene changed: {changed}"
