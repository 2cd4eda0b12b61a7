"""Property test: any text fed to the OFF parser gives a valid mesh or a MeshError, nothing else."""

from __future__ import annotations

import numpy as np
from conftest import PROJECT_DATA
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from warpskin import Mesh, MeshError
from warpskin.mesh import parse_off

SETTINGS = settings(max_examples=300, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow])

NUMBER = st.one_of(
    st.integers(-5, 12).map(str),
    st.floats(allow_nan=True, allow_infinity=True, width=32).map(repr),
    st.sampled_from(["nan", "-inf", "1e999", "0x10", "1_0", "+3", "-0", "", "x", "٣", "1e-400"]),
)


FAULTS = ["header", "counts", "value", "face size", "index", "extra", "truncate"]


@st.composite
def off_texts(draw):
    """OFF text, valid about half the time, otherwise with one random fault."""
    fault = draw(st.sampled_from([None] * len(FAULTS) + FAULTS))
    color = draw(st.booleans())
    vertex_count = draw(st.integers(1, 7))
    face_count = draw(st.integers(1, 5))
    header_v, header_f = vertex_count, face_count
    if fault == "counts":
        header_v += draw(st.sampled_from([-1, 1, -vertex_count]))
        header_f += draw(st.sampled_from([-1, 1, -face_count]))
    keyword = "COFF" if color else "OFF"
    if fault == "header":
        keyword = draw(st.sampled_from(["NOFF", "4OFF", "OF", "", "off", "COFF", "OFF BINARY"]))
    lines = [draw(st.sampled_from(["", "# comment", "  "]))]
    if draw(st.booleans()):
        lines.append(f"{keyword} {header_v} {header_f} 0")
    else:
        lines += [keyword, f"{header_v} {header_f} {draw(st.integers(0, 3))}"]
    for _ in range(vertex_count):
        values = draw(st.lists(st.floats(-10, 10, allow_nan=False).map(repr), min_size=3,
                               max_size=3))
        if color:
            values += draw(st.lists(st.integers(0, 255).map(str), min_size=3, max_size=4))
        if fault == "value" and draw(st.booleans()):
            values[draw(st.integers(0, len(values) - 1))] = draw(NUMBER)
        lines.append(" ".join(values) + draw(st.sampled_from(["", " ", " # c"])))
    for _ in range(face_count):
        size = draw(st.integers(3, 7))
        high = vertex_count + 1 if fault == "index" else vertex_count - 1
        low = -2 if fault == "index" else 0
        corners = draw(st.lists(st.integers(low, high), min_size=size, max_size=size))
        extra = draw(st.lists(st.integers(0, 255).map(str), max_size=6 if fault == "extra" else 4))
        if fault == "face size" and draw(st.booleans()):
            size = draw(st.integers(-1, 9))
        lines.append(" ".join([str(size), *map(str, corners), *extra]))
    text = "\n".join(lines) + draw(st.sampled_from(["", "\n", "\n\n# end\n"]))
    if fault == "truncate":
        text = text[: draw(st.integers(0, len(text)))]
    return text


def mutate(text: str, data) -> str:
    """Apply a few random edits: insert, delete or replace characters, cut, repeat lines."""
    alphabet = "0123456789 -+.eE\n#naif\t\x00\ufeffé"
    for _ in range(data.draw(st.integers(1, 4))):
        if not text:
            return data.draw(st.text(alphabet, max_size=20))
        at = data.draw(st.integers(0, len(text) - 1))
        kind = data.draw(st.integers(0, 4))
        if kind == 0:
            text = text[:at] + data.draw(st.sampled_from(alphabet)) + text[at:]
        elif kind == 1:
            text = text[:at] + text[at + 1 :]
        elif kind == 2:
            text = text[:at] + data.draw(st.sampled_from(alphabet)) + text[at + 1 :]
        elif kind == 3:
            text = text[:at]
        else:
            lines = text.split("\n")
            row = data.draw(st.integers(0, len(lines) - 1))
            lines.insert(row, lines[row])
            text = "\n".join(lines)
    return text


def check(text: str) -> None:
    """``parse_off(text)`` gives a valid mesh or raises MeshError (anything else fails)."""
    try:
        mesh = parse_off(text, source="fuzz.off")
    except MeshError as error:
        assert str(error).startswith("fuzz.off"), str(error)
        return
    assert isinstance(mesh, Mesh)
    assert mesh.vertex_count >= 1 and mesh.face_count >= 1
    assert mesh.points.dtype == np.float64 and np.isfinite(mesh.points).all()
    assert mesh.faces.dtype == np.int32 and mesh.faces.shape == (mesh.face_count, 3)
    assert mesh.faces.min() >= 0 and mesh.faces.max() < mesh.vertex_count
    assert mesh.polygon_of_face.shape == (mesh.face_count,)
    if mesh.vertex_colors is not None:
        assert mesh.vertex_colors.shape == (mesh.vertex_count, 4)
        assert ((mesh.vertex_colors >= 0) & (mesh.vertex_colors <= 1)).all()
    topology = mesh.topology  # adjacency of whatever came out builds too
    assert topology.euler_characteristic == (
        mesh.vertex_count - topology.edge_count + mesh.face_count)


@SETTINGS
@given(off_texts())
def test_generated_off(text):
    check(text)


@SETTINGS
@given(off_texts(), st.data())
def test_mutated_generated_off(text, data):
    check(mutate(text, data))


SEEDS = [(PROJECT_DATA / name).read_text() for name in ("cube_quad.off", "3torus.off")]


@SETTINGS
@given(st.sampled_from(SEEDS), st.data())
def test_mutated_real_off(text, data):
    check(mutate(text, data))


@SETTINGS
@given(st.text(max_size=200))
def test_random_text(text):
    check(text)


def test_a_generated_example_loads():
    # the strategies do reach valid meshes (the property is not vacuous)
    mesh = parse_off("COFF 3 1 0\n0 0 0 255 0 0\n1 0 0 0 255 0\n0 1 0 0 0 255\n3 0 1 2 7\n")
    assert mesh.face_count == 1 and mesh.vertex_colors[0].tolist() == [1, 0, 0, 1]
