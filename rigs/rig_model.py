"""A character rig as plain numpy data: bones, rest matrices, hierarchy, object transform.

Everything here is in ARMATURE space (like Blender's `bone.matrix_local`, `bone.head_local`)
unless a name says world. `Rig.world_matrix` is the armature object's `matrix_world`
(scale 0.01 and rotations are common for FBX/glTF imports).

`Rig.pose(basis)` is a small forward-kinematics model of Blender's pose evaluation:
posed = posed(parent) @ inv(rest(parent)) @ rest @ basis, and a bone driven by a world-space
COPY_TRANSFORMS constraint takes its source's posed matrix (that is how Rigify's ORG/DEF
bones follow the FK controls). Other constraints are ignored: they are at rest when the
controls they read are.
"""
from __future__ import annotations

import dataclasses
import hashlib
from typing import Any, Iterable, Mapping

import numpy as np

from ..core.rotations import axis_angle_matrix, cross, norm, rotation_between  # noqa: F401 (solver)
from ..core.rotations import times_constant, times_frames
from ..core.rotations import unit as _unit

_EPS = 1e-9


class RigError(ValueError):
    """The rig description is unusable (the message names the bone and the problem)."""


@dataclasses.dataclass
class RigBone:
    """One bone at rest.

    matrix: (4, 4) rest matrix in armature space (Blender `bone.matrix_local`): columns 0..2
            are the bone's X, Y (head -> tail), Z axes, column 3 the head.
    copy_sources: bones this one copies in world space (COPY_TRANSFORMS, enabled), in
            constraint order; the FK model follows the first one that leads to a posed bone.
    copy_rotations: world-space COPY_ROTATION (replace) sources with their influence, in
            order: Rigify's head and neck follow the torso's rotation this way.
    inherit_rotation: False for Blender's "Inherit Rotation" off (follows the parent's
            position only).
    rotation_limits: optional {"x"|"y"|"z": (min_rad, max_rad)} in the bone's local frame
            (Blender IK limits / LIMIT_ROTATION), used only by the optional joint-limit clamp.
    """

    name: str
    parent: str | None
    head: np.ndarray
    tail: np.ndarray
    matrix: np.ndarray
    children: list[str] = dataclasses.field(default_factory=list)
    copy_sources: tuple[str, ...] = ()
    copy_rotations: tuple[tuple[str, float], ...] = ()
    inherit_rotation: bool = True
    rotation_limits: dict[str, tuple[float, float]] | None = None

    def __post_init__(self) -> None:
        self.head = np.asarray(self.head, dtype=np.float64).reshape(3)
        self.tail = np.asarray(self.tail, dtype=np.float64).reshape(3)
        self.matrix = np.asarray(self.matrix, dtype=np.float64).reshape(4, 4)
        if not (np.isfinite(self.head).all() and np.isfinite(self.tail).all()
                and np.isfinite(self.matrix).all()):
            raise RigError(f"bone {self.name!r}: non-finite rest data")

    @classmethod
    def checked(cls, name: str, parent: str | None, head: np.ndarray, tail: np.ndarray,
                matrix: np.ndarray, copy_sources: tuple[str, ...] = (),
                copy_rotations: tuple[tuple[str, float], ...] = (), inherit_rotation: bool = True,
                rotation_limits: dict[str, tuple[float, float]] | None = None) -> "RigBone":
        """A bone from rest data the caller has already validated in bulk (float64 arrays of
        shapes (3,), (3,), (4, 4), all finite): the same bone, without the per-bone checks of
        __post_init__ (a bulk reader builds ~1000 of them per take)."""
        bone = cls.__new__(cls)
        bone.__dict__.update(name=name, parent=parent, head=head, tail=tail, matrix=matrix,
                             children=[], copy_sources=copy_sources,
                             copy_rotations=copy_rotations, inherit_rotation=inherit_rotation,
                             rotation_limits=rotation_limits)
        return bone

    @property
    def rotation(self) -> np.ndarray:
        """(3, 3) rest orientation (orthonormalised) in armature space."""
        return orthonormalise(self.matrix[:3, :3])

    @property
    def length(self) -> float:
        return float(np.linalg.norm(self.tail - self.head))


