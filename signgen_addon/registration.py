"""Registers every bpy class of the extension, in dependency order, and removes them again."""
from __future__ import annotations

import bpy

# Modules that each expose `CLASSES` (a tuple of bpy classes) and optionally
# `register_extra()` / `unregister_extra()` for properties and handlers.
_MODULE_NAMES: tuple[str, ...] = ()


def _modules() -> list:
    import importlib
    package = __package__.rsplit(".", 1)[0]
    return [importlib.import_module(f"{package}.{name}") for name in _MODULE_NAMES]


def register() -> None:
    for module in _modules():
        for cls in getattr(module, "CLASSES", ()):
            bpy.utils.register_class(cls)
        if hasattr(module, "register_extra"):
            module.register_extra()


def unregister() -> None:
    for module in reversed(_modules()):
        if hasattr(module, "unregister_extra"):
            module.unregister_extra()
        for cls in reversed(getattr(module, "CLASSES", ())):
            bpy.utils.unregister_class(cls)
