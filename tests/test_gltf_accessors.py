"""Every glTF accessor form decoded by ``warpskin.importers._gltf_accessors`` against numpy.

Each test writes the bytes itself (``gltf_builder``) from known arrays and compares what the
reader returns with the arrays, or with the spec's normalization formulas applied in the test.
"""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest
from gltf_builder import GltfBuilder

from warpskin.character import CharacterError
from warpskin.importers._gltf_accessors import AccessorReader
from warpskin.importers.gltf import read_gltf_document


def reader_for(b: GltfBuilder, tmp_path, suffix=".glb", external=False) -> AccessorReader:
    path = b.write(tmp_path / f"a{suffix}", external=external)
    doc, blob = read_gltf_document(path)
    return AccessorReader(doc, path, blob)


@pytest.mark.parametrize("suffix,external", [(".glb", False), (".gltf", False), (".gltf", True)])
def test_float_vectors_from_every_container(tmp_path, rng, suffix, external):
    values = rng.normal(size=(7, 3)).astype(np.float32)
    b = GltfBuilder()
    a = b.accessor(values)
    s = b.accessor(np.arange(5.0))
    reader = reader_for(b, tmp_path, suffix, external)
    np.testing.assert_array_equal(reader.read(a), values.astype(np.float64))
    np.testing.assert_array_equal(reader.read(s)[:, 0], np.arange(5.0))


