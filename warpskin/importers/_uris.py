"""URIs of rig files (glTF buffers and images, USD layers) resolved inside the file's folder.

A glTF file names its external data by URI (glTF 2.0 §3.6.1: RFC 3986, relative to the file);
a USD layer names its sublayers, references and payloads by asset path. Rig files come from
strangers, so such a name is followed only when it is:

* (glTF) a ``data:`` URI (base64 or percent-encoded payload), or
* a relative path (percent-decoded for glTF) that, with every ``..`` and symlink resolved,
  stays inside the folder of the file that was opened.

Absolute paths and paths leaving the folder are refused unless ``allow_outside`` is given
(``--allow-outside-uris``); any other scheme (``file:``, ``http:``, ...) is always refused and
never opened: nothing here touches the network.
"""

from __future__ import annotations

import base64
import binascii
import re
import urllib.parse
from pathlib import Path, PurePosixPath
from typing import Any

from ..character import CharacterError

__all__ = ["check_document_uris", "check_usd_layers", "decode_data_uri", "resolve_file_uri"]

#: RFC 3986 scheme: a letter, then letters, digits, ``+``, ``-``, ``.``, then ``:``.
_SCHEME = re.compile(r"^([A-Za-z][A-Za-z0-9+.\-]*):")
_ALLOW_HINT = "pass --allow-outside-uris (allow_outside_uris=True) to read it anyway"


def _refuse(path: Path, what: str, uri: str, reason: str, noun: str = "URI") -> CharacterError:
    label = f"{what}: {noun}" if what else noun
    return CharacterError(f"{path}: {label} {uri!r} {reason}")


def decode_data_uri(uri: str, path: Path, what: str) -> bytes:
    """The payload of a ``data:`` URI (``;base64`` or percent-encoded)."""
    header, sep, payload = uri.partition(",")
    if not sep:
        raise CharacterError(f"{path}: {what}: malformed data URI (no ',')")
    try:
        if header.endswith(";base64"):
            return base64.b64decode(payload, validate=False)
        return urllib.parse.unquote_to_bytes(payload)
    except (binascii.Error, ValueError) as exc:
        raise CharacterError(f"{path}: {what}: bad base64 data URI: {exc}") from None


def resolve_file_uri(uri: str, path: Path, what: str, *, allow_outside: bool = False,
                     root: Path | None = None, percent: bool = True,
                     noun: str = "URI") -> Path:
    """The file a relative URI of ``path`` names, checked to stay in ``root``'s folder.

    Args:
        uri: The URI as written in the file (not a ``data:`` URI).
        path: The file the URI belongs to (relative URIs start from its folder).
        what: What the URI is for, for messages (``"buffer 0"``, ``"image 2"``).
        allow_outside: Also accept absolute paths and paths resolving outside the folder.
        root: The file whose folder confines every URI (default ``path``: a layer referenced
            by a USD file may name others, all confined to the first file's folder).
        percent: Percent-decode the URI (glTF's URIs are RFC 3986; USD asset paths are not).
        noun: What the URI is called in messages (``"URI"``, ``"layer asset path"``).

    Returns:
        The resolved path (symlinks followed); it may not exist.

    Raises:
        CharacterError: A scheme other than ``data:``, an absolute path or a path leaving the
            folder (unless ``allow_outside``), or an undecodable path; one line naming the
            URI and the file.
    """

    def refuse(reason: str) -> CharacterError:
        return _refuse(path, what, uri, reason, noun)

    scheme = _SCHEME.match(uri)
    if scheme:
        raise refuse(f"has scheme {scheme.group(1)!r}:; only data: URIs and paths relative to "
                     "the file are read (nothing is fetched)")
    try:
        relative = urllib.parse.unquote(uri, errors="strict") if percent else uri
    except UnicodeDecodeError:
        raise refuse("is not valid percent-encoded UTF-8") from None
    if "\0" in relative:
        raise refuse("contains a NUL character")
    folder = (root or path).parent.resolve()
    absolute = PurePosixPath(relative).is_absolute() or Path(relative).is_absolute()
    try:
        target = (path.parent.resolve() / relative).resolve()
    except (OSError, RuntimeError) as exc:  # a symlink loop
        raise refuse(f"cannot be resolved: {exc}") from None
    if not allow_outside:
        if absolute:
            raise refuse(f"is an absolute path, outside the folder {folder}; {_ALLOW_HINT}")
        if not target.is_relative_to(folder):
            raise refuse(f"resolves to {target}, outside the folder {folder}; {_ALLOW_HINT}")
    return target


def check_document_uris(doc: Any, path: Path, *, allow_outside: bool = False) -> None:
    """Refuse a glTF document whose buffer or image URIs reach outside its folder.

    Checked up front, before anything is read: images are not imported at all, and a file
    without skin goes on to another reader (trimesh, for ``warpskin info``). A file pointing
    its textures at ``/etc`` or ``../..`` is not a rig from a careful exporter; refusing it as
    a whole keeps the rule simple: no URI of an imported file leaves its folder.
    """
    for kind, items in (("buffer", doc.buffers), ("image", doc.images)):
        for i, item in enumerate(items or []):
            uri = item.uri
            if isinstance(uri, str) and not uri.startswith("data:"):
                resolve_file_uri(uri, path, f"{kind} {i}", allow_outside=allow_outside)


def check_usd_layers(path: Path, *, allow_outside: bool = False) -> list:
    """Refuse a USD file whose sublayers, references or payloads (at any depth) leave its folder.

    Each layer is opened alone (``Sdf.Layer``, nothing composed) and its composition asset
    paths checked before the stage is composed, so nothing outside the folder is read.
    Package-internal paths (``x.usdz[inner.usda]``) and expressions are left to USD.

    Returns:
        The opened ``Sdf.Layer`` s: keep them while the stage is opened, so that USD's layer
        registry hands them over instead of parsing each file again.

    Raises:
        CharacterError: One line naming the layer, the asset path and where it resolves.
    """
    from pxr import Sdf, Tf

    path = Path(path)
    seen: set[Path] = set()
    layers = []
    stack = [path.resolve()]
    while stack:
        layer_path = stack.pop()
        if layer_path in seen:
            continue
        seen.add(layer_path)
        try:
            layer = Sdf.Layer.FindOrOpen(str(layer_path))
        except Tf.ErrorException:
            layer = None  # unreadable: Usd.Stage.Open reports it in one line
        if layer is None:
            continue
        layers.append(layer)
        shown = path if layer_path == path.resolve() else layer_path
        for asset in layer.GetCompositionAssetDependencies():
            asset = str(asset)
            if not asset or "[" in asset or asset.startswith("`"):
                continue
            target = resolve_file_uri(asset, shown, "", root=path, allow_outside=allow_outside,
                                      percent=False, noun="layer asset path")
            if target.is_file():
                stack.append(target)
    return layers
