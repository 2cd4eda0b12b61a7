"""Face and vertex normals of a triangle mesh, computed by Warp kernels.

Two levels of API:

* :func:`compute_vertex_normals` / :func:`vertex_normals` take a :class:`~warpskin.mesh.Mesh`
  (or a :class:`~warpskin.mesh.DeviceMesh`) and optional points, validate, warn about isolated
  vertices and return a ``wp.array`` (or a numpy array);
* :func:`launch_vertex_normals` is the per-frame inner call: a ``DeviceMesh``, a points
  ``wp.array`` and a preallocated output, no validation, no host sync, and no allocation
  after the first call on a mesh (its ``(F,)`` face scratch is cached per device mesh, see
  :func:`normals_scratch`).

A vertex normal is the normalized sum of the normals of the faces around the vertex (its
1-star), each weighted by

* ``"uniform"``: 1 (the plain mean of unit face normals);
* ``"area"``: the face's area (the un-normalized cross product of two edges);
* ``"angle"``: the face's interior angle at the vertex (Thürmer & Wüthrich), which does not
  change when a face is split.

A vertex used by no face (isolated) gets the zero normal, never NaN.
"""

from __future__ import annotations

import threading
import warnings
import weakref

import numpy as np
import warp as wp

from .errors import MeshError, MeshWarning
from .kernels import normals as kn
from .launch import launch_elements
from .mesh import DeviceMesh, Mesh

__all__ = [
    "WEIGHTINGS",
    "NormalsScratch",
    "resolve_device_points",
    "compute_face_normals",
    "compute_vertex_normals",
    "launch_vertex_normals",
    "normals_scratch",
    "vertex_normals",
    "weighting_code",
]

#: The vertex-normal weightings, by name, and the kernel's code for each.
WEIGHTINGS = {"uniform": 0, "area": 1, "angle": 2}


def weighting_code(weighting: str) -> int:
    """Kernel code of a weighting name.

    Raises:
        MeshError: For an unknown name.
    """
    try:
        return WEIGHTINGS[weighting]
    except (KeyError, TypeError):
        raise MeshError(
            f"unknown normal weighting {weighting!r}; expected one of {', '.join(WEIGHTINGS)}"
        ) from None


class NormalsScratch:
    """Per-face work arrays of the two-pass vertex normals (allocated once, reused per frame).

    Attributes:
        face_normals: ``(F,)`` ``wp.vec3`` face normals of the last call (un-normalized for
            ``"area"``, unit for ``"uniform"`` and ``"angle"``).
        face_angles: ``(F,)`` ``wp.vec3`` corner angles (radians), allocated on the first
            ``"angle"`` call; None before.
    """

    def __init__(self, device_mesh: DeviceMesh):
        self.device = device_mesh.device
        self.face_count = device_mesh.face_count
        self.face_normals = wp.empty(self.face_count, dtype=wp.vec3, device=self.device)
        self.face_angles: wp.array | None = None

    def angles(self) -> wp.array:
        """The ``(F,)`` corner-angle array, allocated on first use."""
        if self.face_angles is None:
            self.face_angles = wp.empty(self.face_count, dtype=wp.vec3, device=self.device)
        return self.face_angles


_scratch: weakref.WeakKeyDictionary[DeviceMesh, NormalsScratch] = weakref.WeakKeyDictionary()
_scratch_lock = threading.Lock()


def normals_scratch(device_mesh: DeviceMesh, *, weighting: str = "area") -> NormalsScratch:
    """The cached :class:`NormalsScratch` of ``device_mesh`` (created on the first call).

    The cache holds the mesh weakly: the scratch is freed with its device mesh. Call this
    once before a ``wp.ScopedCapture`` so that the captured frame allocates nothing. Two
    Python threads computing normals of the same device mesh at once would share it: give
    each its own with ``NormalsScratch(device_mesh)`` and the ``scratch=`` argument.

    Args:
        device_mesh: The mesh on its device.
        weighting: The weighting to prepare for (``"angle"`` also allocates the angles).
    """
    code = weighting_code(weighting)
    scratch = _scratch.get(device_mesh)
    if scratch is None:
        with _scratch_lock:
            scratch = _scratch.get(device_mesh)
            if scratch is None:
                scratch = _scratch[device_mesh] = NormalsScratch(device_mesh)
    if code == WEIGHTINGS["angle"]:
        scratch.angles()
    return scratch


