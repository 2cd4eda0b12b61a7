"""Loading and saving meshes: exact counts on real files, OFF variants, errors, round trips."""

from __future__ import annotations

import re
import struct
import warnings

import numpy as np
import pytest
from conftest import PROJECT_DATA, SHARED_MESHES, require_shared_data, shared_mesh

from warpskin import Mesh, MeshError, MeshWarning
from warpskin.errors import OutputError
from warpskin.io import save_mesh, triangulate_polygon
from warpskin.mesh import load_mesh, parse_off


# -- independent header readers (no code from warpskin.io) -----------------------------------
def off_header_counts(path):
    """``(vertices, triangles, polygon sizes)`` read straight from an OFF file."""
    records = []
    for raw in path.read_text().split("\n"):
        tokens = raw.split("#")[0].split()
        if tokens:
            records.append(tokens)
    header = records[0]
    assert header[0].endswith("OFF")
    if len(header) > 1:
        counts, body = header[1:], records[1:]
    else:
        counts, body = records[1], records[2:]
    v, f = int(counts[0]), int(counts[1])
    sizes = [int(r[0]) for r in body[v : v + f]]
    assert len(sizes) == f
    return v, sum(n - 2 for n in sizes), sizes


def ply_header_counts(path):
    header = path.read_bytes().split(b"end_header")[0].decode("ascii")
    v = int(re.search(r"element vertex (\d+)", header).group(1))
    f = int(re.search(r"element face (\d+)", header).group(1))
    return v, f


OFF_FILES = [
    "3torus.off", "armadillo.off", "cactus.off", "cow.off", "cube_quad.off", "dodec.off",
    "double-torus-example.off", "elephant-with-holes.off", "fandisk.off", "knot1.off",
    "pig.off", "sphere.off",
]


def test_every_shared_mesh_is_covered():
    require_shared_data()
    names = {p.name for p in SHARED_MESHES.iterdir()}
    assert names == set(OFF_FILES) | {"dragon_100k.ply", "pig_cartoon.stl"}


@pytest.mark.parametrize("name", OFF_FILES)
def test_off_counts_match_header(name):
    path = shared_mesh(name)
    vertices, triangles, sizes = off_header_counts(path)
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always", MeshWarning)  # only the duplicates of two files
        mesh = load_mesh(path)
    coincident = {"cow.off": 1, "elephant-with-holes.off": 65}.get(name)
    expected = [] if coincident is None else [f"{coincident} coincident vertex(es)"]
    assert [str(w.message).split(": ", 1)[1][: len(e)] for w, e in zip(record, expected)] \
        == expected and len(record) == len(expected)
    assert mesh.vertex_count == vertices
    assert mesh.face_count == triangles
    assert np.bincount(mesh.polygon_of_face).tolist() == [n - 2 for n in sizes]
    assert mesh.faces.dtype == np.int32 and mesh.points.dtype == np.float64
    assert mesh.name.isidentifier()


def test_documented_counts():
    # the numbers of the data README, independent of any parser
    assert load_mesh(shared_mesh("pig.off")).face_count == 891
    assert load_mesh(shared_mesh("cow.off")).vertex_count == 2904
    assert load_mesh(shared_mesh("cactus.off")).face_count == 1236
    assert load_mesh(shared_mesh("dodec.off")).face_count == 12 * 3


def test_dragon_ply_counts_and_unreferenced_warning():
    path = shared_mesh("dragon_100k.ply")
    vertices, faces = ply_header_counts(path)
    with pytest.warns(MeshWarning, match=r"43 unreferenced vertex"):
        mesh = load_mesh(path)
    assert (mesh.vertex_count, mesh.face_count) == (vertices, faces) == (100250, 202520)


def test_stl_merges_coincident_corners():
    path = shared_mesh("pig_cartoon.stl")
    (triangles,) = struct.unpack("<I", path.read_bytes()[80:84])
    mesh = load_mesh(path)
    assert mesh.face_count == triangles == 16848
    assert mesh.vertex_count == 8642
    # every triangle's corners are the file's corners, in the file's order
    data = np.frombuffer(path.read_bytes()[84:], dtype=np.dtype(
        [("n", "<f4", 3), ("p", "<f4", (3, 3)), ("attr", "<u2")]))
    assert np.array_equal(mesh.points[mesh.faces], data["p"].astype(np.float64))
    # vertices are numbered by first use
    first_use = np.unique(mesh.faces.ravel(), return_index=True)[1]
    assert np.all(np.diff(first_use) > 0)


