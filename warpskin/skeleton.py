"""Hierarchical animation skeletons: joints, validation, bind pose and forward kinematics.

A :class:`Skeleton` holds ``J`` joints stored parent-before-child (as UsdSkel requires), each
with a name, a parent index (``-1`` for a root) and a rest transform local to its parent
(``(4, 4)`` float64, column vectors: ``p_parent = L · [p_joint, 1]``). By default the bind pose is
the rest pose: ``bind_world = FK(rest_local)``; an explicit ``bind_world`` (glTF inverse bind
matrices, UsdSkel ``bindTransforms``) may differ from it. Skinning matrices are
``world · inverse(bind_world)``.

Build one with :meth:`Skeleton.builder`::

    skel = (
        Skeleton.builder()
        .joint("hip", translation=(0, 1, 0))
        .joint("spine", parent="hip", translation=(0, 0.3, 0))
        .build()
    )

Forward kinematics runs on the device (:func:`compute_joint_world`: one thread per joint
walking up its parent chain, or for skeletons deeper than :data:`FK_WALK_DEPTH` one pass in
parent-first order, so that the work stays linear in the joint count) or on the host in float64
(:meth:`Skeleton.world_transforms`).

UsdSkel names every joint by its full path from the root (``hip/spine/neck``), so the paths of a
chain ``J`` joints deep hold ``J²/2`` names: :attr:`Skeleton.joint_paths` refuses skeletons deeper
than :data:`MAX_JOINT_PATH_DEPTH` (the points output has no such limit).
"""

from __future__ import annotations

import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import warp as wp

from . import transforms
from .devices import get_device
from .errors import SkeletonError
from .kernels import skeleton as skeleton_kernels
from .launch import launch_elements

__all__ = [
    "FK_WALK_DEPTH",
    "MAX_JOINT_PATH_DEPTH",
    "DeviceSkeleton",
    "Skeleton",
    "SkeletonBuilder",
    "compute_joint_world",
    "decompose_local",
    "matrix_shear",
    "sum_up_chain",
]

_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
#: Smallest ``|det|`` of a rest transform's 3×3 block accepted as invertible.
MIN_DETERMINANT = 1e-12
#: Largest :func:`matrix_shear` of a rest transform (UsdSkel stores joints as T · R · S).
SHEAR_TOLERANCE = 1e-5
#: Deepest joint (its number of ancestors) for which device FK walks each joint's chain in its
#: own thread (``J × depth`` work, parallel); deeper skeletons run one pass in parent-first order.
FK_WALK_DEPTH = 64
#: Deepest joint :attr:`Skeleton.joint_paths` names: UsdSkel joint paths hold every ancestor's
#: name, ``J × depth`` in all (a 20,000-joint chain: 200 million names, gigabytes of tokens).
MAX_JOINT_PATH_DEPTH = 256


def sum_up_chain(parents: Any, values: Any) -> np.ndarray:
    """For each element, the sum of ``values`` over it and all its ancestors.

    Pointer jumping: ``O(N log depth)`` work, ``O(N)`` memory.

    Args:
        parents: ``(N,)`` parent index of each element, negative for a root; no cycles.
        values: ``(N,)`` integers.

    Returns:
        ``(N,)`` int64 sums (``values`` of ones give ``depth + 1``).
    """
    total = np.array(values, dtype=np.int64)
    up = np.array(parents, dtype=np.int64)
    live = np.flatnonzero(up >= 0)
    for _ in range(len(up).bit_length() + 1):  # each pass doubles the span: log2(depth) passes
        if not len(live):
            return total
        above = up[live]  # total[j]: sum over j up to up[j] (excluded)
        total[live] += total[above]
        up[live] = up[above]
        live = live[up[live] >= 0]
    raise SkeletonError("parent indices have a cycle")


