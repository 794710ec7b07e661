"""pose-format `.pose` files: MediaPipe Holistic layouts in, the 50-joint layout in and out.

Layouts are recognised by component and point NAMES, never by offsets:
  * MediaPipe Holistic: POSE_LANDMARKS (33, or the reduced 8 = shoulders, elbows, wrists,
    hips), optional FACE_LANDMARKS (468/478 or a reduced subset named by mesh index),
    LEFT_HAND_LANDMARKS / RIGHT_HAND_LANDMARKS (21 each). LEFT_HAND is the person's left hand.
  * SignGen's own 50-joint layout (`write_pose`): SIGNGEN_UPPER_BODY (8), SIGNGEN_LEFT_HAND
    (21), SIGNGEN_RIGHT_HAND (21).

MediaPipe coordinates, as pose-format stores them: x, y in pixels (x right, y down), z in
normalised image-width units (smaller = nearer the camera, some files add a constant offset).
For a signer facing the camera, image right is the signer's left, so canonical
X = x, Y = -y, Z = -z * width * scale. MediaPipe pose depth is strongly exaggerated: the
scale 0.3 (POSE_Z_SCALE) is the value that keeps the arm bones most constant on the shared
DGS / lexicon / fingerspelling samples (scanned 0-1.0). Hand z is relative to the hand's wrist
and is used at the image scale (HAND_Z_SCALE 1.0, as MediaPipe documents), hung on the arm's
wrist depth. Where a hand is detected its wrist (the more precise detector) is also the arm's
wrist, so the hand root and the arm wrist coincide as the primal skeleton wants.
"""
from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

import numpy as np

from ..finger_depth import plausible_finger_depth
from ..sequence import KeypointError, KeypointSequence
from ..skeleton import (BONES, HAND_POINT_NAMES, HAND_SIZE, HAND_START, JOINT_INDEX,
                        L_SHOULDER, NECK, NOSE, NUM_JOINTS, R_SHOULDER, SIDES)
from ._common import build_sequence, require_file

POSE_Z_SCALE = 0.3
HAND_Z_SCALE = 1.0

POSE = "POSE_LANDMARKS"
FACE = "FACE_LANDMARKS"
MP_HAND = {"left": "LEFT_HAND_LANDMARKS", "right": "RIGHT_HAND_LANDMARKS"}
# Face-mesh points at the nose tip, best first (MediaPipe canonical face mesh indices).
FACE_NOSE_POINTS = ("1", "4", "5", "195")

SG_BODY = "SIGNGEN_UPPER_BODY"
SG_HAND = {"left": "SIGNGEN_LEFT_HAND", "right": "SIGNGEN_RIGHT_HAND"}
SG_BODY_POINTS = ("NOSE", "NECK", "RIGHT_SHOULDER", "RIGHT_ELBOW", "RIGHT_WRIST",
                  "LEFT_SHOULDER", "LEFT_ELBOW", "LEFT_WRIST")
# Pixel placement of canonical units in files we write, so other pose-format tools draw them
# upright and in frame: pixel = centre + scale * (X, -Y, -Z).
SG_SCALE = 100.0
SG_CENTRE = np.array([256.0, 200.0, 0.0])
SG_SIZE = 512

_MP_FINGER = {"thumb": "THUMB", "index": "INDEX_FINGER", "middle": "MIDDLE_FINGER",
              "ring": "RING_FINGER", "pinky": "PINKY"}


def _mp_hand_point(name: str) -> str:
    """MediaPipe name of one of our HAND_POINT_NAMES (`index_mcp` -> INDEX_FINGER_MCP)."""
    if name == "wrist":
        return "WRIST"
    finger, joint = name.split("_")
    return f"{_MP_FINGER[finger]}_{joint.upper()}"


MP_HAND_POINTS: tuple[str, ...] = tuple(_mp_hand_point(n) for n in HAND_POINT_NAMES)


def _require_pose_format(path: Path) -> None:
    """pose-format is imported only where .pose files are used; say so when it is missing."""
    try:
        import pose_format  # noqa: F401
    except ImportError as exc:
        raise KeypointError(f"{path}: reading/writing .pose needs the pose-format package "
                            "(pip install pose-format==0.15.0), which is not installed") from exc


