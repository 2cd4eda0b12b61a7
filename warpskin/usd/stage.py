"""Stages written by warpskin: metadata, mesh topology, matrices, atomic save.

Every file warpskin writes gets ``upAxis``, ``metersPerUnit``, ``timeCodesPerSecond`` =
``framesPerSecond`` = fps, start and end time codes and a default prim. warpskin matrices are
column-vector (``p' = M @ [p, 1]``); ``Gf.Matrix4d`` is row-vector, so :func:`gf_matrix` and
:func:`gf_matrix_array` transpose, once, here.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from pxr import Gf, Sdf, Tf, Usd, UsdGeom, Vt

from ..errors import OutputError
from ..mesh import Mesh

__all__ = [
    "USD_EXTENSIONS",
    "Float32RangeError",
    "check_usd_path",
    "create_stage",
    "define_mesh",
    "gf_matrix",
    "gf_matrix_array",
    "mesh_is_open",
    "set_transform",
    "vec3f_array",
    "vt_array_view",
]

#: File extensions a stage can be written to.
USD_EXTENSIONS = (".usda", ".usdc", ".usd")


def check_usd_path(path: str | os.PathLike) -> Path:
    """``path`` as a Path after checking its extension and folder.

    Raises:
        OutputError: If the extension is not .usda/.usdc/.usd or the folder does not exist.
    """
    path = Path(path)
    if path.suffix.lower() not in USD_EXTENSIONS:
        raise OutputError(f"{path}: output must end in .usda, .usdc or .usd (binary), got "
                          f"{path.suffix!r}")
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise OutputError(f"{path}: output folder {folder} does not exist")
    if path.is_dir():
        raise OutputError(f"{path}: is a folder, not a file")
    if not os.access(folder, os.W_OK):
        raise OutputError(f"{path}: output folder {folder} is not writable")
    return path


def create_stage(
    path: str | os.PathLike,
    *,
    default_prim: str,
    fps: float,
    start: float,
    end: float,
    up_axis: str = "Y",
    meters_per_unit: float = 1.0,
) -> tuple[Usd.Stage, Usd.Prim]:
    """A new stage at ``path`` with warpskin's metadata and an Xform default prim.

    Args:
        path: File to create (the format follows its extension).
        default_prim: Name of the root Xform made the default prim.
        fps: Frames (and time codes) per second.
        start: First time code.
        end: Last time code.
        up_axis: ``"Y"`` or ``"Z"``.
        meters_per_unit: Metres per scene unit.

    Returns:
        ``(stage, root prim)``.
    """
    try:
        stage = Usd.Stage.CreateNew(str(path))
    except Tf.ErrorException as exc:
        raise OutputError(f"{path}: USD cannot create a stage here: {exc}") from None
    if stage is None:
        raise OutputError(f"{path}: USD cannot create a stage here")
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y if up_axis == "Y" else UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, float(meters_per_unit))
    stage.SetTimeCodesPerSecond(float(fps))
    stage.SetFramesPerSecond(float(fps))
    stage.SetStartTimeCode(float(start))
    stage.SetEndTimeCode(float(end))
    root = UsdGeom.Xform.Define(stage, Sdf.Path.absoluteRootPath.AppendChild(default_prim))
    stage.SetDefaultPrim(root.GetPrim())
    return stage, root.GetPrim()


class Float32RangeError(OutputError):
    """Values to write as float32 are beyond its range (they would be written as ``inf``)."""


#: Largest finite float32.
_FLOAT32_MAX = float(np.finfo(np.float32).max)


def vec3f_array(values: np.ndarray, what: str = "values") -> Vt.Vec3fArray:
    """``(N, 3)`` numbers as a new ``Vt.Vec3fArray`` (one memcpy-speed copy, never a list).

    ``Vt.Vec3fArray.FromNumpy`` converts element by element (1.0 ms for 100k points, 17× a
    memcpy: docs/BAKE.md); this allocates the array and fills its storage through a numpy view
    (:func:`vt_array_view`), 0.08 ms, then checks the float32 values are finite. Below
    :data:`_VIEW_FILL_ROWS` rows ``FromNumpy`` of the float32 rows is faster (1 µs for 31).

    Raises:
        Float32RangeError: A value is NaN or beyond float32's range (±3.4e38): a file must
            never hold ``inf`` written silently (e.g. joints chained past float32 at a frame).
    """
    values = np.asarray(values).reshape(-1, 3)
    if len(values) < _VIEW_FILL_ROWS:  # small arrays (joints, bones): the view costs more
        with np.errstate(over="ignore", invalid="ignore"):
            stored = np.ascontiguousarray(values, dtype=np.float32)
        _check_float32(stored, values, what)
        return Vt.Vec3fArray.FromNumpy(stored)
    array = Vt.Vec3fArray(len(values))
    if len(values):
        view = vt_array_view(array, np.float32, (len(values), 3))
        with np.errstate(over="ignore", invalid="ignore"):
            view[...] = values
        _check_float32(view, values, what)
    return array


#: Rows from which :func:`vec3f_array` fills a new array through a view (about 25 µs of
#: fixed cost) rather than ``FromNumpy`` (about 10 ns a row): the two cross near 2,500 rows.
_VIEW_FILL_ROWS = 2048


def _check_float32(stored: np.ndarray, values: np.ndarray, what: str) -> None:
    """Raise :class:`Float32RangeError` naming the first row of ``stored`` that is not finite.

    ``stored``: the float32 rows written; ``values``: the same rows as given.
    """
    if np.isfinite(stored).all():  # the fast path (a per-row reduction costs 20x more)
        return
    finite = np.isfinite(stored).all(axis=1)
    if not finite.all():
        row = int(np.argmin(finite))
        raise Float32RangeError(
            f"{what} to write as float32 hold {values[row].tolist()} (row {row}), beyond "
            f"the float32 range (±{_FLOAT32_MAX:.4g}); nothing was written"
        )


def vt_array_view(array, dtype, shape: tuple[int, ...]) -> np.ndarray:
    """A writable numpy view of a freshly made ``Vt`` array's storage (fill it, then Set it).

    Vt exports its buffer read-only, because a ``VtArray`` shares storage copy-on-write. A new
    array (``Vt.Vec3fArray(n)``) is the only owner of its storage until it is handed to USD
    (``Set``, a time sample), so filling it before that is safe; never write through the view
    afterwards.

    Args:
        array: A ``Vt`` array made by the caller and not yet given to USD.
        dtype: numpy dtype of one scalar (``np.float32`` for ``Vec3f``).
        shape: The view's shape (its byte size must be the array's).
    """
    import ctypes

    count = int(np.prod(shape))
    itemsize = np.dtype(dtype).itemsize
    exported = np.asarray(array)  # read-only view on the storage (no copy)
    if exported.nbytes != count * itemsize:
        raise ValueError(f"shape {shape} of {np.dtype(dtype)} does not cover the Vt array's "
                         f"{exported.nbytes} bytes")
    address = exported.__array_interface__["data"][0]
    storage = (ctypes.c_char * exported.nbytes).from_address(address)
    return np.frombuffer(storage, dtype=dtype).reshape(shape)


def gf_matrix(matrix: np.ndarray) -> Gf.Matrix4d:
    """A column-vector ``(4, 4)`` matrix as USD's row-vector ``Gf.Matrix4d`` (transposed)."""
    m = np.asarray(matrix, dtype=np.float64)
    if m.shape != (4, 4):
        raise ValueError(f"expected a (4, 4) matrix, got shape {m.shape}")
    return Gf.Matrix4d(m.T.tolist())


