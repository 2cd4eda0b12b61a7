"""Face and vertex normals of a triangle mesh, computed by Warp kernels.

Two levels of API:

* :func:`compute_vertex_normals` / :func:`vertex_normals` take a :class:`~warpskin.mesh.Mesh`
  (or a :class:`~warpskin.mesh.DeviceMesh`) and optional points, validate, warn about isolated
  vertices and return a ``wp.array`` (or a numpy array);
* :func:`launch_vertex_normals` is the per-frame inner call: a ``DeviceMesh``, a points
  ``wp.array`` and a preallocated output, one kernel launch, no validation, no host sync and
  no allocation after the first call on a mesh (which builds the mesh's :class:`VertexFans`,
  cached per device mesh, see :func:`vertex_fans`).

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
from dataclasses import dataclass

import numpy as np
import warp as wp

from .errors import MeshError, MeshWarning
from .kernels import normals as kn
from .launch import launch_elements
from .mesh import DeviceMesh, Mesh, get_device

__all__ = [
    "WEIGHTINGS",
    "NormalsError",
    "VertexFans",
    "build_vertex_fans",
    "check_orientation",
    "resolve_device_points",
    "compute_face_normals",
    "compute_vertex_normals",
    "launch_vertex_normals",
    "vertex_fans",
    "vertex_normals",
    "weighting_code",
]

#: The vertex-normal weightings, by name, and the kernel's code for each.
WEIGHTINGS = {
    "uniform": kn.WEIGHTING_UNIFORM,
    "area": kn.WEIGHTING_AREA,
    "angle": kn.WEIGHTING_ANGLE,
}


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


class NormalsError(MeshError):
    """A mesh's 1-star is too large for the fan encoding of the vertex normals."""


@dataclass(frozen=True, eq=False)
class VertexFans:
    """Each vertex's 1-star as counter-clockwise fans of corners (built once per mesh).

    For vertex ``i``, ``corners[offsets[i]:offsets[i + 1]]`` lists the corners around it:
    ``−(j + 1)`` starts a fan at vertex ``j``, a non-negative ``k`` adds the face
    ``(i, previous corner, k)``. Every face of the star appears once; a closed manifold fan
    of ``n`` faces takes ``n + 1`` entries. See :func:`~warpskin.kernels.normals.
    build_vertex_fans_kernel`.

    Attributes:
        offsets: ``(V + 1,)`` int32 CSR offsets.
        corners: ``(C,)`` int32 encoded corners.
    """

    offsets: wp.array
    corners: wp.array


_fans: weakref.WeakKeyDictionary[DeviceMesh, VertexFans] = weakref.WeakKeyDictionary()
_fans_lock = threading.Lock()


def build_vertex_fans(device_mesh: DeviceMesh) -> VertexFans:
    """Build the :class:`VertexFans` of a device mesh (one search pass, a scan, a compaction).

    Raises:
        NormalsError: If the encoding would need more than 2³¹ − 1 entries.
    """
    dm = device_mesh
    return _build_fans(dm.faces, dm.star_offsets, dm.star_faces, dm.device)


def _build_fans(faces: wp.array, star_offsets: wp.array, star_faces: wp.array,
                device: wp.context.Device) -> VertexFans:
    """:class:`VertexFans` from the faces and the 1-star CSR (all on ``device``)."""
    v = star_offsets.shape[0] - 1
    star_size = star_faces.shape[0]
    if 2 * star_size > np.iinfo(np.int32).max:
        raise NormalsError(f"the vertex fans need up to {2 * star_size} scratch entries, more "
                           "than int32 holds")
    lengths = _scratch((v,), wp.int32, device)
    pairs = _scratch((star_size,), wp.vec3i, device)
    scratch = _scratch((2 * star_size,), wp.int32, device)
    launch_elements(kn.build_vertex_fans_kernel, v, inputs=[faces, star_offsets, star_faces],
                    outputs=[pairs, lengths, scratch], device=device)
    offsets = np.zeros(v + 1, dtype=np.int32)  # at most 2 · star_size: no int32 overflow
    np.cumsum(lengths.numpy(), out=offsets[1:])
    offsets_wp = wp.array(offsets, dtype=wp.int32, device=device)
    corners = _scratch((int(offsets[-1]),), wp.int32, device)
    launch_elements(kn.compact_vertex_fans_kernel, v, inputs=[star_offsets, scratch, offsets_wp],
                    outputs=[corners], device=device)
    return VertexFans(offsets=offsets_wp, corners=corners)