def _load(path: Path) -> Any:
    _require_pose_format(path)
    from pose_format import Pose

    require_file(path)
    data = path.read_bytes()
    try:
        pose = Pose.read(data)
        body = np.ma.asarray(pose.body.data)
        confidence = np.asarray(pose.body.confidence, dtype=np.float64)
    except Exception as exc:  # pose-format raises struct/Value/Index errors on broken bytes
        raise KeypointError(f"{path}: not a readable .pose file "
                            f"(truncated or corrupt: {type(exc).__name__}: {exc})") from exc
    _check_body_size(data, path)
    total = sum(len(c.points) for c in pose.header.components)
    if body.ndim != 4 or body.shape[2] != total or confidence.shape != body.shape[:3]:
        raise KeypointError(f"{path}: body shape {body.shape} does not match the header's "
                            f"{total} points")
    if body.shape[0] == 0:
        raise KeypointError(f"{path}: the file has no frames")
    if body.shape[1] == 0:
        raise KeypointError(f"{path}: the file has no person")
    return pose, body, confidence


def _check_body_size(data: bytes, path: Path) -> None:
    """Refuse truncated files: pose-format 0.1 infers the frame count from the bytes left and
    so silently reads half a file (with confidence taken from coordinate bytes)."""
    from pose_format.pose_header import PoseHeader
    from pose_format.utils.reader import BufferReader, ConstStructs

    reader = BufferReader(data)
    try:
        header = PoseHeader.read(reader)
        version = round(float(header.version), 3)
        points = sum(len(c.points) for c in header.components)
        dims = header.num_dims()
        if version < 0.1:
            return  # legacy per-frame layout: pose-format's own reader checks it
        if version < 0.2:
            _fps, frames = reader.unpack(ConstStructs.double_ushort)
        else:
            _fps = reader.unpack(ConstStructs.float)
            frames = reader.unpack(ConstStructs.uint)
        people = reader.unpack(ConstStructs.ushort)
    except Exception as exc:
        raise KeypointError(f"{path}: not a readable .pose file (header: {exc})") from exc
    per_frame = people * points * (dims + 1) * 4
    left = len(data) - reader.read_offset
    if per_frame == 0 or left % per_frame:
        raise KeypointError(f"{path}: truncated or corrupt .pose body ({left} bytes is not a "
                            f"whole number of {per_frame}-byte frames)")
    stored = left // per_frame
    # 0.1 stores the frame count as a 16-bit number, which long files overflow
    expected_ok = stored % 65536 == frames if version < 0.2 else stored == frames
    if not expected_ok:
        raise KeypointError(f"{path}: truncated .pose body: the header says {frames} frames, "
                            f"the file holds {stored}")


class NamedPoints:
    """Name-based access to one person's (T, N, D) points: of a pose-format file (`from_pose`)
    or of any source laid out in named components (`core.io.mediapipe_json`, `core.io.video`)."""

    def __init__(self, components: list[tuple[str, list[str]]], xyz: np.ndarray,
                 conf: np.ndarray, path: Path):
        self.path = path
        self.xyz = np.asarray(xyz, dtype=np.float64)
        self.dims = self.xyz.shape[-1]
        self.conf = np.asarray(conf, dtype=np.float64)
        self.index: dict[tuple[str, str], int] = {}
        self.components: dict[str, list[str]] = {}
        offset = 0
        for name, component_points in components:
            self.components[name] = list(component_points)
            for k, point in enumerate(component_points):
                self.index[(name, point)] = offset + k
            offset += len(component_points)
        if offset != self.xyz.shape[1] or self.conf.shape != self.xyz.shape[:2]:
            raise KeypointError(f"{path}: {self.xyz.shape[1]} points for components of {offset}")

    @classmethod
    def from_pose(cls, pose: Any, body: np.ma.MaskedArray, confidence: np.ndarray,
                  path: Path) -> "NamedPoints":
        xyz = np.ma.getdata(body[:, 0]).astype(np.float64)
        mask = np.ma.getmaskarray(body[:, 0]).any(axis=-1)
        conf = np.where(mask, 0.0, confidence[:, 0])
        return cls([(c.name, list(c.points)) for c in pose.header.components], xyz, conf, path)

    def has(self, component: str, point: str | None = None) -> bool:
        if point is None:
            return component in self.components
        return (component, point) in self.index

    def get(self, component: str, point: str) -> tuple[np.ndarray, np.ndarray]:
        """(T, 3) coordinates (z = 0 for 2-D files) and (T,) confidence of one named point."""
        i = self.index[(component, point)]
        xyz = np.zeros((self.xyz.shape[0], 3))
        xyz[:, :min(3, self.dims)] = self.xyz[:, i, :3]
        return xyz, self.conf[:, i].copy()


