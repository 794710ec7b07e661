"""Scene data of the add-on: one PropertyGroup per kind of data.

`SignGenViolation`  one violations-list row: KALS spans merged per (layer, rule, bone), with a
                    severity (core.violations), in scene frames
`SignGenSettings`   everything the panel edits (input, languages, target rig, options) plus the
                    results of the last take shown back to the user; lives at `scene.signgen`.
"""
from __future__ import annotations

import sys

import bpy
from bpy.props import (BoolProperty, CollectionProperty, EnumProperty, FloatProperty,
                       IntProperty, PointerProperty, StringProperty)

from ..app.errors import SignGenError
from ..core.kals import DEFAULT_THRESHOLDS
from ..app.take import match_rig
from ..operators.common import focus_violation, show_match
from ..rigs.presets import PresetError, load_presets

# (id, label, description). Sign languages: the ones the planner has fingerspelling/lexicon data
# for (ISO 639-3), most used first.
SIGN_LANGUAGES: tuple[tuple[str, str, str], ...] = (
    ("gsg", "DGS (German)", "Deutsche Gebärdensprache"),
    ("ase", "ASL (American)", "American Sign Language"),
    ("sgg", "DSGS (Swiss German)", "Deutschschweizer Gebärdensprache"),
    ("bfi", "BSL (British)", "British Sign Language"),
    ("fsl", "LSF (French)", "Langue des signes française"),
    ("csl", "CSL (Chinese)", "Chinese Sign Language"),
    ("ise", "LIS (Italian)", "Lingua dei segni italiana"),
    ("ssp", "LSE (Spanish)", "Lengua de signos española"),
    ("psr", "LGP (Portuguese)", "Língua gestual portuguesa"),
    ("swl", "STS (Swedish)", "Svenskt teckenspråk"),
)
SPOKEN_LANGUAGES: tuple[tuple[str, str, str], ...] = (
    ("de", "German", "The sentence is German"),
    ("en", "English", "The sentence is English"),
    ("zh", "Chinese", "The sentence is Chinese"),
    ("fr", "French", "The sentence is French"),
    ("it", "Italian", "The sentence is Italian"),
    ("es", "Spanish", "The sentence is Spanish"),
    ("pt", "Portuguese", "The sentence is Portuguese"),
    ("sv", "Swedish", "The sentence is Swedish"),
)
# The spoken language a sign language is usually glossed from; used when the user changes the sign
# language so the pair stays sensible (they may still change it back).
DEFAULT_SPOKEN = {"gsg": "de", "ase": "en", "sgg": "de", "bfi": "en", "fsl": "fr", "csl": "zh",
                  "ise": "it", "ssp": "es", "psr": "pt", "swl": "sv"}

AUTO_PRESET = "AUTO"


def _poll_armature(_self: bpy.types.PropertyGroup, obj: bpy.types.Object) -> bool:
    return obj.type == 'ARMATURE'


# Enum items returned by a callback must stay referenced from Python, or Blender shows garbage.
_PRESET_ITEMS: list[tuple[str, str, str]] = []


def preset_items(_self: object, _context: bpy.types.Context | None) -> list[tuple[str, str, str]]:
    """'Auto-detect' followed by every rig preset `rigs.presets.load_presets` knows.

    Unusable preset files leave 'Auto-detect' only (a menu callback cannot raise), with the
    reason printed once; Sign / Detect Preset then report it where the user asked for a rig."""
    if _PRESET_ITEMS:  # read the preset files once, not on every redraw
        return _PRESET_ITEMS
    _PRESET_ITEMS.append((AUTO_PRESET, "Auto-detect",
                          "Detect the rig's naming scheme from its bones"))
    try:
        presets = load_presets()
    except PresetError as exc:
        print(f"SignGen: rig presets are unusable, the menu offers Auto-detect only: {exc}",
              file=sys.stderr)
        return _PRESET_ITEMS
    _PRESET_ITEMS.extend((p.name, p.name, str(p.description or p.name)) for p in presets)
    return _PRESET_ITEMS


def _sign_language_changed(self: "SignGenSettings", _context: bpy.types.Context) -> None:
    self.spoken_language = DEFAULT_SPOKEN.get(self.sign_language, self.spoken_language)


def _target_changed(self: "SignGenSettings", _context: bpy.types.Context) -> None:
    """Show the picked rig's preset right away (detection takes some 50 ms on 900 bones)."""
    self.detected_preset, self.detection_message = "", ""
    if self.target_rig is None:
        return
    try:
        show_match(self, match_rig(self.target_rig, AUTO_PRESET))
    except SignGenError as exc:  # shown in the panel; Sign reports it again
        self.detection_message = str(exc)[:200]