def orthonormalise(m: np.ndarray) -> np.ndarray:
    """Nearest rotation matrix (SVD), for rest matrices with rounding noise."""
    u, _, vt = np.linalg.svd(np.asarray(m, dtype=np.float64))
    r = u @ vt
    if np.linalg.det(r) < 0:
        u[:, -1] *= -1
        r = u @ vt
    return r


def nearest_rotations(m: np.ndarray) -> np.ndarray:
    """`orthonormalise` for a stack (..., 3, 3) at once: Newton's polar iteration
    X <- (X + X^-T) / 2 converges quadratically from rest matrices with float32 rounding
    noise; anything it does not settle (reflections, degenerate input) goes through the SVD."""
    x = np.array(m, dtype=np.float64)
    for _ in range(4):
        x = 0.5 * (x + np.swapaxes(inverse3(x), -1, -2))
    flat = x.reshape(-1, 3, 3)
    err = np.abs(np.swapaxes(flat, -1, -2) @ flat - np.eye(3)).max(axis=(1, 2))
    bad = ~(err < 1e-12) | ~(det3(flat) > 0)
    for i in np.flatnonzero(bad):
        flat[i] = orthonormalise(np.asarray(m, dtype=np.float64).reshape(-1, 3, 3)[i])
    return flat.reshape(x.shape)


