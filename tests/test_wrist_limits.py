"""rigs.wrist_limits: the elbow swivel and the hand turn that keep the wrist within limits."""
from __future__ import annotations

import numpy as np

from signgen.core.kinematics import wrist_angles
from signgen.core.rotations import axis_angle_matrix, unit
from signgen.rigs import wrist_limits as wl

EYE = np.eye(3)
LIMITS = np.array([[-70.0, 80.0], [-30.0, 20.0]])


def _forearm(flex: float, dev: float) -> np.ndarray:
    """A forearm direction with these wrist angles in the identity palm frame."""
    return unit(np.array([1.0, -np.tan(np.radians(dev)), -np.tan(np.radians(flex))]))


def test_wrist_angles_inverts():
    a = wrist_angles(_forearm(50.0, -20.0), *EYE)
    assert np.allclose(a, [50.0, -20.0])
    bent = np.array([np.cos(np.radians(100.0)), 0.0, -np.sin(np.radians(100.0))])
    assert np.allclose(wrist_angles(bent, *EYE), [100.0, 180.0]) or \
        np.allclose(wrist_angles(bent, *EYE), [100.0, -180.0])


def test_allowed_keeps_the_limits_the_source_respects():
    src = np.array([[10.0, 0.0], [95.0, 0.0], [10.0, -40.0], [0.0, 0.0]])
    b = wl.allowed(src, np.array([True, True, True, False]), LIMITS)
    assert np.allclose(b[0], LIMITS + [[wl.TOLERANCE_DEG, -wl.TOLERANCE_DEG]])   # aimed inside
    # past a limit: the signer's angle plus the slack on that side, the other side kept
    assert b[1, 0, 1] == 95.0 + wl.SOURCE_SLACK_DEG and b[1, 0, 0] == -70.0 + wl.TOLERANCE_DEG
    assert b[2, 1, 0] == -40.0 - wl.SOURCE_SLACK_DEG and b[2, 1, 1] == 20.0 - wl.TOLERANCE_DEG
    assert np.isinf(b[3]).all()                              # unmeasured: free


def test_clamp_hand_turns_only_as_far_as_needed():
    T = 3
    along, radial, palmar = (np.tile(v, (T, 1)) for v in EYE)
    bent = np.array([np.cos(np.radians(100.0)), 0.0, -np.sin(np.radians(100.0))])  # flexion 100
    fore = np.stack([bent, _forearm(30.0, 0.0), _forearm(10.0, 35.0)])
    bounds = np.broadcast_to(LIMITS, (T, 2, 2))
    source = np.stack([_forearm(20.0, 0.0)] * T)
    a, r, turn = wl.clamp_hand(fore, along, radial, palmar, bounds, source)
    p = np.cross(a, r)                                   # the identity frame is right-handed
    after = wrist_angles(fore, a, r, p)
    assert wl.excess(after, bounds).max() <= wl.TOLERANCE_DEG
    assert np.allclose(turn[1], EYE)                     # within limits: untouched
    # the turn is about the excess (20 and 15 deg; past 90 deg of flexion the deviation reads
    # 180 too, so the first turns 22.5), not a jump to the source's angle
    angle = np.degrees(np.arccos(np.clip((np.trace(turn, axis1=1, axis2=2) - 1) / 2, -1, 1)))
    assert 19.0 < angle[0] < 23.0 and 14.0 < angle[2] < 16.5, angle


def test_swivel_elbow_moves_the_elbow_only_where_the_wrist_needs_it():
    T = 40
    shoulder = np.zeros((T, 3))
    wrist = np.tile([0.0, 0.0, -0.5], (T, 1))
    elbow_a = np.tile([0.3, 0.0, -0.25], (T, 1))         # elbow out to the side
    ideal = np.tile([0.0, 0.3, -0.25], (T, 1))           # elbow forward: forearm along (0, -.3, -.25)
    # palm frame: along = straight down; the side-elbow forearm dir (-.3, 0, -.25) bends it
    along = np.tile([0.0, 0.0, -1.0], (T, 1))
    radial = np.tile([1.0, 0.0, 0.0], (T, 1))
    palmar = np.cross(radial, along)
    bounds = np.broadcast_to(np.array([[-70.0, 80.0], [-20.0, 20.0]]), (T, 2, 2)).copy()
    bounds[:20] = [[-np.inf, np.inf], [-np.inf, np.inf]]   # the first half: nothing to respect
    before = wrist_angles(wrist - elbow_a, along, radial, palmar)
    assert wl.excess(before, bounds)[20:].min() > 10
    elbow, share = wl.swivel_elbow(shoulder, elbow_a, wrist, ideal, (along, radial, palmar), bounds)
    after = wrist_angles(wrist - elbow, along, radial, palmar)
    assert wl.excess(after, bounds).max() <= wl.TOLERANCE_DEG
    assert (share[:15] == 0).all() and (share[22:] > 0).all() and share.max() < 1.0
    assert np.allclose(np.linalg.norm(elbow - shoulder, axis=1), np.linalg.norm(elbow_a[0]))
    assert np.allclose(np.linalg.norm(wrist - elbow, axis=1), np.linalg.norm(wrist[0] - elbow_a[0]))