def test_coff_colours_kept():
    path = shared_mesh("cactus.off")
    lines = [line.split() for line in path.read_text().splitlines()[2:5]]
    mesh = load_mesh(path)
    assert mesh.vertex_colors.shape == (620, 4)
    for row, tokens in enumerate(lines):
        assert np.allclose(mesh.points[row], [float(t) for t in tokens[:3]])
        assert np.allclose(mesh.vertex_colors[row], [int(t) / 255 for t in tokens[3:7]])


def test_double_torus_mixed_polygons():
    path = shared_mesh("double-torus-example.off")
    _, triangles, sizes = off_header_counts(path)
    assert set(sizes) == {4, 5, 6, 7}
    mesh = load_mesh(path)
    assert mesh.face_count == triangles
    # every triangle uses only corners of its polygon
    records = [r.split() for r in path.read_text().splitlines() if r.split()]
    polygons = [[int(t) for t in r[1:]] for r in records[2 + 231 :]]
    for triangle, polygon in zip(mesh.faces, mesh.polygon_of_face):
        assert set(triangle.tolist()) <= set(polygons[polygon])
    assert mesh.topology.is_closed  # the polygons' triangulations stitch into a closed surface


def test_project_data_copies_are_the_shared_files():
    for name in ["pig.off", "cow.off", "sphere.off", "3torus.off", "cube_quad.off"]:
        shared = shared_mesh(name)
        assert (PROJECT_DATA / name).read_bytes() == shared.read_bytes()


