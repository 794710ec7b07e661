"""The solver's rig-only values kept between takes (rigs.rig_setup) change nothing: a take on
a kept setup equals one computed from scratch, bit for bit, and any change to the rig's
content is a new key (so an edited rig is never solved with the values of the old one)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from signgen.core.io import load_keypoints
from signgen.rigs import rig_setup
from signgen.rigs.rig_model import Rig
from signgen.rigs.solver import retarget

from file_modules import load_module

_solver_tests = load_module(Path(__file__).with_name("test_solver.py"), "_solver_tests")
synthetic_rig = _solver_tests.synthetic_rig


@pytest.fixture(scope="module")
def clip(shared_data):
    return load_keypoints(shared_data / "phoenix14t_pt50" / "dev.skels")[1].slice_frames(0, 40)


def _same(a, b) -> None:
    assert a.rotations.keys() == b.rotations.keys() and a.locations.keys() == b.locations.keys()
    for name in a.rotations:
        assert np.array_equal(a.rotations[name], b.rotations[name]), name
    for name in a.locations:
        assert np.array_equal(a.locations[name], b.locations[name]), name
    assert np.array_equal(a.fitted_joints, b.fitted_joints) and a.report == b.report


def test_a_kept_setup_gives_the_same_take(clip):
    rig, bone_map = synthetic_rig()
    rig_setup.clear()
    cold = retarget(clip, rig, bone_map)
    assert len(rig_setup._SETUPS) == 1
    warm = retarget(clip, Rig.from_dict(rig.to_dict()), bone_map)   # a fresh read, same content
    assert len(rig_setup._SETUPS) == 1                               # ... found again
    _same(cold, warm)


def test_every_kind_of_rig_change_is_a_new_key():
    rig, bone_map = synthetic_rig()
    base = rig.fingerprint()
    assert Rig.from_dict(rig.to_dict()).fingerprint() == base
    edits = {
        "head": lambda r: r.bones["farm.L"].head.__setitem__(0, r.bones["farm.L"].head[0] + 1e-6),
        "matrix": lambda r: r.bones["hand.L"].matrix.__setitem__((0, 1), 1e-7),
        "parent": lambda r: setattr(r.bones["hand.L"], "parent", "uarm.L"),
        "copy source": lambda r: setattr(r.bones["hand.L"], "copy_sources", ("farm.L",)),
        "copy rotation": lambda r: setattr(r.bones["neck"], "copy_rotations", (("hips", 0.5),)),
        "inherit": lambda r: setattr(r.bones["neck"], "inherit_rotation", False),
        "limits": lambda r: setattr(r.bones["farm.L"], "rotation_limits", {"x": (-0.1, 0.1)}),
        "object": lambda r: r.world_matrix.__setitem__((0, 3), 0.5),
    }
    for what, edit in edits.items():
        changed = Rig.from_dict(rig.to_dict())
        edit(changed)
        assert changed.fingerprint() != base, what


def test_a_rig_edited_in_place_is_solved_anew(clip):
    """Moving the forearm's rest head changes the arm's lengths: the take must see it."""
    rig, bone_map = synthetic_rig()
    before = retarget(clip, rig, bone_map)
    rig.bones["hand.L"].head[1] += 0.05
    after = retarget(clip, rig, bone_map)
    rig_setup.clear()
    fresh = retarget(clip, rig, bone_map)
    _same(after, fresh)
    assert not np.array_equal(before.rotations["uarm.L"], after.rotations["uarm.L"])
