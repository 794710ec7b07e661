"""rigs.proximity: a hand keeps the signer's distance to the face and the sternum."""
from __future__ import annotations

import numpy as np

from signgen.rigs import proximity as px

NOSE = np.array([0.0, 0.55, 0.4])


def _hand(tip: np.ndarray, frames: int = 4) -> np.ndarray:
    """(T, 3, 3) a 'hand' of three points in a row ending at `tip` (pointing up)."""
    pts = np.array([tip - [0, 0.2, 0], tip - [0, 0.1, 0], tip])
    return np.broadcast_to(pts, (frames, 3, 3)).copy()


def test_face_distance_kept_within_tolerance():
    src = _hand(NOSE - [0, 0.15, 0])                 # tip 0.15 below the signer's nose
    rig = _hand(NOSE - [0, 0.09, 0])                 # the rig's 0.09: 0.06 nearer
    shift = px.keep_distances(src, np.broadcast_to(NOSE, (4, 3)), rig, NOSE)
    d = px.to_point(rig + shift[:, None], np.broadcast_to(NOSE, (4, 3)))[0]
    assert np.all(np.abs(d - 0.15) <= px.TOLERANCE + 1e-6), d
    assert np.allclose(np.linalg.norm(shift, axis=1), 0.06 - px.TOLERANCE, atol=1e-3)


def test_within_tolerance_or_far_away_nothing_moves():
    nose = np.broadcast_to(NOSE, (4, 3))
    near = px.keep_distances(_hand(NOSE - [0, 0.15, 0]), nose, _hand(NOSE - [0, 0.14, 0]), NOSE)
    assert np.abs(near).max() < 1e-9
    # far from face and sternum (a hand out to the side): distances are not kept
    far = px.keep_distances(_hand(np.array([1.5, 0.0, 0.6])), nose,
                            _hand(np.array([1.5, 0.0, 0.3])), NOSE)
    assert np.abs(far).max() < 1e-9


def test_the_shift_is_capped():
    src = _hand(NOSE - [0, 0.2, 0])                  # a contact (nearer than FLOOR) ...
    rig = _hand(NOSE - [0, 0.05, 0])                 # 0.15 too near: moved MAX_SHIFT only
    shift = px.keep_distances(src, np.broadcast_to(NOSE, (4, 3)), rig, NOSE)
    assert np.allclose(np.linalg.norm(shift, axis=1), px.MAX_SHIFT)


def test_no_new_contact_whatever_the_signers_distance():
    nose = np.broadcast_to(NOSE, (4, 3))
    src = _hand(NOSE + [1.2, 0, 0])                  # far beyond the fade (FAR): nothing kept
    near = px.keep_distances(src, nose, _hand(NOSE - [0, 0.22, 0]), NOSE)
    d = px.to_point(_hand(NOSE - [0, 0.22, 0]) + near[:, None], nose)[0]
    assert np.allclose(d, px.FLOOR), d               # ... but pushed out to FLOOR
    inside = px.keep_distances(src, nose, _hand(NOSE - [0, 0.1, 0]), NOSE)
    assert np.allclose(np.linalg.norm(inside, axis=1), px.MAX_FLOOR_SHIFT)   # at most this
    apart = px.keep_distances(src, nose, _hand(NOSE - [0, 0.3, 0]), NOSE)
    assert np.abs(apart).max() < 1e-9                # clear of the face: left alone


def test_sternum_distance():
    d, direction = px.to_segment(_hand(np.array([0.0, -0.5, 0.4])), *px.STERNUM)
    assert np.allclose(d, 0.3) and np.allclose(direction, [0, 0, 1])