# -- ear clipping ------------------------------------------------------------------------------
def shoelace(xy):
    x, y = xy[:, 0], xy[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def triangle_areas(xy, triangles):
    a, b, c = (xy[np.asarray(triangles)[:, k]] for k in range(3))
    ab, ac = b - a, c - a
    return 0.5 * (ab[:, 0] * ac[:, 1] - ab[:, 1] * ac[:, 0])


# A counter-clockwise "comb": non-convex, and a fan from corner 0 would leave the polygon.
COMB = np.array([[0, 0], [6, 0], [6, 3], [5, 3], [5, 1], [4, 1], [4, 3], [3, 3], [3, 1], [2, 1],
                 [2, 3], [1, 3], [1, 1], [0, 1]], dtype=float)


def test_ear_clipping_nonconvex_polygon():
    points = np.column_stack([COMB, np.zeros(len(COMB))])
    corners = list(range(len(COMB)))
    fan = [[0, i, i + 1] for i in range(1, len(COMB) - 1)]
    assert (triangle_areas(COMB, fan) < 0).any()  # the naive fan flips triangles here
    triangles = triangulate_polygon(points, corners)
    assert len(triangles) == len(COMB) - 2
    areas = triangle_areas(COMB, triangles)
    assert np.all(areas > 0)  # winding kept, none flipped
    assert np.isclose(areas.sum(), shoelace(COMB))  # area preserved
    edges = {tuple(sorted(e)) for t in triangles
             for e in ((t[0], t[1]), (t[1], t[2]), (t[2], t[0]))}
    assert all(tuple(sorted((k, (k + 1) % len(COMB)))) in edges for k in corners)


def test_ear_clipping_in_3d_keeps_the_normal(rng):
    # the comb rotated in space and clockwise-indexed: triangles follow the polygon's normal
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    points = np.column_stack([COMB, np.zeros(len(COMB))]) @ q.T + rng.normal(size=3)
    corners = list(range(len(COMB)))[::-1]
    triangles = np.asarray(triangulate_polygon(points, corners))
    normal = -q[:, 2]  # the reversed polygon faces the other way
    p = points[triangles]
    cross = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    assert np.all(cross @ normal > 0)
    assert np.isclose(0.5 * np.linalg.norm(cross, axis=1).sum(), shoelace(COMB))


def test_polygon_triangles_in_off_file(tmp_path):
    rows = "\n".join(f"{x} {y} 0" for x, y in COMB)
    path = tmp_path / "comb.off"
    corners = " ".join(map(str, range(len(COMB))))
    path.write_text(f"OFF\n{len(COMB)} 1 0\n{rows}\n{len(COMB)} {corners}\n")
    mesh = load_mesh(path)
    assert mesh.face_count == len(COMB) - 2
    assert np.all(triangle_areas(COMB, mesh.faces) > 0)


# -- OFF variants -------------------------------------------------------------------------------
def test_off_variants():
    text = ("# a comment\nOFF 4 2 0 # counts on the header line\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n"
            "3 0 1 2\n3 0 2 3 255 0 0\n")
    mesh = parse_off(text)
    assert (mesh.vertex_count, mesh.face_count) == (4, 2)
    noff = "NOFF\n3 1\n0 0 0 0 0 1\n1 0 0 0 0 1\n0 1 0 0 0 1\n3 0 1 2\n"
    assert np.array_equal(parse_off(noff).points[1], [1, 0, 0])
    coff = "COFF\n3 1 0\n0 0 0 1 0 0\n1 0 0 0 1 0 0.5\n0 1 0 0 0 1\n3 0 1 2\n"
    colours = parse_off(coff).vertex_colors
    assert np.allclose(colours, [[1, 0, 0, 1], [0, 1, 0, 0.5], [0, 0, 1, 1]])
    crlf = "OFF\r\n3 1 0\r\n0 0 0\r\n1 0 0\r\n0 1 0\r\n3 0 1 2\r\n"
    assert parse_off(crlf).face_count == 1


# -- bad input ---------------------------------------------------------------------------------
TRI = "0 0 0\n1 0 0\n0 1 0\n"
BAD_OFF = [
    # (case, text, message pattern, line)
    ("truncated vertices", "OFF\n3 1 0\n0 0 0\n1 0 0\n", r"truncated file.*3 vertices", 4),
    ("truncated faces", "OFF\n3 2 0\n" + TRI + "3 0 1 2\n", r"truncated file.*2 faces", 6),
    ("no counts", "OFF\n", r"truncated file: expected", 1),
    ("too many vertices announced", "OFF\n4 1 0\n" + TRI + "3 0 1 2\n",
     r"vertex 3: expected 3 values, found 4 \(does the header announce too many", 6),
    ("too few vertices announced", "OFF\n2 1 0\n0 0 0\n1 0 0\n0.5 1 0\n3 0 1 2\n",
     r"face 0: the corner count must be an integer.*too few vertices", 5),
    ("more data than announced", "OFF\n3 1 0\n" + TRI + "3 0 1 2\n3 0 1 2\n",
     r"more data than the header", 7),
    ("index out of range", "OFF\n3 1 0\n" + TRI + "3 0 1 3\n",
     r"face 0: vertex index 3 out of range \[0, 3\)", 6),
    ("negative index", "OFF\n3 1 0\n" + TRI + "3 0 -1 2\n", r"face 0: negative vertex index -1", 6),
    ("nan coordinate", "OFF\n3 1 0\n0 0 0\n1 nan 0\n0 1 0\n3 0 1 2\n",
     r"vertex 1: non-finite value", 4),
    ("inf coordinate", "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 -inf\n3 0 1 2\n",
     r"vertex 2: non-finite value", 5),
    ("overflowing coordinate", "OFF\n3 1 0\n0 0 1e999\n1 0 0\n0 1 0\n3 0 1 2\n",
     r"vertex 0: non-finite value", 3),
    ("text coordinate", "OFF\n3 1 0\n0 0 0\n1 x 0\n0 1 0\n3 0 1 2\n", r"vertex 1: non-numeric", 4),
    ("zero vertices", "OFF\n0 0 0\n", r"empty mesh: the header announces 0 vertices", 2),
    ("zero faces", "OFF\n3 0 0\n" + TRI, r"empty mesh: the header announces 0 faces", 2),
    ("empty file", "", r"empty file", None),
    ("comments only", "# nothing\n\n", r"empty file", None),
    ("bad header", "PLY\n3 1 0\n" + TRI + "3 0 1 2\n", r"expected an OFF header", 1),
    ("4D OFF", "4OFF\n3 1 0\n", r"only 3-dimensional", 1),
    ("binary OFF", "OFF BINARY\n", r"binary OFF is not supported", 1),
    ("negative count", "OFF\n3 -1 0\n", r"negative count", 2),
    ("float count", "OFF\n3.0 1 0\n", r"counts must be integers", 2),
    ("too many counts", "OFF\n3 1 0 7\n", r"expected counts", 2),
    ("two-corner face", "OFF\n3 1 0\n" + TRI + "2 0 1\n", r"face 0: a face needs at least 3", 6),
    ("short face", "OFF\n3 1 0\n" + TRI + "4 0 1 2\n",
     r"face 0: expected 4 vertex indices, found 3", 6),
    ("float index", "OFF\n3 1 0\n" + TRI + "3 0 1.5 2\n",
     r"face 0: vertex indices must be integers", 6),
    ("junk after face", "OFF\n3 1 0\n" + TRI + "3 0 1 2 1 2 3 4 5\n",
     r"at most a 4-value colour", 6),
    ("COFF without colour", "COFF\n3 1 0\n" + TRI + "3 0 1 2\n",
     r"vertex 0: expected 6 or 7 values", 3),
    ("COFF colour above 255", "COFF\n3 1 0\n0 0 0 9 9 300\n1 0 0 9 9 9\n0 1 0 9 9 9\n3 0 1 2\n",
     r"vertex 0: colour value above 255", 3),
    ("COFF negative colour", "COFF\n3 1 0\n0 0 0 -1 0 0\n1 0 0 0 0 0\n0 1 0 0 0 0\n3 0 1 2\n",
     r"vertex 0: negative colour", 3),
]


@pytest.mark.parametrize("case, text, pattern, line", BAD_OFF, ids=[c[0] for c in BAD_OFF])
def test_bad_off_names_file_and_line(tmp_path, case, text, pattern, line):
    path = tmp_path / "bad.off"
    path.write_text(text)
    with pytest.raises(MeshError, match=pattern) as info:
        load_mesh(path)
    assert str(info.value).startswith(str(path) + ":")
    assert info.value.path == str(path)
    assert info.value.line == line
    if line is not None:
        assert str(info.value).startswith(f"{path}:{line}: ")


def test_parse_off_without_source_still_names_the_line():
    with pytest.raises(MeshError, match=r"^<text>:6: face 0: negative vertex index"):
        parse_off("OFF\n3 1 0\n" + TRI + "3 0 -1 2\n")


@pytest.mark.parametrize("suffix", [".off", ".ply", ".stl", ".obj", ".glb"])
def test_binary_garbage(tmp_path, rng, suffix):
    path = tmp_path / f"garbage{suffix}"
    path.write_bytes(bytes(rng.integers(0, 256, 4096, dtype=np.uint8)))
    with pytest.raises(MeshError) as info:
        load_mesh(path)
    assert str(path) in str(info.value)


def test_non_utf8_off(tmp_path):
    path = tmp_path / "latin.off"
    path.write_bytes(b"OFF\n3 1 0\n0 0 0\n1 0 0 \xff\n0 1 0\n3 0 1 2\n")
    with pytest.raises(MeshError, match=r"latin.off:4: not a text OFF file"):
        load_mesh(path)


def test_missing_file_folder_and_format(tmp_path):
    with pytest.raises(MeshError, match=r"nope.off: no such file"):
        load_mesh(tmp_path / "nope.off")
    folder = tmp_path / "folder.off"
    folder.mkdir()
    with pytest.raises(MeshError, match=r"not a regular file"):
        load_mesh(folder)
    (tmp_path / "mesh.xyz").write_text("1 2 3\n")
    with pytest.raises(MeshError, match=r"unsupported mesh format '.xyz'; expected one of"):
        load_mesh(tmp_path / "mesh.xyz")
    with pytest.raises(MeshError, match=r"no extension"):
        load_mesh(tmp_path / "mesh")


def ascii_ply(points, faces):
    head = (f"ply\nformat ascii 1.0\nelement vertex {len(points)}\nproperty float x\n"
            f"property float y\nproperty float z\nelement face {len(faces)}\n"
            "property list uchar int vertex_indices\nend_header\n")
    body = "".join(" ".join(map(str, p)) + "\n" for p in points)
    return head + body + "".join("3 " + " ".join(map(str, f)) + "\n" for f in faces)


def test_bad_ply_contents(tmp_path):
    path = tmp_path / "bad.ply"
    path.write_text(ascii_ply([[0, 0, 0], [1, "nan", 0], [0, 1, 0]], [[0, 1, 2]]))
    with pytest.raises(MeshError, match=r"bad.ply: vertex 1 has a non-finite coordinate"):
        load_mesh(path)
    path.write_text(ascii_ply([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 7]]))
    with pytest.raises(MeshError, match=r"bad.ply: face 0 has vertex index out of range"):
        load_mesh(path)
    path.write_text(ascii_ply([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, -1, 2]]))
    with pytest.raises(MeshError, match=r"bad.ply: face 0 has vertex index out of range"):
        load_mesh(path)
    path.write_text(ascii_ply([[0, 0, 0], [1, 0, 0], [0, 1, 0]], []))
    with pytest.raises(MeshError, match=r"bad.ply: empty mesh"):
        load_mesh(path)


