"""Reading and writing meshes.

OFF is parsed here in full (``OFF``/``COFF``/``NOFF``/``STOFF`` headers, comments, counts on the
header line, per-vertex and per-face colours, polygons of any size triangulated by ear
clipping). OBJ, PLY, STL and GLB go through trimesh. Every problem is reported as a
:class:`~warpskin.errors.MeshError` naming the file and, for OFF, the line.

Files are read in their own coordinates and vertex order; only STL (a triangle soup with no
shared vertices) has coincident vertices merged.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np

from .atomic import atomic_write_path
from .errors import MeshError
from .mesh import Mesh

__all__ = ["load_mesh", "save_mesh", "parse_off", "triangulate_polygon"]

TRIMESH_FORMATS = {".obj", ".ply", ".stl", ".glb", ".gltf"}
SUPPORTED_FORMATS = {".off", *TRIMESH_FORMATS}
_HEADER = re.compile(r"^(ST)?(C)?(N)?(4)?(n)?OFF$")


def load_mesh(path: str | os.PathLike, *, check: bool = True) -> Mesh:
    """Load a triangle mesh from a file.

    Args:
        path: An ``.off``, ``.obj``, ``.ply``, ``.stl``, ``.glb`` or ``.gltf`` file.
        check: Warn (:class:`~warpskin.errors.MeshWarning`) about degenerate faces and
            unreferenced vertices, with counts.

    Returns:
        The mesh, its polygons triangulated. ``Mesh.vertex_colors`` holds COFF colours.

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
    if not path.is_file():
        raise MeshError("no such file", path=str(path))
    if suffix == ".off":
        try:
            text = path.read_text(encoding="utf-8", errors="strict")
        except UnicodeDecodeError as exc:
            raise MeshError(f"not a text OFF file (binary OFF is unsupported): {exc.reason}",
                            path=str(path)) from None
        mesh = parse_off(text, source=str(path))
    else:
        mesh = _load_with_trimesh(path)
    if check:
        mesh.check()
    return mesh


def parse_off(text: str, *, source: str | None = None, name: str | None = None) -> Mesh:
    """Parse the text of an OFF file.

    Args:
        text: The file's contents.
        source: File name for error messages.
        name: Mesh name; defaults to the file's stem.

    Returns:
        The triangulated mesh.

    Raises:
        MeshError: On a bad header, wrong counts, a truncated file, non-numeric or non-finite
            values, or face indices out of range; the message names the line.
    """
    # Tokens per meaningful line, with 1-based line numbers; '#' starts a comment.
    lines: list[tuple[int, list[str]]] = []
    for number, raw in enumerate(text.splitlines(), start=1):
        tokens = raw.split("#", 1)[0].split()
        if tokens:
            lines.append((number, tokens))
    if not lines:
        raise MeshError("empty file: expected an 'OFF' header", path=source)

    number, tokens = lines[0]
    match = _HEADER.match(tokens[0])
    if not match:
        raise MeshError(f"expected an OFF header (OFF, COFF, NOFF, ...), found {tokens[0]!r}",
                        path=source, line=number)
    has_texcoord, has_color, has_normal, has_dim4, has_ndim = match.groups()
    if has_dim4 or has_ndim:
        raise MeshError(f"{tokens[0]!r}: only 3-dimensional OFF is supported", path=source,
                        line=number)
    rest = tokens[1:]
    if rest and rest[0].upper() == "BINARY":
        raise MeshError("binary OFF is not supported; convert it to text OFF", path=source,
                        line=number)
    cursor = 1
    if not rest:
        if len(lines) < 2:
            raise MeshError("truncated file: expected 'vertices faces edges' counts after the "
                            "header", path=source, line=number)
        number, rest = lines[1]
        cursor = 2
    if len(rest) < 2:
        raise MeshError(f"expected 'vertices faces [edges]' counts, found {' '.join(rest)!r}",
                        path=source, line=number)
    try:
        counts = [int(token) for token in rest[:3]]
    except ValueError:
        raise MeshError(f"counts must be integers, found {' '.join(rest)!r}", path=source,
                        line=number) from None
    vertex_count, face_count = counts[0], counts[1]
    if vertex_count < 0 or face_count < 0:
        raise MeshError(f"negative count in header: {' '.join(rest)!r}", path=source, line=number)
    if vertex_count == 0:
        raise MeshError("mesh has no vertices (header says 0)", path=source, line=number)
    if face_count == 0:
        raise MeshError("mesh has no faces (header says 0)", path=source, line=number)

    vertex_lines = lines[cursor : cursor + vertex_count]
    if len(vertex_lines) < vertex_count:
        last = lines[-1][0]
        raise MeshError(f"truncated file: header announces {vertex_count} vertices, found "
                        f"{len(vertex_lines)}", path=source, line=last)
    face_lines = lines[cursor + vertex_count : cursor + vertex_count + face_count]
    if len(face_lines) < face_count:
        last = lines[-1][0]
        raise MeshError(f"truncated file: header announces {face_count} faces, found "
                        f"{len(face_lines)}", path=source, line=last)
    extra = lines[cursor + vertex_count + face_count :]
    if extra:
        raise MeshError(f"more data than the header announces ({vertex_count} vertices, "
                        f"{face_count} faces)", path=source, line=extra[0][0])

    points, colors = _parse_off_vertices(vertex_lines, bool(has_normal), bool(has_color),
                                         bool(has_texcoord), source)
    triangles, polygon_of_face = _parse_off_faces(face_lines, points, source)
    stem = name or (Path(source).stem if source else "mesh")
    return Mesh(points, triangles, vertex_colors=colors, name=_prim_name(stem), source=source,
                polygon_of_face=polygon_of_face)


