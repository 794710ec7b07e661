"""KALS on both layers of a take, on real data and a real rig, with violations injected on
known frames: a PHOENIX14T dev clip with the right forearm stretched 10 % on some frames and the
right elbow folded to 165 deg on others, written to .npz, imported and baked onto the MPFB
game-engine rig and onto the default Rigify character by `signgen.import_keypoints`. The source
layer must find both (precision and recall >= 0.95 against the injected frames); the baked rig
copies the fold but cannot stretch."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from signgen.core import kals, roles  # noqa: E402
from signgen.core import kinematics as kin  # noqa: E402
from signgen.core.io import load_keypoints, save_keypoints  # noqa: E402
from signgen.core.skeleton import (BONE_NAMES, L_SHOULDER, R_ELBOW, R_SHOULDER,  # noqa: E402
                                   R_WRIST, RIGHT_HAND)
from signgen.app import take as pipeline  # noqa: E402
from signgen.app.errors import SignGenError  # noqa: E402
from signgen.app.keypoints import stored_sequence  # noqa: E402
from signgen.operators.common import show_take, take_options  # noqa: E402
from signgen.app.blender import kals_layers  # noqa: E402
from signgen.app.blender import actions as act  # noqa: E402

pytestmark = pytest.mark.bpy

CLIP = 1          # dev.skels clip 2: 111 frames
START = 11        # scene frame of keypoint frame 0
STRETCH = 0.10
FOLD_DEG = 165.0
FOREARM = "right_elbow->right_wrist"


@pytest.fixture(scope="module", params=["mpfb_game_engine.glb", "default character"])
def rig_blend(request, addon, shared_rigs, tmp_path_factory) -> Path:
    """The MPFB game-engine rig (glTF) and SignGen's default Rigify character, saved once."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    if request.param == "default character":
        bpy.ops.signgen.add_default_character()
    else:
        bpy.ops.import_scene.gltf(filepath=str(shared_rigs / request.param))
    path = tmp_path_factory.mktemp("rig") / "rig.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path), copy=True)
    return path


def _open(rig_blend: Path) -> bpy.types.Object:
    bpy.ops.wm.open_mainfile(filepath=str(rig_blend), load_ui=False)
    rig = bpy.data.objects.get("SignGen Character") or next(
        o for o in bpy.data.objects if o.type == 'ARMATURE')
    bpy.context.view_layer.objects.active = rig
    return rig