def _layout(points: NamedPoints) -> str:
    if points.has(SG_BODY) and all(points.has(c) for c in SG_HAND.values()):
        return "signgen50"
    needed = ("LEFT_SHOULDER", "RIGHT_SHOULDER", "LEFT_ELBOW", "RIGHT_ELBOW",
              "LEFT_WRIST", "RIGHT_WRIST")
    if points.has(POSE) and all(points.has(POSE, p) for p in needed):
        return "mediapipe_holistic"
    names = ", ".join(f"{n} ({len(p)})" for n, p in points.components.items())
    raise KeypointError(f"{points.path}: unknown pose layout, components: {names}; expected "
                        f"MediaPipe Holistic ({POSE} with shoulders/elbows/wrists, hands) or "
                        f"SignGen's {SG_BODY}")


def _from_signgen(points: NamedPoints) -> tuple[np.ndarray, np.ndarray]:
    frames = points.xyz.shape[0]
    joints = np.zeros((frames, NUM_JOINTS, 3))
    conf = np.zeros((frames, NUM_JOINTS))
    for j, name in enumerate(SG_BODY_POINTS):
        joints[:, j], conf[:, j] = points.get(SG_BODY, name)
    for side in SIDES:
        for k, name in enumerate(MP_HAND_POINTS):
            joints[:, HAND_START[side] + k], conf[:, HAND_START[side] + k] = points.get(
                SG_HAND[side], name)
    joints = (joints - SG_CENTRE) / SG_SCALE * np.array([1.0, -1.0, -1.0])
    return joints, conf


