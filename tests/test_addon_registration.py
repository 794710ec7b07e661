"""Registering the extension adds its classes and properties; unregistering leaves nothing
behind. The panels draw against the real RNA (every property and operator they show exists)."""
from __future__ import annotations

import sys

import pytest

bpy = pytest.importorskip("bpy")

pytestmark = pytest.mark.bpy

OPERATORS = ("generate", "sign", "retarget_bake", "import_keypoints", "export",
             "clear_highlights", "detect_rig", "jump_to_violation", "add_default_character")


def _signgen_types() -> set[str]:
    return {name for name in dir(bpy.types) if "SIGNGEN" in name.upper()}


def _handler_counts() -> dict[str, int]:
    return {name: len(getattr(bpy.app.handlers, name)) for name in dir(bpy.app.handlers)
            if not name.startswith("_") and isinstance(getattr(bpy.app.handlers, name), list)}


def _operator_registered(name: str) -> bool:
    try:
        getattr(bpy.ops.signgen, name).get_rna_type()
        return True
    except KeyError:
        return False


@pytest.fixture
def package():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    package = sys.modules["signgen"]
    if hasattr(bpy.types.Scene, "signgen"):  # another test left it registered
        package.unregister()
    return package


def test_register_unregister_leaves_nothing_behind(package):
    types_before, handlers_before = _signgen_types(), _handler_counts()
    assert not hasattr(bpy.types.Scene, "signgen")
    for _cycle in range(2):  # a second cycle proves the first one cleaned up completely
        package.register()
        assert hasattr(bpy.types.Scene, "signgen")
        assert all(_operator_registered(op) for op in OPERATORS)
        assert {"SIGNGEN_PT_main", "SIGNGEN_UL_violations"} <= _signgen_types()
        groups = sys.modules["signgen.signgen_addon.properties"].CLASSES
        assert all(cls.is_registered for cls in groups)
        assert bpy.context.scene.signgen.sign_language == "gsg"
        package.unregister()
        assert not hasattr(bpy.types.Scene, "signgen")
        assert not any(_operator_registered(op) for op in OPERATORS)
        assert _signgen_types() == types_before
        assert not any(cls.is_registered for cls in groups)
        assert _handler_counts() == handlers_before


def test_sign_language_sets_a_matching_spoken_language(package):
    package.register()
    try:
        settings = bpy.context.scene.signgen
        settings.sign_language = "ase"
        assert settings.spoken_language == "en"
        settings.spoken_language = "de"  # the user may still override it
        assert settings.spoken_language == "de"
        items = sys.modules["signgen.signgen_addon.properties"].preset_items(settings, bpy.context)
        assert items[0][0] == "AUTO" and "Mixamo" in [i[0] for i in items]
        settings.preset = "Mixamo"  # Blender checks the value against the callback's items
        assert settings.preset == "Mixamo"
    finally:
        package.unregister()


class _OpProps:
    """Stands in for an operator button's properties: only real ones can be set."""

    def __init__(self, rna) -> None:
        object.__setattr__(self, "_rna", rna)

    def __setattr__(self, name, value) -> None:
        assert name in self._rna.properties, f"operator has no property {name}"


class _Layout:
    """Stands in for UILayout and checks every call against the real RNA."""

    def __init__(self) -> None:
        self.shown: list[str] = []
        self.use_property_split = False
        self.active = True
        self.scale_y = 1.0
        self.alignment = 'EXPAND'

    def _child(self, *_a, **_k) -> "_Layout":
        child = _Layout()
        child.shown = self.shown
        return child

    row = column = box = split = _child

    def prop(self, data, name, **_k) -> None:
        assert name in data.bl_rna.properties, f"{type(data).__name__} has no property {name}"
        self.shown.append(f"prop:{name}")

    def operator(self, idname, **_k) -> None:
        module, op = idname.split(".")
        rna = getattr(getattr(bpy.ops, module), op).get_rna_type()  # KeyError if unregistered
        self.shown.append(f"op:{idname}")
        return _OpProps(rna)

    def label(self, **_k) -> None:
        self.shown.append("label")

    def template_list(self, list_type, _id, data, prop, active_data, active_prop, **_k) -> None:
        assert hasattr(bpy.types, list_type)
        assert prop in data.bl_rna.properties and active_prop in active_data.bl_rna.properties
        self.shown.append(f"list:{prop}")