def matrix_shear(m: Any) -> float:
    """Shear of a transform: the largest ``|cos|`` of the angle between two of its axes.

    A ``T · R · S`` transform (translation, rotation, per-axis scale) has orthogonal columns
    in its 3×3 block, hence shear 0; UsdSkel stores joint transforms that way, so a sheared
    one cannot be written faithfully.

    Args:
        m: ``(4, 4)`` (or ``(3, 3)``) transform, column-vector convention.

    Returns:
        The shear in ``[0, 1]`` (dimensionless); 0 for a degenerate axis.
    """
    linear = np.asarray(m, dtype=np.float64)[:3, :3]
    norms = np.linalg.norm(linear, axis=0)
    if not (norms > 0).all():
        return 0.0
    unit = linear / norms
    gram = unit.T @ unit
    return float(np.abs(gram - np.diag(np.diag(gram))).max())


def _joint_matrix(
    name: str,
    *,
    matrix: Any = None,
    translation: Any = None,
    rotation: Any = None,
    scale: Any = None,
) -> np.ndarray:
    """A joint's rest local ``(4, 4)`` from a matrix or from translation / rotation / scale."""
    if matrix is not None:
        if translation is not None or rotation is not None or scale is not None:
            raise SkeletonError(
                f"joint {name!r}: give either matrix or translation/rotation/scale, not both"
            )
        m = np.asarray(matrix, dtype=np.float64)
        if m.shape != (4, 4):
            raise SkeletonError(f"joint {name!r}: matrix must be 4x4, got shape {m.shape}")
        return m.copy()
    t = np.zeros(3) if translation is None else np.asarray(translation, dtype=np.float64)
    r = np.array([0.0, 0.0, 0.0, 1.0]) if rotation is None else np.asarray(rotation, float)
    s = np.ones(3) if scale is None else np.broadcast_to(np.asarray(scale, float), (3,))
    if t.shape != (3,):
        raise SkeletonError(f"joint {name!r}: translation must have 3 numbers, got {t.shape}")
    if r.shape == (3, 3):
        m = np.eye(4)
        m[:3, :3] = r * s
        m[:3, 3] = t
        return m
    if r.shape != (4,):
        raise SkeletonError(
            f"joint {name!r}: rotation must be a quaternion (x, y, z, w) or a 3x3 matrix, "
            f"got shape {r.shape}"
        )
    if not (np.isfinite(r).all() and np.linalg.norm(r) > 1e-12):
        raise SkeletonError(f"joint {name!r}: rotation quaternion must be finite and non-zero")
    return transforms.trs_matrix(t, r, s)


def _check_matrix(name: str, m: np.ndarray, what: str = "rest transform") -> None:
    if not np.isfinite(m).all():
        raise SkeletonError(f"joint {name!r}: {what} has non-finite entries")
    if not np.allclose(m[3], [0.0, 0.0, 0.0, 1.0], atol=1e-9):
        raise SkeletonError(
            f"joint {name!r}: {what} is not affine (last row {m[3].tolist()}, "
            "expected [0, 0, 0, 1])"
        )
    det = float(np.linalg.det(m[:3, :3]))
    if abs(det) < MIN_DETERMINANT:
        raise SkeletonError(f"joint {name!r}: {what} is not invertible (det = {det:.3g})")


def _check_all(names: Sequence[str], ms: np.ndarray, what: str, *, shear: bool) -> None:
    """:func:`_check_matrix` (and :func:`_check_shear`) of every joint, vectorized.

    The first joint that fails is checked again one by one, for the same message.
    """
    finite = np.isfinite(ms).all(axis=(1, 2))
    ok = finite.copy()
    last_row = np.array([0.0, 0.0, 0.0, 1.0])
    with np.errstate(invalid="ignore", over="ignore"):
        ok &= (np.abs(ms[:, 3] - last_row) <= 1e-9 + 1e-5 * last_row).all(axis=1)  # allclose
        ok[finite] &= np.abs(np.linalg.det(ms[finite, :3, :3])) >= MIN_DETERMINANT
        if shear:
            linear = ms[:, :3, :3]
            norms = np.linalg.norm(linear, axis=1)  # (J, 3) column lengths
            degenerate = ~(norms > 0).all(axis=1)
            unit = linear / np.where(norms > 0, norms, 1.0)[:, None, :]
            gram = np.abs(np.einsum("jik,jil->jkl", unit, unit) - np.eye(3))
            ok &= degenerate | ~(gram.max(axis=(1, 2)) > SHEAR_TOLERANCE)
    for k in np.flatnonzero(~ok)[:1]:
        _check_matrix(names[k], ms[k], what)
        if shear:
            _check_shear(names[k], ms[k], what)


