"""Reading and writing mesh files, as arrays: this module builds no Mesh.

The readers return :class:`MeshArrays` (the arguments of a :class:`~warpskin.mesh.Mesh`);
:func:`warpskin.mesh.load_mesh` (``Mesh.load``) and :func:`warpskin.mesh.parse_off` build the
Mesh from them, and :func:`save_mesh` (``Mesh.save``) writes any mesh. So ``mesh`` imports
``io`` and never the other way.

OFF is parsed here in full (``OFF``/``COFF``/``NOFF``/``STOFF`` headers, comments, counts on the
header line, per-vertex and per-face colours, polygons of any size triangulated by ear
clipping). OBJ, PLY, STL and GLB go through trimesh. Every problem is reported as a
:class:`~warpskin.errors.MeshError` naming the file and, for OFF, the line.

Files are read in their own coordinates and vertex order; only STL (a triangle soup with no
shared vertices) has coincident vertices merged.
"""

from __future__ import annotations

import contextlib
import contextvars
import math
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .atomic import atomic_write_path
from .errors import MeshError
from .names import identifier

__all__ = ["MeshArrays", "read_mesh_file", "save_mesh", "parse_off_arrays",
           "triangulate_polygon", "weld_on_load", "welding_on_load"]

TRIMESH_FORMATS = {".obj", ".ply", ".stl", ".glb", ".gltf"}
SUPPORTED_FORMATS = {".off", *TRIMESH_FORMATS}
WRITE_FORMATS = {".off", ".obj", ".ply", ".stl", ".glb"}
_HEADER = re.compile(r"^(ST)?(C)?(N)?(4)?(n)?OFF$")


@dataclass
class MeshArrays:
    """A mesh file's contents: the arguments of :class:`~warpskin.mesh.Mesh`.

    Attributes:
        points: ``(V, 3)`` float64 positions.
        faces: ``(F, 3)`` vertex indices of the triangles (polygons triangulated).
        name: Mesh name (the file's stem, as an identifier).
        source: The file, for error messages (None: text parsed without a file).
        vertex_colors: ``(V, 3|4)`` colours in [0, 1], or None.
        polygon_of_face: ``(F,)`` polygon of each triangle (OFF), or None.
        polygons: ``(offsets, corners)`` of the file's polygons when some have more than
            three corners (OFF), or None.
    """

    points: np.ndarray
    faces: np.ndarray
    name: str
    source: str | None = None
    vertex_colors: np.ndarray | None = None
    polygon_of_face: np.ndarray | None = None
    polygons: tuple[np.ndarray, np.ndarray] | None = None


