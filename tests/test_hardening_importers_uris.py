"""Issue 22, item 1: glTF buffer and image URIs never read outside the file's folder.

Each case is a small valid rig (``test_gltf.chain_rig``) whose buffer lives somewhere its URI
should not reach: an absolute path, ``..``, percent-encoded ``%2E%2E``, a symlink pointing out,
``file://`` or ``http://``. Every one is refused in one line naming the URI and the file, unless
``allow_outside_uris`` (``--allow-outside-uris``) says otherwise; schemes are never followed.
"""

from __future__ import annotations

import json
import socket
from pathlib import Path

import numpy as np
import pytest
from gltf_builder import GltfBuilder
from test_gltf import chain_rig

from warpskin.character import CharacterError
from warpskin.cli import main
from warpskin.importers import load_character


def _split_rig(tmp_path: Path) -> tuple[Path, Path, dict]:
    """A rig ``rig/x.gltf`` and its buffer ``secret/x.bin`` (outside the rig's folder)."""
    b = GltfBuilder()
    chain_rig(b)
    (tmp_path / "secret").mkdir()
    (tmp_path / "rig").mkdir()
    path = b.write(tmp_path / "secret" / "x.gltf", external=True)
    doc = json.loads(path.read_text())
    path.unlink()
    return tmp_path / "rig" / "x.gltf", tmp_path / "secret" / "x.bin", doc


def _with_uri(path: Path, doc: dict, uri: str) -> Path:
    doc["buffers"][0]["uri"] = uri
    path.write_text(json.dumps(doc))
    return path


@pytest.fixture
def no_network(monkeypatch):
    """Fail the test on any attempt to open a network connection."""
    def refuse(*args, **kwargs):
        raise AssertionError("the importer tried to open a network connection")

    monkeypatch.setattr(socket, "create_connection", refuse)
    monkeypatch.setattr(socket.socket, "connect", refuse)


@pytest.mark.parametrize("case", ["absolute", "dotdot", "percent", "percent_lower"])
def test_buffer_uri_outside_the_folder_is_refused(tmp_path, case):
    path, secret, doc = _split_rig(tmp_path)
    uri = {"absolute": str(secret), "dotdot": "../secret/x.bin", "percent": "%2E%2E/secret/x.bin",
           "percent_lower": "sub/%2e%2e/%2e%2e/secret/x.bin"}[case]
    _with_uri(path, doc, uri)
    with pytest.raises(CharacterError) as info:
        load_character(path)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(f"{path}: buffer 0: URI {uri!r}")
    assert "outside the folder" in message and "--allow-outside-uris" in message


def test_symlink_pointing_out_of_the_folder_is_refused(tmp_path):
    path, secret, doc = _split_rig(tmp_path)
    (path.parent / "x.bin").symlink_to(secret)
    _with_uri(path, doc, "x.bin")
    with pytest.raises(CharacterError, match=r"buffer 0: URI 'x\.bin' .*outside the folder"):
        load_character(path)


@pytest.mark.parametrize("uri", ["file:///etc/passwd", "http://127.0.0.1:9/x.bin",
                                 "https://example.com/x.bin", "ftp://example.com/x.bin",
                                 "FILE:x.bin"])
def test_schemes_other_than_data_are_refused_without_a_network_attempt(tmp_path, uri,
                                                                       no_network):
    path, _, doc = _split_rig(tmp_path)
    _with_uri(path, doc, uri)
    for allow in (False, True):  # schemes stay refused even when outside paths are allowed
        with pytest.raises(CharacterError, match=r"buffer 0: URI .* scheme"):
            load_character(path, allow_outside_uris=allow)


def test_allow_outside_uris_reads_the_buffer(tmp_path):
    path, secret, doc = _split_rig(tmp_path)
    _with_uri(path, doc, "../secret/x.bin")
    character = load_character(path, allow_outside_uris=True)
    assert character.joint_count == 3
    np.testing.assert_allclose(character.meshes[0].mesh.points[:, 1].max(), 2.0)


def test_uris_inside_the_folder_still_load(tmp_path):
    path, secret, doc = _split_rig(tmp_path)
    (path.parent / "sub").mkdir()
    secret.rename(path.parent / "sub" / "a b.bin")
    for uri in ("sub/a%20b.bin", "sub/../sub/a%20b.bin", "./sub/a%20b.bin"):
        _with_uri(path, doc, uri)
        assert load_character(path).joint_count == 3


