"""Add-on preferences: generator checkpoint, inference backend, default rig preset."""
from __future__ import annotations

import bpy
from bpy.props import EnumProperty, StringProperty

from ..operators.common import ADDON_ID  # the operators read these (operators.common.get_prefs)
from .properties import preset_items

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


CLASSES = (SIGNGEN_AP_preferences,)