def _violation_clicked(self: "SignGenSettings", context: bpy.types.Context) -> None:
    """Clicking a row of the violations list jumps to its first frame and selects its bone."""
    if 0 <= self.violation_index < len(self.violations):
        focus_violation(context, self.violations[self.violation_index])


class SignGenViolation(bpy.types.PropertyGroup):
    """One KALS violation span, in scene frames, on one bone of the target rig."""

    layer: StringProperty(name="Layer", description="Where KALS found it: 'source' (the "
                          "keypoints as given) or 'rig' (the baked rig, evaluated)")
    rule: StringProperty(name="Rule", description="bone_length, joint_angle, symmetry or torso")
    joint: StringProperty(name="Joint", description="Joint of the 50-joint skeleton")
    detail: StringProperty(name="Detail", description="Bone or angle that broke the rule")
    bone: StringProperty(name="Bone", description="Bone of the target rig for that joint")
    rig: StringProperty(name="Rig", description="Armature object the take was baked on")
    frame_start: IntProperty(name="Start", description="First scene frame of the violation")
    frame_end: IntProperty(name="End", description="Last scene frame of the violation")
    peak: FloatProperty(name="Peak", description="Largest size of the violation in the span")
    # core.violations: one row = spans merged per (layer, rule, bone), with a severity
    label: StringProperty(name="Bone", description="Short readable name of the bone")
    severity: FloatProperty(name="Severity", description="How far past the rule's limit the "
                            "worst frame went, in the rule's unit")
    unit: StringProperty(name="Unit", description="Unit of the severity: % of the bone length, "
                         "degrees, SW = shoulder widths")
    score: FloatProperty(name="Score", description="Severity in steps of the rule (5 % bone "
                         "length, 10°, 0.25 SW symmetry, 0.05 SW torso); the list's order")
    num_spans: IntProperty(name="Spans", description="KALS spans merged into this row")
    joints_text: StringProperty(name="Joints", description="Every joint of the row")
    tooltip: StringProperty(name="Description", description="The row in words")


