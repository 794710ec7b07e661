"""Cleaning of loaded keypoint sequences: gap filling, resampling, normalisation, smoothing.

Every function takes a `KeypointSequence` and returns a new one (the input is never changed).
Confidence 0 marks a missing joint; its coordinates are placeholders and are never used to
compute a statistic.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from .sequence import KeypointError, KeypointSequence
from .skeleton import FPS, JOINT_NAMES, L_SHOULDER, NECK, R_SHOULDER

# Confidence given to an interpolated joint, relative to the weaker of the two frames it
# was interpolated between: filled joints are usable but less trustworthy than detected ones.
FILLED_CONFIDENCE_FACTOR = 0.5


@dataclasses.dataclass(frozen=True)
class Gap:
    """A run of frames (inclusive) where one joint was missing."""
    joint: str
    start: int
    end: int
    filled: bool
    reason: str  # "filled", "long" (over max_gap_frames), "edge" (touches the start/end)

    @property
    def length(self) -> int:
        return self.end - self.start + 1


@dataclasses.dataclass
class GapReport:
    """What `fill_gaps` did: every missing run, filled or not."""
    max_gap_frames: int
    gaps: list[Gap] = dataclasses.field(default_factory=list)

    @property
    def filled(self) -> list[Gap]:
        return [g for g in self.gaps if g.filled]

    @property
    def long_gaps(self) -> list[Gap]:
        """Runs left missing (confidence 0): longer than max_gap_frames or at an edge."""
        return [g for g in self.gaps if not g.filled]

    def summary(self) -> str:
        return (f"{len(self.filled)} gaps filled (<= {self.max_gap_frames} frames), "
                f"{len(self.long_gaps)} left missing")


def _runs(missing: np.ndarray) -> list[tuple[int, int]]:
    """(start, end inclusive) of every True run in a 1-D bool array."""
    padded = np.concatenate([[False], missing, [False]])
    changes = np.flatnonzero(np.diff(padded.astype(np.int8)))
    return [(int(s), int(e) - 1) for s, e in zip(changes[::2], changes[1::2])]


def fill_gaps(seq: KeypointSequence,
              max_gap_frames: int = 10) -> tuple[KeypointSequence, GapReport]:
    """Linearly interpolate every missing run of a joint up to `max_gap_frames` long.

    Longer runs, and runs touching the first or last frame (nothing to interpolate from),
    keep confidence 0 and are listed in the report.
    """
    if max_gap_frames < 0:
        raise ValueError("max_gap_frames must be >= 0")
    joints = seq.joints.copy()
    confidence = seq.confidence.copy()
    report = GapReport(max_gap_frames=max_gap_frames)
    num_frames = seq.num_frames
    for j in range(joints.shape[1]):
        missing = confidence[:, j] <= 0
        if not missing.any():
            continue
        for start, end in _runs(missing):
            name = JOINT_NAMES[j]
            if start == 0 or end == num_frames - 1:
                report.gaps.append(Gap(name, start, end, False, "edge"))
                continue
            if end - start + 1 > max_gap_frames:
                report.gaps.append(Gap(name, start, end, False, "long"))
                continue
            before, after = start - 1, end + 1
            weights = (np.arange(start, end + 1) - before) / (after - before)
            joints[start:end + 1, j] = ((1.0 - weights)[:, None] * joints[before, j]
                                        + weights[:, None] * joints[after, j])
            confidence[start:end + 1, j] = FILLED_CONFIDENCE_FACTOR * min(
                confidence[before, j], confidence[after, j])
            report.gaps.append(Gap(name, start, end, True, "filled"))
    return seq.copy(joints=joints, confidence=confidence), report


def resample(seq: KeypointSequence, fps: float = FPS) -> KeypointSequence:
    """Resample to `fps` by per-joint linear interpolation in time.

    A resampled joint is valid only where both source frames it is interpolated from were
    valid (its confidence is the smaller of the two), so no data is invented across a gap.
    """
    if not (np.isfinite(fps) and fps > 0):
        raise KeypointError(f"{seq.meta.get('source', '<array>')}: target fps must be positive")
    if abs(seq.fps - fps) < 1e-6:
        return seq.copy(fps=float(fps))
    duration = (seq.num_frames - 1) / seq.fps
    count = int(np.floor(duration * fps + 1e-6)) + 1
    source_pos = np.arange(count) * (seq.fps / fps)  # fractional source frame of each new frame
    low = np.clip(np.floor(source_pos).astype(np.int64), 0, seq.num_frames - 1)
    high = np.clip(low + 1, 0, seq.num_frames - 1)
    frac = (source_pos - low).astype(np.float64)
    exact = frac < 1e-6  # landing on a source frame: take it as is
    high = np.where(exact, low, high)
    frac = np.where(exact, 0.0, frac)
    j = seq.joints.astype(np.float64)
    joints = (1.0 - frac)[:, None, None] * j[low] + frac[:, None, None] * j[high]
    conf = np.minimum(seq.confidence[low], seq.confidence[high])
    joints[conf <= 0] = 0.0
    meta = dict(seq.meta, resampled_from_fps=float(seq.fps))
    return seq.copy(joints=joints.astype(np.float32), confidence=conf, fps=float(fps), meta=meta)


def _median_valid(values: np.ndarray, valid: np.ndarray) -> np.ndarray | None:
    return np.median(values[valid], axis=0) if valid.any() else None


def normalise(seq: KeypointSequence) -> KeypointSequence:
    """Neck at the origin in every frame, median shoulder width 1, shoulders along +X.

    The rotation is one per sequence, about the vertical (Y) axis, taken from the mean
    right->left shoulder direction, so the body faces +Z (X left x Y up = Z forward).
    Missing joints stay missing, with their placeholder coordinates set to 0.
    """
    source = seq.meta.get("source", "<array>")
    joints = seq.joints.astype(np.float64)
    mask = seq.mask
    neck_ok = mask[:, NECK]
    if not neck_ok.any():
        raise KeypointError(f"{source}: the neck (or both shoulders) is never detected, "
                            "cannot normalise")
    # Frames without a neck take it interpolated from the frames with one (held at the ends),
    # so the body does not jump to the origin.
    frames = np.arange(seq.num_frames)
    seen = np.flatnonzero(neck_ok)
    neck = np.stack([np.interp(frames, seen, joints[seen, NECK, k]) for k in range(3)], axis=-1)
    centred = joints - neck[:, None, :]
    shoulders_ok = mask[:, L_SHOULDER] & mask[:, R_SHOULDER]
    across = centred[:, L_SHOULDER] - centred[:, R_SHOULDER]
    width_values = np.linalg.norm(across, axis=-1)
    width = _median_valid(width_values, shoulders_ok & (width_values > 0))
    if width is None or not np.isfinite(width) or width <= 1e-9:
        raise KeypointError(f"{source}: the shoulders are never both detected apart, "
                            "cannot normalise the scale")
    # Yaw of the shoulder line in the XZ plane from the mean of its unit directions: robust
    # (each frame counts once) and exactly rotation-equivariant, so normalising twice is a no-op.
    flat = across[shoulders_ok][:, [0, 2]]
    flat = flat / np.maximum(np.linalg.norm(flat, axis=-1, keepdims=True), 1e-12)
    direction = flat.mean(axis=0)
    angle = (float(np.arctan2(direction[1], direction[0]))
             if np.linalg.norm(direction) > 1e-9 else 0.0)
    # Rotation about +Y by `angle` takes (cos a, 0, sin a) to +X.
    c, s = np.cos(angle), np.sin(angle)
    rotation = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    out = (centred @ rotation.T) / width
    out[~mask] = 0.0
    meta = dict(seq.meta, normalised=True, normalise_scale=float(width),
                normalise_yaw_deg=float(np.degrees(angle)))
    return seq.copy(joints=out.astype(np.float32), meta=meta)


def _savgol_numpy(values: np.ndarray, window: int, polyorder: int) -> np.ndarray:
    """scipy.signal.savgol_filter(values, window, polyorder, axis=0) (mode "interp") in numpy,
    for Blender's Python, which ships numpy but not scipy."""
    half = window // 2
    offsets = np.arange(-half, half + 1, dtype=np.float64)
    centre = np.linalg.pinv(np.vander(offsets, polyorder + 1, increasing=True))[0]
    out = np.empty_like(values)
    n = values.shape[0]
    windows = np.lib.stride_tricks.sliding_window_view(values, window, axis=0)  # window last
    out[half:n - half] = np.tensordot(windows, centre, axes=([-1], [0]))
    # the ends: a polynomial fitted to the first / last window, evaluated inside it
    fit = np.vander(np.arange(window, dtype=np.float64), polyorder + 1, increasing=True)
    project = fit @ np.linalg.pinv(fit)  # (window, window): fitted values from samples
    out[:half] = np.tensordot(project[:half], values[:window], axes=(1, 0))
    out[n - half:] = np.tensordot(project[window - half:], values[n - window:], axes=(1, 0))
    return out