@pytest.mark.parametrize("component", ["u1", "u2", "i1", "i2"])
def test_normalized_integers_follow_the_spec_table(tmp_path, component):
    dtype = np.dtype("<" + component)
    info = np.iinfo(dtype)
    codes = np.array([[info.min, info.min + 1, 0, info.max],
                      [1, 2, info.max // 2, info.max - 1]], dtype=dtype)
    b = GltfBuilder()
    view = b.view(codes.tobytes())
    a = b.accessor(codes, component=component, normalized=True, view=view)
    raw = b.accessor(codes, component=component, view=view)
    reader = reader_for(b, tmp_path)
    # spec: unsigned c / (2^n - 1); signed max(c / (2^(n-1) - 1), -1)
    if info.min < 0:
        expected = np.maximum(codes.astype(np.float64) / info.max, -1.0)
    else:
        expected = codes.astype(np.float64) / info.max
    np.testing.assert_allclose(reader.read(a), expected, rtol=0, atol=1e-15)
    assert reader.read(a).min() >= (-1.0 if info.min < 0 else 0.0)
    np.testing.assert_array_equal(reader.read(raw), codes.astype(np.int64))
    np.testing.assert_array_equal(reader.read(a, raw=True), codes.astype(np.int64))


def test_unsigned_int_and_integers_are_exact(tmp_path):
    values = np.array([0, 1, 70000, 2**32 - 1], dtype=np.uint32)
    b = GltfBuilder()
    a = b.accessor(values, component="u4")
    reader = reader_for(b, tmp_path)
    np.testing.assert_array_equal(reader.read(a)[:, 0], values.astype(np.int64))


@pytest.mark.parametrize("pad", [0, 8])
def test_interleaved_byte_stride(tmp_path, rng, pad):
    pos = rng.normal(size=(6, 3)).astype(np.float32)
    joints = rng.integers(0, 200, size=(6, 4))
    weights = rng.uniform(size=(6, 4))
    b = GltfBuilder()
    ap, aj, aw = b.interleaved([(pos, "f4", False), (joints, "u1", False),
                                (weights, "u2", True)], pad=pad)
    assert b.doc["bufferViews"][-1]["byteStride"] == 12 + 4 + 8 + pad
    reader = reader_for(b, tmp_path)
    np.testing.assert_array_equal(reader.read(ap), pos.astype(np.float64))
    np.testing.assert_array_equal(reader.read(aj), joints)
    np.testing.assert_allclose(reader.read(aw), np.round(weights * 65535) / 65535, atol=1e-15)


def test_sparse_over_a_view_and_over_zeros(tmp_path, rng):
    base = rng.normal(size=(8, 3)).astype(np.float32)
    b = GltfBuilder()
    a = b.accessor(base)
    b.sparse(a, [1, 5, 6], [[9, 9, 9], [8, 8, 8], [7, 7, 7]], index_component="u1")
    z = b.accessor(np.zeros((6, 2)), count=6)  # no bufferView: zeros
    b.sparse(z, [0, 4], [[1, 2], [3, 4]], index_component="u4")
    empty = b.accessor(np.zeros((4, 4)), count=4)
    reader = reader_for(b, tmp_path)
    expected = base.astype(np.float64)
    expected[[1, 5, 6]] = [[9, 9, 9], [8, 8, 8], [7, 7, 7]]
    np.testing.assert_array_equal(reader.read(a), expected)
    zeros = np.zeros((6, 2))
    zeros[[0, 4]] = [[1, 2], [3, 4]]
    np.testing.assert_array_equal(reader.read(z), zeros)
    np.testing.assert_array_equal(reader.read(empty), np.zeros((4, 4)))
    assert "bufferView" not in b.doc["accessors"][z]


def test_matrices_column_major_and_padded_columns(tmp_path, rng):
    m = rng.normal(size=(3, 4, 4))
    m[:, 3] = [0, 0, 0, 1]
    b = GltfBuilder()
    a = b.matrices(m)
    # MAT2 of bytes: each 2-byte column padded to 4 bytes (the spec's data alignment rules)
    mat2 = np.array([[[1, 2], [3, 4]], [[5, 6], [7, 8]]], dtype=np.uint8)  # [element, col, row]
    raw = np.zeros((2, 2, 4), dtype=np.uint8)
    raw[:, :, :2] = mat2
    view = b.view(raw.tobytes())
    a2 = b.accessor(np.zeros((2, 4)), component="u1", type="MAT2", view=view)
    # MAT3 of shorts: 6-byte columns padded to 8
    mat3 = np.arange(18, dtype=np.int16).reshape(2, 3, 3)
    raw3 = np.zeros((2, 3, 4), dtype=np.int16)
    raw3[:, :, :3] = mat3
    view3 = b.view(raw3.tobytes())
    a3 = b.accessor(np.zeros((2, 9)), component="i2", type="MAT3", view=view3)
    reader = reader_for(b, tmp_path)
    got = reader.read(a).reshape(-1, 4, 4).transpose(0, 2, 1)
    np.testing.assert_allclose(got, m.astype(np.float32), atol=0)
    np.testing.assert_array_equal(reader.read(a2), mat2.reshape(2, 4))
    np.testing.assert_array_equal(reader.read(a3), mat3.reshape(2, 9))


def test_percent_encoded_external_buffer_and_plain_data_uri(tmp_path):
    values = np.arange(6, dtype=np.float32)
    (tmp_path / "my data.bin").write_bytes(values.tobytes())
    doc = {"asset": {"version": "2.0"},
           "buffers": [{"uri": "my%20data.bin", "byteLength": 24},
                       {"uri": "data:application/octet-stream,%00%00%80%3F", "byteLength": 4}],
           "bufferViews": [{"buffer": 0, "byteLength": 24}, {"buffer": 1, "byteLength": 4}],
           "accessors": [{"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC2"},
                         {"bufferView": 1, "componentType": 5126, "count": 1, "type": "SCALAR"}]}
    path = tmp_path / "uri.gltf"
    path.write_text(json.dumps(doc))
    reader = AccessorReader(*read_gltf_document(path)[:1], path)
    np.testing.assert_array_equal(reader.read(0), values.reshape(3, 2))
    assert reader.read(1)[0, 0] == 1.0


def _broken(tmp_path, edit, name="broken.gltf"):
    b = GltfBuilder()
    b.accessor(np.zeros((4, 3)))
    edit(b.doc)
    path = b.write(tmp_path / name)
    doc, blob = read_gltf_document(path)
    return AccessorReader(doc, path, blob)


@pytest.mark.parametrize("edit,message", [
    (lambda d: d["accessors"][0].update(count=5), r"accessor 0: 5 elements .* out of range"),
    (lambda d: d["accessors"][0].update(byteOffset=4), r"accessor 0: .* out of range"),
    (lambda d: d["bufferViews"][0].update(byteLength=1000),
     r"accessor 0: bufferView 0 \(bytes 0\.\.1000\) is out of range of buffer 0"),
    (lambda d: d["bufferViews"][0].update(byteStride=8),
     r"accessor 0: byteStride 8 is smaller than an element \(12\)"),
    (lambda d: d["accessors"][0].update(componentType=5124),
     "accessor 0: unknown componentType 5124"),
    (lambda d: d["accessors"][0].update(bufferView=3), "accessor 0: bufferView 3 does not exist"),
])
def test_accessor_errors_name_the_file_and_accessor(tmp_path, edit, message):
    reader = _broken(tmp_path, edit)
    with pytest.raises(CharacterError, match=r"broken\.gltf: " + message):
        reader.read(0)


def test_sparse_errors(tmp_path):
    b = GltfBuilder()
    a = b.accessor(np.zeros((4, 3)))
    b.sparse(a, [1, 9], [[1, 1, 1], [2, 2, 2]])
    c = b.accessor(np.zeros((4, 3)))
    b.sparse(c, [2, 1], [[1, 1, 1], [2, 2, 2]])
    reader = reader_for(b, tmp_path, ".gltf")
    with pytest.raises(CharacterError, match=r"accessor 0 \(sparse\): index 9 .* out of range"):
        reader.read(a)
    with pytest.raises(CharacterError, match="strictly increasing"):
        reader.read(c)


def test_buffer_errors(tmp_path):
    b = GltfBuilder()
    b.accessor(np.zeros((4, 3)))
    path = b.write(tmp_path / "short.gltf")
    doc = json.loads(path.read_text())
    doc["buffers"][0]["byteLength"] = 4096
    path.write_text(json.dumps(doc))
    reader = AccessorReader(read_gltf_document(path)[0], path)
    with pytest.raises(CharacterError, match=r"short\.gltf: buffer 0: byteLength is 4096 but it "
                       r"holds only 48 bytes"):
        reader.read(0)
    # a GLB chunk header cut off
    glb = b.write(tmp_path / "x.glb").read_bytes()
    bad = tmp_path / "chunk.glb"
    length = struct.unpack_from("<I", glb, 12)[0]
    cut = glb[: 20 + length + 4]
    bad.write_bytes(cut[:8] + struct.pack("<I", len(cut)) + cut[12:])
    with pytest.raises(CharacterError, match=r"chunk\.glb: truncated GLB: chunk 1 header"):
        read_gltf_document(bad)
