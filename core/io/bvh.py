"""BVH of the primal skeleton: write (positions -> rotations) and read back (forward kinematics).

Hierarchy = core.skeleton.PARENTS, root = the neck. Axes are the canonical ones, which are
BVH's usual ones (Y up, the character facing +Z), so Blender's BVH importer with its defaults
(forward -Z, up Y) stands the figure up facing the viewer. One unit = one shoulder width
(times `scale`).

Rest offsets: the bone's median direction (normalised median vector) times its median length
over the frames where both ends were seen. Each frame, a joint's world rotation turns its rest
child offsets onto the observed child bones: the minimal (swing) rotation from the parent's
frame for a single child, a best-fit (Kabsch) rotation for several (neck: nose + shoulders;
hand root: the five finger roots), the parent's rotation for a wrist (its only child, the hand
root, sits on it). Bone directions are reproduced exactly for single-child chains; what cannot
be, is length changes (the bone keeps its median length) and non-rigid multi-child fans.
A joint not seen in a frame keeps its previous local rotation.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from ..rotations import rotation_between
from ..sequence import KeypointError, KeypointSequence
from ..skeleton import (JOINT_NAMES, L_SHOULDER, MIRROR_INDEX, NECK, NOSE, NUM_JOINTS, PARENTS,
                        R_SHOULDER)
from ._common import build_sequence, require_file

ROOT = NECK
EULER_ORDER = "ZXY"  # channel order Zrotation Xrotation Yrotation: R = Rz @ Rx @ Ry


def _children() -> list[list[int]]:
    children: list[list[int]] = [[] for _ in range(NUM_JOINTS)]
    for j in range(NUM_JOINTS):
        if PARENTS[j] >= 0:
            children[int(PARENTS[j])].append(j)
    return children


CHILDREN = _children()
# Weights of a fan's children in the best-fit rotation of the fan joint itself (its overall
# orientation: the torso for the neck, the palm for a hand root).
FAN_WEIGHTS = np.ones(NUM_JOINTS)
FAN_WEIGHTS[[R_SHOULDER, L_SHOULDER]] = 10.0


def _is_fan(j: int) -> bool:
    return len(CHILDREN[j]) > 1


def helper_name(parent: int, child: int) -> str:
    """Name of the zero-offset BVH joint that aims one bone of a fan (neck, hand roots)."""
    special = {R_SHOULDER: "right_clavicle", L_SHOULDER: "left_clavicle", NOSE: "head"}
    if child in special:
        return special[child]
    return JOINT_NAMES[child].rsplit("_", 1)[0] + "_metacarpal"  # left_hand_index_metacarpal


@dataclasses.dataclass(frozen=True)
class _Node:
    name: str
    parent: int          # node index, -1 for the root
    joint: int           # primal joint this node's head sits on
    aims: int            # helper: the primal child whose bone it aims; -1 for primal nodes


def _build_nodes() -> list[_Node]:
    """BVH joints, depth first: the 50 primal joints plus one helper per bone of a fan."""
    nodes: list[_Node] = []

    def add(j: int, parent: int) -> None:
        nodes.append(_Node(JOINT_NAMES[j], parent, j, -1))
        here = len(nodes) - 1
        for c in CHILDREN[j]:
            if _is_fan(j):
                nodes.append(_Node(helper_name(j, c), here, j, c))
                add(c, len(nodes) - 1)
            else:
                add(c, here)

    add(ROOT, -1)
    return nodes


NODES = _build_nodes()
NODE_CHILDREN: list[list[int]] = [[k for k, n in enumerate(NODES) if n.parent == i]
                                  for i in range(len(NODES))]


def rest_offsets(seq: KeypointSequence) -> np.ndarray:
    """(50, 3) offset of each primal joint from its parent in the rest pose (root: zeros):
    the median bone direction times the median bone length over frames where both ends
    were seen; a bone never seen borrows its mirror partner's."""
    joints = seq.joints.astype(np.float64)
    mask = seq.mask
    offsets = np.zeros((NUM_JOINTS, 3))
    seen = np.zeros(NUM_JOINTS, dtype=bool)
    for j in range(NUM_JOINTS):
        p = int(PARENTS[j])
        if p < 0:
            seen[j] = True
            continue
        both = mask[:, j] & mask[:, p]
        if not both.any():
            continue
        vectors = joints[both, j] - joints[both, p]
        lengths = np.linalg.norm(vectors, axis=-1)
        direction = np.median(vectors, axis=0)
        norm = np.linalg.norm(direction)
        offsets[j] = direction / norm * np.median(lengths) if norm > 1e-9 else 0.0
        seen[j] = True
    for j in np.flatnonzero(~seen):  # never seen (a hand off camera): mirror the other side
        m = int(MIRROR_INDEX[j])
        offsets[j] = offsets[m] * np.array([-1.0, 1.0, 1.0]) if seen[m] else np.array([0, -0.05, 0])
    return offsets