def _check_shear(name: str, m: np.ndarray, what: str = "rest transform") -> None:
    shear = matrix_shear(m)
    if shear > SHEAR_TOLERANCE:
        raise SkeletonError(
            f"joint {name!r}: {what} has shear {shear:.3g} (> {SHEAR_TOLERANCE:g}, the largest "
            "|cos| between two of its axes); UsdSkel stores joints as translation, rotation "
            "and scale, so a sheared joint cannot be exported faithfully"
        )


def _parent_index(parents: Sequence[Any], names: Sequence[str]) -> np.ndarray:
    index = {n: k for k, n in enumerate(names)}
    out = np.empty(len(names), dtype=np.int64)
    for k, (name, parent) in enumerate(zip(names, parents, strict=True)):
        if parent is None or (isinstance(parent, (int, np.integer)) and parent < 0):
            out[k] = -1
        elif isinstance(parent, str):
            if parent not in index:
                raise SkeletonError(f"joint {name!r}: unknown parent {parent!r}")
            out[k] = index[parent]
        elif isinstance(parent, (int, np.integer)):
            if parent >= len(names):
                raise SkeletonError(
                    f"joint {name!r}: parent index {int(parent)} out of range [0, {len(names)})"
                )
            out[k] = int(parent)
        else:
            raise SkeletonError(f"joint {name!r}: parent must be a name, an index or None")
        if out[k] == k:
            raise SkeletonError(f"joint {name!r} is its own parent")
    return out


def parent_first_order(parents: np.ndarray,
                       cycle_error: Callable[[list[int]], Exception]) -> list[int]:
    """Indices in a parent-before-child order; keeps a valid input order unchanged.

    Args:
        parents: ``(N,)`` parent index of each element, negative for a root.
        cycle_error: Called with the first cycle found (its indices in chain order, starting
            at the element reached twice); the exception it returns is raised.

    Returns:
        The ``N`` indices, each after its parent.
    """
    count = len(parents)
    state = np.zeros(count, dtype=np.int8)  # 0 new, 1 on the current chain, 2 placed
    order: list[int] = []
    for start in range(count):
        chain = []
        j = start
        while j >= 0 and state[j] == 0:
            state[j] = 1
            chain.append(j)
            j = int(parents[j])
        if j >= 0 and state[j] == 1:
            raise cycle_error(chain[chain.index(j) :])
        for c in reversed(chain):
            state[c] = 2
            order.append(c)
    return order


def _parent_first_order(parents: np.ndarray, names: Sequence[str]) -> np.ndarray:
    """Input indices in a parent-before-child order; a cycle is a ``SkeletonError``."""

    def cycle_error(cycle: list[int]) -> SkeletonError:
        path = " -> ".join(names[c] for c in cycle) + f" -> {names[cycle[0]]}"
        return SkeletonError(f"joint hierarchy has a cycle: {path}")

    return np.asarray(parent_first_order(parents, cycle_error), dtype=np.int64)