@dataclasses.dataclass
class Rig:
    """An armature: bones by name (parents before children) and the object's world matrix."""

    name: str
    bones: dict[str, RigBone]
    world_matrix: np.ndarray = dataclasses.field(default_factory=lambda: np.eye(4))

    def __post_init__(self) -> None:
        self.world_matrix = np.asarray(self.world_matrix, dtype=np.float64).reshape(4, 4)
        if not np.isfinite(self.world_matrix).all() or abs(np.linalg.det(self.world_matrix)) < 1e-12:
            raise RigError(f"rig {self.name!r}: the object world matrix is singular or not finite")
        for bone in self.bones.values():
            if bone.parent is not None and bone.parent not in self.bones:
                raise RigError(f"rig {self.name!r}: bone {bone.name!r} has unknown parent "
                               f"{bone.parent!r}")
        children: dict[str, list[str]] = {name: [] for name in self.bones}
        for bone in self.bones.values():  # one pass (not bones x bones: Rigify has ~700)
            if bone.parent is not None:
                children[bone.parent].append(bone.name)
        for bone in self.bones.values():
            bone.children = children[bone.name]
        self.bones = {n: self.bones[n] for n in self._parents_first()}

    def _parents_first(self) -> list[str]:
        order: list[str] = []
        seen: set[str] = set()
        for name in self.bones:
            chain = []
            cur: str | None = name
            while cur is not None and cur not in seen:
                if cur in chain:
                    raise RigError(f"rig {self.name!r}: parent cycle at bone {cur!r}")
                chain.append(cur)
                cur = self.bones[cur].parent
            for n in reversed(chain):
                seen.add(n)
                order.append(n)
        return order

    # ---- construction / serialisation (tests build rigs without Blender) ----
    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "Rig":
        bones = {}
        for b in data["bones"]:
            head, tail = np.asarray(b["head"], float), np.asarray(b["tail"], float)
            matrix = b.get("matrix")
            if matrix is None:
                matrix = rest_matrix_from_head_tail(head, tail, b.get("roll", 0.0))
            limits = b.get("rotation_limits")
            bones[b["name"]] = RigBone(
                name=b["name"], parent=b.get("parent"), head=head, tail=tail, matrix=matrix,
                copy_sources=tuple(b.get("copy_sources", ())),
                copy_rotations=tuple((str(n), float(w)) for n, w in b.get("copy_rotations", ())),
                inherit_rotation=bool(b.get("inherit_rotation", True)),
                rotation_limits={k: tuple(v) for k, v in limits.items()} if limits else None)
        return cls(name=data.get("name", "rig"), bones=bones,
                   world_matrix=np.asarray(data.get("world_matrix", np.eye(4)), float))

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "world_matrix": self.world_matrix.tolist(), "bones": [
            {"name": b.name, "parent": b.parent, "head": b.head.tolist(), "tail": b.tail.tolist(),
             "matrix": b.matrix.tolist(), "copy_sources": list(b.copy_sources),
             "copy_rotations": [list(c) for c in b.copy_rotations],
             "inherit_rotation": b.inherit_rotation,
             "rotation_limits": b.rotation_limits} for b in self.bones.values()]}

    # ---- rest geometry ----
    def __contains__(self, name: object) -> bool:
        return name in self.bones

    def ancestors(self, name: str) -> list[str]:
        out, cur = [], self.bones[name].parent
        while cur is not None:
            out.append(cur)
            cur = self.bones[cur].parent
        return out

    def is_ancestor(self, ancestor: str, name: str) -> bool:
        return ancestor in self.ancestors(name)

    def pose_ancestors(self, name: str) -> set[str]:
        """Every bone whose pose moves `name`: parents and world copy-constraint sources,
        transitively (Rigify fingers hang from DEF-hand.L, which copies hand_fk.L)."""
        out: set[str] = set()
        todo = [name]
        while todo:
            bone = self.bones[todo.pop()]
            sources = bone.copy_sources + tuple(n for n, _ in bone.copy_rotations)
            for n in ((bone.parent,) if bone.parent else ()) + sources:
                if n in self.bones and n not in out:
                    out.add(n)
                    todo.append(n)
        out.discard(name)
        return out

    def fingerprint(self) -> bytes:
        """A digest of everything the rig holds: bone names and order, parents, rest heads,
        tails and matrices, constraint sources and influences, inherit-rotation flags, rotation
        limits, the object matrix. Recomputed on every call (never stale, also after a bone is
        edited in place): what caches of rig-derived values key on (rigs.rig_setup)."""
        bones = list(self.bones.values())
        digest = hashlib.blake2b(digest_size=20)
        digest.update(self.world_matrix.astype(np.float64).tobytes())
        if not bones:
            return digest.digest()
        for arrays in ([b.matrix for b in bones], [b.head for b in bones], [b.tail for b in bones]):
            digest.update(np.stack(arrays).astype(np.float64, copy=False).tobytes())
        names = [b.name for b in bones]
        parents = [b.parent if b.parent is not None else "\1" for b in bones]
        if any("\0" in n for n in names + parents):
            digest.update(repr((names, parents)).encode("utf-8", "surrogatepass"))
        else:   # NUL-separated (Blender names cannot hold a NUL)
            digest.update("\0".join(names + parents).encode("utf-8", "surrogatepass"))
        # the rarer settings, only for the bones that have any
        extras = [(i, b.copy_sources, b.copy_rotations, b.inherit_rotation, b.rotation_limits)
                  for i, b in enumerate(bones) if b.copy_sources or b.copy_rotations
                  or not b.inherit_rotation or b.rotation_limits]
        digest.update(repr(extras).encode("utf-8", "surrogatepass"))
        return digest.digest()

    @property
    def is_flat(self) -> bool:
        """True when no bone has a parent (e.g. the WebXR hand: every joint a root)."""
        return all(b.parent is None for b in self.bones.values())

    def world_rest_heads(self) -> dict[str, np.ndarray]:
        """Rest head of every bone in world space (object matrix applied)."""
        return {n: self.to_world(b.head) for n, b in self.bones.items()}

    def to_world(self, points: np.ndarray) -> np.ndarray:
        """(..., 3) armature-space points -> world space."""
        p = np.asarray(points, dtype=np.float64)
        flat = p.reshape(-1, 3) @ self.world_matrix[:3, :3].T   # 2-D: one BLAS call
        return (flat + self.world_matrix[:3, 3]).reshape(p.shape)

    def direction_to_armature(self, world_direction: np.ndarray) -> np.ndarray:
        """A world-space direction expressed (unit length) in armature space."""
        linear = self.world_matrix[:3, :3]
        return _unit(inverse3(linear) @ np.asarray(world_direction, float))

    def effective_end(self, name: str, toward: str | None = None) -> np.ndarray:
        """Where a bone really points at rest: the head of `toward` (the next bone of the
        chain) if given, else the head of its only child that does not start at its own head,
        else its tail. Importers invent tails (glTF has none); child heads are real joints."""
        bone = self.bones[name]
        if toward is not None:
            return self.bones[toward].head.copy()
        ends = []
        for c in bone.children:
            head = self.bones[c].head
            gap = head - bone.head
            if float(gap @ gap) > 1e-12:     # |gap| > 1e-6
                ends.append(head)
        if len(ends) == 1:
            return ends[0].copy()
        return bone.tail.copy()

    def effective_direction(self, name: str, toward: str | None = None) -> np.ndarray:
        """Unit armature-space rest direction head -> `effective_end`."""
        bone = self.bones[name]
        d = self.effective_end(name, toward) - bone.head
        length = float(np.sqrt(d @ d))
        if length < 1e-9:
            d = bone.tail - bone.head
            length = float(np.sqrt(d @ d))
        return d / max(length, _EPS)

    # ---- forward kinematics ----
    def pose(self, basis: Mapping[str, np.ndarray], names: Iterable[str] | None = None,
             frames: int | None = None) -> dict[str, np.ndarray]:
        """Posed armature-space matrices (T, 4, 4) of `names` (default: every bone) for
        per-bone (T, 4, 4) matrix_basis; bones missing from `basis` stay at rest (identity)."""
        if frames is None:
            frames = next((len(m) for m in basis.values()), 1)
        evaluator = PoseEvaluator(self, basis, frames)
        return {n: evaluator.matrix(n) for n in (names if names is not None else self.bones)}


