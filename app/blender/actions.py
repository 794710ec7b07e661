"""Action helpers that work on Blender 4.4+/5.0 slotted (layered) actions and on 4.2's legacy ones.

Blender 4.4 introduced slotted actions: an Action holds `slots` (one per animated ID) and
`layers -> strips -> channelbags`, and the F-curves live in a channelbag, not in
`action.fcurves` (which 5.0 removed). The choice is made by feature detection, never by
version number, so 4.2/4.3 (legacy `action.fcurves`) keep working.

Everything here uses the data API only (no `bpy.ops`), so a caller's operator stays one undo step.
"""
from __future__ import annotations

from typing import Any, Iterable

import bpy
import numpy as np

# RNA enum values of `Keyframe.interpolation`, as `foreach_set` wants them.
INTERPOLATION_VALUES: dict[str, int] = {"CONSTANT": 0, "LINEAR": 1, "BEZIER": 2}


def has_slotted_actions() -> bool:
    """True on Blender builds whose actions have slots and layers (4.4+)."""
    return hasattr(bpy.types.Action, "bl_rna") and "slots" in bpy.types.Action.bl_rna.properties \
        and "layers" in bpy.types.Action.bl_rna.properties


class ActionWriter:
    """Creates F-curves for one ID in one new action, on either action API.

    `ActionWriter(action, id_owner)` adds a slot (slotted API) bound to the ID's type and name,
    and one layer/keyframe strip/channelbag; `fcurve(path, index, group)` then creates curves.
    """

    def __init__(self, action: bpy.types.Action, owner: bpy.types.ID | None = None,
                 slot: Any = None) -> None:
        """A new slot for `owner`, or (slotted API) the existing `slot`'s channelbag."""
        self.action = action
        self.slot: Any = slot
        self._groups: dict[str, Any] = {}
        self._keyed: dict[tuple, bpy.types.FCurve] = {}   # keyed_fcurve's copy sources
        if has_slotted_actions():
            if self.slot is None:
                if owner is None:
                    raise ValueError("ActionWriter needs an owner ID or an existing slot")
                self.slot = action.slots.new(id_type=owner.id_type, name=owner.name)
            self._container = _ensure_channelbag(action, self.slot)
        else:  # Blender 4.2/4.3: the action's own F-curves and groups
            self._container = action
        self._can_copy = hasattr(self._container.fcurves, "new_from_fcurve")   # Blender 5.0+

    def remove_fcurve(self, curve: bpy.types.FCurve) -> None:
        self._container.fcurves.remove(curve)

    def remove_group(self, name: str) -> None:
        group = self._container.groups.get(name)
        if group is not None:
            self._container.groups.remove(group)
            self._groups.pop(name, None)

    @property
    def fcurves(self) -> Any:
        return self._container.fcurves

    def _group(self, name: str) -> Any:
        if name not in self._groups:
            existing = self._container.groups.get(name)
            self._groups[name] = existing if existing is not None else \
                self._container.groups.new(name)
        return self._groups[name]

    def fcurve(self, data_path: str, index: int = 0, group: str | None = None) -> bpy.types.FCurve:
        curve = self._container.fcurves.new(data_path, index=index)
        if group:
            curve.group = self._group(group)
        return curve

    def keyed_fcurve(self, data_path: str, index: int, group: str | None, co: np.ndarray,
                     modes: np.ndarray) -> bpy.types.FCurve:
        """A new F-curve holding the keys `co` (flat frame, value pairs) with interpolations
        `modes`. Where the API can copy a curve (Blender 5.0+: `new_from_fcurve`), a curve
        with the same index, frames and interpolations written before is copied and only the
        values are set: the keys' other fields are not written one RNA item at a time."""
        key = (index, co[0::2].tobytes(), modes.tobytes())
        source = self._keyed.get(key)
        if source is not None:
            curve = self._container.fcurves.new_from_fcurve(source, data_path=data_path)
            if group:
                curve.group = self._group(group)
            curve.keyframe_points.foreach_set("co", co)
            curve.update()  # sorts and recomputes the (auto) handles from the new keys
        else:
            curve = self.fcurve(data_path, index, group=group)
            _fill_keys(curve, co, modes)
            if self._can_copy:
                self._keyed[key] = curve
        return curve


def _ensure_channelbag(action: bpy.types.Action, slot: Any) -> Any:
    for layer in action.layers:
        for strip in layer.strips:
            bags = getattr(strip, "channelbags", None)
            if bags is None:
                continue
            for bag in bags:
                if bag.slot == slot:
                    return bag
            return bags.new(slot)
    layer = action.layers.new("Layer")
    return layer.strips.new(type="KEYFRAME").channelbags.new(slot)


def write_keys(curve: bpy.types.FCurve, frames: np.ndarray, values: np.ndarray,
               interpolation: str = "LINEAR") -> None:
    """Fill an empty F-curve in bulk: `keyframe_points.add(n)` + `foreach_set` (no per-key calls)."""
    frames = np.asarray(frames, dtype=np.float32).ravel()
    values = np.asarray(values, dtype=np.float32).ravel()
    if frames.shape != values.shape:
        raise ValueError(f"{curve.data_path}[{curve.array_index}]: {frames.size} frames but "
                         f"{values.size} values")
    co = np.empty(2 * frames.size, dtype=np.float32)
    co[0::2], co[1::2] = frames, values
    _fill_keys(curve, co, _interpolations(frames.size, interpolation))


