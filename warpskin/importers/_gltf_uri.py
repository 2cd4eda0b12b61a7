"""glTF URIs (buffers, images) resolved without ever leaving the file's folder.

A glTF file names its external data by URI (glTF 2.0 §3.6.1: RFC 3986, relative to the file).
Rig files come from strangers, so a URI is read only when it is:

* a ``data:`` URI (base64 or percent-encoded payload), or
* a relative path (percent-decoded) that, with every ``..`` and symlink resolved, stays inside
  the folder of the ``.gltf`` file.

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

__all__ = ["check_image_uris", "decode_data_uri", "resolve_file_uri"]

#: RFC 3986 scheme: a letter, then letters, digits, ``+``, ``-``, ``.``, then ``:``.
_SCHEME = re.compile(r"^([A-Za-z][A-Za-z0-9+.\-]*):")
_ALLOW_HINT = "pass --allow-outside-uris (allow_outside_uris=True) to read it anyway"


def _refuse(path: Path, what: str, uri: str, reason: str) -> CharacterError:
    return CharacterError(f"{path}: {what}: URI {uri!r} {reason}")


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


def resolve_file_uri(uri: str, path: Path, what: str, *, allow_outside: bool = False) -> Path:
    """The file a relative URI of ``path`` names, checked to stay in ``path``'s folder.

    Args:
        uri: The URI as written in the file (not a ``data:`` URI).
        path: The ``.gltf`` file the URI belongs to.
        what: What the URI is for, for messages (``"buffer 0"``, ``"image 2"``).
        allow_outside: Also accept absolute paths and paths resolving outside the folder.

    Returns:
        The resolved path (symlinks followed); it may not exist.

    Raises:
        CharacterError: A scheme other than ``data:``, an absolute path or a path leaving the
            folder (unless ``allow_outside``), or an undecodable path; one line naming the
            URI and the file.
    """
    scheme = _SCHEME.match(uri)
    if scheme:
        raise _refuse(path, what, uri, f"has scheme {scheme.group(1)!r}:; only data: URIs and "
                      "paths relative to the file are read (nothing is fetched)")
    try:
        relative = urllib.parse.unquote(uri, errors="strict")
    except UnicodeDecodeError:
        raise _refuse(path, what, uri, "is not valid percent-encoded UTF-8") from None
    if "\0" in relative:
        raise _refuse(path, what, uri, "contains a NUL character")
    folder = path.parent.resolve()
    absolute = PurePosixPath(relative).is_absolute() or Path(relative).is_absolute()
    try:
        target = (folder / relative).resolve()
    except (OSError, RuntimeError) as exc:  # a symlink loop
        raise _refuse(path, what, uri, f"cannot be resolved: {exc}") from None
    if not allow_outside:
        if absolute:
            raise _refuse(path, what, uri, f"is an absolute path, outside the folder {folder}; "
                          f"{_ALLOW_HINT}")
        if not target.is_relative_to(folder):
            raise _refuse(path, what, uri, f"resolves to {target}, outside the folder "
                          f"{folder}; {_ALLOW_HINT}")
    return target


def check_image_uris(doc: Any, path: Path, *, allow_outside: bool = False) -> None:
    """Refuse a document whose image URIs reach outside its folder (images are not read).

    A file pointing its textures at ``/etc`` or ``../..`` is not a rig from a careful
    exporter; refusing it as a whole keeps the rule simple: no URI of an imported file leaves
    its folder.
    """
    for i, image in enumerate(doc.images or []):
        uri = image.uri
        if isinstance(uri, str) and not uri.startswith("data:"):
            resolve_file_uri(uri, path, f"image {i}", allow_outside=allow_outside)
