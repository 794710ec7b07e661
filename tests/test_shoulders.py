"""rigs.shoulders: the rest clavicle lowered to a hanging arm by the scapulohumeral rhythm."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from signgen.rigs import shoulders

from file_modules import load_module

synthetic_rig = load_module(Path(__file__).with_name("test_solver.py"), "test_solver_for_shoulders").synthetic_rig
UP = np.array([0.0, 0.0, 1.0])


def test_the_rhythm_law():
    assert shoulders.drop_deg(0.0) == 0.0
    assert shoulders.drop_deg(shoulders.SETTING_DEG) == 0.0
    assert shoulders.drop_deg(90.0) == pytest.approx(shoulders.RHYTHM * 60.0)   # 19.2 deg
    assert shoulders.drop_deg(180.0) == shoulders.MAX_DROP_DEG


@pytest.mark.parametrize("arm_drop_deg, abduction", [(0.0, 90.0), (40.0, 50.0), (75.0, 15.0)])
def test_relaxed_shoulders_lower_the_rest_clavicle(arm_drop_deg, abduction):
    """The synthetic rig's clavicle (0.16 m, horizontal) turned down by the rhythm's angle
    about its head, both sides alike; an arm already hanging leaves it where it is."""
    rig, bone_map = synthetic_rig(arm_drop_deg=arm_drop_deg)
    rest = {s: rig.bones[bone_map[f"{s}_upper_arm"]].head for s in ("left", "right")}
    relaxed = shoulders.relaxed_shoulders(rig, bone_map, UP)
    arm = rig.bones[bone_map["left_forearm"]].head - rest["left"]      # the elbow sits 2 cm ahead
    assert np.degrees(np.arccos(-arm[2] / np.linalg.norm(arm))) == pytest.approx(abduction, abs=1.0)
    angle = np.radians(shoulders.RHYTHM * max(np.degrees(np.arccos(-arm[2] / np.linalg.norm(arm)))
                                              - shoulders.SETTING_DEG, 0.0))
    for side, sx in (("left", 1.0), ("right", -1.0)):
        moved = relaxed[side] - rest[side]
        assert moved[2] == pytest.approx(-0.16 * np.sin(angle), abs=1e-9)
        assert moved[0] == pytest.approx(-sx * 0.16 * (1 - np.cos(angle)), abs=1e-9)
        assert moved[1] == pytest.approx(0.0, abs=1e-9)
    if abduction <= shoulders.SETTING_DEG:
        assert np.allclose(relaxed["left"], rest["left"])


def test_no_clavicle_bone_keeps_the_rest_shoulder():
    rig, bone_map = synthetic_rig(arm_drop_deg=0.0)
    bone_map = {r: b for r, b in bone_map.items() if not r.endswith("_shoulder")}
    relaxed = shoulders.relaxed_shoulders(rig, bone_map, UP)
    assert np.allclose(relaxed["left"], rig.bones[bone_map["left_upper_arm"]].head)
    assert shoulders.clavicle_drops(rig, bone_map, UP) == {}
