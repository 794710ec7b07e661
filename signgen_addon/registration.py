"""Registers every bpy class of the extension, in dependency order, and removes them again."""
from __future__ import annotations

import importlib
import importlib.util
import sys

import bpy

# Modules that each expose `CLASSES` (a tuple of bpy classes) and optionally
# `register_extra()` / `unregister_extra()` for properties and handlers. Order matters:
# property groups before the properties that point at them, UI lists before panels.
_MODULE_NAMES: tuple[str, ...] = (
    "signgen_addon.properties",
    "signgen_addon.preferences",
    "signgen_addon.ui_lists",
    "operators.generate",
    "operators.bake_ops",
    "operators.io_ops",
    "operators.video_ops",
    "operators.character",
    "signgen_addon.panels",
)
# RIG-BAKE's viewport overlay (draw handler), registered after the classes when present.
_OVERLAY_MODULE = "signgen_addon.overlay"

_registered: list = []   # classes, in registration order, so unregister undoes exactly that
_extras: list = []       # modules whose register_extra ran
_overlay_on = False


def _package() -> str:
    return __package__.rsplit(".", 1)[0]


def _modules() -> list:
    return [importlib.import_module(f"{_package()}.{name}") for name in _MODULE_NAMES]


def _overlay():
    name = f"{_package()}.{_OVERLAY_MODULE}"
    if name not in sys.modules and importlib.util.find_spec(name) is None:
        return None
    return importlib.import_module(name)


def register() -> None:
    global _overlay_on
    try:
        for module in _modules():
            for cls in getattr(module, "CLASSES", ()):
                bpy.utils.register_class(cls)
                _registered.append(cls)
            if hasattr(module, "register_extra"):
                module.register_extra()
                _extras.append(module)
        overlay = _overlay()
        if overlay is not None and hasattr(overlay, "register_overlay"):
            overlay.register_overlay()
            _overlay_on = True
    except Exception:
        unregister()  # a half-registered add-on would leave classes behind
        raise


def unregister() -> None:
    global _overlay_on
    if _overlay_on:
        overlay = _overlay()
        if overlay is not None:
            overlay.unregister_overlay()
        _overlay_on = False
    while _extras:
        _extras.pop().unregister_extra()
    while _registered:
        cls = _registered.pop()
        if getattr(cls, "is_registered", True):
            bpy.utils.unregister_class(cls)
    # Generators hold model weights; drop them with the add-on.
    pipeline = sys.modules.get(f"{_package()}.operators.pipeline")
    if pipeline is not None:
        pipeline._GENERATORS.clear()