def _fill_keys(curve: bpy.types.FCurve, co: np.ndarray, modes: np.ndarray) -> None:
    """Add len(modes) keys to an empty F-curve: positions `co` (flat frame, value pairs),
    interpolations `modes` (RNA values)."""
    points = curve.keyframe_points
    points.add(len(modes))
    points.foreach_set("co", co)
    points.foreach_set("interpolation", modes)
    curve.update()  # sorts and recomputes the (auto) handles from the new keys


def write_channels(writer: ActionWriter, data_path: str, frames: np.ndarray, channels: np.ndarray,
                   interpolation: str = "LINEAR", group: str | None = None) -> None:
    """`write_keys` for each column of (N, C) `channels` (indices 0..C-1 of `data_path`), with
    the key buffers of all columns built in one go (a bake writes ~4 curves per bone)."""
    frames = np.asarray(frames, dtype=np.float32).ravel()
    channels = np.asarray(channels, dtype=np.float32)
    n = frames.size
    if channels.ndim != 2 or channels.shape[0] != n:
        raise ValueError(f"{data_path}: {n} frames but channels of shape {channels.shape}")
    co = np.empty((channels.shape[1], 2 * n), dtype=np.float32)
    co[:, 0::2], co[:, 1::2] = frames, channels.T
    modes = _interpolations(n, interpolation)
    for k in range(channels.shape[1]):
        writer.keyed_fcurve(data_path, k, group, co[k], modes)


_MODES: dict[tuple[int, str], np.ndarray] = {}


def _interpolations(n: int, interpolation: str) -> np.ndarray:
    """(n,) int32 RNA values of `interpolation` (read-only, shared)."""
    modes = _MODES.get((n, interpolation))
    if modes is None:
        if len(_MODES) > 64:
            _MODES.clear()
        modes = _MODES[(n, interpolation)] = np.full(n, INTERPOLATION_VALUES[interpolation],
                                                     dtype=np.int32)
        modes.flags.writeable = False
    return modes


def read_keys(curve: bpy.types.FCurve) -> tuple[np.ndarray, np.ndarray]:
    """(frames, values) of every key of an F-curve, read in bulk."""
    n = len(curve.keyframe_points)
    co = np.empty(2 * n, dtype=np.float32)
    curve.keyframe_points.foreach_get("co", co)
    return co[0::2].copy(), co[1::2].copy()


def action_fcurves(action: bpy.types.Action, slot: Any = None) -> list[bpy.types.FCurve]:
    """All F-curves of `action` (for `slot` only, when given), on either action API."""
    if not has_slotted_actions():
        return list(action.fcurves)
    curves: list[bpy.types.FCurve] = []
    for layer in action.layers:
        for strip in layer.strips:
            for bag in getattr(strip, "channelbags", ()):
                if slot is None or bag.slot == slot:
                    curves.extend(bag.fcurves)
    return curves


def find_fcurve(action: bpy.types.Action, data_path: str, index: int = 0,
                slot: Any = None) -> bpy.types.FCurve | None:
    for curve in action_fcurves(action, slot):
        if curve.data_path == data_path and curve.array_index == index:
            return curve
    return None


def assign_action(owner: bpy.types.ID, action: bpy.types.Action, slot: Any = None) -> None:
    """Make `action` (and its `slot`, slotted API) the owner's active action."""
    anim = owner.animation_data or owner.animation_data_create()
    anim.action = action
    if slot is not None and hasattr(anim, "action_slot"):
        anim.action_slot = slot


def push_active_to_nla(owner: bpy.types.ID, *, track_name: str, mute: bool = True
                       ) -> bpy.types.NlaTrack | None:
    """Move the owner's active action (if any) onto a new NLA track, keeping the action intact.

    The track is muted by default so the new take plays exactly as baked; unmute it to blend.
    Returns the track, or None when there was no active action.
    """
    anim = owner.animation_data
    if anim is None or anim.action is None:
        return None
    action = anim.action
    slot = getattr(anim, "action_slot", None)
    track = anim.nla_tracks.new()
    track.name = track_name
    start = int(np.floor(action.frame_range[0]))
    strip = track.strips.new(action.name, start, action)
    if slot is not None and hasattr(strip, "action_slot"):
        strip.action_slot = slot
    track.mute = mute
    anim.action = None
    return track


def _truncate_utf8(text: str, max_bytes: int) -> str:
    return text.encode("utf-8")[:max_bytes].decode("utf-8", errors="ignore").rstrip()


def unique_action_name(base: str, existing: Iterable[str] | None = None) -> str:
    """`base`, or `base (2)`, `base (3)` ... : the first name no action has yet."""
    names = set(existing if existing is not None else (a.name for a in bpy.data.actions))
    base = _truncate_utf8(base.strip() or "SignGen take", 56)  # 4.x ID names hold 63 bytes
    if base not in names:
        return base
    k = 2
    while f"{base} ({k})" in names:
        k += 1
    return f"{base} ({k})"
