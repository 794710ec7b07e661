"""Registers every bpy class of the extension, in dependency order, and removes them again."""
from __future__ import annotations

import bpy

from ..app import keypoints
from ..operators import bake_ops, character, generate, io_ops, video_ops
from . import overlay, panels, preferences, properties, ui_lists

# Modules that each expose `CLASSES` (a tuple of bpy classes) and optionally
# `register_extra()` / `unregister_extra()` for properties and handlers. Order matters:
# property groups before the properties that point at them, UI lists before panels.
_MODULES = (properties, preferences, ui_lists, generate, bake_ops, io_ops, video_ops, character,
            panels)

_registered: list = []   # classes, in registration order, so unregister undoes exactly that
_extras: list = []       # modules whose register_extra ran
_overlay_on = False


def register() -> None:
    global _overlay_on
    try:
        for module in _MODULES:
            for cls in getattr(module, "CLASSES", ()):
                bpy.utils.register_class(cls)
                _registered.append(cls)
            if hasattr(module, "register_extra"):
                module.register_extra()
                _extras.append(module)
        # The viewport overlay (a draw handler) after the classes; none in background mode.
        _overlay_on = overlay.register_overlay()
    except Exception:
        unregister()  # a half-registered add-on would leave classes behind
        raise


def unregister() -> None:
    global _overlay_on
    if _overlay_on:
        overlay.unregister_overlay()
        _overlay_on = False
    while _extras:
        _extras.pop().unregister_extra()
    while _registered:
        cls = _registered.pop()
        if getattr(cls, "is_registered", True):
            bpy.utils.unregister_class(cls)
    keypoints.clear_generators()  # generators hold model weights; drop them with the add-on
