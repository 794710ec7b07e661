"""Generate (keypoints + preview skeleton) and Sign (generate, retarget and bake in one go)."""
from __future__ import annotations

import bpy

from ..app.blender.preview import build_preview, remove_preview
from ..app.keypoints import generate_keypoints, store_sequence
from ..app.take import match_rig, retarget_and_bake, scene_fps
from .common import (SignGenOperatorMixin, prefs_of, quick_target_problem, report_warnings,
                     sentence_of, settings_of, show_take, take_options, target_of)


def _sentence_problem(context: bpy.types.Context) -> str:
    settings = getattr(context.scene, "signgen", None)
    if settings is None:
        return "SignGen is not registered on this scene"
    if settings.use_text_block:
        if settings.text_block is None:
            return "Pick a Text datablock (or turn 'Use Text Datablock' off)"
        if not settings.text_block.as_string().strip():
            return f"Text '{settings.text_block.name}' is empty"
        return ""
    return "" if settings.text.strip() else "Type a sentence to sign first"


def _generate(context: bpy.types.Context, progress) -> tuple:
    settings = settings_of(context)
    prefs = prefs_of(context)
    text = sentence_of(settings)
    progress(0.05)
    seq, words = generate_keypoints(
        text, sign_language=settings.sign_language, seed=settings.seed, speed=settings.speed,
        checkpoint=prefs.checkpoint_path, backend=prefs.backend, lexicon_dirs=prefs.lexicon_dirs,
        spoken_language=settings.spoken_language)
    label = f"'{text[:40]}' ({seq.num_frames} frames, {seq.duration_s:.1f} s)"
    return seq, words, label


def _words_text(words: list) -> str:
    """'pizza [lexicon], kind [fingerspelled]' (at most 12 words)."""
    return ", ".join(f"{w} [{k}]" for w, k in words[:12]) + (" ..." if len(words) > 12 else "")


class SIGNGEN_OT_generate(SignGenOperatorMixin, bpy.types.Operator):
    """Generate the sentence's 50-joint skeleton and show it as an animated preview"""

    bl_idname = "signgen.generate"
    bl_label = "Generate"
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def problem(cls, context: bpy.types.Context) -> str:
        return _sentence_problem(context)

    def run(self, context, progress) -> set[str]:
        seq, words, label = _generate(context, progress)
        store_sequence(context.scene, seq)
        settings = settings_of(context)
        settings.keypoints_label = label
        settings.plan_words = _words_text(words)
        progress(0.7)
        build_preview(context.scene, seq, settings.start_frame,
                      scene_fps(context.scene) / seq.fps)
        msg = f"Generated {seq.num_frames} frames ({seq.duration_s:.1f} s)"
        self.report({'INFO'}, msg + (f": {_words_text(words)}" if words else ""))
        return {'FINISHED'}


class SIGNGEN_OT_sign(SignGenOperatorMixin, bpy.types.Operator):
    """Generate the sentence and bake it onto the target rig as a new take"""

    bl_idname = "signgen.sign"
    bl_label = "Sign"
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def problem(cls, context: bpy.types.Context) -> str:
        return _sentence_problem(context) or quick_target_problem(context)

    def run(self, context, progress) -> set[str]:
        obj = target_of(context)            # check the rig before spending time generating
        options = take_options(context)
        match = match_rig(obj, options.preset, options.default_preset)
        seq, words, label = _generate(context, lambda v: progress(0.4 * v))
        take = retarget_and_bake(context, obj, seq, options, match=match,
                                 progress=lambda v: progress(0.4 + 0.6 * v))
        settings = settings_of(context)
        show_take(settings, take)
        store_sequence(context.scene, seq)  # only once the take exists
        settings.keypoints_label = label
        settings.plan_words = _words_text(words)
        remove_preview(context.scene)  # a preview of an earlier sentence would mislead
        report_warnings(self, take)
        self.report({'INFO'}, f"Signed onto '{obj.name}' as '{take.action.name}' "
                    f"(frames {take.frame_start}-{take.frame_end}, "
                    f"{len(take.violations)} violations from {len(take.spans)} KALS spans)")
        return {'FINISHED'}


CLASSES = (SIGNGEN_OT_generate, SIGNGEN_OT_sign)

WARMUP_DELAY_S = 1.0  # after registration, once Blender's own start-up is through


def _start_warmup() -> None:
    """Timer callback (main thread): read the preferences, then load the model and lexicons
    in app.warmup's background thread, so the first press does not wait for them."""
    from ..app import warmup
    try:
        prefs = prefs_of(bpy.context)
        warmup.start(prefs.checkpoint_path, prefs.backend, tuple(prefs.lexicon_dirs))
    except Exception as exc:  # noqa: BLE001 - never break start-up; the press loads instead
        warmup.state["error"] = f"{type(exc).__name__}: {exc}"
    return None  # run once


def register_extra() -> None:
    # Background runs (batch, tests) press at once and gain nothing from a thread.
    if not bpy.app.background and not bpy.app.timers.is_registered(_start_warmup):
        bpy.app.timers.register(_start_warmup, first_interval=WARMUP_DELAY_S)


def unregister_extra() -> None:
    if bpy.app.timers.is_registered(_start_warmup):
        bpy.app.timers.unregister(_start_warmup)
    from ..app import warmup
    warmup.wait()
