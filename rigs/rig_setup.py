"""What the solver derives from a rig and a bone map alone, kept between takes.

A Sign press reads the armature afresh (`rig_from_armature` builds a new `Rig` every time),
so the solver's rig-only work (rest orientations, rest offsets, chain directions, arm
lengths, hand segment tables, which bones move which) would be redone on every take. It is
kept here under the rig's CONTENT (`Rig.fingerprint`, recomputed on every take, so an edited
rig, a changed constraint or another object transform is a new key, never a stale entry)
and the bone map. Values are read-only for their users (arrays are made non-writeable).
"""
from __future__ import annotations

from collections import OrderedDict
from typing import Any, Mapping

import numpy as np

from .rig_model import Rig

_MAX_RIGS = 8   # a scene with a few characters, each retargeted over and over


class RigSetup:
    """Memo tables of one (rig content, bone map); the solver fills them lazily."""

    def __init__(self) -> None:
        self.pose: dict[str, Any] = {}           # PoseEvaluator's rest offsets and dependents
        self.rest_rotations: dict[str, np.ndarray] = {}
        self.role_parents: dict[str, str | None] = {}
        self.memo: dict[tuple, Any] = {}         # (what, args...) -> value

    def get(self, key: tuple, compute) -> Any:
        """The value under `key`, computed once by `compute()` (arrays in it frozen)."""
        try:
            return self.memo[key]
        except KeyError:
            value = self.memo[key] = _frozen(compute())
            return value


def _frozen(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        value.flags.writeable = False
    elif isinstance(value, (tuple, list)):
        for v in value:
            _frozen(v)
    return value


_SETUPS: "OrderedDict[tuple, RigSetup]" = OrderedDict()


def setup_for(rig: Rig, bone_map: Mapping[str, str]) -> RigSetup:
    """The RigSetup of this rig's content and this bone map (a new, empty one the first
    time; least recently used ones dropped beyond _MAX_RIGS)."""
    key = (rig.fingerprint(), tuple(sorted(bone_map.items())))
    setup = _SETUPS.get(key)
    if setup is None:
        setup = _SETUPS[key] = RigSetup()
        while len(_SETUPS) > _MAX_RIGS:
            _SETUPS.popitem(last=False)
    else:
        _SETUPS.move_to_end(key)
    return setup


def clear() -> None:
    """Forget every kept setup (tests; nothing needs it for correctness)."""
    _SETUPS.clear()