def test_image_uri_outside_the_folder_is_refused(tmp_path):
    path, secret, doc = _split_rig(tmp_path)
    secret.rename(path.parent / "x.bin")
    doc["images"] = [{"uri": "../../../etc/passwd"}]
    _with_uri(path, doc, "x.bin")
    with pytest.raises(CharacterError, match=r"x\.gltf: image 0: URI '\.\./\.\./\.\./etc/passwd'"
                       r" .*outside the folder"):
        load_character(path)
    assert load_character(path, allow_outside_uris=True).joint_count == 3


@pytest.mark.parametrize("command", ["bake", "info"])
def test_cli_refuses_in_one_line_and_allows_with_the_flag(tmp_path, capsys, command):
    path, secret, doc = _split_rig(tmp_path)
    _with_uri(path, doc, str(secret))
    out = tmp_path / "out.usda"
    args = [command, str(path)] + (["-o", str(out), "--frames", "2", "--no-progress"]
                                   if command == "bake" else [])
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"warpskin: error: {path}: buffer 0: URI")
    assert not out.exists()
    assert main(args + ["--allow-outside-uris"]) == 0
    captured = capsys.readouterr()
    assert "3 joints" in captured.out or command == "bake"
    assert out.exists() or command == "info"


# -- the same rule for USD rigs: sublayers, references, payloads ---------------------------


@pytest.mark.parametrize("arc", ["subLayers", "references", "payload"])
def test_usd_layers_outside_the_folder_are_refused(tmp_path, arc, no_network):
    from test_hardening_importers_usdskel import rig_text

    (tmp_path / "secret").mkdir()
    (tmp_path / "rig").mkdir()
    (tmp_path / "secret" / "s.usda").write_text('#usda 1.0\ndef Xform "Secret" {}\n')
    text = rig_text()
    if arc == "subLayers":
        text = text.replace("(\n    defaultPrim", "(\n    subLayers = [@../secret/s.usda@]\n"
                            "    defaultPrim", 1)
    else:
        keyword = "prepend references" if arc == "references" else "prepend payload"
        text += (f'\ndef Xform "Extra" (\n    {keyword} = @{tmp_path}/secret/s.usda@</Secret>\n'
                 ")\n{\n}\n")
    path = tmp_path / "rig" / "rig.usda"
    path.write_text(text)
    with pytest.raises(CharacterError, match=r"rig\.usda: layer asset path '.*s\.usda' "
                       r".*outside the folder"):
        load_character(path)
    assert load_character(path, allow_outside_uris=True).joint_count == 3


def test_usd_layer_inside_the_folder_naming_one_outside_is_refused(tmp_path):
    from test_hardening_importers_usdskel import rig_text

    (tmp_path / "rig" / "sub").mkdir(parents=True)
    (tmp_path / "secret.usda").write_text('#usda 1.0\ndef Xform "Secret" {}\n')
    (tmp_path / "rig" / "sub" / "inner.usda").write_text(
        '#usda 1.0\n(\n    subLayers = [@../../secret.usda@]\n)\n')
    text = rig_text().replace("(\n    defaultPrim", "(\n    subLayers = [@sub/inner.usda@]\n"
                              "    defaultPrim", 1)
    path = tmp_path / "rig" / "rig.usda"
    path.write_text(text)
    with pytest.raises(CharacterError, match=r"inner\.usda: layer asset path "
                       r"'\.\./\.\./secret\.usda' resolves to .*outside the folder"):
        load_character(path)
    (tmp_path / "rig" / "sub" / "inner.usda").write_text('#usda 1.0\n')
    assert load_character(path).joint_count == 3  # a sublayer inside the folder is fine


@pytest.mark.parametrize("uri", ["absolute", "../secret/x.bin"])
def test_info_on_a_gltf_without_skin_refuses_outside_buffers_too(tmp_path, capsys, uri):
    """Without a skin, ``info`` reads the file as a plain mesh (trimesh): the URIs are checked
    before that, by the importer (trimesh's own resolver refused these too, with its message;
    the rule no longer depends on it)."""
    from test_gltf import STRIP, STRIP_FACES

    b = GltfBuilder()
    b.node("plain", mesh=b.mesh(STRIP, STRIP_FACES))
    (tmp_path / "secret").mkdir()
    (tmp_path / "rig").mkdir()
    path = b.write(tmp_path / "secret" / "x.gltf", external=True)
    doc = json.loads(path.read_text())
    path.unlink()
    target = tmp_path / "rig" / "x.gltf"
    _with_uri(target, doc, str(tmp_path / "secret" / "x.bin") if uri == "absolute" else uri)
    assert main(["info", str(target)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"warpskin: error: {target}: buffer 0: URI")