def test_stl_nan_and_empty(tmp_path):
    path = tmp_path / "bad.stl"
    path.write_text("solid s\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 nan 0\n"
                    "vertex 0 1 0\nendloop\nendfacet\nendsolid s\n")
    with pytest.raises(MeshError, match=r"bad.stl: triangle 0: non-finite"):
        load_mesh(path)
    path.write_bytes(b"\0" * 80 + struct.pack("<I", 0))
    with pytest.raises(MeshError, match=r"bad.stl"):
        load_mesh(path)


def test_obj_without_faces(tmp_path):
    path = tmp_path / "points.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n")
    with pytest.raises(MeshError, match=r"points.obj: empty mesh"):
        load_mesh(path)


def test_warnings_for_degenerate_and_unreferenced(tmp_path):
    path = tmp_path / "odd.off"
    path.write_text("OFF\n6 3 0\n0 0 0\n1 0 0\n0 1 0\n2 0 0\n5 5 5\n6 6 6\n"
                    "3 0 1 2\n3 0 1 3\n3 2 2 1\n")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        mesh = load_mesh(path)
    messages = sorted(str(w.message) for w in caught if issubclass(w.category, MeshWarning))
    assert messages == [f"{path}: 2 degenerate face(s) (repeated vertex or zero area)",
                        f"{path}: 2 unreferenced vertex(es) (used by no face)"]
    with pytest.warns(MeshWarning):
        assert mesh.check() == {"degenerate_faces": 2, "unreferenced_vertices": 2}
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        load_mesh(path, check=False)