def launch_vertex_normals(
    device_mesh: DeviceMesh,
    points: wp.array,
    out: wp.array,
    *,
    weighting: str = "area",
    scratch: NormalsScratch | None = None,
) -> wp.array:
    """Per-frame vertex normals: two kernel launches, no validation, no allocation.

    A face pass writes each face's weighted normal once into the scratch (instead of once per
    corner), then a vertex pass sums each vertex's 1-star in CSR order and normalizes. Both
    are split over the CPU threads of :mod:`warpskin.launch`; the result is bit-identical
    whatever the split.

    Args:
        device_mesh: Static arrays of the mesh on the device of ``points``.
        points: ``(V,)`` ``wp.vec3`` current positions (metres).
        out: ``(V,)`` ``wp.vec3`` output buffer, written with unit normals (zero if isolated).
        weighting: ``"uniform"``, ``"area"`` or ``"angle"``.
        scratch: Work arrays for this mesh; the mesh's cached :func:`normals_scratch` when None
            (allocated on the first call only).

    Returns:
        ``out``.
    """
    code = weighting_code(weighting)
    if scratch is None:
        scratch = normals_scratch(device_mesh, weighting=weighting)
    device = points.device
    faces = device_mesh.faces
    face_normals = scratch.face_normals
    star = [device_mesh.star_offsets, device_mesh.star_faces]
    if code == WEIGHTINGS["angle"]:
        angles = scratch.angles()
        launch_elements(kn.compute_face_angle_normals_kernel, device_mesh.face_count,
                        inputs=[points, faces], outputs=[face_normals, angles], device=device)
        launch_elements(kn.sum_vertex_angle_normals_kernel, device_mesh.vertex_count,
                        inputs=[faces, face_normals, angles, *star], outputs=[out], device=device)
        return out
    face_kernel = (kn.compute_face_area_normals_kernel if code == WEIGHTINGS["area"]
                   else kn.compute_face_normals_kernel)
    launch_elements(face_kernel, device_mesh.face_count, inputs=[points, faces],
                    outputs=[face_normals], device=device)
    launch_elements(kn.sum_vertex_normals_kernel, device_mesh.vertex_count,
                    inputs=[face_normals, *star], outputs=[out], device=device)
    return out


def resolve_device_points(
    mesh: Mesh | DeviceMesh,
    points: wp.array | np.ndarray | None,
    device: wp.context.Device | str | None = None,
) -> tuple[DeviceMesh, wp.array, Mesh | None]:
    """Validate ``points`` for ``mesh`` and put both on one device.

    Args:
        mesh: A host mesh (uploaded to ``device`` and cached) or a device mesh.
        points: None (the mesh's rest points), ``(V, 3)`` numpy positions (uploaded), or a
            ``(V,)`` ``wp.vec3`` array on the mesh's device (used as is).
        device: Warp device for a host mesh; must match a device mesh's device.

    Returns:
        ``(device_mesh, device_points, host_mesh)``, ``host_mesh`` None for a device mesh.

    Raises:
        MeshError: For a wrong type, shape, device or a non-finite coordinate.
    """
    host = mesh if isinstance(mesh, Mesh) else None
    if host is not None:
        device_mesh = host.to_device(device)
    elif isinstance(mesh, DeviceMesh):
        device_mesh = mesh
        if device is not None and wp.get_device(device) != mesh.device:
            raise MeshError(f"device mesh lives on {mesh.device}, not on {wp.get_device(device)}")
    else:
        raise MeshError(f"expected a Mesh or DeviceMesh, got {type(mesh).__name__}")
    v = device_mesh.vertex_count
    if points is None:
        return device_mesh, device_mesh.points, host
    if isinstance(points, wp.array):
        if points.dtype != wp.vec3 or points.shape != (v,):
            raise MeshError(f"points must be a ({v},) wp.vec3 array, got {points.shape} {points.dtype}")
        if points.device != device_mesh.device:
            raise MeshError(f"points live on {points.device}, the mesh on {device_mesh.device}")
        return device_mesh, points, host
    array = np.asarray(points, dtype=np.float32)
    if array.shape != (v, 3):
        raise MeshError(f"points must have shape ({v}, 3), got {array.shape}")
    if not np.isfinite(array).all():
        bad = int(np.argmin(np.isfinite(array).all(axis=1)))
        raise MeshError(f"vertex {bad} has a non-finite coordinate: {array[bad].tolist()}")
    return device_mesh, wp.array(array, dtype=wp.vec3, device=device_mesh.device), host