def _parse_off_vertices(lines, has_normal, has_color, has_texcoord, source):
    points = np.empty((len(lines), 3), dtype=np.float64)
    colors = [] if has_color else None
    needed = 3 + (3 if has_normal else 0)
    for row, (number, tokens) in enumerate(lines):
        if len(tokens) < 3:
            raise MeshError(f"vertex {row}: expected 3 coordinates, found {len(tokens)}",
                            path=source, line=number)
        try:
            values = [float(token) for token in tokens]
        except ValueError:
            raise MeshError(f"vertex {row}: non-numeric value in {' '.join(tokens)!r}",
                            path=source, line=number) from None
        if not all(np.isfinite(values[:3])):
            raise MeshError(f"vertex {row}: non-finite coordinate {tokens[:3]}", path=source,
                            line=number)
        points[row] = values[:3]
        if colors is not None:
            rgba = values[needed : len(values) - (2 if has_texcoord else 0)]
            if len(rgba) not in (3, 4):
                raise MeshError(f"vertex {row}: COFF expects 3 or 4 colour values, found "
                                f"{len(rgba)}", path=source, line=number)
            colors.append(rgba + [255.0 if any(c > 1 for c in rgba) else 1.0] * (4 - len(rgba)))
    if colors is not None:
        colors = np.asarray(colors, dtype=np.float64)
        if (colors > 1).any():  # integer 0..255 colours
            colors = colors / 255.0
        colors = np.clip(colors, 0.0, 1.0)
    return points, colors


def _parse_off_faces(lines, points, source):
    vertex_count = points.shape[0]
    triangles: list[list[int]] = []
    polygon_of_face: list[int] = []
    for row, (number, tokens) in enumerate(lines):
        try:
            size = int(tokens[0])
            corners = [int(token) for token in tokens[1 : 1 + size]]
        except ValueError:
            raise MeshError(f"face {row}: vertex indices must be integers, found "
                            f"{' '.join(tokens)!r}", path=source, line=number) from None
        if size < 3:
            raise MeshError(f"face {row}: a face needs at least 3 vertices, found {size}",
                            path=source, line=number)
        if len(corners) < size:
            raise MeshError(f"face {row}: expected {size} vertex indices, found {len(corners)}",
                            path=source, line=number)
        for corner in corners:
            if corner < 0 or corner >= vertex_count:
                raise MeshError(f"face {row}: vertex index {corner} out of range "
                                f"[0, {vertex_count})", path=source, line=number)
        if size == 3:
            triangles.append(corners)
        else:
            triangles.extend(triangulate_polygon(points, corners))
            polygon_of_face.extend([row] * (size - 2))
            continue
        polygon_of_face.append(row)
    faces = np.asarray(triangles, dtype=np.int32).reshape(-1, 3)
    return faces, np.asarray(polygon_of_face, dtype=np.int32)


