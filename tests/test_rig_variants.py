"""Rigs the solver was never tuned on (scripts/make_variant_rigs.py: the MPFB skeleton with
other proportions, names, rest pose, rolls, finger counts, object scale and facing), written
as FBX and read back through Blender's FBX importer, then retargeted and measured by
rigs.fidelity against targets from the keypoints and the rig's own proportions.

Measured (docs/retargeting.md, "Unseen characters"): on PHOENIX dev 0, DGS test_12 and ASL
'hello' every variant keeps the wrist within median 0.027 / p95 0.085 shoulder widths, hand
shapes ~0 deg, contact F1 >= 0.957; over all 121 sequences see the docs (two-handed ASL
signs on the small-handed variant are the misses)."""
from __future__ import annotations

import pytest

bpy = pytest.importorskip("bpy")

from signgen.core.io import load_keypoints  # noqa: E402
from signgen.rigs.presets import load_presets  # noqa: E402
from signgen.rigs.solver import RetargetOptions  # noqa: E402

from file_modules import load_script  # noqa: E402

variants = load_script("make_variant_rigs.py", "make_variant_rigs")
wide = load_script("measure_fidelity_wide.py", "measure_fidelity_wide_variants")

EXPECTED = {"rpm_tpose_bighands": ("Mixamo", 4), "biped_longarms": ("3ds Max Biped", 3),
            "mixamo_short_2bone": ("Mixamo", 2)}


@pytest.fixture(scope="module")
def variant_files(tmp_path_factory):
    out = tmp_path_factory.mktemp("variants")
    files = {}
    for name in variants.VARIANTS:
        path = out / f"{name}.fbx"
        variants.write(variants.build(name), path, "fbx")
        files[name] = path
    return files


@pytest.fixture(scope="module")
def sequences(shared_data):
    dgs = shared_data / "dgs_corpus_sample" / "test" / "test_12_original.pose"
    hello = shared_data / "asl_signs_mediapipe" / "signs" / "hello.json"
    return [load_keypoints(shared_data / "phoenix14t_pt50" / "dev.skels")[0],
            load_keypoints(dgs)[0], load_keypoints(hello, fill_gaps=False)[0]]


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_unseen_character_signs_faithfully(name, variant_files, sequences):
    obj = wide.load_rig_scene(str(variant_files[name]))
    rig = wide.rig_from_armature(obj)
    detection = wide.detect_preset(rig, load_presets())
    preset, phalanges = EXPECTED[name]
    assert detection.preset is not None and detection.preset.name == preset, detection.message
    bone_map = dict(detection.mapped)
    mapped = [k for k in range(1, 5) if f"left_index_{k}" in bone_map]
    assert mapped == list(range(1, phalanges + 1)), bone_map
    options = RetargetOptions(arm_mode="place", rig_nose=wide.rig_nose(obj, rig, bone_map))
    for seq in sequences:
        r = wide.one(rig, bone_map, wide.mesh_nose(obj, bone_map), options, seq)
        assert r["wrist_err_sw_median"] <= 0.035 and r["wrist_err_sw_p95"] <= 0.10, r
        assert r["handshape_deg_p95"] <= 1.0 and r["thumb_deg_median"] <= 1.0, r
        assert r["palm_deg_median"] <= 1.0, r
        assert r["contact_f1"] >= 0.93, r
        assert r["missing_jump_max_deg"] <= 90.0, r
