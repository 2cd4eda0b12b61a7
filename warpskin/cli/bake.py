"""``warpskin bake SCENE -o OUT.usda|.usdc``: evaluate a scene and write time-sampled USD."""

from __future__ import annotations

import argparse
import ast
import sys
import time

from ..errors import WarpskinError
from ._common import DeviceError, resolve_device  # noqa: F401 - DeviceError re-exported

ORDER = 1


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "bake",
        help="evaluate a scene and write it as time-sampled USD",
        description="Evaluate every frame of a scene on a Warp device and write a USD point cache, "
        "a UsdSkel rig, or both. SCENE is a path to a scene file or the name of a bundled scene "
        "(see `warpskin scenes`).",
    )
    parser.add_argument("scene", help="scene file (.py) or bundled scene name")
    parser.add_argument("-o", "--output", required=True, help="output file, .usda or .usdc")
    parser.add_argument("--frames", type=int, help="number of frames (default: the scene's)")
    parser.add_argument("--fps", type=float, help="frames per second (default: the scene's)")
    parser.add_argument("--device", default="cpu", help="Warp device: cpu (default) or cuda:0")
    parser.add_argument("--method", choices=("lbs", "dqs"),
                        help="skinning method of skeletal scenes (default: the scene's)")
    parser.add_argument("--format", choices=("points", "skel", "both"),
                        help="points: point cache; skel: UsdSkel rig; both: rig plus warpskin's "
                        "points as an invisible mesh (default: skel for purely skinned scenes, "
                        "points otherwise)")
    parser.add_argument("--set", dest="options", action="append", default=[], metavar="KEY=VALUE",
                        help="option passed to the scene's build_scene (repeatable)")
    parser.add_argument("--preview", action="store_true",
                        help="also render a PNG preview next to the output")
    parser.add_argument("--no-progress", action="store_true", help="never show a progress bar")
    parser.set_defaults(func=run)


def parse_options(pairs: list[str]) -> dict:
    """``["a=1", "b=x"]`` as ``{"a": 1, "b": "x"}`` (Python literals, else strings)."""
    options = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key.isidentifier():
            raise WarpskinError(f"--set expects KEY=VALUE, got {pair!r}")
        try:
            options[key] = ast.literal_eval(value)
        except (ValueError, SyntaxError):
            options[key] = value
    return options


class ProgressBar:
    """A one-line progress bar on stderr, shown only on a terminal and after one second."""

    def __init__(self, label: str, *, enabled: bool = True, stream=None):
        self.stream = stream or sys.stderr
        self.enabled = enabled and self.stream.isatty()
        self.label = label
        self.start = time.perf_counter()
        self.shown = False

    def __call__(self, done: int, total: int) -> None:
        if not self.enabled:
            return
        elapsed = time.perf_counter() - self.start
        if elapsed < 1.0 and done < total:
            return
        if not self.shown and done == total:
            return
        width = 30
        filled = int(width * done / max(total, 1))
        bar = "#" * filled + "-" * (width - filled)
        self.stream.write(f"\r{self.label} [{bar}] {done}/{total} frames {elapsed:5.1f} s")
        self.shown = True
        if done == total:
            self.stream.write("\n")
        self.stream.flush()


def _size(n: int) -> str:
    """A byte count in decimal units (1 kB = 1000 B, 1 MB = 10⁶ B), as in docs/LAB.md."""
    value = float(n)
    for unit in ("B", "kB", "MB"):
        if value < 1000:
            return f"{value:.0f} {unit}" if unit == "B" else f"{value:.1f} {unit}"
        value /= 1000
    return f"{value:.1f} GB"


def run(args: argparse.Namespace) -> int:
    from ..scenes import load_scene, scene_options
    from ..timeline import Timeline
    from ..usd import bake_scene, check_usd_path

    check_usd_path(args.output)
    device = resolve_device(args.device)
    options = parse_options(args.options)
    if args.method is not None:
        if "method" not in scene_options(args.scene):
            raise WarpskinError(
                f"scene {args.scene!r} has no skinning method option; drop --method")
        options["method"] = args.method
    scene = load_scene(args.scene, **options)
    if args.frames is not None or args.fps is not None:
        try:
            scene.timeline = Timeline(
                args.frames if args.frames is not None else scene.timeline.frame_count,
                args.fps if args.fps is not None else scene.timeline.fps,
            )
        except ValueError as exc:
            raise WarpskinError(str(exc)) from None
    progress = ProgressBar(f"baking {scene.name}", enabled=not args.no_progress)
    result = bake_scene(scene, args.output, device=device, format=args.format, progress=progress)
    frames = result.frames
    print(f"wrote {result.path} ({result.format}, {frames} frames at {scene.timeline.fps:g} fps, "
          f"{result.vertices} vertices, {_size(result.file_size)})")
    evaluate = (f"evaluate {1000 * result.evaluate_seconds / frames:.2f}" if result.evaluated
                else "evaluate skipped (rig only: USD skins it at playback)")
    print(f"  {result.ms_per_frame:.2f} ms/frame on {result.device}: {evaluate}, write "
          f"{1000 * result.write_seconds / frames:.2f} ms/frame; "
          f"setup {result.setup_seconds:.2f} s, save {result.save_seconds:.2f} s, "
          f"total {result.total_seconds:.2f} s")
    for note in result.notes:
        print(f"  note: {note}")
    if args.preview:
        try:
            from ..preview import preview_usd
        except ImportError as exc:
            raise WarpskinError(f"preview unavailable: {exc}") from None
        image = result.path.with_suffix(".png")
        preview_usd(result.path, image)
        print(f"preview: {image}")
    return 0