class SignGenSettings(bpy.types.PropertyGroup):
    """What the SignGen panel edits; `scene.signgen`."""

    # Input ---------------------------------------------------------------------------------
    text: StringProperty(name="Sentence", description="The sentence to sign",
                         default="")
    use_text_block: BoolProperty(
        name="Use Text Datablock", default=False,
        description="Read the sentence from a Text datablock (for long or multi-line input)")
    text_block: PointerProperty(name="Text", type=bpy.types.Text,
                                description="Text datablock holding the sentence")
    sign_language: EnumProperty(name="Sign Language", items=SIGN_LANGUAGES, default="gsg",
                                update=_sign_language_changed,
                                description="Sign language to produce")
    spoken_language: EnumProperty(name="Spoken Language", items=SPOKEN_LANGUAGES, default="de",
                                  description="Language the sentence is written in")
    # Target --------------------------------------------------------------------------------
    target_rig: PointerProperty(
        name="Target Rig", type=bpy.types.Object, poll=_poll_armature, update=_target_changed,
        description="Armature to animate; empty = the active armature")
    preset: EnumProperty(name="Rig Preset", items=preset_items,
                         description="Bone naming scheme of the target rig (override detection)")
    # Options -------------------------------------------------------------------------------
    start_frame: IntProperty(name="Start Frame", default=1, min=-1048574, max=1048574,
                             description="Scene frame of the first keyframe")
    fps_mode: EnumProperty(
        name="Frame Rate", default='KEEP',
        items=(('KEEP', "Keep Scene FPS",
                "Keep the scene's frame rate and retime the 25 fps animation to it"),
               ('SET', "Set Scene to 25 fps",
                "Change the scene's frame rate to the animation's 25 fps")),
        description="How the 25 fps animation meets the scene's frame rate")
    speed: FloatProperty(name="Speed", default=1.0, min=0.25, max=4.0, soft_min=0.5,
                         soft_max=2.0, description="Signing speed (2 = twice as fast)")
    seed: IntProperty(name="Seed", default=0, min=0, description="Random seed of the generator")
    set_frame_range: BoolProperty(name="Fit Frame Range", default=True,
                                  description="Set the scene's frame range to the new take")
    bone_tolerance: FloatProperty(
        name="Bone Length", default=DEFAULT_THRESHOLDS.bone_tolerance, min=0.0, max=1.0,
        subtype='FACTOR', description="KALS: allowed relative bone-length error")
    symmetry_tolerance: FloatProperty(
        name="Symmetry", default=DEFAULT_THRESHOLDS.symmetry_tolerance, min=0.0, max=5.0,
        description="KALS: allowed left/right mismatch, in shoulder widths")
    torso_margin: FloatProperty(
        name="Torso", default=DEFAULT_THRESHOLDS.torso_margin, min=0.0, max=1.0,
        description="KALS: allowed hand depth inside the torso, in shoulder widths")
    symmetry_check: EnumProperty(
        name="Symmetry Check", default='AUTO',
        items=(('AUTO', "Auto",
                "Check symmetry when the sentence holds a two-handed symmetric sign"),
               ('ON', "On", "Always check left/right symmetry"),
               ('OFF', "Off", "Never check symmetry")),
        description="When KALS checks the two hands for symmetry")
    kals_limits: EnumProperty(
        name="Angle Limits", default='CALIBRATED',
        items=(('CALIBRATED', "Calibrated",
                "Anatomical ranges widened to the 1-99 % percentiles of the training data"),
               ('ANATOMICAL', "Anatomical", "The strict textbook ranges of motion (AAOS)")),
        description="KALS: the joint-angle limits a take is checked against")
    arm_mode: EnumProperty(
        name="Arm Placement", default='PLACE',
        items=(('PLACE', "Place Hands",
                "The wrist goes where the signer's is relative to the body, in the rig's "
                "proportions (shoulder widths, nose height, arm length); contacts kept"),
               ('DIRECTION', "Copy Directions",
                "Each arm bone points as the signer's does; the hand lands wherever the "
                "rig's arm lengths take it"),
               ('REACH', "Reach",
                "The wrist relative to the shoulders, scaled by shoulder width only")),
        description="How the retargeter poses the arms (the hand's orientation and fingers "
                    "come from the data in every mode)")
    output_mode: EnumProperty(
        name="Take", default='ACTION',
        items=(('ACTION', "New Action", "Each take becomes the rig's active action; earlier "
                "actions are kept (fake user)"),
               ('NLA', "NLA Strip", "Each take is pushed to a new NLA track; the rig's own "
                "action stays active")),
        description="Where a new take goes")
    highlight: BoolProperty(name="Highlight Violations", default=True,
                            description="Colour the bones that break KALS rules after baking")
    # Results of the last take (shown in the panel) -----------------------------------------
    detected_preset: StringProperty(name="Detected Preset", default="")
    detection_message: StringProperty(name="Detection", default="")
    last_action: StringProperty(name="Last Take", default="")
    last_kvr: FloatProperty(name="KVR", default=-1.0,
                            description="Share of frames valid on both KALS layers")
    last_kvr_source: FloatProperty(name="KVR Source", default=-1.0,
                                   description="KVR of the keypoints as given")
    last_kvr_rig: FloatProperty(name="KVR Rig", default=-1.0,
                                description="KVR of the baked rig, as Blender evaluates it")
    keypoints_label: StringProperty(name="Keypoints", default="",
                                    description="What the stored keypoint sequence came from")
    plan_words: StringProperty(name="Words", default="",
                               description="How the planner signed each word of the sentence")
    violations: CollectionProperty(type=SignGenViolation)
    violation_layer: EnumProperty(
        name="Layer", default='ALL', description="Show the violations of this KALS layer",
        items=(('ALL', "All Layers", "Source keypoints and baked rig"),
               ('source', "Source", "The keypoints as given"),
               ('rig', "Rig", "The baked rig, as Blender evaluates it")))
    violation_rule: EnumProperty(
        name="Rule", default='ALL', description="Show the violations of this rule",
        items=(('ALL', "All Rules", "Every KALS rule"),
               ('bone_length', "Bone Length", "Bones stretched or shrunk"),
               ('joint_angle', "Joint Angle", "Angles outside their limits"),
               ('symmetry', "Symmetry", "Hands not mirrored in a symmetric sign"),
               ('torso', "Torso", "Hands inside the torso")))
    violation_min_score: FloatProperty(
        name="Min Severity", default=0.0, min=0.0, soft_max=5.0, step=10,
        description="Hide rows below this severity, in steps of the rule (5 % bone length, "
                    "10°, 0.25 SW symmetry, 0.05 SW torso)")
    violation_index: IntProperty(name="Violation", default=-1, update=_violation_clicked)


CLASSES = (SignGenViolation, SignGenSettings)


def register_extra() -> None:
    bpy.types.Scene.signgen = PointerProperty(type=SignGenSettings)


def unregister_extra() -> None:
    if hasattr(bpy.types.Scene, "signgen"):
        del bpy.types.Scene.signgen