def node_offsets(offsets: np.ndarray) -> np.ndarray:
    """(N, 3) BVH offsets: a helper sits on its fan joint, a fan child hangs off its helper."""
    out = np.zeros((len(NODES), 3))
    for k, node in enumerate(NODES):
        if node.aims < 0 and node.parent >= 0:
            out[k] = offsets[node.joint]
    return out


def _kabsch(rest: np.ndarray, observed: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """(T, 3, 3) rotations R minimising sum_i w_ti |R rest_i - observed_ti|^2.

    rest (K, 3) and observed (T, K, 3) unit vectors, weights (T, K) (0 = child not seen)."""
    h = np.einsum("tk,ki,tkj->tij", weights, rest, observed)
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(np.swapaxes(vt, -1, -2) @ np.swapaxes(u, -1, -2)))
    d[d == 0] = 1.0
    fix = np.tile(np.eye(3), (h.shape[0], 1, 1))
    fix[:, 2, 2] = d
    return np.swapaxes(vt, -1, -2) @ fix @ np.swapaxes(u, -1, -2)


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(n, 1e-12)


def _hold(local: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Frames without a measurement take the last measured local rotation (identity before)."""
    index = np.where(valid, np.arange(len(valid)), -1)
    index = np.maximum.accumulate(index)
    held = np.tile(np.eye(3), (len(valid), 1, 1))
    have = index >= 0
    held[have] = local[index[have]]
    return held


def solve_rotations(seq: KeypointSequence, offsets: np.ndarray) -> np.ndarray:
    """(T, N, 3, 3) local rotation of every BVH node (in its parent's frame).

    A primal joint with one real child swings from its parent's frame onto the observed bone;
    a fan joint takes the weighted best-fit rotation of its fan (needs two bones seen) and each
    helper then swings its own bone exactly; a wrist (only child the hand root on it) and
    leaves add nothing. A node whose bone was not seen keeps its previous local rotation.
    Vectorised over frames, node by node in depth-first order.
    """
    joints = seq.joints.astype(np.float64)
    mask = seq.mask
    frames, count = seq.num_frames, len(NODES)
    local = np.tile(np.eye(3), (frames, count, 1, 1))
    world = np.zeros((frames, count, 3, 3))
    real = [np.linalg.norm(offsets[j]) > 1e-9 for j in range(NUM_JOINTS)]
    for k, node in enumerate(NODES):
        parent_world = world[:, node.parent] if node.parent >= 0 else np.tile(np.eye(3),
                                                                               (frames, 1, 1))
        j = node.joint
        if node.aims >= 0:
            targets = [node.aims] if real[node.aims] else []
        else:
            targets = [c for c in CHILDREN[j] if real[c]]
        if not targets:  # leaf or wrist: follows its parent
            world[:, k] = parent_world
            continue
        vectors = joints[:, targets] - joints[:, [j]]  # (T, K, 3)
        seen = (mask[:, targets] & mask[:, [j]]) & (np.linalg.norm(vectors, axis=-1) > 1e-9)
        observed = _unit(vectors)
        measured = np.tile(np.eye(3), (frames, 1, 1))
        if len(targets) == 1:
            valid = seen[:, 0]
            rest = np.einsum("tij,j->ti", parent_world, _unit(offsets[targets[0]]))
            new_world = rotation_between(rest, observed[:, 0]) @ parent_world
        else:
            valid = seen.sum(axis=1) >= 2
            weights = seen * FAN_WEIGHTS[targets][None, :]
            new_world = _kabsch(_unit(offsets[targets]), observed, weights)
        measured[valid] = np.swapaxes(parent_world[valid], -1, -2) @ new_world[valid]
        local[:, k] = _hold(measured, valid)
        world[:, k] = parent_world @ local[:, k]
    return local


def _euler_zxy(matrices: np.ndarray) -> np.ndarray:
    """(..., 3) Z, X, Y angles in degrees with R = Rz @ Rx @ Ry, unwrapped along axis 0.

    Closed form (no scipy, so it runs in Blender's Python): R[2,1] = sin x,
    R[2,0] / R[2,2] = -tan y, R[0,1] / R[1,1] = -tan z; at gimbal lock (cos x ~ 0) y = 0.
    """
    r = np.asarray(matrices, dtype=np.float64)
    x = np.arcsin(np.clip(r[..., 2, 1], -1.0, 1.0))
    locked = np.abs(r[..., 2, 1]) > 1.0 - 1e-9
    y = np.where(locked, 0.0, np.arctan2(-r[..., 2, 0], r[..., 2, 2]))
    z = np.where(locked, np.arctan2(r[..., 1, 0], r[..., 0, 0]),
                 np.arctan2(-r[..., 0, 1], r[..., 1, 1]))
    angles = np.degrees(np.stack([z, x, y], axis=-1))
    return np.unwrap(angles, period=360.0, axis=0)


def write_bvh(seq: KeypointSequence, path: str | Path, *, scale: float = 1.0) -> Path:
    """Write `seq` as BVH (root = neck, 6 channels; every other joint 3 rotation channels)."""
    path = Path(path)
    seq.validate()
    if not (np.isfinite(scale) and scale > 0):
        raise ValueError("scale must be positive")
    offsets = rest_offsets(seq)
    local = solve_rotations(seq, offsets)
    angles = _euler_zxy(local)  # (T, N, 3)
    bvh_offsets = node_offsets(offsets) * scale
    lines = ["HIERARCHY"]

    def emit(k: int, depth: int) -> None:
        pad = "  " * depth
        node = NODES[k]
        lines.append(f"{pad}{'ROOT' if node.parent < 0 else 'JOINT'} {node.name}")
        lines.append(f"{pad}{{")
        x, y, z = bvh_offsets[k]
        lines.append(f"{pad}  OFFSET {x:.6f} {y:.6f} {z:.6f}")
        if node.parent < 0:
            lines.append(f"{pad}  CHANNELS 6 Xposition Yposition Zposition "
                         "Zrotation Xrotation Yrotation")
        else:
            lines.append(f"{pad}  CHANNELS 3 Zrotation Xrotation Yrotation")
        for c in NODE_CHILDREN[k]:
            emit(c, depth + 1)
        if not NODE_CHILDREN[k]:  # a short end bone along the joint's own bone for importers
            end = bvh_offsets[k] * 0.25 if np.linalg.norm(bvh_offsets[k]) > 1e-9 else (0, 0.01, 0)
            lines.append(f"{pad}  End Site")
            lines.append(f"{pad}  {{")
            lines.append(f"{pad}    OFFSET {end[0]:.6f} {end[1]:.6f} {end[2]:.6f}")
            lines.append(f"{pad}  }}")
        lines.append(f"{pad}}}")

    emit(0, 0)
    lines.append("MOTION")
    lines.append(f"Frames: {seq.num_frames}")
    lines.append(f"Frame Time: {1.0 / seq.fps:.8f}")
    root_pos = seq.joints[:, ROOT].astype(np.float64) * scale
    for t in range(seq.num_frames):
        values = np.concatenate([root_pos[t], angles[t].reshape(-1)])
        lines.append(" ".join(f"{v:.6f}" for v in values))
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


# ---------------------------------------------------------------- reading (forward kinematics)

_AXIS = {"X": 0, "Y": 1, "Z": 2}


def _axis_rotation(axis: int, degrees: np.ndarray) -> np.ndarray:
    """(T, 3, 3) rotation about one axis."""
    a = np.radians(degrees)
    c, s = np.cos(a), np.sin(a)
    out = np.tile(np.eye(3), (a.shape[0], 1, 1))
    i, k = [(1, 2), (2, 0), (0, 1)][axis]
    out[:, i, i], out[:, i, k], out[:, k, i], out[:, k, k] = c, -s, s, c
    return out


def read_bvh_positions(path: str | Path) -> tuple[list[str], np.ndarray, float]:
    """Joint names, (T, J, 3) world positions by forward kinematics and fps of a BVH file."""
    path = Path(path)
    require_file(path)
    tokens = path.read_text(encoding="utf-8", errors="replace").split()
    names: list[str] = []
    parents: list[int] = []
    offsets: list[list[float]] = []
    channels: list[list[str]] = []
    stack: list[int] = []
    i = 0
    pending_end = False
    try:
        if tokens[i] != "HIERARCHY":
            raise KeypointError(f"{path}: not a BVH file (no HIERARCHY)")
        i += 1
        while tokens[i] != "MOTION":
            tok = tokens[i]
            if tok in ("ROOT", "JOINT"):
                names.append(tokens[i + 1])
                parents.append(stack[-1] if stack else -1)
                offsets.append([0.0, 0.0, 0.0])
                channels.append([])
                i += 2
            elif tok == "End":
                pending_end = True
                i += 2
            elif tok == "{":
                stack.append(-2 if pending_end else len(names) - 1)
                pending_end = False
                i += 1
            elif tok == "}":
                stack.pop()
                i += 1
            elif tok == "OFFSET":
                if stack[-1] >= 0:
                    offsets[stack[-1]] = [float(v) for v in tokens[i + 1:i + 4]]
                i += 4
            elif tok == "CHANNELS":
                count = int(tokens[i + 1])
                channels[stack[-1]] = tokens[i + 2:i + 2 + count]
                i += 2 + count
            else:
                raise KeypointError(f"{path}: unexpected token {tok!r} in the hierarchy")
        frames = int(tokens[i + 2])
        frame_time = float(tokens[i + 5])
        values = np.asarray(tokens[i + 6:], dtype=np.float64)
    except (IndexError, ValueError) as exc:
        raise KeypointError(f"{path}: malformed BVH ({exc})") from exc
    per_frame = sum(len(c) for c in channels)
    if frames <= 0 or values.size != frames * per_frame:
        raise KeypointError(f"{path}: {values.size} motion values for {frames} frames of "
                            f"{per_frame} channels: truncated or malformed")
    motion = values.reshape(frames, per_frame)
    count = len(names)
    world_rot = np.zeros((frames, count, 3, 3))
    positions = np.zeros((frames, count, 3))
    column = 0
    for j in range(count):  # BVH lists joints depth first, parents before children
        rotation = np.tile(np.eye(3), (frames, 1, 1))
        translation = np.zeros((frames, 3))
        for name in channels[j]:
            axis = _AXIS[name[0].upper()]
            if name.lower().endswith("rotation"):
                rotation = rotation @ _axis_rotation(axis, motion[:, column])
            else:
                translation[:, axis] = motion[:, column]
            column += 1
        offset = np.asarray(offsets[j]) + translation
        p = parents[j]
        if p < 0:
            positions[:, j] = offset
            world_rot[:, j] = rotation
        else:
            positions[:, j] = positions[:, p] + np.einsum("tij,tj->ti", world_rot[:, p], offset)
            world_rot[:, j] = world_rot[:, p] @ rotation
    return names, positions, 1.0 / frame_time


def read_bvh(path: str | Path, *, normalise: bool = True) -> list[KeypointSequence]:
    """A BVH whose joints are the 50 primal joint names (as `write_bvh` writes them)."""
    path = Path(path)
    names, positions, fps = read_bvh_positions(path)
    index = {n: k for k, n in enumerate(names)}
    missing = [n for n in JOINT_NAMES if n not in index]
    if missing:
        raise KeypointError(f"{path}: not a SignGen 50-joint BVH, missing joints "
                            f"{', '.join(missing[:5])}{' ...' if len(missing) > 5 else ''}")
    joints = positions[:, [index[n] for n in JOINT_NAMES]]
    return [build_sequence(joints, np.ones(joints.shape[:2]), fps=fps, source=path, fmt="bvh",
                           normalise=normalise, meta={"layout": "signgen50"})]