def triangulate_polygon(points: np.ndarray, corners: list[int]) -> list[list[int]]:
    """Cut a simple polygon into ``n − 2`` triangles by ear clipping.

    The polygon is projected on the plane of its Newell normal; an ear is a corner whose
    triangle turns the polygon's way and contains no other corner. If no ear is found (a
    self-intersecting or degenerate polygon) the rest is cut as a fan.

    Args:
        points: ``(V, 3)`` vertex positions.
        corners: The polygon's vertex indices in order (counter-clockwise seen from outside).

    Returns:
        ``n − 2`` triangles, each a list of three vertex indices, with the polygon's winding.
    """
    ring = list(corners)
    if len(ring) == 3:
        return [ring]
    p = points[ring]
    normal = np.cross(p, np.roll(p, -1, axis=0)).sum(axis=0)  # Newell's method
    axis = int(np.argmax(np.abs(normal)))
    u, v = [(1, 2), (2, 0), (0, 1)][axis]
    sign = 1.0 if normal[axis] >= 0 else -1.0
    xy = {index: (points[index][u], points[index][v]) for index in ring}

    def turn(a, b, c):
        (ax, ay), (bx, by), (cx, cy) = xy[a], xy[b], xy[c]
        return sign * ((bx - ax) * (cy - ay) - (by - ay) * (cx - ax))

    triangles = []
    while len(ring) > 3:
        n = len(ring)
        for k in range(n):
            a, b, c = ring[k - 1], ring[k], ring[(k + 1) % n]
            if turn(a, b, c) <= 0:
                continue
            others = (q for q in ring if q not in (a, b, c))
            if any(turn(a, b, q) >= 0 and turn(b, c, q) >= 0 and turn(c, a, q) >= 0
                   for q in others):
                continue
            triangles.append([a, b, c])
            del ring[k]
            break
        else:  # no ear: degenerate or self-intersecting polygon
            triangles.extend([ring[0], ring[i], ring[i + 1]] for i in range(1, len(ring) - 1))
            return triangles
    triangles.append(ring)
    return triangles


def _load_with_trimesh(path: Path) -> Mesh:
    import trimesh

    suffix = path.suffix.lower()
    try:
        loaded = trimesh.load(str(path), force="mesh", process=suffix == ".stl")
    except Exception as exc:  # trimesh raises many kinds; name the file and the reason
        raise MeshError(f"cannot read {suffix[1:].upper()} file: {exc}", path=str(path)) from None
    faces = getattr(loaded, "faces", None)
    vertices = getattr(loaded, "vertices", None)
    if faces is None or vertices is None or len(vertices) == 0:
        raise MeshError("file holds no mesh vertices", path=str(path))
    if len(faces) == 0:
        raise MeshError("file holds no faces (a point cloud?)", path=str(path))
    colors = None
    visual = getattr(loaded, "visual", None)
    if getattr(visual, "kind", None) == "vertex":
        colors = np.asarray(visual.vertex_colors, dtype=np.float64) / 255.0
    return Mesh(np.asarray(vertices), np.asarray(faces), vertex_colors=colors,
                name=_prim_name(path.stem), source=str(path))


def save_mesh(mesh: Mesh, path: str | os.PathLike) -> None:
    """Write ``mesh`` to ``path``; the format follows the extension.

    The file is written to a temporary file in the same folder and renamed, so a failed write
    never leaves a truncated file nor replaces an existing one.

    Raises:
        MeshError: For an unsupported extension or an unwritable folder.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in SUPPORTED_FORMATS:
        raise MeshError(f"cannot write {suffix or '(no extension)'!r}; expected one of "
                        f"{', '.join(sorted(SUPPORTED_FORMATS))}", path=str(path))
    with atomic_write_path(path) as tmp:
        if suffix == ".off":
            _write_off(mesh, tmp)
        else:
            import trimesh

            colors = None
            if mesh.vertex_colors is not None:
                colors = np.clip(np.round(mesh.vertex_colors * 255), 0, 255).astype(np.uint8)
            tm = trimesh.Trimesh(mesh.points, mesh.faces, vertex_colors=colors, process=False)
            tm.export(str(tmp), file_type=suffix[1:])


def _write_off(mesh: Mesh, path: Path) -> None:
    colors = mesh.vertex_colors
    header = "COFF" if colors is not None else "OFF"
    with open(path, "w", encoding="utf-8") as out:
        out.write(f"{header}\n{mesh.vertex_count} {mesh.face_count} 0\n")
        if colors is not None:
            rgba = colors if colors.shape[1] == 4 else np.hstack([colors, np.ones((len(colors), 1))])
            np.savetxt(out, np.hstack([mesh.points, rgba]), fmt="%.9g")
        else:
            np.savetxt(out, mesh.points, fmt="%.9g")
        np.savetxt(out, np.hstack([np.full((mesh.face_count, 1), 3), mesh.faces]), fmt="%d")


def _prim_name(stem: str) -> str:
    """A valid USD prim name derived from a file stem."""
    name = re.sub(r"[^A-Za-z0-9_]", "_", stem) or "mesh"
    return name if not name[0].isdigit() else f"_{name}"