def from_mediapipe(points: NamedPoints, width: float) -> tuple[np.ndarray, np.ndarray, dict]:
    """MediaPipe Holistic points (x, y in pixels, z in image-width units) -> raw canonical-axis
    (T, 50, 3) joints, (T, 50) confidence and what was done (meta). The one mapping for .pose
    files, landmark JSON and video."""
    frames = points.xyz.shape[0]
    joints = np.zeros((frames, NUM_JOINTS, 3))
    conf = np.zeros((frames, NUM_JOINTS))
    flip = np.array([1.0, -1.0, -1.0])  # image (x right, y down, z away) -> canonical

    def pose_point(name: str) -> tuple[np.ndarray, np.ndarray]:
        xyz, c = points.get(POSE, name)
        xyz[:, 2] *= width * POSE_Z_SCALE
        return xyz * flip, c

    for side in SIDES:
        for part in ("SHOULDER", "ELBOW", "WRIST"):
            j = JOINT_INDEX[f"{side}_{part.lower()}"]
            joints[:, j], conf[:, j] = pose_point(f"{side.upper()}_{part}")
    both = (conf[:, L_SHOULDER] > 0) & (conf[:, R_SHOULDER] > 0)
    joints[:, NECK] = 0.5 * (joints[:, L_SHOULDER] + joints[:, R_SHOULDER])
    conf[:, NECK] = np.where(both, np.minimum(conf[:, L_SHOULDER], conf[:, R_SHOULDER]), 0.0)

    info: dict[str, Any] = check_handedness(points)
    if points.has(POSE, "NOSE"):
        joints[:, NOSE], conf[:, NOSE] = pose_point("NOSE")
        info["nose_from"] = "pose NOSE"
    elif points.has(FACE):
        tip = next((p for p in FACE_NOSE_POINTS if points.has(FACE, p)), None)
        if tip is not None:
            xyz, c = points.get(FACE, tip)
            info["nose_from"] = f"face mesh point {tip}"
        else:  # reduced face mesh without the nose: the centroid of what is there
            ids = [points.index[(FACE, p)] for p in points.components[FACE]]
            seen = points.conf[:, ids] > 0
            xyz = np.zeros((frames, 3))
            counts = np.maximum(seen.sum(axis=1), 1)
            xyz[:, :2] = (points.xyz[:, ids, :2] * seen[..., None]).sum(axis=1) / counts[:, None]
            c = np.where(seen.all(axis=1), points.conf[:, ids].min(axis=1), 0.0)
            info["nose_from"] = "face mesh centroid (no nose point in the file)"
        joints[:, NOSE] = xyz * flip
        # Face-mesh depth is relative to the face, not the body: put the nose at neck depth,
        # as the lifted PHOENIX data has it.
        joints[:, NOSE, 2] = joints[:, NECK, 2]
        conf[:, NOSE] = c
    else:
        info["nose_from"] = "missing (no NOSE and no face)"

    info["hands"] = []
    for side in SIDES:
        component = MP_HAND[side]
        if not points.has(component):
            continue
        if not all(points.has(component, p) for p in MP_HAND_POINTS):
            raise KeypointError(f"{points.path}: {component} lacks some of the 21 named points")
        info["hands"].append(side)
        arm_wrist = JOINT_INDEX[f"{side}_wrist"]
        wrist_xyz, wrist_c = points.get(component, "WRIST")
        seen = wrist_c > 0
        # The hand detector's wrist replaces the pose wrist in x, y (depth stays the pose's).
        # Between hand detections the pose wrist is shifted by the interpolated difference of
        # the two detectors, so the arm's wrist does not jump when the hand drops out (the pose
        # wrist sits ~30 % of a forearm nearer the elbow in the lexicon files).
        hand_xy = (wrist_xyz * flip)[:, :2]
        both = seen & (conf[:, arm_wrist] > 0)
        if both.any():
            frames = np.arange(joints.shape[0])
            shift = hand_xy[both] - joints[both, arm_wrist, :2]
            offset = np.stack([np.interp(frames, np.flatnonzero(both), shift[:, a])
                               for a in range(2)], axis=-1)
            joints[~seen, arm_wrist, :2] += offset[~seen]
            info.setdefault("wrist_shift_px", {})[side] = float(np.median(
                np.linalg.norm(shift, axis=-1)))
        joints[seen, arm_wrist, :2] = hand_xy[seen]
        conf[seen, arm_wrist] = np.maximum(conf[seen, arm_wrist], wrist_c[seen])
        for k, name in enumerate(MP_HAND_POINTS):
            xyz, c = points.get(component, name)
            local = xyz * flip
            local[:, 2] = -(xyz[:, 2] - wrist_xyz[:, 2]) * width * HAND_Z_SCALE
            j = HAND_START[side] + k
            joints[:, j, :2] = local[:, :2]
            joints[:, j, 2] = joints[:, arm_wrist, 2] + local[:, 2]
            conf[:, j] = np.where(seen, c, 0.0)
    return joints, conf, info


def _sidecar(path: Path) -> tuple[str, str, dict[str, Any]]:
    """Text, gloss and meta from files that ship beside .pose files, when present:
    a DGS-Corpus-style `<name>_metadata.json`, or an `index.csv` (path, words, glosses, ...)
    up to two folders above, as in the sign.mt lexicon / fingerspelling sets."""
    meta: dict[str, Any] = {"id": path.stem}
    sidecar = path.with_name(path.stem.removesuffix("_original") + "_metadata.json")
    if sidecar.exists():
        try:
            info = json.loads(sidecar.read_text(encoding="utf-8"))
            sentence = info["sentence"]
            glosses = sentence.get("glosses", {}).get("gloss", [])
            meta.update(dataset="dgs_corpus", split=path.parent.name,
                        id=str(info.get("id", path.stem)),
                        english=str(sentence.get("english", "")),
                        document_id=info.get("document_id"))
            return str(sentence.get("german", "")), " ".join(map(str, glosses)), meta
        except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
            raise KeypointError(f"{sidecar}: unreadable sentence metadata ({exc})") from exc
    for folder in (path.parent, path.parent.parent):
        index = folder / "index.csv"
        if not index.exists():
            continue
        relative = path.relative_to(folder).as_posix()
        with index.open(encoding="utf-8", newline="") as handle:
            for row in csv.DictReader(handle):
                if row.get("path") == relative:
                    meta.update(signed_language=row.get("signed_language", ""),
                                spoken_language=row.get("spoken_language", ""),
                                dataset=folder.name)
                    return row.get("words", ""), row.get("glosses", ""), meta
    return "", "", meta