def _scratch(shape: tuple[int, ...], dtype, device: wp.context.Device) -> wp.array:
    """An uninitialized array; on the CPU backed by numpy memory (Warp keeps it alive).

    numpy's large allocations are faulted in faster than Warp's CPU allocations (the kernel
    gives them huge pages), which halves the one-off cost of the fan build at 650k vertices.
    """
    if not device.is_cpu:
        return wp.empty(shape, dtype=dtype, device=device)
    width = getattr(dtype, "_length_", 1)
    host = np.empty((*shape, width) if width > 1 else shape, dtype=np.int32)
    return wp.array(host, dtype=dtype, device=device, copy=False)


def vertex_fans(device_mesh: DeviceMesh) -> VertexFans:
    """The cached :class:`VertexFans` of ``device_mesh``, built on the first call.

    The cache holds the device mesh weakly (the fans are freed with it). The first call
    allocates and synchronizes with the device: make it (or one normals call) before a
    ``wp.ScopedCapture``, so that the captured frame allocates nothing.
    """
    fans = _fans.get(device_mesh)
    if fans is None:
        with _fans_lock:
            fans = _fans.get(device_mesh)
            if fans is None:
                fans = _fans[device_mesh] = build_vertex_fans(device_mesh)
    return fans


def launch_vertex_normals(
    device_mesh: DeviceMesh,
    points: wp.array,
    out: wp.array,
    *,
    weighting: str = "area",
    fans: VertexFans | None = None,
) -> wp.array:
    """Per-frame vertex normals: one kernel launch, no validation, no allocation.

    Each vertex walks its fans (:class:`VertexFans`): every neighbour's position is read once
    and every face normal is the cross product of two edges at the vertex, so no per-face
    scratch is needed. The launch is split over the CPU threads of :mod:`warpskin.launch`;
    the result is bit-identical whatever the split.

    Args:
        device_mesh: Static arrays of the mesh on the device of ``points``.
        points: ``(V,)`` ``wp.vec3`` current positions (metres).
        out: ``(V,)`` ``wp.vec3`` output buffer, written with unit normals (zero if isolated).
        weighting: ``"uniform"``, ``"area"`` or ``"angle"``.
        fans: The mesh's fans; its cached :func:`vertex_fans` when None (built, and
            allocated, on the first call for a device mesh only).

    Returns:
        ``out``.
    """
    code = weighting_code(weighting)
    if fans is None:
        fans = vertex_fans(device_mesh)
    launch_elements(
        kn.compute_vertex_normals_kernel,
        device_mesh.vertex_count,
        inputs=[points, fans.offsets, fans.corners, code],
        outputs=[out],
        device=points.device,
    )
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
    return device_mesh, _points_on(points, v, device_mesh.device), host