class PoseEvaluator:
    """Memoised FK over frames, see `Rig.pose`. `posed` is the set of bones whose basis is set
    (copy constraints are followed when their source leads to one of them).

    Everything is batched over frames: each bone costs one (T,4,4) product, its rest offset
    from the parent (inv(rest(parent)) @ rest) is computed once, and changing one bone's basis
    (`invalidate(name)`) drops only what depends on it, so a solver that poses parents before
    children evaluates each bone about once."""

    def __init__(self, rig: Rig, basis: Mapping[str, np.ndarray], frames: int,
                 shared: dict[str, Any] | None = None) -> None:
        """`shared`: a dict kept with the rig's content (rigs.rig_setup) in which the rig-only
        tables (rest offsets, constraint dependents) are kept between evaluators."""
        self.rig, self.basis, self.frames = rig, basis, frames
        self._cache: dict[str, np.ndarray] = {}    # posed (T,4,4), basis applied
        self._local: dict[str, np.ndarray] = {}    # posed before the bone's own basis
        self._leads: dict[str, bool] = {}
        self._shared = shared if shared is not None else {}
        self._rel: dict[str, np.ndarray] = self._shared.setdefault("rest_offsets", {})
        self._keys = frozenset(basis)
        self._copy_dependents: dict[str, list[str]] | None = self._shared.get("copy_dependents")

    def invalidate(self, name: str | None = None) -> None:
        """Forget cached poses: all of them, or (after `basis[name]` changed) those of `name`
        and of every bone that follows it (children, copy-constraint targets)."""
        if name is None or frozenset(self.basis) != self._keys:
            self._cache.clear()
            self._local.clear()
            self._leads.clear()
            self._keys = frozenset(self.basis)
            return
        # A cached pose implies its inputs were cached, so the walk stops at uncached bones.
        if self._cache.pop(name, None) is None:
            return
        todo = list(self.dependents(name))
        while todo:
            n = todo.pop()
            self._local.pop(n, None)
            if self._cache.pop(n, None) is not None:
                todo.extend(self.dependents(n))

    def dependents(self, name: str) -> list[str]:
        """Bones whose pose reads `name`'s directly: children and constraint targets."""
        if self._copy_dependents is None:
            deps: dict[str, list[str]] = {}
            for bone in self.rig.bones.values():
                for s in bone.copy_sources + tuple(n for n, _ in bone.copy_rotations):
                    deps.setdefault(s, []).append(bone.name)
            self._copy_dependents = self._shared["copy_dependents"] = deps
        return self.rig.bones[name].children + self._copy_dependents.get(name, [])

    def _leads_to_posed(self, name: str, depth: int = 0) -> bool:
        if name in self._leads:
            return self._leads[name]
        if depth > 256:
            return False
        bone = self.rig.bones[name]
        result = name in self.basis or any(
            s in self.rig.bones and self._leads_to_posed(s, depth + 1) for s in bone.copy_sources)
        if not result and bone.parent is not None:
            result = self._leads_to_posed(bone.parent, depth + 1)
        self._leads[name] = result
        return result

    def copy_source(self, name: str) -> str | None:
        for s in self.rig.bones[name].copy_sources:
            if s in self.rig.bones and s != name and self._leads_to_posed(s):
                return s
        return None

    def _copy_rotations(self, bone: RigBone, local: np.ndarray, depth: int) -> np.ndarray:
        """Apply world COPY_ROTATION constraints (replace mode) to the parent-derived matrix."""
        if not bone.copy_rotations:
            return local
        out = np.array(local)
        for source, weight in bone.copy_rotations:
            if source not in self.rig.bones or source == bone.name or weight <= 0:
                continue
            src = self.matrix(source, depth + 1)[:, :3, :3]
            src = src / np.linalg.norm(src, axis=-2, keepdims=True)
            scale = np.linalg.norm(out[:, :3, :3], axis=-2, keepdims=True)
            cur = out[:, :3, :3] / scale
            rot = src if weight >= 0.999 else _slerp_matrices(cur, src, weight)
            out[:, :3, :3] = rot * scale
        return out

    def rest_offset(self, name: str) -> np.ndarray:
        """(4, 4) inv(rest(parent)) @ rest: the bone's rest matrix in its parent's frame."""
        rel = self._rel.get(name)
        if rel is None:
            # In one batch for every bone this one or a posed bone can depend on.
            todo, need = [name, *self.basis], set()
            while todo:
                n = todo.pop()
                if n in need or n not in self.rig.bones or n in self._rel:
                    continue
                need.add(n)
                bone = self.rig.bones[n]
                todo.extend(bone.copy_sources)
                todo.extend(s for s, _ in bone.copy_rotations)
                if bone.parent is not None:
                    todo.append(bone.parent)
            bones = [self.rig.bones[n] for n in need if self.rig.bones[n].parent is not None]
            parents = np.array([self.rig.bones[b.parent].matrix for b in bones])
            dets = det3(parents[:, :3, :3])
            if (np.abs(dets) < 1e-15).any():
                bad = bones[int(np.argmin(np.abs(dets)))].parent
                raise RigError(f"rig {self.rig.name!r}: bone {bad!r} has a singular rest matrix")
            rels = affine_inverse(parents) @ np.array([b.matrix for b in bones])
            self._rel.update((b.name, rels[i]) for i, b in enumerate(bones))
            rel = self._rel[name]
        return rel

    def unposed(self, name: str, depth: int = 0) -> np.ndarray:
        """(T, 4, 4) where the parent (and COPY_ROTATION) put `name` before its own basis;
        for a bone that follows a copy source this is the source's posed matrix."""
        local = self._local.get(name)
        if local is not None:
            return local
        if depth > 512:
            raise RigError(f"rig {self.rig.name!r}: constraint/parent loop at bone {name!r}")
        bone = self.rig.bones[name]
        source = self.copy_source(name) if name not in self.basis else None
        if source is not None:
            local = self.matrix(source, depth + 1)
        else:
            if bone.parent is None:
                local = np.broadcast_to(bone.matrix, (self.frames, 4, 4))
            else:
                rel = self.rest_offset(name)
                local = times_constant(self.matrix(bone.parent, depth + 1), rel)
                if not bone.inherit_rotation:
                    # Blender: the head goes where the posed parent carries it, the
                    # orientation stays what the parent's REST orientation gives.
                    local[:, :3, :3] = (self.rig.bones[bone.parent].matrix @ rel)[:3, :3]
            local = self._copy_rotations(bone, local, depth)
        self._local[name] = local
        return local

    def unposed_many(self, names: list[str]) -> np.ndarray:
        """(R, T, 4, 4) `unposed` of several bones; the plain ones (posed parent already
        evaluated, no constraints) in one batched product."""
        out: list[np.ndarray | None] = []
        plain: list[int] = []
        for i, name in enumerate(names):
            local = self._local.get(name)
            bone = self.rig.bones[name]
            if (local is None and name in self.basis and bone.parent in self._cache
                    and bone.inherit_rotation and not bone.copy_rotations):
                plain.append(i)
                out.append(None)
            else:
                out.append(local if local is not None else self.unposed(name))
        if plain:
            parents = np.array([self._cache[self.rig.bones[names[i]].parent] for i in plain])
            rels = np.array([self.rest_offset(names[i]) for i in plain])[:, None]
            locals_ = times_constant(parents, rels)
            if len(plain) == len(names):
                for i in plain:
                    self._local[names[i]] = locals_[i]
                return locals_
            for j, i in enumerate(plain):
                out[i] = self._local[names[i]] = locals_[j]
        return np.array(out)

    def remember(self, name: str, posed: np.ndarray) -> None:
        """Cache `posed` for `name`; it must equal unposed(name) @ basis[name] (a caller that
        computed it batched saves the product)."""
        self._cache[name] = posed

    def matrix(self, name: str, depth: int = 0) -> np.ndarray:
        posed = self._cache.get(name)
        if posed is not None:
            return posed
        local = self.unposed(name, depth)
        b = self.basis.get(name)
        posed = times_frames(local, b) if b is not None else np.array(local)
        self._cache[name] = posed
        return posed