def read_pose(path: str | Path, *, normalise: bool = True, finger_depth: bool = True
              ) -> list[KeypointSequence]:
    """The first person of a `.pose` file as one canonical sequence (in a list, like every
    reader). finger_depth: choose the depth of finger segments a monocular detector may
    have got the wrong way round (core.finger_depth; MediaPipe layouts only). Raises
    KeypointError for unreadable files and unknown layouts."""
    path = Path(path)
    pose, body, confidence = _load(path)
    points = NamedPoints.from_pose(pose, body, confidence, path)
    text, gloss, extra = _sidecar(path)
    extra["people"] = int(body.shape[1])
    return [points_to_sequence(points, width=float(pose.header.dimensions.width or 1),
                               fps=float(pose.body.fps), normalise=normalise, text=text,
                               gloss=gloss, meta=extra, fmt="pose", finger_depth=finger_depth)]


def points_to_sequence(points: NamedPoints, *, width: float, fps: float, normalise: bool,
                       text: str = "", gloss: str = "", meta: dict[str, Any] | None = None,
                       fmt: str = "pose", finger_depth: bool = True) -> KeypointSequence:
    """Named points of a known layout (SignGen's or MediaPipe Holistic) -> a checked sequence.
    `width` is the image width in the points' x unit (MediaPipe z is in image widths).
    finger_depth: on MediaPipe points, core.finger_depth's choice of each finger segment's
    depth (in the camera's axes, before normalising); meta["finger_depth_mirrored"]."""
    path = points.path
    if points.dims not in (2, 3):
        raise KeypointError(f"{path}: points have {points.dims} dimensions, expected 2 or 3")
    layout = _layout(points)
    out_meta: dict[str, Any] = {"layout": layout, "is_2d": points.dims == 2}
    if layout == "signgen50":
        joints, conf = _from_signgen(points)
    else:
        joints, conf, info = from_mediapipe(points, width)
        out_meta.update(info)
        if finger_depth and points.dims == 3:
            joints, out_meta["finger_depth_mirrored"] = plausible_finger_depth(joints, conf > 0)
        out_meta["layout_detail"] = ", ".join(f"{n} {len(p)}" for n, p in points.components.items())
    if not (np.isfinite(fps) and fps > 0):
        raise KeypointError(f"{path}: the file's fps is {fps}")
    out_meta.update(meta or {})
    return build_sequence(joints, conf, fps=round(fps, 3), source=path, fmt=fmt,
                          normalise=normalise, text=text, gloss=gloss, meta=out_meta)


# A hand is relabelled in a frame only when its wrist is nearer the other arm's wrist by more
# than this many shoulder widths: hands touching or crossing (ASL "stand", "school") sit
# near both pose wrists and are left as the detector labelled them.
HANDEDNESS_MARGIN = 0.5