def read_mesh_file(path: str | os.PathLike) -> MeshArrays:
    """Read the arrays of a triangle mesh file (:func:`warpskin.mesh.load_mesh` builds the Mesh).

    Args:
        path: An ``.off``, ``.obj``, ``.ply``, ``.stl``, ``.glb`` or ``.gltf`` file.

    Returns:
        The file's arrays, its polygons triangulated; ``vertex_colors`` holds COFF colours.

    Raises:
        MeshError: If the file is missing, unreadable, of an unsupported format or invalid.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in SUPPORTED_FORMATS:
        raise MeshError(
            f"unsupported mesh format {suffix or '(no extension)'!r}; "
            f"expected one of {', '.join(sorted(SUPPORTED_FORMATS))}",
            path=str(path),
        )
    if not path.exists():
        raise MeshError("no such file", path=str(path))
    if not path.is_file():
        raise MeshError("not a regular file (a folder?)", path=str(path))
    if suffix == ".off":
        return parse_off_arrays(_read_text(path), source=str(path))
    if suffix == ".stl":
        return _load_stl(path)
    return _load_with_trimesh(path)


_WELD_ON_LOAD: contextvars.ContextVar[bool] = contextvars.ContextVar("weld_on_load",
                                                                     default=False)


@contextlib.contextmanager
def weld_on_load():
    """Within the block, :func:`warpskin.mesh.load_mesh` (``Mesh.load``) welds coincident vertices.

    ``warpskin bake --weld`` builds a scene inside it, so the scene's meshes are welded as they
    are read, before any deformer, weight or vertex index refers to them.
    """
    token = _WELD_ON_LOAD.set(True)
    try:
        yield
    finally:
        _WELD_ON_LOAD.reset(token)


def welding_on_load() -> bool:
    """Whether a :func:`weld_on_load` block is open (in this thread or task)."""
    return _WELD_ON_LOAD.get()


def _read_text(path: Path) -> str:
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise MeshError(f"cannot read file: {exc.strerror}", path=str(path)) from None
    if b"\0" in data:
        raise MeshError("binary data in a text OFF file (binary OFF is unsupported)",
                        path=str(path), line=data[: data.index(b"\0")].count(b"\n") + 1)
    try:
        return data.decode("utf-8-sig")  # a UTF-8 byte-order mark (Windows editors) is dropped
    except UnicodeDecodeError as exc:
        raise MeshError(f"not a text OFF file (byte {exc.start} is not UTF-8); binary OFF is "
                        "unsupported", path=str(path),
                        line=data[: exc.start].count(b"\n") + 1) from None


def parse_off_arrays(text: str, *, source: str | None = None,
                     name: str | None = None) -> MeshArrays:
    """Parse the text of an OFF file (:func:`warpskin.mesh.parse_off` builds the Mesh).

    Lines hold one record each: the header keyword (``OFF``, ``COFF``, ``NOFF``, ``CNOFF``,
    ``STOFF`` ...), the counts ``vertices faces [edges]`` (on the header line or the next),
    one line per vertex (``x y z`` then normals, colour, texture coordinates as the keyword
    announces), one line per face (``n i_1 … i_n`` and an optional colour). ``#`` starts a
    comment.

    Args:
        text: The file's contents.
        source: File name for error messages (``"<text>"`` when None).
        name: Mesh name; defaults to the file's stem.

    Returns:
        The triangulated mesh's arrays; ``polygon_of_face`` maps each triangle to its polygon.

    Raises:
        MeshError: On a bad header, wrong counts, a truncated file, non-numeric or non-finite
            values, or face indices out of range; the message names the line and the vertex
            or face.
    """
    where = source if source is not None else "<text>"
    # Tokens per meaningful line, with 1-based line numbers; '#' starts a comment.
    lines: list[tuple[int, list[str]]] = []
    for number, raw in enumerate(text.split("\n"), start=1):
        tokens = raw.split("#", 1)[0].split()
        if tokens:
            lines.append((number, tokens))
    if not lines:
        raise MeshError("empty file: expected an 'OFF' header", path=where)

    number, tokens = lines[0]
    match = _HEADER.match(tokens[0])
    if not match:
        raise MeshError(f"expected an OFF header (OFF, COFF, NOFF, ...), found "
                        f"{_clip(tokens[0])!r}", path=where, line=number)
    has_texcoord, has_color, has_normal, has_dim4, has_ndim = match.groups()
    if has_dim4 or has_ndim:
        raise MeshError(f"{tokens[0]!r}: only 3-dimensional OFF is supported", path=where,
                        line=number)
    rest = tokens[1:]
    if rest and rest[0].upper() == "BINARY":
        raise MeshError("binary OFF is not supported; convert it to text OFF", path=where,
                        line=number)
    cursor = 1
    if not rest:
        if len(lines) < 2:
            raise MeshError("truncated file: expected 'vertices faces edges' counts after the "
                            "header", path=where, line=number)
        number, rest = lines[1]
        cursor = 2
    counts_text = _clip(" ".join(rest))
    if not 2 <= len(rest) <= 3:
        raise MeshError(f"expected counts 'vertices faces [edges]', found {counts_text!r}",
                        path=where, line=number)
    try:
        counts = [int(token) for token in rest]
    except ValueError:
        raise MeshError(f"counts must be integers, found {counts_text!r}", path=where,
                        line=number) from None
    if min(counts) < 0:
        raise MeshError(f"negative count in header: {counts_text!r}", path=where, line=number)
    vertex_count, face_count = counts[0], counts[1]
    if vertex_count == 0:
        raise MeshError("empty mesh: the header announces 0 vertices", path=where, line=number)
    if face_count == 0:
        raise MeshError("empty mesh: the header announces 0 faces", path=where, line=number)

    vertex_lines = lines[cursor : cursor + vertex_count]
    face_lines = lines[cursor + vertex_count : cursor + vertex_count + face_count]

    def truncated():
        return MeshError(
            f"truncated file: the header (line {number}) announces {vertex_count} vertices and "
            f"{face_count} faces, the file has {len(vertex_lines)} vertex and {len(face_lines)} "
            "face lines", path=where, line=lines[-1][0])

    if len(vertex_lines) < vertex_count:
        raise truncated()
    points, colors = _parse_off_vertices(vertex_lines, bool(has_normal), bool(has_color),
                                         bool(has_texcoord), where)
    if len(face_lines) < face_count:
        raise truncated()
    triangles, polygon_of_face, polygons = _parse_off_faces(face_lines, points, where)
    extra = lines[cursor + vertex_count + face_count :]
    if extra:
        raise MeshError(f"more data than the header (line {number}) announces "
                        f"({vertex_count} vertices, {face_count} faces)", path=where,
                        line=extra[0][0])
    stem = name or (Path(source).stem if source else "mesh")
    return MeshArrays(points, triangles, name=identifier(stem), source=source,
                      vertex_colors=colors, polygon_of_face=polygon_of_face,
                      polygons=polygons if len(polygons[1]) > 3 * len(polygons[0][1:]) else None)


def _clip(text: str, width: int = 60) -> str:
    """``text`` shortened to ``width`` characters for an error message."""
    return text if len(text) <= width else text[: width - 3] + "..."


def _parse_off_vertices(lines, has_normal, has_color, has_texcoord, source):
    points = np.empty((len(lines), 3), dtype=np.float64)
    colors = np.ones((len(lines), 4), dtype=np.float64) if has_color else None
    fixed = 3 + (3 if has_normal else 0) + (2 if has_texcoord else 0)
    allowed = (fixed + 3, fixed + 4) if has_color else (fixed,)
    expected = " or ".join(str(n) for n in allowed)
    for row, (number, tokens) in enumerate(lines):
        if len(tokens) not in allowed:
            hint = ""
            if len(tokens) > allowed[-1] or len(tokens) == 4:
                hint = " (does the header announce too many vertices?)"
            raise MeshError(f"vertex {row}: expected {expected} values, found {len(tokens)}"
                            f"{hint}", path=source, line=number)
        try:
            values = [float(token) for token in tokens]
        except ValueError:
            raise MeshError(f"vertex {row}: non-numeric value in "
                            f"{_clip(' '.join(tokens))!r}", path=source, line=number) from None
        if not all(math.isfinite(x) for x in values):
            raise MeshError(f"vertex {row}: non-finite value in {_clip(' '.join(tokens))!r}",
                            path=source, line=number)
        points[row] = values[:3]
        if colors is not None:
            first = 6 if has_normal else 3
            rgba = values[first : first + len(tokens) - fixed]
            if min(rgba) < 0:
                raise MeshError(f"vertex {row}: negative colour value in {rgba}", path=source,
                                line=number)
            colors[row, : len(rgba)] = rgba
            if len(rgba) == 3:
                colors[row, 3] = np.nan  # alpha: opaque in the colours' own scale, set below
    if colors is not None:
        if np.nanmax(colors[:, :3]) > 1:  # integer 0..255 colours
            colors[np.isnan(colors)] = 255.0
            if np.nanmax(colors) > 255:
                row = int(np.argmax(colors.max(axis=1) > 255))
                raise MeshError(f"vertex {row}: colour value above 255", path=source,
                                line=lines[row][0])
            colors = colors / 255.0
        else:
            colors[np.isnan(colors)] = 1.0
            colors = np.minimum(colors, 1.0)
    return points, colors


def _parse_off_faces(lines, points, source):
    vertex_count = points.shape[0]
    triangles: list[list[int]] = []
    polygon_of_face: list[int] = []
    offsets: list[int] = [0]
    polygon_corners: list[int] = []
    for row, (number, tokens) in enumerate(lines):
        try:
            size = int(tokens[0])
        except ValueError:
            raise MeshError(f"face {row}: the corner count must be an integer, found "
                            f"{_clip(tokens[0])!r} (does the header announce too few "
                            "vertices?)", path=source, line=number) from None
        if size < 3:
            raise MeshError(f"face {row}: a face needs at least 3 corners, found {size}",
                            path=source, line=number)
        if len(tokens) < 1 + size:
            raise MeshError(f"face {row}: expected {size} vertex indices, found "
                            f"{len(tokens) - 1}", path=source, line=number)
        if len(tokens) > 1 + size + 4:
            raise MeshError(f"face {row}: {len(tokens) - 1 - size} values after the {size} "
                            "vertex indices (at most a 4-value colour may follow)", path=source,
                            line=number)
        try:
            corners = [int(token) for token in tokens[1 : 1 + size]]
            [float(token) for token in tokens[1 + size :]]  # the optional colour
        except ValueError:
            raise MeshError(f"face {row}: vertex indices must be integers, found "
                            f"{_clip(' '.join(tokens))!r}", path=source, line=number) from None
        for corner in corners:
            if corner < 0:
                raise MeshError(f"face {row}: negative vertex index {corner}", path=source,
                                line=number)
            if corner >= vertex_count:
                raise MeshError(f"face {row}: vertex index {corner} out of range "
                                f"[0, {vertex_count})", path=source, line=number)
        if size == 3:
            triangles.append(corners)
        else:
            triangles.extend(triangulate_polygon(points, corners))
        polygon_of_face.extend([row] * (size - 2))
        polygon_corners.extend(corners)
        offsets.append(len(polygon_corners))
    faces = np.asarray(triangles, dtype=np.int32).reshape(-1, 3)
    polygons = (np.asarray(offsets, dtype=np.int64), np.asarray(polygon_corners, dtype=np.int32))
    return faces, np.asarray(polygon_of_face, dtype=np.int32), polygons


def triangulate_polygon(points: np.ndarray, corners: list[int]) -> list[list[int]]:
    """Cut a simple polygon into ``n − 2`` triangles by ear clipping.

    The polygon is projected on the coordinate plane most orthogonal to its Newell normal; an
    ear is a corner whose triangle turns the polygon's way and contains no other corner. If no
    ear is left (a self-intersecting or degenerate polygon) the rest is cut as a fan.

    Args:
        points: ``(V, 3)`` vertex positions.
        corners: The polygon's vertex indices in order (counter-clockwise seen from outside).

    Returns:
        ``n − 2`` triangles, each a list of three vertex indices, with the polygon's winding.
    """
    ring = [int(c) for c in corners]
    if len(ring) == 3:
        return [ring]
    with np.errstate(all="ignore"):
        p = np.asarray(points, dtype=np.float64)[ring]
        normal = np.cross(p, np.roll(p, -1, axis=0)).sum(axis=0)  # Newell's method
    normal = np.nan_to_num(normal)
    axis = int(np.argmax(np.abs(normal)))
    u, v = [(1, 2), (2, 0), (0, 1)][axis]
    sign = 1.0 if normal[axis] >= 0 else -1.0
    # positions by place in the ring (a vertex may repeat in a degenerate polygon)
    xy = [(float(q[u]), float(q[v])) for q in p]
    place = list(range(len(ring)))

    def turn(a, b, c):
        (ax, ay), (bx, by), (cx, cy) = xy[a], xy[b], xy[c]
        return sign * ((bx - ax) * (cy - ay) - (by - ay) * (cx - ax))

    triangles = []
    while len(place) > 3:
        n = len(place)
        for k in range(n):
            a, b, c = place[k - 1], place[k], place[(k + 1) % n]
            if not turn(a, b, c) > 0:
                continue
            if any(turn(a, b, q) >= 0 and turn(b, c, q) >= 0 and turn(c, a, q) >= 0
                   for q in place if q not in (a, b, c) and xy[q] not in (xy[a], xy[b], xy[c])):
                continue
            triangles.append([ring[a], ring[b], ring[c]])
            del place[k]
            break
        else:  # no ear: degenerate or self-intersecting polygon
            break
    triangles.extend([ring[place[0]], ring[place[i]], ring[place[i + 1]]]
                     for i in range(1, len(place) - 1))
    return triangles


def _load_stl(path: Path) -> MeshArrays:
    """An STL triangle soup with exactly coincident corners merged (first appearance order)."""
    import trimesh

    try:
        loaded = trimesh.load(str(path), file_type="stl", force="mesh", process=False)
    except Exception as exc:  # trimesh raises many kinds; name the file and the reason
        raise MeshError(f"cannot read STL file: {_clip(str(exc), 200)}", path=str(path)) from None
    corners = np.asarray(getattr(loaded, "vertices", np.zeros((0, 3))), dtype=np.float64)
    soup = np.asarray(getattr(loaded, "faces", np.zeros((0, 3))))
    if soup.size == 0 or corners.size == 0:
        raise MeshError("empty mesh: the STL file holds no triangles", path=str(path))
    corners = corners[soup.ravel()]
    finite = np.isfinite(corners).all(axis=1)
    if not finite.all():
        bad = int(np.argmin(finite))
        raise MeshError(f"triangle {bad // 3}: non-finite coordinate {corners[bad].tolist()}",
                        path=str(path))
    corners = corners + 0.0  # -0.0 and 0.0 are the same point
    unique, first, inverse = np.unique(corners, axis=0, return_index=True, return_inverse=True)
    order = np.argsort(first, kind="stable")  # number vertices by first appearance
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    faces = rank[inverse.ravel()].reshape(-1, 3)
    return MeshArrays(unique[order], faces, name=identifier(path.stem), source=str(path))


def _load_with_trimesh(path: Path) -> MeshArrays:
    import trimesh

    suffix = path.suffix.lower()
    try:
        loaded = trimesh.load(str(path), force="mesh", process=False)
    except Exception as exc:  # trimesh raises many kinds; name the file and the reason
        raise MeshError(f"cannot read {suffix[1:].upper()} file: {_clip(str(exc), 200)}",
                        path=str(path)) from None
    faces = getattr(loaded, "faces", None)
    vertices = getattr(loaded, "vertices", None)
    if vertices is None or len(vertices) == 0:
        raise MeshError("empty mesh: the file holds no vertices", path=str(path))
    if faces is None or len(faces) == 0:
        raise MeshError("empty mesh: the file holds no faces (a point cloud?)", path=str(path))
    colors = None
    visual = getattr(loaded, "visual", None)
    if getattr(visual, "kind", None) == "vertex":
        colors = np.asarray(visual.vertex_colors, dtype=np.float64) / 255.0
    return MeshArrays(np.asarray(vertices), np.asarray(faces), name=identifier(path.stem),
                      source=str(path), vertex_colors=colors)


def save_mesh(mesh, path: str | os.PathLike) -> None:
    """Write ``mesh``, a :class:`~warpskin.mesh.Mesh`, to ``path``; the format follows the suffix.

    OFF (``COFF`` when the mesh has colours) is written with 17 significant digits, so it loads
    back bit-identical; so is PLY (binary, float64 vertices). OBJ (8 decimals) and GLB
    (float32) keep the vertex order; STL
    stores float32 triangles, so vertices come back in order of first use by the faces, and
    unreferenced ones are lost. The file is written to a temporary file in the same folder
    and renamed, so a failed write never leaves a truncated file nor replaces an existing one.

    Raises:
        MeshError: For an unsupported extension.
        OutputError: For a missing or unwritable folder.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in WRITE_FORMATS:
        raise MeshError(f"cannot write {suffix or '(no extension)'!r}; expected one of "
                        f"{', '.join(sorted(WRITE_FORMATS))}", path=str(path))
    with atomic_write_path(path) as tmp:
        if suffix == ".off":
            _write_off(mesh, tmp)
        elif suffix == ".ply":
            _write_ply(mesh, tmp)
        else:
            import trimesh

            colors = None
            if mesh.vertex_colors is not None and suffix != ".stl":
                colors = np.clip(np.round(mesh.vertex_colors * 255), 0, 255).astype(np.uint8)
            tm = trimesh.Trimesh(np.array(mesh.points), np.array(mesh.faces),
                                 vertex_colors=colors, process=False)
            options = {"include_normals": False} if suffix == ".obj" else {}
            tm.export(str(tmp), file_type=suffix[1:], **options)