def gf_matrix_array(matrices: np.ndarray) -> Vt.Matrix4dArray:
    """``(N, 4, 4)`` column-vector matrices as a row-vector ``Vt.Matrix4dArray``."""
    m = np.asarray(matrices, dtype=np.float64)
    if m.ndim != 3 or m.shape[1:] != (4, 4):
        raise ValueError(f"expected (N, 4, 4) matrices, got shape {m.shape}")
    return Vt.Matrix4dArray.FromNumpy(np.ascontiguousarray(np.transpose(m, (0, 2, 1))))


def set_transform(xformable: UsdGeom.Xformable, matrix: np.ndarray, time=None) -> None:
    """Author ``matrix`` (column-vector ``(4, 4)``) as the prim's single ``xformOp:transform``.

    Nothing is written for the identity at the default time.
    """
    ops = xformable.GetOrderedXformOps()
    op = ops[0] if ops else None
    if op is None:
        if time is None and np.allclose(matrix, np.eye(4), atol=0.0):
            return
        op = xformable.AddTransformOp()
    value = gf_matrix(matrix)
    if time is None:
        op.Set(value)
    else:
        op.Set(value, Usd.TimeCode(time))


def mesh_is_open(mesh: Mesh) -> bool:
    """True when ``mesh`` has boundary edges (edges used by one face): it is not closed."""
    return len(mesh.topology.boundary_edges) > 0


def define_mesh(
    stage: Usd.Stage,
    path: Sdf.Path | str,
    mesh: Mesh,
    *,
    normals: np.ndarray | None = None,
    display_color: np.ndarray | None = None,
) -> UsdGeom.Mesh:
    """A ``UsdGeom.Mesh`` with ``mesh``'s topology and rest points, all without time samples.

    Args:
        stage: The stage.
        path: Prim path.
        mesh: Triangles and rest points (file order kept).
        normals: Optional ``(V, 3)`` rest vertex normals (default value).
        display_color: Optional ``(V, 3)`` vertex colours, written as the ``displayColor``
            primvar with vertex interpolation.

    ``doubleSided`` is true for an open mesh (one with boundary edges, :func:`mesh_is_open`),
    so viewers that cull back faces do not show holes; false for a closed mesh.
    """
    usd_mesh = UsdGeom.Mesh.Define(stage, path)
    faces = np.ascontiguousarray(mesh.faces, dtype=np.int32)
    usd_mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(len(faces), 3, np.int32)))
    usd_mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(faces.ravel()))
    usd_mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
    usd_mesh.CreateOrientationAttr(UsdGeom.Tokens.rightHanded)
    # An open surface shows its inside through its holes: back-face culling would show gaps.
    usd_mesh.CreateDoubleSidedAttr(mesh_is_open(mesh))
    points = np.asarray(mesh.points)  # float64: vec3f_array checks the float32 range
    usd_mesh.CreatePointsAttr(vec3f_array(points, f"points of {path}"))
    usd_mesh.CreateExtentAttr(vec3f_array(np.stack([points.min(axis=0), points.max(axis=0)])))
    if normals is not None:
        usd_mesh.CreateNormalsAttr(vec3f_array(normals))
        usd_mesh.SetNormalsInterpolation(UsdGeom.Tokens.vertex)
    if display_color is not None:
        primvar = usd_mesh.CreateDisplayColorPrimvar(UsdGeom.Tokens.vertex)
        primvar.Set(vec3f_array(display_color))
    return usd_mesh
