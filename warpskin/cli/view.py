"""``warpskin view FILE [--port N] [--no-browser]``: play a glTF or baked USD in the browser.

The page (three.js shipped inside the package, no network) is served on 127.0.0.1 only; the
command prints its URL and serves until Ctrl-C, which stops it cleanly (exit 0).
"""

from __future__ import annotations

import argparse
import errno
import sys
import tempfile

from ..errors import WarpskinError

ORDER = 8
#: The port tried first when ``--port`` is not given (a free one when it is taken).
DEFAULT_PORT = 8642


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "view",
        help="play a .glb/.gltf or baked USD file in a local web page",
        description="Serve a page on 127.0.0.1 that plays FILE's animation with three.js "
        "(shipped with warpskin: no network): Play/Pause (Space), a frame scrubber, "
        "wireframe and joints toggles, an orbit camera. USD files are converted to glTF "
        "on the fly. Ctrl-C stops the server.",
    )
    parser.add_argument("file", help=".glb, .gltf, .usd, .usda or .usdc file")
    parser.add_argument("--port", type=int,
                        help=f"TCP port on 127.0.0.1 (default {DEFAULT_PORT}, else a free one; "
                        "0: a free one)")
    parser.add_argument("--no-browser", action="store_true",
                        help="only print the URL, do not open a browser")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from ..atomic import Terminated
    from ..viewer.asset import prepare_asset

    if args.port is not None and not 0 <= args.port <= 65535:
        raise WarpskinError(f"--port must be 0..65535, got {args.port}")
    with tempfile.TemporaryDirectory(prefix="warpskin-view-") as workdir:
        asset = prepare_asset(args.file, Path(workdir))
        server = _bind(asset, args.port)
        try:
            print(f"warpskin view: {asset.name} at {server.url} (Ctrl-C stops)", flush=True)
            if not args.no_browser:
                import webbrowser

                webbrowser.open(server.url)
            server.serve_forever(poll_interval=0.2)
        except KeyboardInterrupt as exc:
            if isinstance(exc, Terminated):
                raise
            print("warpskin view: stopped", file=sys.stderr)
        finally:
            server.server_close()
    return 0


def _bind(asset, port: int | None):
    from ..viewer.server import ViewerServer

    try:
        return ViewerServer(asset, DEFAULT_PORT if port is None else port)
    except OSError as exc:
        if port is None and exc.errno == errno.EADDRINUSE:
            return ViewerServer(asset, 0)
        raise WarpskinError(f"cannot serve on 127.0.0.1:{port}: {exc.strerror or exc}") from None