def _write_off(mesh, path: Path) -> None:
    colors = mesh.vertex_colors
    header = "COFF" if colors is not None else "OFF"
    polygons = mesh.polygons
    faces = mesh.face_count if polygons is None else len(polygons[0]) - 1
    with open(path, "w", encoding="utf-8") as out:
        out.write(f"{header}\n{mesh.vertex_count} {faces} 0\n")
        if colors is not None:
            if colors.shape[1] == 3:
                colors = np.hstack([colors, np.ones((len(colors), 1))])
            rgba = colors
            np.savetxt(out, np.hstack([mesh.points, rgba]), fmt="%.17g")
        else:
            np.savetxt(out, mesh.points, fmt="%.17g")
        if polygons is None:
            np.savetxt(out, np.hstack([np.full((mesh.face_count, 1), 3), mesh.faces]), fmt="%d")
            return
        offsets, corners = polygons
        out.writelines(f"{stop - start} " + " ".join(map(str, corners[start:stop].tolist()))
                       + "\n" for start, stop in zip(offsets[:-1].tolist(), offsets[1:].tolist()))


def _write_ply(mesh, path: Path) -> None:
    """Write binary little-endian PLY: float64 vertices, 8-bit RGBA colours if any.

    Float64 keeps the round trip bit-identical, even far from the origin.
    """
    colors = mesh.vertex_colors
    fields = [("x", "<f8"), ("y", "<f8"), ("z", "<f8")]
    header = ["ply", "format binary_little_endian 1.0", "comment written by warpskin",
              f"element vertex {mesh.vertex_count}", "property double x", "property double y",
              "property double z"]
    if colors is not None:
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1"), ("alpha", "u1")]
        header += ["property uchar red", "property uchar green", "property uchar blue",
                   "property uchar alpha"]
    header += [f"element face {mesh.face_count}", "property list uchar int vertex_indices",
               "end_header"]
    vertices = np.zeros(mesh.vertex_count, dtype=fields)
    for axis, name in enumerate("xyz"):
        vertices[name] = mesh.points[:, axis]
    if colors is not None:
        rgba = np.ones((mesh.vertex_count, 4))
        rgba[:, : colors.shape[1]] = colors
        rgba = np.clip(np.round(rgba * 255), 0, 255).astype(np.uint8)
        for axis, name in enumerate(("red", "green", "blue", "alpha")):
            vertices[name] = rgba[:, axis]
    faces = np.zeros(mesh.face_count, dtype=[("n", "u1"), ("i", "<i4", (3,))])
    faces["n"] = 3
    faces["i"] = mesh.faces
    with open(path, "wb") as out:
        out.write(("\n".join(header) + "\n").encode("ascii"))
        out.write(vertices.tobytes())
        out.write(faces.tobytes())


