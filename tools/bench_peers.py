"""Benchmark data, float64 references and the peer implementations ``tools/bench.py`` times.

Every implementation of an operation is wrapped as a :class:`Case`: an untimed ``setup`` run
before each repetition (fresh inputs for in-place peers), the timed ``run``, and ``result``
returning the output as float64 numpy for the check against a float64 reference. Peers get the
same data in their own native formats (converted once, untimed), and are called the way a user
would call them.

Peers whose library is missing raise :class:`Unavailable` (the bench prints why and goes on).
Some peers compute a different variant of an operation (trimesh's angle-weighted normals,
Open3D's inverse-distance Laplacian); they declare it in ``Case.variant`` and are checked
against a float64 reference of that variant.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

LAMBDA = 0.5  # uniform Laplacian step y = x + λ (barycentre(1-ring) − x)
INFLUENCES = 4
MAX_DENSE_BYTES = 1 << 30  # skip peers that would need a dense (V × J·k) matrix above 1 GiB


class Unavailable(Exception):
    """A peer that cannot run here (library missing, or too large); the message says why."""


@dataclass
class Case:
    """One implementation of one operation, ready to time.

    Attributes:
        impl: Name shown in the table (``"warpskin"``, ``"scipy.sparse"`` …).
        threads: Threads it uses, as text (``"1"``, ``"2"``, ``"OpenMP"``).
        run: The timed call.
        result: Returns the last ``run``'s output as numpy (float64 for geometry).
        setup: Untimed call before each repetition (e.g. a fresh copy for in-place peers).
        sync: Called after ``run`` inside the timed region (device synchronisation).
        variant: Reference variant the output is checked against (``"default"`` or a name).
        note: Short remark printed under the table.
        is_warpskin: True for warpskin's own rows.
        output_path: File the case writes (its size is reported), if any.
    """

    impl: str
    threads: str
    run: Callable[[], Any]
    result: Callable[[], Any]
    setup: Callable[[], None] | None = None
    sync: Callable[[], None] | None = None
    variant: str = "default"
    note: str = ""
    is_warpskin: bool = False
    output_path: Path | None = None


# --------------------------------------------------------------------------------------------
# data
# --------------------------------------------------------------------------------------------

SIZES = {"10k": 5, "160k": 7, "650k": 8, "2.6M": 9}  # icosphere subdivisions
DRAGON = Path(__file__).resolve().parents[2] / "shared" / "data" / "meshes" / "dragon_100k.ply"
CACHE = Path(__file__).resolve().parents[1] / ".cache" / "bench"


@dataclass
class MeshData:
    """A benchmark mesh: float32 points and int32 faces, with derived data cached.

    Attributes:
        name: Size label (``"160k"``, ``"dragon"``).
        points: ``(V, 3)`` float32 positions (metres).
        faces: ``(F, 3)`` int32 triangles (``None`` for a points-only set used by skinning).
    """

    name: str
    points: np.ndarray
    faces: np.ndarray | None
    _cache: dict = field(default_factory=dict, repr=False)

    @property
    def vertex_count(self) -> int:
        return int(self.points.shape[0])

    @property
    def face_count(self) -> int:
        return 0 if self.faces is None else int(self.faces.shape[0])

    @cached_property
    def points64(self) -> np.ndarray:
        return self.points.astype(np.float64)

    @cached_property
    def faces64(self) -> np.ndarray:
        return self.faces.astype(np.int64)

    @cached_property
    def diagonal(self) -> float:
        return float(np.linalg.norm(self.points64.max(0) - self.points64.min(0)))

    @cached_property
    def ring(self) -> tuple[np.ndarray, np.ndarray]:
        """Reference vertex→vertex CSR ``(offsets, neighbours)``, int32, rows sorted."""
        return reference_adjacency(self.faces, self.vertex_count)

    @property
    def directed_edge_count(self) -> int:
        return int(self.ring[1].shape[0])


def load_mesh(name: str) -> MeshData:
    """The benchmark mesh ``name`` (an icosphere size from :data:`SIZES`, ``dragon`` or ``10M``).

    Icospheres come from ``trimesh.creation.icosphere`` (radius 1) and are cached as ``.npz``
    under ``.cache/bench``; ``10M`` is 10,000,000 random points without faces (skinning only).
    """
    if name == "dragon":
        import trimesh

        if not DRAGON.exists():
            raise Unavailable(f"{DRAGON} not found")
        mesh = trimesh.load(DRAGON, process=False, force="mesh")
        return MeshData(name, np.asarray(mesh.vertices, np.float32),
                        np.asarray(mesh.faces, np.int32))
    if name == "10M":
        rng = np.random.default_rng(10)
        return MeshData(name, rng.uniform(-1, 1, (10_000_000, 3)).astype(np.float32), None)
    if name not in SIZES:
        choices = ", ".join([*SIZES, "dragon", "10M"])
        raise ValueError(f"unknown size {name!r}; choose from {choices}")
    path = CACHE / f"icosphere_{SIZES[name]}.npz"
    if path.exists():
        with np.load(path) as data:
            return MeshData(name, data["points"], data["faces"])
    import trimesh

    mesh = trimesh.creation.icosphere(subdivisions=SIZES[name], radius=1.0)
    points = np.asarray(mesh.vertices, np.float32)
    faces = np.asarray(mesh.faces, np.int32)
    try:
        CACHE.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp.npz")
        np.savez(tmp, points=points, faces=faces)
        os.replace(tmp, path)
    except OSError:
        pass
    return MeshData(name, points, faces)


@dataclass
class SkinData:
    """Random but fixed skinning data: 4 influences per vertex over ``J`` joints.

    Attributes:
        joint_count: Number of joints ``J``.
        indices: ``(V, 4)`` int32 joint indices in ``[0, J)``.
        weights: ``(V, 4)`` float32 weights ≥ 0, rows summing to 1.
        matrices: ``(J, 4, 4)`` float64 rigid skinning matrices (column vectors,
            ``p' = M @ [p, 1]``); rotations of less than 90° about random axes, so all the
            joints' quaternions lie in one hemisphere and DQS is independent of sign conventions.
    """

    joint_count: int
    indices: np.ndarray
    weights: np.ndarray
    matrices: np.ndarray

    @cached_property
    def weights64(self) -> np.ndarray:
        return self.weights.astype(np.float64)

    @cached_property
    def matrices32(self) -> np.ndarray:
        return self.matrices.astype(np.float32)

    @cached_property
    def dual_quaternions(self) -> np.ndarray:
        """``(J, 8)`` float64 unit dual quaternions ``(real xyzw, dual xyzw)`` of the matrices."""
        return np.stack([matrix_to_dual_quaternion(m) for m in self.matrices])


def make_skin(vertex_count: int, joint_count: int, seed: int = 8) -> SkinData:
    """Seeded skinning data for ``vertex_count`` vertices (see :class:`SkinData`).

    Like a real rig, neighbouring vertices share their joints: vertex ``v`` is bound to the
    ``INFLUENCES`` consecutive joints from ``v · J // V`` (in a shuffled order), with random
    weights. Vertex order of the meshes is spatially coherent, so this mimics bones covering
    bands of the mesh. (Uniformly random joints per vertex is the GPU's worst case: gathers of
    four unrelated matrices per thread; ``docs/BENCHMARKS.md`` quotes it too.)
    """
    rng = np.random.default_rng(seed + joint_count)
    base = (np.arange(vertex_count, dtype=np.int64) * joint_count) // max(vertex_count, 1)
    offsets = rng.permuted(np.tile(np.arange(INFLUENCES), (vertex_count, 1)), axis=1)
    indices = ((base[:, None] + offsets) % joint_count).astype(np.int32)
    raw = rng.random((vertex_count, INFLUENCES), dtype=np.float32) + np.float32(0.05)
    weights = (raw / raw.sum(axis=1, keepdims=True)).astype(np.float32)
    matrices = np.zeros((joint_count, 4, 4))
    for j in range(joint_count):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        angle = rng.uniform(0.0, 0.49 * np.pi)
        k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
        matrices[j, :3, :3] = np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * (k @ k)
        matrices[j, :3, 3] = rng.uniform(-0.5, 0.5, 3)
        matrices[j, 3, 3] = 1.0
    return SkinData(joint_count, indices, weights, matrices)


def make_frame_rig(joint_count: int):
    """A ``joint_count``-joint binary-tree skeleton and a procedural animation of every joint.

    Joint ``j``'s parent is ``(j − 1) // 2``; every joint turns about its own fixed axis by
    ``0.4 sin(2π t + j)`` radians. Returns ``(Skeleton, SkeletonAnimation)`` (warpskin types).
    """
    from warpskin.animation import JointTrack, SkeletonAnimation, axis_angle_rotation
    from warpskin.device_frame import Oscillation
    from warpskin.skeleton import Skeleton

    rng = np.random.default_rng(joint_count)
    names = [f"j{j}" for j in range(joint_count)]
    parents = [None] + [f"j{(j - 1) // 2}" for j in range(1, joint_count)]
    rest = np.tile(np.eye(4), (joint_count, 1, 1))
    rest[1:, :3, 3] = rng.uniform(-0.2, 0.2, (joint_count - 1, 3))
    skeleton = Skeleton(names, parents, rest)
    tracks = {}
    for j, name in enumerate(names):
        axis = rng.normal(size=3)
        # 0.4 sin(2π t + j): a Python callable on the host, evaluated in a kernel on the device
        angle = Oscillation(0.4, omega=2 * np.pi, phase=float(j))
        tracks[name] = JointTrack(rotation=axis_angle_rotation(axis, angle))
    return skeleton, SkeletonAnimation(skeleton, tracks)


def reference_frame(mesh: MeshData, skin: SkinData, skeleton, animation, frame: int,
                    frame_count: int) -> tuple[np.ndarray, np.ndarray]:
    """Float64 reference of a skeletal frame: host FK, LBS, area-weighted normals.

    ``skin``'s indices and weights are used with the skeleton's own skinning matrices at
    normalized time ``frame / (frame_count − 1)``.
    """
    local = animation.sample_local(frame / (frame_count - 1))
    matrices = skeleton.skinning_matrices(local)
    posed = SkinData(skin.joint_count, skin.indices, skin.weights, matrices)
    points = reference_lbs(mesh.points64, posed)
    return points, reference_normals(points, mesh.faces)


# --------------------------------------------------------------------------------------------
# float64 references (small, readable numpy)
# --------------------------------------------------------------------------------------------


def reference_adjacency(faces: np.ndarray, vertex_count: int) -> tuple[np.ndarray, np.ndarray]:
    """Vertex→vertex CSR of a triangle list: ``(V + 1,)`` offsets and sorted neighbours."""
    a = faces.ravel().astype(np.int64)
    b = faces[:, [1, 2, 0]].ravel().astype(np.int64)
    pairs = np.unique(np.concatenate([a * vertex_count + b, b * vertex_count + a]))
    pairs = pairs[pairs // vertex_count != pairs % vertex_count]
    offsets = np.zeros(vertex_count + 1, np.int64)
    np.cumsum(np.bincount(pairs // vertex_count, minlength=vertex_count), out=offsets[1:])
    return offsets.astype(np.int32), (pairs % vertex_count).astype(np.int32)


def reference_normals(points: np.ndarray, faces: np.ndarray, weighting: str = "area") -> np.ndarray:
    """``(V, 3)`` float64 unit vertex normals, face normals weighted by area or corner angle."""
    p = np.asarray(points, np.float64)
    corners = p[faces]
    cross = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])  # 2·area·n
    normals = np.zeros_like(p)
    if weighting == "area":
        for c in range(3):
            np.add.at(normals, faces[:, c], cross)
    else:  # "angle"
        unit = cross / np.linalg.norm(cross, axis=1, keepdims=True)
        for c in range(3):
            e1 = corners[:, (c + 1) % 3] - corners[:, c]
            e2 = corners[:, (c + 2) % 3] - corners[:, c]
            cos = np.einsum("ij,ij->i", e1, e2) / (
                np.linalg.norm(e1, axis=1) * np.linalg.norm(e2, axis=1)
            )
            np.add.at(normals, faces[:, c], unit * np.arccos(np.clip(cos, -1, 1))[:, None])
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    return normals / np.where(length > 0, length, 1.0)


def normal_conditioning(points: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """``(V,)`` ``|Σ c_f| / Σ |c_f|`` over the faces around each vertex (``c_f``: cross products).

    1 on a flat fan, near 0 where the area-weighted face normals cancel (the vertex normal's
    direction is then ill-conditioned), 0 for isolated vertices.
    """
    p = np.asarray(points, np.float64)
    corners = p[faces]
    cross = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    total = np.zeros_like(p)
    size = np.zeros(p.shape[0])
    length = np.linalg.norm(cross, axis=1)
    for c in range(3):
        np.add.at(total, faces[:, c], cross)
        np.add.at(size, faces[:, c], length)
    return np.linalg.norm(total, axis=1) / np.where(size > 0, size, 1.0)


def reference_laplacian(
    points: np.ndarray, offsets: np.ndarray, neighbours: np.ndarray, lam: float = LAMBDA,
    weighting: str = "uniform",
) -> np.ndarray:
    """One Laplacian step ``y = x + λ (Σ w_j x_j / Σ w_j − x)`` over the 1-ring, float64.

    ``weighting`` is ``"uniform"`` (``w_j = 1``) or ``"inverse_distance"``
    (``w_j = 1 / (|x − x_j| + 1e-12)``, Open3D's variant). Isolated vertices stay put.
    """
    x = np.asarray(points, np.float64)
    rows = np.repeat(np.arange(x.shape[0]), np.diff(offsets))
    if weighting == "uniform":
        w = np.ones(rows.shape[0])
    else:
        w = 1.0 / (np.linalg.norm(x[rows] - x[neighbours], axis=1) + 1e-12)
    total = np.bincount(rows, weights=w, minlength=x.shape[0])
    weighted = np.stack(
        [np.bincount(rows, weights=w * x[neighbours, c], minlength=x.shape[0]) for c in range(3)], 1
    )
    safe = np.where(total > 0, total, 1.0)[:, None]
    barycentre = np.where(total[:, None] > 0, weighted / safe, x)
    return x + lam * (barycentre - x)


def reference_lbs(points: np.ndarray, skin: SkinData) -> np.ndarray:
    """Linear blend skinning, float64: ``y_i = Σ_k w_ik (M_{j_ik} @ [x_i, 1])``."""
    p = np.asarray(points, np.float64)
    out = np.zeros_like(p)
    for k in range(skin.indices.shape[1]):
        m = skin.matrices[skin.indices[:, k]]  # (V, 4, 4)
        moved = np.einsum("vij,vj->vi", m[:, :3, :3], p) + m[:, :3, 3]
        out += skin.weights64[:, k : k + 1] * moved
    return out


def matrix_to_dual_quaternion(m: np.ndarray) -> np.ndarray:
    """``(8,)`` unit dual quaternion ``(real xyzw, dual xyzw)`` of a rigid ``(4, 4)`` matrix."""
    r = m[:3, :3]
    w = np.sqrt(max(1.0 + np.trace(r), 1e-12)) / 2.0  # angles < 180°: w > 0
    real = np.array([(r[2, 1] - r[1, 2]) / (4 * w), (r[0, 2] - r[2, 0]) / (4 * w),
                     (r[1, 0] - r[0, 1]) / (4 * w), w])
    real /= np.linalg.norm(real)
    t = np.array([*m[:3, 3], 0.0])
    return np.concatenate([real, 0.5 * _quat_mul(t, real)])


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of ``(..., 4)`` quaternions ``(x, y, z, w)``."""
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack([aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw,
                     aw * bw - ax * bx - ay * by - az * bz], -1)


def reference_dqs(points: np.ndarray, skin: SkinData, dtype=np.float64) -> np.ndarray:
    """Dual-quaternion skinning: blend, normalize by the real part's norm, apply.

    All quaternions are in one hemisphere (see :class:`SkinData`), so no sign flips are needed.
    """
    p = np.asarray(points, dtype)
    dq = skin.dual_quaternions.astype(dtype)[skin.indices]  # (V, 4, 8)
    b = np.einsum("vk,vkc->vc", skin.weights.astype(dtype), dq)
    norm = np.linalg.norm(b[:, :4], axis=1, keepdims=True)
    real, dual = b[:, :4] / norm, b[:, 4:] / norm
    u, s = real[:, :3], real[:, 3:4]
    rotated = p + 2.0 * np.cross(u, np.cross(u, p) + s * p)
    conj = real * np.array([-1, -1, -1, 1], dtype)
    t = 2.0 * _quat_mul(dual, conj)[:, :3]
    return rotated + t


# --------------------------------------------------------------------------------------------
# peers: adjacency
# --------------------------------------------------------------------------------------------


def adjacency_scipy(mesh: MeshData) -> Case:
    """scipy.sparse: COO of both directions of every face edge → CSR (duplicates summed)."""
    import scipy.sparse as sp

    v, f = mesh.vertex_count, mesh.faces
    box: dict = {}

    def run():
        rows = np.concatenate([f[:, 0], f[:, 1], f[:, 2], f[:, 1], f[:, 2], f[:, 0]])
        cols = np.concatenate([f[:, 1], f[:, 2], f[:, 0], f[:, 0], f[:, 1], f[:, 2]])
        ones = np.ones(rows.shape[0], dtype=np.int8)
        box["csr"] = sp.coo_matrix((ones, (rows, cols)), shape=(v, v)).tocsr()

    return Case("scipy.sparse coo→csr", "1", run,
                lambda: (box["csr"].indptr, box["csr"].indices))


def adjacency_trimesh(mesh: MeshData) -> Case:
    """trimesh: ``Trimesh.vertex_neighbors`` (Python lists) on a fresh mesh."""
    import trimesh

    if mesh.vertex_count > 200_000:
        raise Unavailable("trimesh vertex_neighbors builds Python lists (1.2 s at 160k); "
                          "skipped above 200k vertices")
    box: dict = {}

    def setup():
        box["mesh"] = trimesh.Trimesh(mesh.points64, mesh.faces, process=False)

    def run():
        box["out"] = box["mesh"].vertex_neighbors

    def result():
        rows = box["out"]
        offsets = np.zeros(len(rows) + 1, np.int64)
        np.cumsum([len(r) for r in rows], out=offsets[1:])
        return offsets, np.concatenate([np.sort(r) for r in rows])

    return Case("trimesh vertex_neighbors", "1", run, result, setup=setup)


# --------------------------------------------------------------------------------------------
# peers: vertex normals (area-weighted)
# --------------------------------------------------------------------------------------------


def normals_numpy(mesh: MeshData) -> Case:
    """numpy vectorized, float32: face cross products summed per vertex with ``np.bincount``."""
    p, f, v = mesh.points, mesh.faces, mesh.vertex_count
    flat = f.T.ravel()  # corner c of every face, c = 0, 1, 2
    box: dict = {}

    def run():
        a, b, c = p[f[:, 0]], p[f[:, 1]], p[f[:, 2]]
        cross = np.cross(b - a, c - a)
        n = np.empty((v, 3), np.float32)
        for axis in range(3):
            n[:, axis] = np.bincount(flat, weights=np.tile(cross[:, axis], 3), minlength=v)
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        box["n"] = n

    return Case("numpy bincount", "1", run, lambda: box["n"])


def normals_trimesh(mesh: MeshData) -> Case:
    """trimesh: ``Trimesh.vertex_normals`` on a fresh mesh (angle-weighted in trimesh 4+)."""
    import trimesh

    box: dict = {}

    def setup():
        box["mesh"] = trimesh.Trimesh(mesh.points64, mesh.faces, process=False)

    def run():
        box["n"] = box["mesh"].vertex_normals

    return Case("trimesh vertex_normals", "1", run, lambda: box["n"], setup=setup,
                variant="angle", note="trimesh weights face normals by corner angle")


def normals_igl(mesh: MeshData) -> Case:
    """libigl: ``igl.per_vertex_normals`` with area weighting (float64 V, int64 F)."""
    import igl

    area = igl.PER_VERTEX_NORMALS_WEIGHTING_TYPE_AREA
    v64, f64 = mesh.points64, mesh.faces64
    box: dict = {}

    def run():
        box["n"] = igl.per_vertex_normals(v64, f64, area)

    return Case("libigl per_vertex_normals", "1", run, lambda: box["n"])


def _open3d():
    try:
        import open3d as o3d
    except ImportError as exc:  # pragma: no cover - depends on the machine
        raise Unavailable(f"open3d not importable ({exc})") from exc
    return o3d


def _open3d_mesh(mesh: MeshData):
    o3d = _open3d()
    return o3d.geometry.TriangleMesh(
        o3d.utility.Vector3dVector(mesh.points64), o3d.utility.Vector3iVector(mesh.faces)
    )


def normals_open3d(mesh: MeshData) -> Case:
    """Open3D: ``TriangleMesh.compute_vertex_normals`` (area-weighted, OpenMP)."""
    o3d_mesh = _open3d_mesh(mesh)

    def run():
        o3d_mesh.compute_vertex_normals()

    return Case("Open3D compute_vertex_normals", "OpenMP", run,
                lambda: np.asarray(o3d_mesh.vertex_normals))


# --------------------------------------------------------------------------------------------
# peers: one uniform Laplacian step
# --------------------------------------------------------------------------------------------


def _uniform_operator(mesh: MeshData, dtype=np.float32):
    """Row-normalized 1-ring adjacency ``W`` (``W[i, j] = 1/deg(i)``) as scipy CSR."""
    import scipy.sparse as sp

    offsets, neighbours = mesh.ring
    deg = np.diff(offsets)
    values = np.repeat(1.0 / np.maximum(deg, 1), deg).astype(dtype)
    v = mesh.vertex_count
    return sp.csr_matrix((values, neighbours, offsets), shape=(v, v))


def laplacian_scipy(mesh: MeshData) -> Case:
    """scipy.sparse: ``y = (1 − λ) x + λ W x`` with the row-normalized CSR ``W`` built once."""
    w = _uniform_operator(mesh)
    x = mesh.points
    box: dict = {}

    def run():
        y = w @ x
        y *= np.float32(LAMBDA)
        y += np.float32(1 - LAMBDA) * x
        box["y"] = y

    return Case("scipy.sparse CSR matvec", "1", run, lambda: box["y"],
                note="scipy: the row-normalized CSR operator is built once, outside the timing")


def laplacian_torch(mesh: MeshData, device: str = "cpu", threads: int = 2) -> Case:
    """PyTorch sparse CSR: ``torch.sparse.mm(W, x)`` then ``λ·Wx + (1 − λ)·x`` (float32)."""
    torch = _torch(device)
    if device == "cpu":
        torch.set_num_threads(threads)
    w = _uniform_operator(mesh)
    dev = _torch_device(device)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # "sparse CSR support is in beta"
        wt = torch.sparse_csr_tensor(
            torch.from_numpy(w.indptr.astype(np.int64)).to(dev),
            torch.from_numpy(w.indices.astype(np.int64)).to(dev),
            torch.from_numpy(w.data).to(dev), size=w.shape, device=dev, check_invariants=False,
        )
    x = torch.from_numpy(mesh.points).to(dev)
    box: dict = {}

    def run():
        y = torch.sparse.mm(wt, x)
        y.mul_(LAMBDA).add_(x, alpha=1 - LAMBDA)
        box["y"] = y

    return Case(f"PyTorch sparse CSR ({device})", _torch_threads(torch, device), run,
                lambda: box["y"].cpu().numpy(), sync=_torch_sync(torch, device))


def laplacian_open3d(mesh: MeshData) -> Case:
    """Open3D: ``filter_smooth_laplacian(1, λ)`` on vertices (inverse-distance weights)."""
    o3d = _open3d()
    o3d_mesh = _open3d_mesh(mesh)
    o3d_mesh.compute_adjacency_list()
    box: dict = {}

    def run():
        box["m"] = o3d_mesh.filter_smooth_laplacian(1, LAMBDA, o3d.geometry.FilterScope.Vertex)

    return Case("Open3D filter_smooth_laplacian", "OpenMP", run,
                lambda: np.asarray(box["m"].vertices), variant="inverse_distance",
                note="Open3D's Laplacian weights neighbours by 1/distance (checked against that)")


def laplacian_trimesh(mesh: MeshData) -> Case:
    """trimesh: ``smoothing.filter_laplacian`` 1 iteration, uniform operator built once."""
    import trimesh
    from trimesh import smoothing

    box: dict = {}
    base = trimesh.Trimesh(mesh.points64, mesh.faces, process=False)
    operator = smoothing.laplacian_calculation(base, equal_weight=True)

    def setup():
        box["mesh"] = trimesh.Trimesh(mesh.points64, mesh.faces, process=False)

    def run():
        smoothing.filter_laplacian(box["mesh"], lamb=LAMBDA, iterations=1,
                                   volume_constraint=False, laplacian_operator=operator)

    isolated = int(np.count_nonzero(np.diff(mesh.ring[0]) == 0))
    note = (f"trimesh filter_laplacian on {mesh.name} ({isolated} isolated vertices): rows of its "
            "laplacian_calculation operator need not sum to 1 there (dragon vertex 267: 7 "
            "weights of 1/8), hence a failed check") if isolated else ""
    return Case("trimesh filter_laplacian", "1", run,
                lambda: np.asarray(box["mesh"].vertices), setup=setup, note=note)


# --------------------------------------------------------------------------------------------
# peers: LBS and DQS
# --------------------------------------------------------------------------------------------


def lbs_numpy(mesh: MeshData, skin: SkinData) -> Case:
    """numpy, float32: gather the 4 matrices, blend with ``einsum``, apply."""
    m34 = skin.matrices32[:, :3, :]
    p, idx, w = mesh.points, skin.indices, skin.weights
    box: dict = {}

    def run():
        blended = np.einsum("vk,vkij->vij", w, m34[idx])
        box["y"] = np.einsum("vij,vj->vi", blended[:, :, :3], p) + blended[:, :, 3]

    return Case("numpy einsum", "1", run, lambda: box["y"])


def lbs_torch(mesh: MeshData, skin: SkinData, device: str = "cpu", threads: int = 2) -> Case:
    """PyTorch, SMPL-style with 4 influences: gather the matrices, blend, ``bmm``."""
    torch = _torch(device)
    if device == "cpu":
        torch.set_num_threads(threads)
    dev = _torch_device(device)
    m12 = torch.from_numpy(skin.matrices32[:, :3, :].reshape(-1, 12).copy()).to(dev)
    idx = torch.from_numpy(skin.indices.astype(np.int64)).to(dev)
    w = torch.from_numpy(skin.weights).to(dev)
    p = torch.from_numpy(mesh.points).to(dev)
    v = mesh.vertex_count
    box: dict = {}

    def run():
        with torch.no_grad():
            t = (w.unsqueeze(-1) * m12[idx]).sum(1).view(v, 3, 4)
            box["y"] = torch.bmm(t[:, :, :3], p.unsqueeze(-1)).squeeze(-1) + t[:, :, 3]

    return Case(f"PyTorch gather+bmm ({device})", _torch_threads(torch, device), run,
                lambda: box["y"].cpu().numpy(), sync=_torch_sync(torch, device))


def lbs_torch_dense(mesh: MeshData, skin: SkinData, device: str = "cpu", threads: int = 2) -> Case:
    """PyTorch as SMPL does it: dense ``(V, J)`` weights ``@ (J, 16)`` matrices, then matmul."""
    torch = _torch(device)
    v, j = mesh.vertex_count, skin.joint_count
    if v * j * 4 > MAX_DENSE_BYTES:
        raise Unavailable(f"dense (V × J) weights need {v * j * 4 / 2**30:.1f} GiB; skipped")
    if device == "cpu":
        torch.set_num_threads(threads)
    dev = _torch_device(device)
    dense = np.zeros((v, j), np.float32)
    np.add.at(dense, (np.arange(v)[:, None], skin.indices), skin.weights)
    wd = torch.from_numpy(dense).to(dev)
    a = torch.from_numpy(skin.matrices32.reshape(j, 16).copy()).to(dev)
    ph = torch.from_numpy(np.hstack([mesh.points, np.ones((v, 1), np.float32)])).to(dev)
    box: dict = {}

    def run():
        with torch.no_grad():
            t = torch.matmul(wd, a).view(v, 4, 4)
            box["y"] = torch.matmul(t, ph.unsqueeze(-1))[:, :3, 0]

    return Case(f"PyTorch SMPL dense W ({device})", _torch_threads(torch, device), run,
                lambda: box["y"].cpu().numpy(), sync=_torch_sync(torch, device),
                note="SMPL dense: (V, J) weight matrix times (J, 16) transforms")


def _usd_skin_inputs(mesh: MeshData, skin: SkinData):
    try:
        from pxr import Gf, UsdSkel, Vt, Work
    except ImportError as exc:  # pragma: no cover - depends on the machine
        raise Unavailable(f"pxr not importable ({exc})") from exc
    # UsdSkel uses row vectors (p' = p · M): pass the transpose of each column-vector matrix.
    xforms = Vt.Matrix4fArray.FromNumpy(np.ascontiguousarray(skin.matrices32.transpose(0, 2, 1)))
    idx = Vt.IntArray.FromNumpy(np.ascontiguousarray(skin.indices.ravel()))
    w = Vt.FloatArray.FromNumpy(np.ascontiguousarray(skin.weights.ravel()))
    return Gf, UsdSkel, Vt, Work, xforms, idx, w


def _usd_case(mesh: MeshData, skin: SkinData, method: str | None, name: str) -> Case:
    gf, usdskel, vt, work, xforms, idx, w = _usd_skin_inputs(mesh, skin)
    bind = gf.Matrix4f(1.0)
    box: dict = {}

    def setup():
        box["p"] = vt.Vec3fArray.FromNumpy(mesh.points)

    if method is None:
        def run():
            if not usdskel.SkinPointsLBS(bind, xforms, idx, w, INFLUENCES, box["p"], False):
                raise RuntimeError("UsdSkel.SkinPointsLBS failed")
    else:
        token = getattr(usdskel.Tokens, method)

        def run():
            if not usdskel.SkinPoints(token, bind, xforms, idx, w, INFLUENCES, box["p"], False):
                raise RuntimeError("UsdSkel.SkinPoints failed")

    return Case(name, f"WorkPool {work.GetConcurrencyLimit()}", run,
                lambda: np.asarray(box["p"]), setup=setup,
                note="OpenUSD skins in place: a fresh Vt.Vec3fArray is made before each repetition"
                " (untimed); inSerial=False")


def lbs_usd(mesh: MeshData, skin: SkinData) -> Case:
    """OpenUSD: ``UsdSkel.SkinPointsLBS`` (multithreaded, ``inSerial=False``), in place."""
    return _usd_case(mesh, skin, None, "OpenUSD SkinPointsLBS")


def dqs_usd(mesh: MeshData, skin: SkinData) -> Case:
    """OpenUSD: ``UsdSkel.SkinPoints`` with the ``dualQuaternion`` method, in place."""
    return _usd_case(mesh, skin, "dualQuaternion", "OpenUSD SkinPoints DQS")


def lbs_igl(mesh: MeshData, skin: SkinData) -> Case:
    """libigl: ``M = igl.lbs_matrix(V, W)`` built once (dense float64), then ``M @ T`` per frame."""
    import igl

    v, j = mesh.vertex_count, skin.joint_count
    need = v * j * 4 * 8 + v * j * 8
    if need > MAX_DENSE_BYTES:
        raise Unavailable(
            f"lbs_matrix is dense V × 4J float64: {need / 2**30:.1f} GiB at V={v}, J={j}; skipped"
        )
    dense = np.zeros((v, j))
    np.add.at(dense, (np.arange(v)[:, None], skin.indices), skin.weights64)
    m = igl.lbs_matrix(mesh.points64, dense)
    del dense
    # T stacks the transposed 3 × 4 transforms: row 4·j + d holds column d of joint j's matrix.
    t = np.ascontiguousarray(skin.matrices[:, :3, :].transpose(0, 2, 1).reshape(4 * j, 3))
    box: dict = {}

    def run():
        box["y"] = m @ t

    return Case("libigl lbs_matrix @ T", "BLAS", run, lambda: box["y"],
                note="libigl: dense M = lbs_matrix(V, W) (V × 4J float64) built once, untimed")


def dqs_numpy(mesh: MeshData, skin: SkinData) -> Case:
    """numpy vectorized, float32: blend dual quaternions, normalize, apply."""
    box: dict = {}

    def run():
        box["y"] = reference_dqs(mesh.points, skin, dtype=np.float32)

    return Case("numpy vectorized", "1", run, lambda: box["y"])


# --------------------------------------------------------------------------------------------
# peer: writing frames to .usdc
# --------------------------------------------------------------------------------------------


class RotatingFrames:
    """Frames of the USD-write test: the mesh turned about y by 0.01 rad per frame.

    Each frame costs a few vectorized column operations (no ``(V, 3) @ (3, 3)`` matmul, which
    numpy runs slowly for this shape), so writing dominates; every frame's values differ (USD's
    crate format would store repeated values once).

    Args:
        points: ``(V, 3)`` float32 rest positions.
        normals: ``(V, 3)`` float32 rest normals.
    """

    def __init__(self, points: np.ndarray, normals: np.ndarray):
        self._columns = [np.ascontiguousarray(a[:, k]) for a in (points, normals) for k in range(3)]
        self.points = np.empty_like(points)
        self.normals = np.empty_like(normals)

    def make(self, frame: int) -> tuple[np.ndarray, np.ndarray]:
        """``(points, normals)`` of ``frame`` (buffers reused from frame to frame)."""
        c, s = np.float32(np.cos(0.01 * frame)), np.float32(np.sin(0.01 * frame))
        for out, (x, y, z) in ((self.points, self._columns[:3]), (self.normals, self._columns[3:])):
            out[:, 0] = c * x + s * z
            out[:, 1] = y
            out[:, 2] = c * z - s * x
        return self.points, self.normals


def usd_write_pxr(mesh: MeshData, path: Path, frames: int = 100, fps: float = 24.0) -> Case:
    """A plain pxr loop: a ``UsdGeom.Mesh`` with time-sampled points, normals and extent.

    Each frame is made by :class:`RotatingFrames` and handed over with ``Vt.Vec3fArray.FromNumpy``
    (no Python loop over vertices); the stage is saved once at the end.
    """
    try:
        from pxr import Usd, UsdGeom, Vt
    except ImportError as exc:  # pragma: no cover
        raise Unavailable(f"pxr not importable ({exc})") from exc
    frames_of = RotatingFrames(mesh.points, reference_normals(mesh.points64, mesh.faces)
                               .astype(np.float32))
    counts = Vt.IntArray.FromNumpy(np.full(mesh.face_count, 3, np.int32))
    indices = Vt.IntArray.FromNumpy(np.ascontiguousarray(mesh.faces.ravel()))

    def run():
        if path.exists():
            path.unlink()
        stage = Usd.Stage.CreateNew(str(path))
        stage.SetTimeCodesPerSecond(fps)
        stage.SetFramesPerSecond(fps)
        stage.SetStartTimeCode(0)
        stage.SetEndTimeCode(frames - 1)
        UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
        geom = UsdGeom.Mesh.Define(stage, "/mesh")
        stage.SetDefaultPrim(geom.GetPrim())
        geom.CreateFaceVertexCountsAttr(counts)
        geom.CreateFaceVertexIndicesAttr(indices)
        points_attr = geom.CreatePointsAttr()
        normals_attr = geom.CreateNormalsAttr()
        extent_attr = geom.CreateExtentAttr()
        for f in range(frames):
            p, n = frames_of.make(f)
            values = Vt.Vec3fArray.FromNumpy(p)
            points_attr.Set(values, f)
            normals_attr.Set(Vt.Vec3fArray.FromNumpy(n), f)
            extent_attr.Set(UsdGeom.PointBased.ComputeExtent(values), f)
        stage.GetRootLayer().Save()

    def result():
        stage = Usd.Stage.Open(str(path))
        attr = UsdGeom.Mesh(stage.GetPrimAtPath("/mesh")).GetPointsAttr()
        return np.asarray(attr.Get(frames - 1), np.float64)

    return Case("pxr loop (Vt FromNumpy)", "1", run, result, output_path=path,
                note=f"USD write: {frames} frames of points + normals + extent to .usdc,"
                " each frame made by RotatingFrames (included: about 1.2 ms per frame at 160k)")


# --------------------------------------------------------------------------------------------
# torch helpers (imported lazily: torch is optional and slow to import)
# --------------------------------------------------------------------------------------------


def _torch(device: str):
    try:
        import torch
    except ImportError as exc:  # pragma: no cover
        raise Unavailable(f"torch not importable ({exc})") from exc
    if device.startswith("cuda") and not torch.cuda.is_available():
        raise Unavailable("torch has no CUDA here")
    return torch


def _torch_device(device: str) -> str:
    return "cpu" if device == "cpu" else device


def _torch_threads(torch, device: str) -> str:
    return str(torch.get_num_threads()) if device == "cpu" else "GPU"


def _torch_sync(torch, device: str):
    if device == "cpu":
        return None
    return lambda: torch.cuda.synchronize(device)