# -- round trips ---------------------------------------------------------------------------------
@pytest.fixture
def pig():
    return load_mesh(PROJECT_DATA / "pig.off")


def test_round_trip_off_is_exact(tmp_path, rng):
    points = rng.normal(size=(50, 3))
    faces = rng.integers(0, 50, size=(80, 3))
    mesh = Mesh(points, faces)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MeshWarning)
        mesh.save(tmp_path / "m.off")
        back = load_mesh(tmp_path / "m.off")
    assert np.array_equal(back.points, points)  # 17 digits: bit-identical
    assert np.array_equal(back.faces, faces)


def test_round_trip_coff_keeps_colours(tmp_path):
    mesh = load_mesh(shared_mesh("cactus.off"))
    mesh.save(tmp_path / "c.off")
    assert (tmp_path / "c.off").read_text().startswith("COFF\n")
    back = load_mesh(tmp_path / "c.off")
    assert np.array_equal(back.points, mesh.points)
    assert np.allclose(back.vertex_colors, mesh.vertex_colors)


@pytest.mark.parametrize("suffix", [".obj", ".ply", ".glb"])
def test_round_trip_keeps_vertex_order(tmp_path, pig, suffix):
    pig.save(tmp_path / f"pig{suffix}")
    back = load_mesh(tmp_path / f"pig{suffix}")
    assert np.array_equal(back.faces, pig.faces)
    if suffix == ".obj":  # 8 decimals
        assert np.abs(back.points - pig.points).max() <= 5e-9
    elif suffix == ".ply":  # float64 storage (issue 15: far-from-origin meshes)
        assert np.array_equal(back.points, pig.points)
    else:  # float32 storage
        assert np.array_equal(back.points, pig.points.astype(np.float32).astype(np.float64))


def test_round_trip_stl_first_use_order(tmp_path, rng):
    # STL keeps no vertex list: renumber the pig by first use, then the round trip is exact
    pig = load_mesh(PROJECT_DATA / "pig.off")
    _, first = np.unique(pig.faces.ravel(), return_index=True)
    order = np.argsort(first)
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    points = pig.points[order].astype(np.float32).astype(np.float64)
    mesh = Mesh(points, rank[pig.faces])
    mesh.save(tmp_path / "pig.stl")
    back = load_mesh(tmp_path / "pig.stl")
    assert np.array_equal(back.points, mesh.points)
    assert np.array_equal(back.faces, mesh.faces)


def test_save_errors(tmp_path, pig):
    with pytest.raises(MeshError, match=r"cannot write '.xyz'"):
        save_mesh(pig, tmp_path / "pig.xyz")
    with pytest.raises(OutputError, match=r"does not exist"):
        save_mesh(pig, tmp_path / "missing" / "pig.off")
    target = tmp_path / "keep.off"
    target.write_text("old")
    with pytest.raises(MeshError):
        save_mesh(pig, tmp_path / "keep.gltf")
    assert target.read_text() == "old"