def _check_out(out: wp.array | None, count: int, device: wp.context.Device) -> wp.array:
    if out is None:
        return wp.empty(count, dtype=wp.vec3, device=device)
    if out.dtype != wp.vec3 or out.shape != (count,) or out.device != device:
        raise MeshError(
            f"out must be a ({count},) wp.vec3 array on {device}, got {out.shape} {out.dtype} "
            f"on {out.device}"
        )
    return out


def _isolated_count(mesh: Mesh | None, device_mesh: DeviceMesh) -> int:
    if mesh is not None:
        return int(np.count_nonzero(mesh.topology.isolated_vertices))
    offsets = device_mesh.star_offsets.numpy()
    return int(np.count_nonzero(np.diff(offsets) == 0))


def compute_vertex_normals(
    mesh: Mesh | DeviceMesh,
    points: wp.array | np.ndarray | None = None,
    *,
    weighting: str = "area",
    device: wp.context.Device | str | None = None,
    out: wp.array | None = None,
) -> wp.array:
    """Unit vertex normals from the 1-star of each vertex.

    Args:
        mesh: The mesh (uploaded to ``device`` once and cached) or its device copy.
        points: ``(V, 3)`` positions (numpy) or ``(V,)`` ``wp.vec3`` array on the mesh's
            device; the mesh's own points when None.
        weighting: ``"uniform"``, ``"area"`` (default) or ``"angle"``.
        device: Warp device for a host :class:`Mesh`; Warp's default when None.
        out: Optional ``(V,)`` ``wp.vec3`` buffer to write into (reused, not reallocated).

    Returns:
        ``(V,)`` ``wp.vec3`` unit normals; zero for isolated vertices.

    Warns:
        MeshWarning: With the number of isolated vertices, when there are any.

    Raises:
        MeshError: For an unknown weighting or points / out of the wrong shape or device.
    """
    weighting_code(weighting)
    device_mesh, device_points, host = resolve_device_points(mesh, points, device)
    out = _check_out(out, device_mesh.vertex_count, device_mesh.device)
    isolated = _isolated_count(host, device_mesh)
    if isolated:
        warnings.warn(
            f"{isolated} isolated vertex(es) (in no face) get a zero normal",
            MeshWarning,
            stacklevel=2,
        )
    return launch_vertex_normals(device_mesh, device_points, out, weighting=weighting)


def vertex_normals(
    mesh: Mesh,
    points: np.ndarray | None = None,
    *,
    weighting: str = "area",
    device: wp.context.Device | str | None = None,
) -> np.ndarray:
    """Numpy convenience of :func:`compute_vertex_normals`: ``(V, 3)`` float32 unit normals."""
    normals = compute_vertex_normals(mesh, points, weighting=weighting, device=device)
    return normals.numpy()


def compute_face_normals(
    mesh: Mesh | DeviceMesh,
    points: wp.array | np.ndarray | None = None,
    *,
    device: wp.context.Device | str | None = None,
    out: wp.array | None = None,
) -> wp.array:
    """Unit normals of the counter-clockwise triangles.

    Args:
        mesh: The mesh or its device copy.
        points: Optional replacement positions, as in :func:`compute_vertex_normals`.
        device: Warp device for a host :class:`Mesh`.
        out: Optional ``(F,)`` ``wp.vec3`` buffer to reuse.

    Returns:
        ``(F,)`` ``wp.vec3`` unit face normals; zero for degenerate (zero-area) faces.
    """
    device_mesh, device_points, _ = resolve_device_points(mesh, points, device)
    out = _check_out(out, device_mesh.face_count, device_mesh.device)
    launch_elements(
        kn.compute_face_normals_kernel,
        device_mesh.face_count,
        inputs=[device_points, device_mesh.faces],
        outputs=[out],
        device=device_mesh.device,
    )
    return out