def test_panels_draw_only_real_properties_and_operators(package):
    package.register()
    try:
        panels = sys.modules["signgen.signgen_addon.panels"]
        settings = bpy.context.scene.signgen
        bpy.ops.object.armature_add()
        v = settings.violations.add()
        v.rule, v.joint, v.bone = "torso", "left_wrist", "Bone"
        settings["violation_index"] = 0
        shown: list[str] = []
        for use_text_block in (False, True):
            settings.use_text_block = use_text_block
            for cls in panels.CLASSES:
                assert cls.bl_space_type == 'VIEW_3D' and cls.bl_category == "SignGen"
                layout = _Layout()
                panel = type("P", (), {"layout": layout})()
                cls.draw(panel, bpy.context)
                if hasattr(cls, "draw_header"):
                    cls.draw_header(panel, bpy.context)
                shown += layout.shown
        lists = sys.modules["signgen.signgen_addon.ui_lists"]
        row = _Layout()
        fake_list = type("L", (), {"layout_type": 'DEFAULT'})()
        lists.SIGNGEN_UL_violations.draw_item(fake_list, bpy.context, row, settings, v, 0,
                                              settings, "violation_index")
        # rule icon + bone (a jump button, for its tooltip) and frames
        assert row.shown == ["op:signgen.jump_to_violation", "label"]
        for expected in ("op:signgen.sign", "op:signgen.generate", "op:signgen.retarget_bake",
                         "op:signgen.import_keypoints", "op:signgen.export",
                         "op:signgen.clear_highlights", "prop:text", "prop:text_block",
                         "prop:target_rig", "prop:preset", "prop:start_frame", "prop:speed",
                         "prop:seed", "prop:bone_tolerance", "prop:symmetry_check",
                         "prop:output_mode", "prop:fps_mode", "list:violations",
                         "prop:violation_layer", "prop:violation_rule",
                         "prop:violation_min_score"):
            assert expected in shown, expected
    finally:
        package.unregister()


def test_preferences_fall_back_to_defaults_when_not_installed(package):
    package.register()
    try:
        prefs = sys.modules["signgen.signgen_addon.preferences"]
        got = sys.modules["signgen.operators.common"].get_prefs(bpy.context)
        assert (got.checkpoint_path, got.backend, got.default_preset) == ("", "auto", "AUTO")
        assert prefs.SIGNGEN_AP_preferences.bl_idname == "signgen"
    finally:
        package.unregister()


def test_buttons_grey_out_until_they_can_run(package):
    """Each operator's `problem` drives its poll: Generate needs a sentence, Sign and Retarget
    & Bake a rig (and Retarget & Bake a stored clip); the rest can always run."""
    package.register()
    try:
        settings = bpy.context.scene.signgen
        ops = sys.modules["signgen.operators.generate"]
        assert "Type a sentence" in ops.SIGNGEN_OT_generate.problem(bpy.context)
        assert not bpy.ops.signgen.generate.poll() and not bpy.ops.signgen.sign.poll()
        settings.text = "guten morgen"
        assert bpy.ops.signgen.generate.poll() and not bpy.ops.signgen.sign.poll()
        assert "armature" in ops.SIGNGEN_OT_sign.problem(bpy.context)
        bpy.ops.object.armature_add()
        assert bpy.ops.signgen.sign.poll() and not bpy.ops.signgen.retarget_bake.poll()
        bake = sys.modules["signgen.operators.bake_ops"].SIGNGEN_OT_retarget_bake
        assert "Nothing to bake yet" in bake.problem(bpy.context)
        assert bpy.ops.signgen.add_default_character.poll() and bpy.ops.signgen.export.poll()
    finally:
        package.unregister()