def _points_on(points: wp.array | np.ndarray, v: int, device: wp.context.Device) -> wp.array:
    """``points`` checked as ``V`` positions and put on ``device`` (a ``wp.array`` as is)."""
    if isinstance(points, wp.array):
        if points.dtype != wp.vec3 or points.shape != (v,):
            raise MeshError(
                f"points must be a ({v},) wp.vec3 array, got {points.shape} {points.dtype}"
            )
        if points.device != device:
            raise MeshError(f"points live on {points.device}, the mesh on {device}")
        return points
    array = np.asarray(points, dtype=np.float32)
    if array.shape != (v, 3):
        raise MeshError(f"points must have shape ({v}, 3), got {array.shape}")
    if not np.isfinite(array).all():
        bad = int(np.argmin(np.isfinite(array).all(axis=1)))
        raise MeshError(f"vertex {bad} has a non-finite coordinate: {array[bad].tolist()}")
    return wp.array(array, dtype=wp.vec3, device=device)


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
        MeshWarning: With the number of isolated vertices, when there are any; and for a
            :class:`Mesh`, from :func:`check_orientation` (inconsistent winding, cancelling
            face normals).

    Raises:
        MeshError: For an unknown weighting or points / out of the wrong shape or device.
    """
    code = weighting_code(weighting)
    if device is not None:
        device = get_device(device)  # an unknown name: DeviceError, naming the devices here
    if isinstance(mesh, Mesh) and not _has_device_copy(mesh, device):
        out, isolated = _one_shot_normals(mesh, points, code, device, out)
        check_orientation(mesh, "normals", stacklevel=3)  # reported by the kernel above
        _warn_isolated(isolated)
        return out
    if isinstance(mesh, Mesh):
        check_orientation(mesh, "normals", stacklevel=3)
    device_mesh, device_points, host = resolve_device_points(mesh, points, device)
    out = _check_out(out, device_mesh.vertex_count, device_mesh.device)
    _warn_isolated(_isolated_count(host, device_mesh))
    return launch_vertex_normals(device_mesh, device_points, out, weighting=weighting)


def check_orientation(mesh: Mesh, what: str = "normals", *, stacklevel: int = 3) -> dict:
    """Warn when a mesh's faces are not consistently oriented or its face normals cancel.

    Both make vertex normals (and what uses them: offsets, mean curvature's sign) point in
    and out arbitrarily. Computed once per mesh geometry (cached on the mesh) by one CPU
    kernel over the mesh's 1-star (:func:`_orientation_report`), without building the rest of
    its topology; the one-shot normals of a fresh mesh count it in their own kernel instead
    (:func:`_one_shot_normals`), so that it costs them no pass of its own.

    Args:
        mesh: The mesh.
        what: What the warning says is affected (``"normals"``, ``"offset directions"`` ...).
        stacklevel: Passed to :func:`warnings.warn`.

    Returns:
        ``{"misoriented_edges": m, "cancelled_normals": c}``.

    Warns:
        MeshWarning: ``m`` edges run the same way by two faces (inconsistent winding); ``c``
            vertices whose face normals cancel (a double-sided mesh, each face repeated with
            reverse winding: their unit normals are arbitrary).
    """
    report = mesh.cached("orientation_report", lambda: _orientation_report(mesh))
    where = f"{mesh.source}: " if mesh.source else ""
    if report["misoriented_edges"]:
        warnings.warn(
            f"{where}faces are not consistently oriented ({report['misoriented_edges']} "
            f"edge(s) run the same way by two faces); {what} may point inwards on some faces",
            MeshWarning, stacklevel=stacklevel)
    if report["cancelled_normals"]:
        warnings.warn(
            f"{where}{report['cancelled_normals']} vertex(es) whose face normals cancel (a "
            f"double-sided mesh, every face repeated in reverse winding?); their {what} are "
            "arbitrary", MeshWarning, stacklevel=stacklevel)
    return report


#: A vertex's face normals cancel when their (area-weighted) sum is this small relative to the
#: sum of their lengths.
CANCELLED_NORMALS = 1e-6


def _orientation_report(mesh: Mesh) -> dict:
    """:func:`check_orientation`'s counts from one kernel over the 1-star (CPU, float64 sums).

    ``misoriented_edges`` equals ``len(topology.misoriented_edges(faces, V))``;
    ``cancelled_normals`` counts the vertices in a face of non-zero area whose face cross
    products, taken at the vertex, sum to at most :data:`CANCELLED_NORMALS` times the sum of
    their lengths: equal, up to float64 rounding far below that tolerance, to the numpy
    bincounts of each face's own cross product (``cancelled_normal_count`` of the tests), at a
    fraction of their cost.
    """
    device = wp.get_device("cpu")
    _, faces, star_offsets, star_faces = _vertex_star(mesh, device)
    v = mesh.vertex_count
    points = _points64(mesh, device)
    targets = _scratch((star_faces.shape[0],), wp.int32, device)
    repeated = _scratch((v,), wp.int32, device)
    cancelled = _scratch((v,), wp.int32, device)
    launch_elements(kn.check_vertex_orientation_kernel, v,
                    inputs=[points, faces, star_offsets, star_faces, CANCELLED_NORMALS],
                    outputs=[targets, repeated, cancelled], device=device)
    return {"misoriented_edges": int(repeated.numpy().sum(dtype=np.int64)),
            "cancelled_normals": int(np.count_nonzero(cancelled.numpy()))}


def _warn_isolated(isolated: int) -> None:
    if isolated:
        warnings.warn(
            f"{isolated} isolated vertex(es) (in no face) get a zero normal",
            MeshWarning,
            stacklevel=3,
        )


def _has_device_copy(mesh: Mesh, device: wp.context.Device | str | None) -> bool:
    """Whether ``mesh`` already holds its :class:`DeviceMesh` for ``device`` (see to_device)."""
    key = ("device", str(wp.get_device(device)))
    return key in getattr(mesh, "_geometry_cache", {})


def _vertex_star(mesh: Mesh, device: wp.context.Device) -> tuple[int, wp.array, wp.array,
                                                                 wp.array]:
    """``(isolated count, faces, star offsets, star faces)`` of ``mesh`` on ``device``.

    Built by :func:`~warpskin.topology.build_vertex_star` and cached on the mesh until a
    vertex or a face changes.
    """
    def build():
        from .topology import build_vertex_star

        v = mesh.vertex_count
        offsets, star_offsets, star_faces = build_vertex_star(mesh.faces, v, device=device)
        faces = wp.array(mesh.faces, dtype=wp.int32, device=device)
        return int(np.count_nonzero(offsets[1:] == offsets[:-1])), faces, star_offsets, star_faces

    return mesh.cached(("vertex_star", str(device)), build)


def _points64(mesh: Mesh, device: wp.context.Device) -> wp.array:
    """The mesh's float64 points as ``(V,)`` ``wp.vec3d`` (on the CPU its own memory, no copy)."""
    return wp.array(mesh.points, dtype=wp.vec3d, device=device, copy=not device.is_cpu)


#: :func:`compute_vertex_normals_oriented_kernel`'s per-vertex value: 2 · repeated + cancelled.
_CANCELLED_BIT = 1


def _one_shot_normals(mesh: Mesh, points, code: int, device,
                      out: wp.array | None) -> tuple[wp.array, int]:
    """Vertex normals of a host mesh without a device copy: only its 1-star is built.

    :meth:`Mesh.to_device` builds the whole topology (1-star, edges, 1-ring) and the fans,
    which pay off over many frames. Here the 1-star alone is built on ``device``, and one
    kernel chains each vertex's fans and sums them as it goes: the same faces, order and
    arithmetic as :func:`launch_vertex_normals`, so the result is bit-identical to the
    device-mesh path. For the mesh's own points that kernel
    (:func:`~warpskin.kernels.normals.compute_vertex_normals_oriented_kernel`) reads the
    float64 points and also counts, in the same walk, what :func:`check_orientation` reports
    (cached on the mesh, so the orientation check costs no pass of its own); other points go
    through :func:`~warpskin.kernels.normals.compute_vertex_normals_one_shot_kernel`. The star
    (and the faces on ``device``) is cached on the mesh until a vertex or a face changes.

    Returns:
        ``(out, isolated vertex count)``.
    """
    device = wp.get_device(device)
    v = mesh.vertex_count
    if points is not None:
        device_points = _points_on(points, v, device)
    out = _check_out(out, v, device)
    isolated, faces, star_offsets, star_faces = _vertex_star(mesh, device)
    pairs = _scratch((star_faces.shape[0],), wp.vec3i, device)
    if points is not None:
        launch_elements(kn.compute_vertex_normals_one_shot_kernel, v,
                        inputs=[device_points, faces, star_offsets, star_faces, code, pairs],
                        outputs=[out], device=device)
        return out, isolated
    orientation = _scratch((v,), wp.int32, device)
    launch_elements(kn.compute_vertex_normals_oriented_kernel, v,
                    inputs=[_points64(mesh, device), faces, star_offsets, star_faces, code,
                            CANCELLED_NORMALS, pairs],
                    outputs=[out, orientation], device=device)

    def report() -> dict:
        values = orientation.numpy()
        cancelled = np.count_nonzero(values & _CANCELLED_BIT)
        return {"misoriented_edges": int(values.sum(dtype=np.int64) - cancelled) // 2,
                "cancelled_normals": int(cancelled)}

    mesh.cached("orientation_report", report)
    return out, isolated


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