def _rotate(points: np.ndarray, axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues: (N, 3) vectors turned by `angle` (radians) about unit `axis`."""
    k = axis / np.linalg.norm(axis)
    return (points * np.cos(angle) + np.cross(k, points) * np.sin(angle)
            + np.outer(points @ k, k) * (1 - np.cos(angle)))


def inject(seq) -> tuple:
    """The clip with a 10 % longer right forearm (wrist and hand moved rigidly along it) on one
    set of frames and the right elbow folded to 165 deg (forearm and hand turned rigidly about
    the elbow, in the arm's plane) on another. Frames are picked where the original is clean
    for that rule (forearm within 2 % of its median; elbow 10-140 deg, inside 0-150)."""
    base = kals.check(seq.joints, seq.mask, thresholds=kals.KalsThresholds.anatomical())
    seen = seq.mask[:, [R_SHOULDER, R_ELBOW, R_WRIST]].all(axis=1)
    error = base.bone_error[:, BONE_NAMES.index(FOREARM)]
    elbow = kin.joint_angles(seq.joints)[:, kin.ANGLE_NAMES.index("right_elbow_flexion")]
    frames = np.arange(seq.num_frames)
    stretch = frames[seen & (np.abs(np.nan_to_num(error, nan=1.0)) < 0.02) & (frames < 55)][:12]
    fold = frames[seen & (elbow > 10) & (elbow < 140) & (frames >= 55)][:12]
    assert len(stretch) >= 8 and len(fold) >= 8, "the clip lacks clean frames to inject into"
    joints = seq.joints.astype(np.float64).copy()
    moved = np.r_[R_WRIST, np.arange(RIGHT_HAND.start, RIGHT_HAND.stop)]
    for t in stretch:
        joints[t, moved] += STRETCH * (joints[t, R_WRIST] - joints[t, R_ELBOW])
    for t in fold:
        upper = joints[t, R_ELBOW] - joints[t, R_SHOULDER]
        fore = joints[t, R_WRIST] - joints[t, R_ELBOW]
        turn = np.radians(FOLD_DEG - elbow[t])
        joints[t, moved] = joints[t, R_ELBOW] + _rotate(joints[t, moved] - joints[t, R_ELBOW],
                                                        np.cross(upper, fore), turn)
    return seq.copy(joints=joints.astype(np.float32)), set(stretch.tolist()), set(fold.tolist())


@pytest.fixture(scope="module")
def clips(shared_data, tmp_path_factory) -> dict:
    seq = load_keypoints(shared_data / "phoenix14t_pt50" / "dev.skels")[CLIP]
    modified, stretch, fold = inject(seq)
    folder = tmp_path_factory.mktemp("clips")
    save_keypoints(seq, folder / "original.npz")
    save_keypoints(modified, folder / "injected.npz")
    return {"original": folder / "original.npz", "injected": folder / "injected.npz",
            "stretch": stretch, "fold": fold, "frames": seq.num_frames}


def test_injection_is_what_it_says(clips):
    """The written clip really has a 10 % longer forearm and a 165 deg elbow on those frames."""
    original = load_keypoints(clips["original"])[0].joints.astype(np.float64)
    injected = load_keypoints(clips["injected"])[0].joints.astype(np.float64)
    length = kin.bone_lengths(injected)[:, BONE_NAMES.index(FOREARM)] / \
        kin.bone_lengths(original)[:, BONE_NAMES.index(FOREARM)]
    stretch = sorted(clips["stretch"])
    np.testing.assert_allclose(length[stretch], 1 + STRETCH, atol=1e-4)
    elbow = kin.joint_angles(injected)[:, kin.ANGLE_NAMES.index("right_elbow_flexion")]
    np.testing.assert_allclose(elbow[sorted(clips["fold"])], FOLD_DEG, atol=0.05)
    untouched = np.setdiff1d(np.arange(clips["frames"]), stretch + sorted(clips["fold"]))
    np.testing.assert_allclose(injected[untouched], original[untouched], atol=1e-6)


def _bake(rig_blend: Path, clip: Path, limits: str = 'ANATOMICAL') -> tuple:
    """Import with the operator, bake as Retarget & Bake does; returns (rig, take). The take's
    raw KALS spans are what is measured here (the panel's list merges them into rows)."""
    rig = _open(rig_blend)
    scene = bpy.context.scene
    settings = scene.signgen
    settings.target_rig, settings.kals_limits = rig, limits
    settings.fps_mode, settings.start_frame = 'SET', START
    assert bpy.ops.signgen.import_keypoints(filepath=str(clip), bake=False,
                                            preview=False) == {'FINISHED'}
    take = pipeline.retarget_and_bake(bpy.context, rig, stored_sequence(scene),
                                      take_options(bpy.context))
    show_take(settings, take)  # what the Retarget & Bake operator does with it
    return rig, take


def _flags(rows: list[dict], layer: str, rule: str, joint: str) -> set[int]:
    """Keypoint frames of the spans (scene frames less the start frame) of one layer/rule/joint."""
    out: set[int] = set()
    for row in rows:
        if (row["layer"], row["rule"], row["joint"]) == (layer, rule, joint):
            out.update(range(row["frame_start"] - START, row["frame_end"] - START + 1))
    return out


def _scene_rows(take) -> list[dict]:
    """The take's raw KALS spans in scene frames (1 scene frame per keypoint frame here)."""
    bones = roles.bone_for_joint(take.match.bone_map)
    return [{"layer": s.layer, "rule": s.rule, "joint": s.joint, "bone": bones.get(s.joint, ""),
             "frame_start": START + s.start, "frame_end": START + s.end} for s in take.spans]


def precision_recall(found: set[int], truth: set[int], ignore: set[int]) -> tuple[float, float]:
    """Frames the unmodified clip already flagged (for that rule and joint) are neither hits
    nor false alarms."""
    found, truth = found - ignore, truth - ignore
    hits = len(found & truth)
    return (hits / len(found) if found else 1.0), (hits / len(truth) if truth else 1.0)


@pytest.fixture(scope="module")
def baked(rig_blend, clips) -> dict:
    """Violation rows of the unmodified and the injected clip (one bake each)."""
    original = _scene_rows(_bake(rig_blend, clips["original"])[1])
    rig, take = _bake(rig_blend, clips["injected"])
    injected = _scene_rows(take)
    assert len(bpy.context.scene.signgen.violations) == len(take.violations) < len(take.spans)
    markers = sorted((m.name, m.frame) for m in bpy.context.scene.timeline_markers)
    from signgen.app.blender.highlight import highlighted_bones
    return {"original": original, "injected": injected, "markers": markers,
            "bones": set(highlighted_bones(rig)), "rig": rig.name}


def test_source_layer_finds_the_stretch_and_the_fold(baked, clips):
    for rule, joint, truth in (("bone_length", "right_wrist", clips["stretch"]),
                               ("joint_angle", "right_elbow", clips["fold"])):
        found = _flags(baked["injected"], "source", rule, joint)
        ignore = _flags(baked["original"], "source", rule, joint)
        precision, recall = precision_recall(found, truth, ignore)
        assert precision >= 0.95 and recall >= 0.95, (rule, joint, precision, recall,
                                                       sorted(found), sorted(truth))


def test_rig_layer_copies_the_fold_but_not_the_stretch(baked, clips):
    found = _flags(baked["injected"], "rig", "joint_angle", "right_elbow")
    ignore = _flags(baked["original"], "rig", "joint_angle", "right_elbow")
    precision, recall = precision_recall(found, clips["fold"], ignore)
    # Place mode (the solver's default) puts the hand where the signer's is and no elbow
    # folds past ~150 deg: the stretched forearm's displaced hand bends the rig's elbow on a
    # frame beside the fold, and one fold frame stays within the rig's reach (measured:
    # precision 11/12, recall 11/12).
    assert precision >= 0.9 and recall >= 0.9, (precision, recall, sorted(found))
    # Rig bones keep their length: no bone-length span on the rig, stretched or not.
    for rows in (baked["original"], baked["injected"]):
        assert not [r for r in rows if r["layer"] == "rig" and r["rule"] == "bone_length"]
        assert {r["layer"] for r in rows} == {"source", "rig"}


def test_highlights_show_the_union_with_layer_markers(baked, clips):
    names = {name for name, _ in baked["markers"]}
    first_stretch, first_fold = min(clips["stretch"]), min(clips["fold"])
    assert ("KALS source bone_length right_wrist", START + first_stretch) in baked["markers"]
    assert ("KALS source joint_angle right_elbow", START + first_fold) in baked["markers"]
    assert ("KALS rig joint_angle right_elbow", START + first_fold) in baked["markers"]
    assert all(n.startswith(("KALS source ", "KALS rig ")) for n in names if n.startswith("KALS"))
    rows = baked["injected"]
    assert len([n for n, _ in baked["markers"] if n.startswith("KALS")]) == len(rows)
    # Bone colours: every bone some row of either layer names.
    assert baked["bones"] == {r["bone"] for r in rows if r["bone"]}


def test_limits_choice_reaches_the_check(addon):
    """Calibrated (the default) widens the elbow range; Anatomical is the textbook 0-150."""
    np.testing.assert_allclose(kals_layers.thresholds("anatomical").angle_limits(),
                               kin.limits_array())
    np.testing.assert_allclose(kals_layers.thresholds().angle_limits(), kals.calibrated_limits())
    with pytest.raises(ValueError, match="CALIBRATED, ANATOMICAL"):
        kals_layers.thresholds("strict")
    bpy.ops.wm.read_factory_settings(use_empty=True)
    settings = bpy.context.scene.signgen
    assert settings.kals_limits == 'CALIBRATED'
    settings.kals_limits = 'ANATOMICAL'
    assert take_options(bpy.context).kals_limits == 'ANATOMICAL'
    with pytest.raises(SignGenError, match="KALS limits"):
        pipeline.kals_thresholds(pipeline.TakeOptions(kals_limits="bogus"))


def test_rig_layer_measures_the_evaluated_rig(addon, rig_blend, clips):
    """The depsgraph-evaluated joints are where the solver put its fitted joints (so the rig
    layer checks the rig as it plays), and the rest-pose reference makes rig bones exact."""
    from signgen.rigs.solver import retarget
    rig = _open(rig_blend)
    seq = load_keypoints(clips["injected"])[0]
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = 25, 1.0
    take = pipeline.retarget_and_bake(bpy.context, rig, seq, pipeline.TakeOptions(
        start_frame=START, kals_limits='ANATOMICAL'))
    match = take.match
    fitted = retarget(seq, match.rig, match.bone_map, options=pipeline.retarget_options(rig, match),
                      bone_properties=match.bone_properties).fitted_joints
    points = roles.joint_points(match.bone_map)
    scene.frame_set(3)
    world, mask = kals_layers.evaluate_joints(scene, rig, points,
                                              START + np.arange(seq.num_frames, dtype=float))
    width = float(np.linalg.norm(world[0, L_SHOULDER] - world[0, R_SHOULDER]))
    close = np.linalg.norm(world[:, mask] - fitted[:, mask], axis=-1)
    assert np.percentile(close, 99) < 1e-3 * width, np.percentile(close, [50, 99, 100])
    assert scene.frame_current == 3  # the evaluation put the frame back
    rig_layer = take.kals.rig
    assert np.nanmax(np.abs(rig_layer.bone_error)) < 1e-3
    # Canonical frame: the rig's shoulders one unit apart along +X, neck midpoint at the origin.
    canonical = kals_layers.to_canonical(kals_layers.rest_joints(rig, points)[0][None],
                                         kals_layers.canonical_transform(
                                             match.rig, match.bone_map, fitted, seq.joints))[0]
    np.testing.assert_allclose(canonical[L_SHOULDER] - canonical[R_SHOULDER], [1.0, 0.0, 0.0],
                               atol=1e-6)
    np.testing.assert_allclose((canonical[L_SHOULDER] + canonical[R_SHOULDER]) / 2, 0.0,
                               atol=1e-6)
    assert take.kals.kvr <= min(take.kals.source.kvr, rig_layer.kvr)
    settings = scene.signgen
    # The application layer writes no UI state; the operators show the take (show_take).
    assert (settings.last_action, settings.last_kvr, len(settings.violations)) == ("", -1.0, 0)
    show_take(settings, take)
    assert settings.last_action == take.action.name
    assert (settings.last_kvr, settings.last_kvr_source, settings.last_kvr_rig) == pytest.approx(
        (take.kals.kvr, take.kals.source.kvr, rig_layer.kvr))
    # the list holds the merged rows (core.violations), which account for every raw span
    assert len(settings.violations) == len(take.violations) > 0
    assert sum(item.num_spans for item in settings.violations) == len(take.spans)
    # 0 is possible: in place mode an elbow never folds past ~150 deg, so a rig may not copy
    # the injected 165 deg fold at all (the default character does not: kvr 0 measured)
    assert 0 <= rig_layer.kvr <= 1 and rig_layer.frame_valid.shape == (seq.num_frames,)


@pytest.mark.slow
def test_batch_reports_both_layers(shared_rigs, clips, tmp_path):
    """scripts/signgen_batch.py with --kals-limits anatomical: the violations JSON carries the
    layer of every span and finds the injected frames; the summary counts each layer."""
    import json
    import subprocess
    root = Path(__file__).resolve().parents[1]
    out = tmp_path / "out"
    proc = subprocess.run(
        [sys.executable, str(root / "scripts" / "signgen_batch.py"), "--keypoints",
         str(clips["original"]), str(clips["injected"]), "--rig",
         str(shared_rigs / "mpfb_game_engine.glb"), "--kals-limits", "anatomical", "--fps", "25",
         "--start-frame", str(START), "--no-blend", "--out", str(out)],
        cwd=root, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = {i["id"]: i for i in json.loads((out / "summary.json").read_text())["items"]}
    rows = {}
    for key in ("original", "injected"):
        item, report = summary[key], json.loads((out / f"{key}_violations.json").read_text())
        assert item["kals_limits"] == report["kals_limits"] == "anatomical"
        spans = report["spans"]
        assert {s["layer"] for s in spans} == {"source", "rig"}
        assert item["kals_spans"] == len(spans) \
            == item["kals_spans_source"] + item["kals_spans_rig"]
        assert item["kals_spans_rig"] == len([s for s in spans if s["layer"] == "rig"])
        assert 0 <= item["kvr"] <= min(item["kvr_source"], item["kvr_rig"]) <= 1
        assert report["kvr_source"] == item["kvr_source"]
        rows[key] = [{"layer": s["layer"], "rule": s["rule"], "joint": s["joint"],
                      "frame_start": s["scene_frame_start"], "frame_end": s["scene_frame_end"]}
                     for s in spans]
        assert not [r for r in rows[key] if r["layer"] == "rig" and r["rule"] == "bone_length"]
    for layer, rule, joint, truth in (("source", "bone_length", "right_wrist", clips["stretch"]),
                                      ("source", "joint_angle", "right_elbow", clips["fold"]),
                                      ("rig", "joint_angle", "right_elbow", clips["fold"])):
        precision, recall = precision_recall(_flags(rows["injected"], layer, rule, joint), truth,
                                             _flags(rows["original"], layer, rule, joint))
        # the rig layer: see test_rig_layer_copies_the_fold_but_not_the_stretch (place mode)
        floor = 0.9 if layer == "rig" else 0.95
        assert precision >= floor and recall >= floor, (layer, rule, joint, precision, recall)


@pytest.mark.parametrize("fps, output_mode", [(30, 'ACTION'), (25, 'NLA')])
def test_rig_layer_follows_retimed_and_nla_takes(addon, rig_blend, clips, fps, output_mode):
    """A take retimed to 30 fps is evaluated between its keys (subframes) and a take on an NLA
    strip through the NLA: either way the evaluated joints are the solver's fitted ones."""
    from signgen.rigs.solver import retarget
    rig = _open(rig_blend)
    seq = load_keypoints(clips["original"])[0]
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = fps, 1.0
    take = pipeline.retarget_and_bake(bpy.context, rig, seq, pipeline.TakeOptions(
        start_frame=START, output_mode=output_mode))
    if output_mode == "NLA":  # the take plays from its strip, highlight curves included
        assert rig.animation_data.action is None
        assert any("signgen_kals" in c.data_path for c in act.action_fcurves(take.action))
    match = take.match
    fitted = retarget(seq, match.rig, match.bone_map, options=pipeline.retarget_options(rig, match),
                      bone_properties=match.bone_properties).fitted_joints
    points = roles.joint_points(match.bone_map)
    frames = pipeline.take_frames(START, seq.num_frames, fps, seq.fps)
    assert frames[1] - frames[0] == pytest.approx(fps / 25)
    world, mask = kals_layers.evaluate_joints(scene, rig, points, frames)
    width = float(np.linalg.norm(world[0, L_SHOULDER] - world[0, R_SHOULDER]))
    close = np.linalg.norm(world[:, mask] - fitted[:, mask], axis=-1) / width
    # Keypoint frames that fall on a key (every 5th at 30 fps: 5 * 1.2 = 6) are exact; between
    # keys the rig plays the resampled rotations, which blend neighbouring keypoint frames.
    on_key = np.abs(frames - np.round(frames)) < 1e-6
    assert on_key.sum() >= seq.num_frames // 5
    assert close[on_key].max() < 1e-3, close[on_key].max()
    assert not (~on_key).any() or np.median(close[~on_key]) < 0.05
    assert not [s for s in take.kals.rig.spans if s.rule == "bone_length"]


def test_default_tolerances_are_read_from_one_place(addon):
    """The take options, the panel and the rig-layer check start from core.kals' defaults."""
    d = kals.DEFAULT_THRESHOLDS
    want = (d.bone_tolerance, d.symmetry_tolerance, d.torso_margin)
    assert want == (0.05, 0.25, 0.05)
    options = pipeline.TakeOptions()
    assert (options.bone_tolerance, options.symmetry_tolerance, options.torso_margin) == want
    made = kals_layers.thresholds()
    assert (made.bone_tolerance, made.symmetry_tolerance, made.torso_margin) == want
    bpy.ops.wm.read_factory_settings(use_empty=True)
    settings = bpy.context.scene.signgen
    assert (settings.bone_tolerance, settings.symmetry_tolerance,
            settings.torso_margin) == pytest.approx(want)


def test_take_reports_untracked_hands_apart_from_violations(addon, rig_blend, clips):
    """The right hand masked in clip frames 30-59: the take lists that one span in its own
    "untracked" category (scene frames too), apart from the KALS spans; the rig's nose measured
    on its mesh is what the solver was given (measured, sw above / in front of the
    mid-shoulders with the arms down, rigs.shoulders: MPFB glTF 0.615 / 0.417; the default
    character's low-poly head, whose most forward point is higher, 0.875 / 0.431)."""
    from signgen.app.blender.rig_measures import rig_nose
    seq = load_keypoints(clips["original"])[0]
    rig = _open(rig_blend)
    options = pipeline.TakeOptions(start_frame=START, highlight=False)
    seen = pipeline.retarget_and_bake(bpy.context, rig, seq, options)
    assert seen.untracked == []
    confidence = seq.confidence.copy()
    confidence[30:60, RIGHT_HAND.start:RIGHT_HAND.stop] = 0.0
    gap = pipeline.retarget_and_bake(bpy.context, rig, seq.copy(confidence=confidence), options)
    assert [(s["side"], s["start"], s["stop"], s["category"]) for s in gap.untracked] == [
        ("right", 30, 60, "untracked")]
    scale = gap.scene_fps / seq.fps          # the scene keeps its own rate: a retimed take
    assert (gap.untracked[0]["scene_frame_start"], gap.untracked[0]["scene_frame_end"]) == (
        START + round(30 * scale), START + round(59 * scale))
    assert any("right hand untracked in 30" in line for line in gap.report), gap.report
    assert all(s.rule != "untracked" for s in gap.spans)
    nose = rig_nose(rig, gap.match.rig, gap.match.bone_map)
    want = (0.875, 0.431) if rig.name == "SignGen Character" else (0.615, 0.417)
    assert nose == pytest.approx(want, abs=0.01), nose
    assert pipeline.retarget_options(rig, gap.match).rig_nose == nose
