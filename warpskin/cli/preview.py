"""``warpskin preview FILE.usd -o OUT.png|OUT.gif``: headless renders of a baked USD file."""

from __future__ import annotations

import argparse
import re

from ..devices import get_device

ORDER = 30


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "preview",
        help="render frames of a USD file into a contact sheet (PNG) or an animated GIF",
        description="Ray-cast frames of a USD file on any Warp device (CPU included, no "
        "display): a contact sheet with the frame number under each tile (.png) or an "
        "animated GIF (.gif). The camera frames the whole animation.",
    )
    parser.add_argument("usd", help="USD file (.usd, .usda, .usdc)")
    parser.add_argument("-o", "--output", required=True, help="output .png or .gif")
    which = parser.add_mutually_exclusive_group()
    which.add_argument("--frames", help="comma-separated time codes, e.g. 0,12,24")
    which.add_argument("--every", type=int, help="render every N-th time code")
    parser.add_argument("--size", default=None,
                        help="tile (PNG) or frame (GIF) size WxH in pixels (default 320x320)")
    parser.add_argument("--device", default="cpu", help="Warp device: cpu (default) or cuda:0")
    parser.set_defaults(func=run)


def parse_size(text: str) -> tuple[int, int]:
    """``"640x480"`` → ``(640, 480)``; raises :class:`~warpskin.preview.PreviewError`."""
    from ..preview import PreviewError

    match = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", text)
    if not match or int(match[1]) < 1 or int(match[2]) < 1:
        raise PreviewError(f"--size must be WxH with positive integers, e.g. 512x512, got {text!r}")
    return int(match[1]), int(match[2])


def parse_frames(text: str) -> list[float]:
    """``"0,12,24"`` → ``[0.0, 12.0, 24.0]``; raises :class:`~warpskin.preview.PreviewError`."""
    from ..preview import PreviewError

    try:
        frames = [float(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise PreviewError(f"--frames must be comma-separated numbers, got {text!r}") from None
    if not frames:
        raise PreviewError(f"--frames lists no frame: {text!r}")
    return frames


def run(args: argparse.Namespace) -> int:
    from ..preview import DEFAULT_PREVIEW_SIZE, preview_usd

    size = parse_size(args.size) if args.size else DEFAULT_PREVIEW_SIZE
    frames = parse_frames(args.frames) if args.frames is not None else None
    device = get_device(args.device)
    out = preview_usd(args.usd, args.output, frames=frames, every=args.every, size=size,
                      device=device)
    print(out)
    return 0