def _slerp_matrices(a: np.ndarray, b: np.ndarray, w: float) -> np.ndarray:
    """Rotation w of the way from a to b, (T, 3, 3)."""
    rel = np.swapaxes(a, -1, -2) @ b
    axis = np.stack([rel[:, 2, 1] - rel[:, 1, 2], rel[:, 0, 2] - rel[:, 2, 0],
                     rel[:, 1, 0] - rel[:, 0, 1]], axis=-1)     # 2 sin(angle) * axis
    # atan2, not arccos of the trace: arccos loses half the digits for small turns.
    angle = np.arctan2(norm(axis), np.trace(rel, axis1=-2, axis2=-1) - 1.0)
    return a @ axis_angle_matrix(_unit(axis), angle * w)


def inverse3(a: np.ndarray) -> np.ndarray:
    """(..., 3, 3) inverse by the adjugate (closed form, no LAPACK call: batched
    `np.linalg.inv` is slow and thread-bound for many tiny matrices)."""
    a = np.asarray(a, dtype=np.float64)
    a00, a01, a02 = a[..., 0, 0], a[..., 0, 1], a[..., 0, 2]
    a10, a11, a12 = a[..., 1, 0], a[..., 1, 1], a[..., 1, 2]
    a20, a21, a22 = a[..., 2, 0], a[..., 2, 1], a[..., 2, 2]
    out = np.empty(a.shape)
    out[..., 0, 0] = a11 * a22 - a12 * a21
    out[..., 1, 0] = a12 * a20 - a10 * a22
    out[..., 2, 0] = a10 * a21 - a11 * a20
    out[..., 0, 1] = a02 * a21 - a01 * a22
    out[..., 1, 1] = a00 * a22 - a02 * a20
    out[..., 2, 1] = a01 * a20 - a00 * a21
    out[..., 0, 2] = a01 * a12 - a02 * a11
    out[..., 1, 2] = a02 * a10 - a00 * a12
    out[..., 2, 2] = a00 * a11 - a01 * a10
    det = a00 * out[..., 0, 0] + a01 * out[..., 1, 0] + a02 * out[..., 2, 0]
    out /= det[..., None, None]
    return out