def savgol(values: np.ndarray, window: int, polyorder: int) -> np.ndarray:
    """Savitzky-Golay along axis 0, in numpy everywhere: the same numbers as
    scipy.signal.savgol_filter (tests/test_cleaning.py), without importing scipy.signal,
    which pulls in scipy.stats (seconds on the first Sign press) for this one filter."""
    return _savgol_numpy(np.asarray(values, dtype=np.float64), window, polyorder)


def smooth3(values: np.ndarray) -> np.ndarray:
    """(T, ...) values smoothed along axis 0 by the kernel (1/4, 1/2, 1/4), edges held: three
    slice products (np.convolve per column costs ~30 us of call overhead each)."""
    p = np.concatenate([values[:1], values, values[-1:]])
    return 0.25 * p[:-2] + 0.5 * p[1:-1] + 0.25 * p[2:]


def smooth(seq: KeypointSequence, window: int = 5, polyorder: int = 2) -> KeypointSequence:
    """Savitzky-Golay smoothing of every joint track (`savgol`).

    Smoothed over each run of detected frames separately, so missing placeholders never
    leak into real data; runs shorter than the window are left as they are.
    """
    if window < 3 or window % 2 == 0:
        raise ValueError("window must be an odd number >= 3")
    if polyorder >= window:
        raise ValueError("polyorder must be smaller than window")
    joints = seq.joints.astype(np.float64).copy()
    whole = seq.mask.all(axis=0)  # joints seen in every frame: one filter call for all of them
    if whole.any() and joints.shape[0] >= window:
        joints[:, whole] = savgol(joints[:, whole], window, polyorder)
    for j in np.flatnonzero(~whole):
        for start, end in _runs(seq.mask[:, j]):
            if end - start + 1 >= window:
                joints[start:end + 1, j] = savgol(joints[start:end + 1, j], window, polyorder)
    return seq.copy(joints=joints.astype(np.float32))
