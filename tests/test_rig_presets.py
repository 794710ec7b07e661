"""Preset files: validation of untrusted JSON, and detection on synthetic name sets."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from signgen.rigs.presets import (ROLES, PresetError, detect_preset, load_preset, load_presets,
                                  preset_from_dict, role_parent)
from signgen.rigs.rig_model import Rig


def test_builtin_presets_load_and_cover_the_arms():
    presets = load_presets()
    names = {p.name for p in presets}
    assert len(presets) >= 13
    for expected in ("Mixamo", "Rigify (generated rig, FK controls)", "Rigify metarig",
                     "Rigify deform bones (DEF-)", "OpenPose body", "VRM humanoid",
                     "3ds Max Biped", "CMU / MotionBuilder", "WebXR hand (left)"):
        assert expected in names
    for p in presets:
        assert set(p.bone_map) <= set(ROLES)
        if not p.name.startswith("WebXR"):
            assert {"left_upper_arm", "right_forearm"} <= set(p.bone_map), p.name


@pytest.mark.parametrize("data, problem", [
    ([], "top level"),
    ({"name": "x"}, "bone_map"),
    ({"name": "x", "bone_map": {"left_paw": "a"}}, "unknown role"),
    ({"name": "x", "bone_map": {"left_hand": 3}}, "expected a bone name"),
    ({"name": "x", "bone_map": {"left_hand": [""]}}, "non-empty string"),
    ({"name": "x", "bone_map": {"left_hand": "a" * 64}}, "longer than"),
    ({"name": "x", "bone_map": {"left_hand": ["a"] * 9}}, "up to 8"),
    ({"name": "x", "bone_map": {"left_hand": "a"}, "match": {"required": ["left_forearm"]}}, "required role"),
    ({"name": "x", "bone_map": {"left_hand": "a"}, "extra": 1}, "unknown keys"),
    ({"name": "x", "bone_map": {"left_hand": "a"}, "set_properties": {"b": {"p": "on"}}}, "numbers"),
])
def test_bad_presets_are_refused_with_the_problem(data, problem):
    with pytest.raises(PresetError, match=problem):
        preset_from_dict(data, "user.json")


def test_bad_files(tmp_path):
    bad = tmp_path / "broken.json"
    bad.write_text("{not json")
    with pytest.raises(PresetError, match="broken.json"):
        load_preset(bad)
    big = tmp_path / "big.json"
    big.write_text(" " * 300_000)
    with pytest.raises(PresetError, match="bytes"):
        load_preset(big)
    with pytest.raises(PresetError, match="does not exist"):
        load_presets([tmp_path / "missing"])


def test_user_folder_adds_presets(tmp_path):
    (tmp_path / "mine.json").write_text(json.dumps({
        "name": "My rig", "bone_map": {"left_upper_arm": "ArmL", "left_forearm": "ElbowL"}}))
    presets = load_presets([tmp_path])
    assert presets[-1].name == "My rig" and presets[-1].bone_map["left_upper_arm"] == ("ArmL",)


def _chain_rig(names_parents: list[tuple[str, str | None]]) -> Rig:
    bones = []
    for i, (n, p) in enumerate(names_parents):
        head = np.array([0.01 * i, 0.0, 1.0])
        bones.append({"name": n, "parent": p, "head": head, "tail": head + [0, 0, 0.05]})
    return Rig.from_dict({"name": "names", "bones": bones})


def test_detects_prefixed_mixamo_and_reports_missing_fingers():
    pre = "mixamorig1:"
    names = [(pre + "Hips", None), (pre + "Spine", pre + "Hips"), (pre + "Spine2", pre + "Spine"),
             (pre + "Neck", pre + "Spine2"), (pre + "Head", pre + "Neck")]
    for s in ("Left", "Right"):
        names += [(pre + f"{s}Shoulder", pre + "Spine2"), (pre + f"{s}Arm", pre + f"{s}Shoulder"),
                  (pre + f"{s}ForeArm", pre + f"{s}Arm"), (pre + f"{s}Hand", pre + f"{s}ForeArm")]
    det = detect_preset(_chain_rig(names))
    assert det.preset is not None and det.preset.name == "Mixamo"
    assert det.mapped["left_upper_arm"] == "mixamorig1:LeftArm"
    assert "body only" in det.message
    assert "left_index_1" in det.unmapped


def test_hierarchy_breaks_ties():
    # Unreal names but the forearm is not under the upper arm: less consistent, lower score.
    good = [("spine_03", None), ("clavicle_l", "spine_03"), ("upperarm_l", "clavicle_l"),
            ("lowerarm_l", "upperarm_l"), ("clavicle_r", "spine_03"), ("upperarm_r", "clavicle_r"),
            ("lowerarm_r", "upperarm_r")]
    bad = [(n, None) for n, _ in good]
    assert detect_preset(_chain_rig(good)).score > detect_preset(_chain_rig(bad)).score


def test_unknown_rig_lists_what_is_missing():
    det = detect_preset(_chain_rig([("Bone", None), ("Bone.001", "Bone")]))
    assert det.preset is None and det.mapped == {}
    assert "no preset fits" in det.message and "left_upper_arm" in det.message


def test_role_parent_skips_missing_roles():
    assert role_parent("left_index_2", {"left_index_1", "left_hand"}) == "left_index_1"
    assert role_parent("left_index_1", {"left_index_0", "left_hand"}) == "left_index_0"
    assert role_parent("left_index_1", {"left_hand"}) == "left_hand"
    assert role_parent("left_upper_arm", {"left_shoulder"}) == "left_shoulder"
    assert role_parent("head", {"neck"}) == "neck"


@pytest.mark.parametrize("preset", load_presets(), ids=lambda p: p.name)
def test_every_preset_detects_its_own_rig(preset):
    """A rig built from a preset's own names (first alternative, first prefix, bones hung
    by role) is detected as that preset, or as one mapping exactly the same bones."""
    prefix = preset.prefixes[0]
    names = {role: prefix + alts[0] for role, alts in preset.bone_map.items()}
    assert len(set(names.values())) == len(names), "a preset must not reuse a bone name"
    bones = []
    for role, name in names.items():
        parent = None if preset.flat else role_parent(role, names)
        bones.append((name, names[parent] if parent else None))
    # parents first
    order, placed = [], set()
    while len(order) < len(bones):
        for name, parent in bones:
            if name not in placed and (parent is None or parent in placed):
                order.append((name, parent))
                placed.add(name)
    det = detect_preset(_chain_rig(order))
    assert det.preset is not None, det.message
    if preset.flat:   # these synthetic bones sit on a line: no shape tells left from right
        assert det.preset.flat and det.score > 0.9, det.message
        return
    assert det.mapped == {r: n for r, n in names.items()} or det.preset.name == preset.name, \
        (preset.name, det.preset.name)
    assert det.score > 0.9, det.message


def test_names_differing_only_in_case_match():
    names = [("Spine_03", None), ("Clavicle_L", "Spine_03"), ("UpperArm_L", "Clavicle_L"),
             ("LowerArm_L", "UpperArm_L"), ("Hand_L", "LowerArm_L"), ("Clavicle_R", "Spine_03"),
             ("UpperArm_R", "Clavicle_R"), ("LowerArm_R", "UpperArm_R"), ("Hand_R", "LowerArm_R")]
    det = detect_preset(_chain_rig(names))
    assert det.preset is not None and det.preset.name.startswith("Unreal"), det.message
    assert det.mapped["left_upper_arm"] == "UpperArm_L"


def test_unknown_prefix_is_inferred():
    pre = "Character1_"
    names = [(pre + "Hips", None), (pre + "Spine1", pre + "Hips"), (pre + "Neck", pre + "Spine1")]
    for s in ("Left", "Right"):
        names += [(pre + f"{s}Shoulder", pre + "Spine1"), (pre + f"{s}Arm", pre + f"{s}Shoulder"),
                  (pre + f"{s}ForeArm", pre + f"{s}Arm"), (pre + f"{s}Hand", pre + f"{s}ForeArm"),
                  (pre + f"{s}HandIndex1", pre + f"{s}Hand")]
    det = detect_preset(_chain_rig(names))
    assert det.preset is not None and det.mapped["right_forearm"] == "Character1_RightForeArm"
    assert det.mapped["left_index_1"] == "Character1_LeftHandIndex1"


def test_rig_index_answers_what_the_rig_does():
    """Detection's per-call index (rigs.presets.RigIndex) gives the rig's own answers: `moves`
    is membership in `Rig.pose_ancestors` for every pair of bones (parents, COPY_TRANSFORMS
    and COPY_ROTATION sources, a constraint cycle, a source that is no bone), and
    `ending_with` the bones whose names end so, in rig order."""
    from signgen.rigs.presets import RigIndex

    def bone(name, parent=None, head=(0, 0, 0), **extra):
        return {"name": name, "parent": parent, "head": list(head),
                "tail": [head[0], head[1] + 0.1, head[2]], **extra}

    rig = Rig.from_dict({"bones": [
        bone("root"), bone("ctrl_arm.L", "root"), bone("DEF-arm.L", copy_sources=["missing", "ctrl_arm.L"]),
        bone("DEF-hand.L", "DEF-arm.L"), bone("a", copy_sources=["b"]), bone("b", copy_sources=["a"]),
        bone("neck", "root", copy_rotations=[["DEF-hand.L", 0.5]]), bone("x_arm.L", "a")]})
    index = RigIndex(rig, ["arm.L", "hand.L"])
    for b in rig.bones:
        ancestors = rig.pose_ancestors(b)
        for a in list(rig.bones) + ["missing"]:
            assert index.moves(a, b) == (a in ancestors), (a, b)
    assert index.ending_with(("arm.L",)) == ["ctrl_arm.L", "DEF-arm.L", "x_arm.L"]
    assert index.ending_with(("nothing",)) == []
    assert RigIndex(rig).ending_with(("hand.L",)) == ["DEF-hand.L"]


def test_preset_files_are_the_folders_json_files(tmp_path):
    from signgen.rigs.presets import PRESET_DIR, _preset_entries

    def files(folder):
        return [Path(path) for path, _stat in _preset_entries(folder)]

    assert files(PRESET_DIR) == sorted(PRESET_DIR.glob("*.json"))
    for name in ("b.json", "a.json", ".hidden.json", "c.JSON", "d.txt"):
        (tmp_path / name).write_text("{}")
    assert files(tmp_path) == sorted(tmp_path.glob("*.json"))


def test_kept_detections_are_the_fresh_ones():
    """detect_preset keeps its result per rig content and preset list: a second read of the
    same rig gets an equal (and separately changeable) result; a changed rig, another rig
    name or another preset list is detected afresh."""
    from signgen.rigs import presets as P
    good = [("spine_03", None), ("clavicle_l", "spine_03"), ("upperarm_l", "clavicle_l"),
            ("lowerarm_l", "upperarm_l"), ("clavicle_r", "spine_03"), ("upperarm_r", "clavicle_r"),
            ("lowerarm_r", "upperarm_r")]
    P._DETECTIONS.clear()
    first = detect_preset(_chain_rig(good))
    again = detect_preset(_chain_rig(good))
    assert len(P._DETECTIONS) == 1 and again == first and again is not first
    again.mapped.clear()
    assert detect_preset(_chain_rig(good)).mapped == first.mapped
    flat = detect_preset(_chain_rig([(n, None) for n, _ in good]))   # hierarchy changed
    assert flat.score < first.score and len(P._DETECTIONS) == 2
    renamed = _chain_rig(good)
    renamed.name = "another"
    assert "'another'" in detect_preset(renamed).message
    only_mixamo = [p for p in load_presets() if p.name == "Mixamo"]
    assert detect_preset(_chain_rig(good), only_mixamo).preset is None