def det3(a: np.ndarray) -> np.ndarray:
    """(...) determinants of (..., 3, 3) matrices, closed form."""
    a = np.asarray(a, dtype=np.float64)
    return (a[..., 0, 0] * (a[..., 1, 1] * a[..., 2, 2] - a[..., 1, 2] * a[..., 2, 1])
            + a[..., 0, 1] * (a[..., 1, 2] * a[..., 2, 0] - a[..., 1, 0] * a[..., 2, 2])
            + a[..., 0, 2] * (a[..., 1, 0] * a[..., 2, 1] - a[..., 1, 1] * a[..., 2, 0]))


def affine_inverse(m: np.ndarray) -> np.ndarray:
    """(..., 4, 4) inverse of affine matrices (last row 0 0 0 1), closed form."""
    m = np.asarray(m, dtype=np.float64)
    inv = inverse3(m[..., :3, :3])
    out = np.zeros(m.shape)
    out[..., :3, :3] = inv
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", inv, m[..., :3, 3])
    out[..., 3, 3] = 1.0
    return out


def rest_matrix_from_head_tail(head: np.ndarray, tail: np.ndarray, roll: float = 0.0) -> np.ndarray:
    """Blender's rest matrix for a bone from head, tail and roll (vec_roll_to_mat3)."""
    y = _unit(np.asarray(tail, float) - np.asarray(head, float))
    # Blender: rotate the Y axis onto the bone direction by the minimal rotation, then roll.
    ref = np.array([0.0, 1.0, 0.0])
    rot = rotation_between(ref, y)
    c, s = np.cos(roll), np.sin(roll)
    roll_m = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    m = np.eye(4)
    m[:3, :3] = rot @ roll_m
    m[:3, 3] = head
    return m
