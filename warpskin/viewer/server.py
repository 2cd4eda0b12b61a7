"""The local web server of ``warpskin view``: the page, the vendored three.js and the model.

It binds ``127.0.0.1`` only and answers ``GET`` for a fixed set of paths: ``/`` (the page),
``/viewer.js``, ``/viewer.css``, ``/vendor/three/…`` (files of the package's vendored copy),
``/info.json`` (the model's name and URL) and ``/asset/<name>`` (the :class:`ViewerAsset`'s
files, nothing else). Everything else is 404; no request reads outside those files.
"""

from __future__ import annotations

import json
import mimetypes
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from urllib.parse import unquote, urlsplit

from .asset import ViewerAsset

__all__ = ["HOST", "STATIC", "ViewerServer"]

HOST = "127.0.0.1"
STATIC = Path(__file__).resolve().parent / "static"
_VENDOR = STATIC / "vendor"
_PAGE_FILES = {"/": "index.html", "/index.html": "index.html", "/viewer.js": "viewer.js",
               "/viewer.css": "viewer.css"}
_TYPES = {".html": "text/html; charset=utf-8", ".js": "text/javascript; charset=utf-8",
          ".css": "text/css; charset=utf-8", ".json": "application/json",
          ".glb": "model/gltf-binary", ".gltf": "model/gltf+json",
          ".bin": "application/octet-stream"}


class ViewerServer(ThreadingHTTPServer):
    """A threading HTTP server on ``127.0.0.1:port`` serving one asset.

    Args:
        asset: The model.
        port: TCP port (0: a free one; :attr:`port` says which).

    Raises:
        OSError: If the port cannot be bound (in use).
    """

    daemon_threads = True

    def __init__(self, asset: ViewerAsset, port: int):
        self.asset = asset
        super().__init__((HOST, port), _Handler)

    @property
    def port(self) -> int:
        return int(self.server_address[1])

    @property
    def url(self) -> str:
        return f"http://{HOST}:{self.port}/"


class _Handler(BaseHTTPRequestHandler):
    server: ViewerServer
    server_version = "warpskin-view"

    def do_GET(self) -> None:  # noqa: N802 - the http.server name
        path = unquote(urlsplit(self.path).path)
        asset = self.server.asset
        if path in _PAGE_FILES:
            self._send_file(STATIC / _PAGE_FILES[path])
        elif path == "/info.json":
            body = json.dumps({"name": asset.name, "asset": f"/asset/{asset.main}"}).encode()
            self._send(body, "application/json")
        elif path.startswith("/asset/") and path[len("/asset/"):] in asset.files:
            self._send_file(asset.files[path[len("/asset/"):]])
        elif path.startswith("/vendor/"):
            target = (STATIC / path.lstrip("/")).resolve()
            if target.is_relative_to(_VENDOR) and target.is_file():
                self._send_file(target)
            else:
                self._not_found()
        else:
            self._not_found()

    def _send_file(self, path: Path) -> None:
        try:
            body = path.read_bytes()
        except OSError:
            self._not_found()
            return
        kind = _TYPES.get(path.suffix.lower()) or mimetypes.guess_type(path.name)[0]
        self._send(body, kind or "application/octet-stream")

    def _send(self, body: bytes, kind: str) -> None:
        self.send_response(HTTPStatus.OK)
        self.send_header("Content-Type", kind)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.end_headers()
        self.wfile.write(body)

    def _not_found(self) -> None:
        self.send_error(HTTPStatus.NOT_FOUND)

    def log_message(self, format: str, *args) -> None:  # noqa: A002 - the http.server name
        """Quiet: stdout carries only the URL line."""
