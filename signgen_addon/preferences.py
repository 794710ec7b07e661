"""Add-on preferences: generator checkpoint, inference backend, default rig preset."""
from __future__ import annotations

import dataclasses

import bpy
from bpy.props import EnumProperty, StringProperty

from .properties import preset_items

# The extension's root package ("signgen" in tests, "bl_ext.<repo>.signgen" in Blender): the
# name Blender files add-on preferences under.
ADDON_ID: str = __package__.rsplit(".", 1)[0]

BACKENDS = (("auto", "Auto", "ONNX Runtime when installed, else PyTorch"),
            ("onnx", "ONNX Runtime", "Run the exported .onnx model with onnxruntime"),
            ("torch", "PyTorch", "Run the .pt checkpoint with PyTorch"))


class SIGNGEN_AP_preferences(bpy.types.AddonPreferences):
    bl_idname = ADDON_ID

    checkpoint_path: StringProperty(
        name="Checkpoint", subtype='FILE_PATH', default="",
        description="Generator checkpoint (.pt or .onnx); empty = the bundled model")
    backend: EnumProperty(name="Inference Backend", items=BACKENDS, default="auto",
                          description="How the generator runs")
    default_preset: EnumProperty(name="Default Rig Preset", items=preset_items,
                                 description="Rig preset used when the panel says Auto-detect "
                                 "and detection is unsure")
    lexicon_dirs: StringProperty(
        name="Extra Lexicon Folders", default="",
        description="Folders of extra lexicon signs for the planner, separated by ';'")

    def draw(self, _context: bpy.types.Context) -> None:
        layout = self.layout
        layout.use_property_split = True
        layout.prop(self, "checkpoint_path")
        layout.prop(self, "backend")
        layout.prop(self, "default_preset")
        layout.prop(self, "lexicon_dirs")


@dataclasses.dataclass(frozen=True)
class Prefs:
    """The preferences as plain values, defaults when the add-on is not installed through the
    Preferences (tests and batch scripts register the package directly)."""

    checkpoint_path: str = ""
    backend: str = "auto"
    default_preset: str = "AUTO"
    lexicon_dirs: tuple[str, ...] = ()


def get_prefs(context: bpy.types.Context | None = None) -> Prefs:
    context = context or bpy.context
    addon = context.preferences.addons.get(ADDON_ID)
    if addon is None or addon.preferences is None:
        return Prefs()
    p = addon.preferences
    dirs = tuple(d.strip() for d in p.lexicon_dirs.split(";") if d.strip())
    return Prefs(checkpoint_path=bpy.path.abspath(p.checkpoint_path) if p.checkpoint_path else "",
                 backend=p.backend, default_preset=p.default_preset, lexicon_dirs=dirs)


CLASSES = (SIGNGEN_AP_preferences,)