class Skeleton:
    """Joints with names, parents and rest local transforms, stored parent-before-child.

    Args:
        names: ``J`` unique joint names (identifiers: letters, digits, ``_``; they become
            UsdSkel joint path elements).
        parents: ``J`` parents: a joint name, an index into ``names``, or None / ``-1``.
        rest_local: ``(J, 4, 4)`` rest transforms relative to the parent (root: to the
            skeleton space), in input order.
        single_root: Require exactly one root joint.
        bind_world: Optional ``(J, 4, 4)`` world bind transforms in input order (the pose the
            mesh was bound in; glTF: inverses of the inverse bind matrices). Default: the rest
            pose's world transforms ``FK(rest_local)``. UsdSkel writes it as
            ``bindTransforms`` while ``restTransforms`` stay ``rest_local``.

    Attributes:
        names: Joint names in stored order.
        parents: ``(J,)`` int32 parent index in stored order (``-1`` for roots); every parent
            index is smaller than its child's.
        rest_local: ``(J, 4, 4)`` float64 rest local transforms (stored order).
        bind_world: ``(J, 4, 4)`` float64 world bind transforms (``FK(rest_local)`` unless
            given).
        explicit_bind: True when ``bind_world`` was given (it may differ from the rest pose).
        inverse_bind: ``(J, 4, 4)`` float64 inverses of ``bind_world``.
        source_index: ``(J,)`` input index of each stored joint.
        stored_index: ``(J,)`` stored index of each input joint (``source_index`` inverted).

    Raises:
        SkeletonError: On duplicate or invalid names, unknown or self parents, cycles, several
            roots when ``single_root``, non-finite, non-affine, non-invertible or sheared
            (:func:`matrix_shear` above :data:`SHEAR_TOLERANCE`) rest transforms.
    """

    def __init__(
        self,
        names: Sequence[str],
        parents: Sequence[Any],
        rest_local: Any,
        *,
        single_root: bool = True,
        bind_world: Any = None,
    ):
        names = [str(n) for n in names]
        if not names:
            raise SkeletonError("a skeleton needs at least one joint")
        seen: set[str] = set()
        for name in names:
            if not _NAME.fullmatch(name):
                raise SkeletonError(
                    f"joint name {name!r} is not an identifier (letters, digits, _; no '/')"
                )
            if name in seen:
                raise SkeletonError(f"duplicate joint name {name!r}")
            seen.add(name)
        if len(parents) != len(names):
            raise SkeletonError(f"{len(names)} joint names but {len(parents)} parents")
        rest = np.asarray(rest_local, dtype=np.float64)
        if rest.shape != (len(names), 4, 4):
            raise SkeletonError(
                f"rest_local must have shape ({len(names)}, 4, 4), got {rest.shape}"
            )
        _check_all(names, rest, "rest transform", shear=True)
        parent_in = _parent_index(parents, names)
        roots = [names[k] for k in np.flatnonzero(parent_in < 0)]
        order = _parent_first_order(parent_in, names)
        if not roots:  # unreachable: no root implies a cycle, reported above
            raise SkeletonError("joint hierarchy has no root")
        if single_root and len(roots) > 1:
            raise SkeletonError(f"skeleton must have one root joint, found {len(roots)}: {roots}")

        stored = np.empty_like(order)
        stored[order] = np.arange(len(order))
        self.source_index = order.astype(np.int32)
        self.stored_index = stored.astype(np.int32)
        self.names: tuple[str, ...] = tuple(names[k] for k in order)
        self.parents = np.array(
            [stored[parent_in[k]] if parent_in[k] >= 0 else -1 for k in order], dtype=np.int32
        )
        self.rest_local = np.ascontiguousarray(rest[order])
        self.rest_local.flags.writeable = False
        self.explicit_bind = bind_world is not None
        if bind_world is None:
            self.bind_world = self.world_transforms(self.rest_local)
        else:
            bind = np.asarray(bind_world, dtype=np.float64)
            if bind.shape != (len(names), 4, 4):
                raise SkeletonError(
                    f"bind_world must have shape ({len(names)}, 4, 4), got {bind.shape}"
                )
            self.bind_world = np.ascontiguousarray(bind[order])
        self.bind_world.flags.writeable = False
        _check_all(self.names, self.bind_world, "bind (world rest) transform", shear=False)
        self.inverse_bind = np.linalg.inv(self.bind_world)
        self.inverse_bind.flags.writeable = False
        self._index = {n: k for k, n in enumerate(self.names)}

    # -- construction --------------------------------------------------------------------
    @staticmethod
    def builder() -> SkeletonBuilder:
        """A :class:`SkeletonBuilder` to add joints one by one."""
        return SkeletonBuilder()

    @classmethod
    def from_positions(
        cls,
        names: Sequence[str],
        parents: Sequence[Any],
        positions: Any,
        *,
        single_root: bool = True,
    ) -> Skeleton:
        """Joints at world rest ``positions`` ``(J, 3)`` with identity rotations.

        Each rest local transform is the translation from the parent's position.
        """
        pos = np.asarray(positions, dtype=np.float64)
        if pos.shape != (len(names), 3):
            raise SkeletonError(f"positions must have shape ({len(names)}, 3), got {pos.shape}")
        parent_in = _parent_index(parents, [str(n) for n in names])
        rest = np.repeat(np.eye(4)[None], len(names), axis=0)
        for k in range(len(names)):
            offset = pos[k] - (pos[parent_in[k]] if parent_in[k] >= 0 else 0.0)
            rest[k, :3, 3] = offset
        return cls(names, parents, rest, single_root=single_root)

    # -- queries ---------------------------------------------------------------------------
    @property
    def joint_count(self) -> int:
        """Number of joints ``J``."""
        return len(self.names)

    def index(self, name: str) -> int:
        """Stored index of the joint called ``name``."""
        try:
            return self._index[name]
        except KeyError:
            raise SkeletonError(f"no joint named {name!r}") from None

    def children(self, joint: int | str) -> list[int]:
        """Stored indices of the direct children of ``joint``."""
        j = self.index(joint) if isinstance(joint, str) else int(joint)
        return [int(c) for c in np.flatnonzero(self.parents == j)]

    @property
    def roots(self) -> list[int]:
        """Stored indices of the root joints."""
        return [int(j) for j in np.flatnonzero(self.parents < 0)]

    @property
    def depths(self) -> np.ndarray:
        """``(J,)`` int32 depth of each joint (roots 0)."""
        return (sum_up_chain(self.parents, np.ones(self.joint_count)) - 1).astype(np.int32)

    def check_joint_path_depth(self, where: str = "skeleton") -> None:
        """Refuse a skeleton deeper than :data:`MAX_JOINT_PATH_DEPTH` (UsdSkel joint paths).

        Args:
            where: What to name first in the message (the rig file).

        Raises:
            SkeletonError: One line naming the deepest joint, its depth and the limit.
        """
        depths = self.depths
        deepest = int(np.argmax(depths))
        if depths[deepest] > MAX_JOINT_PATH_DEPTH:
            raise SkeletonError(
                f"{where}: joint {self.names[deepest]!r} is at depth {int(depths[deepest])}; "
                "UsdSkel names every joint by its full path from the root, so a skeleton "
                f"(--format skel or both) may be at most {MAX_JOINT_PATH_DEPTH} joints deep: "
                "bake the point cache (--format points)"
            )

    @property
    def joint_paths(self) -> list[str]:
        """UsdSkel joint paths, e.g. ``hip/spine/neck`` (stored order).

        Raises:
            SkeletonError: Deeper than :data:`MAX_JOINT_PATH_DEPTH`
                (:meth:`check_joint_path_depth`).
        """
        self.check_joint_path_depth()
        paths: list[str] = []
        for j, p in enumerate(self.parents):
            paths.append(self.names[j] if p < 0 else f"{paths[p]}/{self.names[j]}")
        return paths

    @property
    def bind_positions(self) -> np.ndarray:
        """``(J, 3)`` world rest position of each joint."""
        return self.bind_world[:, :3, 3].copy()

    def rest_trs(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Rest local transforms as translations, quaternions and scales.

        Returns:
            ``(translations (J, 3), quaternions (J, 4) (x, y, z, w), scales (J, 3))`` float64.
        """
        return decompose_local(self.rest_local)

    # -- kinematics on the host (float64) -----------------------------------------------------
    def world_transforms(self, local: Any) -> np.ndarray:
        """Forward kinematics on the host: ``(..., J, 4, 4)`` local → world, float64.

        Args:
            local: ``(J, 4, 4)`` local transforms in stored order, or ``(F, J, 4, 4)`` for
                ``F`` frames at once (one matrix product per joint for all the frames).
        """
        local = np.asarray(local, dtype=np.float64)
        if local.shape[-3:] != (self.joint_count, 4, 4) or local.ndim not in (3, 4):
            raise SkeletonError(
                f"expected local transforms of shape ({self.joint_count}, 4, 4), got {local.shape}"
            )
        world = np.empty_like(local)
        for j, p in enumerate(self.parents):
            world[..., j, :, :] = (local[..., j, :, :] if p < 0
                                   else world[..., p, :, :] @ local[..., j, :, :])
        return world

    def skinning_matrices(self, local: Any) -> np.ndarray:
        """``(J, 4, 4)`` float64 ``world · inverse_bind`` for ``local`` transforms (host)."""
        return self.world_transforms(local) @ self.inverse_bind

    def to_device(self, device: wp.context.Device | str | None = None) -> DeviceSkeleton:
        """Upload parents and inverse bind transforms; allocate FK buffers on ``device``."""
        device = get_device(device)
        count = self.joint_count
        return DeviceSkeleton(
            device=device,
            parents=wp.array(self.parents, dtype=wp.int32, device=device),
            inverse_bind=wp.array(
                self.inverse_bind.astype(np.float32), dtype=wp.mat44, device=device
            ),
            local=wp.array(self.rest_local.astype(np.float32), dtype=wp.mat44, device=device),
            world=wp.zeros(count, dtype=wp.mat44, device=device),
            skin=wp.zeros(count, dtype=wp.mat44, device=device),
            in_order=int(self.depths.max()) > FK_WALK_DEPTH,
        )

    def __repr__(self) -> str:
        return f"Skeleton(joints={self.joint_count}, roots={[self.names[r] for r in self.roots]})"


def decompose_local(local: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Split ``(J, 4, 4)`` transforms into translations, quaternions ``(x, y, z, w)`` and scales.

    Uses :func:`warpskin.transforms.decompose_trs` (no shear; a mirror is carried by a
    negative x scale); each quaternion has ``w ≥ 0``.
    """
    local = np.asarray(local, dtype=np.float64)
    count = local.shape[0]
    t = np.empty((count, 3))
    r = np.empty((count, 4))
    s = np.empty((count, 3))
    for j in range(count):
        t[j], r[j], s[j] = transforms.decompose_trs(local[j])
    return t, r, s


class SkeletonBuilder:
    """Adds joints one at a time; :meth:`build` validates and orders them.

    Each :meth:`joint` call returns the builder, so calls chain.
    """

    def __init__(self) -> None:
        self._names: list[str] = []
        self._parents: list[str | None] = []
        self._rest: list[np.ndarray] = []

    def joint(
        self,
        name: str,
        parent: str | None = None,
        *,
        translation: Any = None,
        rotation: Any = None,
        scale: Any = None,
        matrix: Any = None,
    ) -> SkeletonBuilder:
        """Add a joint with a rest transform relative to ``parent``.

        Args:
            name: Unique joint name (an identifier).
            parent: Parent joint name (it may be added later), or None for a root.
            translation: ``(3,)`` offset from the parent, metres.
            rotation: Quaternion ``(x, y, z, w)`` or ``(3, 3)`` rotation matrix.
            scale: A number or ``(3,)`` per-axis scale.
            matrix: ``(4, 4)`` rest local transform instead of translation/rotation/scale.
        """
        self._rest.append(
            _joint_matrix(
                name, matrix=matrix, translation=translation, rotation=rotation, scale=scale
            )
        )
        self._names.append(name)
        self._parents.append(parent)
        return self

    add_joint = joint

    def build(self, *, single_root: bool = True) -> Skeleton:
        """The validated :class:`Skeleton` (joints re-ordered parent-before-child)."""
        if not self._names:
            raise SkeletonError("a skeleton needs at least one joint")
        return Skeleton(self._names, self._parents, np.stack(self._rest), single_root=single_root)


@dataclass(frozen=True, eq=False)
class DeviceSkeleton:
    """A skeleton's static arrays and FK buffers on one device.

    Attributes:
        device: The Warp device.
        parents: ``(J,)`` int32 parent indices.
        inverse_bind: ``(J,)`` ``wp.mat44`` inverse bind transforms.
        local: ``(J,)`` ``wp.mat44`` local transforms of the current pose (input of FK).
        world: ``(J,)`` ``wp.mat44`` world transforms (output of FK).
        skin: ``(J,)`` ``wp.mat44`` skinning matrices (output of FK).
        in_order: Run FK as one pass in parent-first order (deeper than
            :data:`FK_WALK_DEPTH`) instead of one thread per joint.
    """

    device: wp.context.Device
    parents: wp.array
    inverse_bind: wp.array
    local: wp.array
    world: wp.array
    skin: wp.array
    in_order: bool = False

    @property
    def joint_count(self) -> int:
        return self.parents.shape[0]

    def update(self) -> None:
        """Run forward kinematics on :attr:`local`, writing :attr:`world` and :attr:`skin`."""
        compute_joint_world(
            self.parents,
            self.local,
            self.inverse_bind,
            world_out=self.world,
            skin_out=self.skin,
            in_order=self.in_order,
        )


def compute_joint_world(
    parents: wp.array,
    local: wp.array,
    inverse_bind: wp.array,
    *,
    world_out: wp.array | None = None,
    skin_out: wp.array | None = None,
    in_order: bool | None = None,
) -> tuple[wp.array, wp.array]:
    """Forward kinematics on the device: world transforms and skinning matrices.

    Args:
        parents: ``(J,)`` int32 parent indices (``-1`` for roots), any order without cycles
            (parent-first for ``in_order``).
        local: ``(J,)`` ``wp.mat44`` local transforms.
        inverse_bind: ``(J,)`` ``wp.mat44`` inverse bind transforms.
        world_out: Optional ``(J,)`` ``wp.mat44`` output buffer for world transforms.
        skin_out: Optional ``(J,)`` ``wp.mat44`` output buffer for ``world · inverse_bind``.
        in_order: One pass over the joints in stored order (``J`` work) instead of one thread
            per joint walking to its root (``J × depth`` work). None: in order when every parent
            precedes its child and the deepest joint is deeper than :data:`FK_WALK_DEPTH` (reads
            ``parents`` back to the host).

    Returns:
        ``(world, skin)``: the two output arrays.
    """
    count = parents.shape[0]
    device = parents.device
    if local.shape[0] != count or inverse_bind.shape[0] != count:
        raise SkeletonError(
            f"{count} parents but {local.shape[0]} local and {inverse_bind.shape[0]} inverse bind "
            "transforms"
        )
    if world_out is None:
        world_out = wp.empty(count, dtype=wp.mat44, device=device)
    if skin_out is None:
        skin_out = wp.empty(count, dtype=wp.mat44, device=device)
    if in_order is None:
        host = parents.numpy()
        in_order = bool(
            (host < np.arange(count)).all()
            and sum_up_chain(host, np.ones(count)).max() - 1 > FK_WALK_DEPTH
        )
    if in_order:
        wp.launch(
            skeleton_kernels.compute_joint_world_in_order_kernel,
            dim=1,
            inputs=[count, parents, local, inverse_bind],
            outputs=[world_out, skin_out],
            device=device,
        )
        return world_out, skin_out
    launch_elements(
        skeleton_kernels.compute_joint_world_kernel,
        count,
        inputs=[parents, local, inverse_bind],
        outputs=[world_out, skin_out],
        device=device,
    )
    return world_out, skin_out