def check_handedness(points: NamedPoints) -> dict[str, Any]:
    """Check MediaPipe's hand labels against the body's wrists and fix them in place.

    A file whose clearly placed hands are mostly (2:1) at the opposite arm has its labels
    mirrored (a selfie-view recording, or a tool that names hands as seen): both hand
    components swap in every frame. Otherwise single frames are relabelled where a hand is
    clearly at the other arm (HANDEDNESS_MARGIN); its slot there must be free or relabelled
    too. Returns meta."""
    if not all(points.has(MP_HAND[s], "WRIST") for s in SIDES) or not all(
            points.has(POSE, f"{s}_WRIST") for s in ("LEFT", "RIGHT")):
        return {}
    ids = {s: [points.index[(MP_HAND[s], p)] for p in MP_HAND_POINTS] for s in SIDES}
    xy = points.xyz[..., :2]
    pose_wrist = {s: points.index[(POSE, f"{s.upper()}_WRIST")] for s in SIDES}
    sh = [points.index[(POSE, f"{s}_SHOULDER")] for s in ("LEFT", "RIGHT")] \
        if all(points.has(POSE, f"{s}_SHOULDER") for s in ("LEFT", "RIGHT")) else None
    body_seen = (points.conf[:, pose_wrist["left"]] > 0) & (points.conf[:, pose_wrist["right"]] > 0)
    if sh is not None:  # the margin is in shoulder widths: both shoulders must be seen
        body_seen &= (points.conf[:, sh[0]] > 0) & (points.conf[:, sh[1]] > 0)
    width = (np.linalg.norm(xy[:, sh[0]] - xy[:, sh[1]], axis=-1) if sh is not None
             else np.linalg.norm(xy[:, pose_wrist["left"]] - xy[:, pose_wrist["right"]], axis=-1))
    # (T, hand side, pose side) distances from each hand's wrist to each arm's wrist
    dist = np.stack([np.stack([np.linalg.norm(xy[:, ids[h][0]] - xy[:, pose_wrist[a]], axis=-1)
                               for a in SIDES], axis=-1) for h in SIDES], axis=1)
    seen = np.stack([points.conf[:, ids[h][0]] > 0 for h in SIDES], axis=1) & body_seen[:, None]
    own = dist[:, [0, 1], [0, 1]]
    other = dist[:, [0, 1], [1, 0]]
    # only clear cases vote: hands apart from each other's arm (touching hands say nothing)
    clear = seen & (np.abs(own - other) > HANDEDNESS_MARGIN * width[:, None])
    votes_own, votes_other = int((clear & (own < other)).sum()), int((clear & (own > other)).sum())
    swap = np.zeros(points.xyz.shape[0], dtype=bool)
    info: dict[str, Any] = {}
    if votes_other > 2 * votes_own:
        swap[:] = True
        info["hands_swapped"] = f"labels mirrored: {votes_other} of {votes_own + votes_other} "\
                                "clear hand detections were at the other arm's wrist"
    else:
        wrong = clear & (own > other)
        free_or_wrong = wrong | ~np.stack([points.conf[:, ids[h][0]] > 0 for h in SIDES], axis=1)
        swap = (wrong[:, 0] & free_or_wrong[:, 1]) | (wrong[:, 1] & free_or_wrong[:, 0])
    if swap.any():
        left, right = ids["left"], ids["right"]
        for array in (points.xyz, points.conf):
            held = array[swap][:, left].copy()
            rows = np.flatnonzero(swap)
            array[np.ix_(rows, left)] = array[np.ix_(rows, right)]
            array[np.ix_(rows, right)] = held
        info["hands_relabelled_frames"] = int(swap.sum())
    return info


def _component(name: str, point_names: list[str], start: int, stop: int) -> Any:
    from pose_format.pose_header import PoseHeaderComponent

    limbs = [(p - start, c - start) for p, c in BONES if start <= p < stop and start <= c < stop]
    colors = [(255, 255, 255)] + [(40 + 40 * (k % 5), 200 - 30 * (k % 5), 90) for k in range(5)]
    return PoseHeaderComponent(name, point_names, limbs, colors, "XYZC")


def pose_header() -> Any:
    """The pose-format header of SignGen's 50-joint layout (limbs = the primal bones)."""
    from pose_format.pose_header import PoseHeader, PoseHeaderDimensions

    components = [_component(SG_BODY, list(SG_BODY_POINTS), 0, HAND_START["left"])]
    for side in SIDES:
        start = HAND_START[side]
        components.append(_component(SG_HAND[side], list(MP_HAND_POINTS), start, start + HAND_SIZE))
    return PoseHeader(0.2, PoseHeaderDimensions(SG_SIZE, SG_SIZE, SG_SIZE), components)


def write_pose(seq: KeypointSequence, path: str | Path) -> Path:
    """Write `seq` as a pose-format file of the 50 joints (readable back exactly by read_pose)."""
    path = Path(path)
    _require_pose_format(path)
    from pose_format import Pose
    from pose_format.numpy.pose_body import NumPyPoseBody

    seq.validate()
    pixels = seq.joints.astype(np.float64) * np.array([1.0, -1.0, -1.0]) * SG_SCALE + SG_CENTRE
    confidence = seq.confidence.astype(np.float32)
    pixels[confidence <= 0] = 0.0
    mask = np.repeat((confidence <= 0)[:, None, :, None], 3, axis=3)
    data = np.ma.masked_array(pixels[:, None].astype(np.float32), mask=mask)
    body = NumPyPoseBody(fps=float(seq.fps), data=data, confidence=confidence[:, None])
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("wb") as handle:
        Pose(pose_header(), body).write(handle)
    return path

