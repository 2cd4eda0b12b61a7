"""``warpskin bake SCENE|RIG -o OUT.usda|.usdc``: evaluate a scene and write time-sampled USD.

RIG is a rigged character or motion capture (``.glb``/``.gltf``, ``.bvh``, ``.usd*``): it is
imported by :func:`warpskin.character.load_character` and one of its clips is baked through
:meth:`warpskin.character.Character.scene`, the same code as in Python.
"""

from __future__ import annotations

import argparse
import ast
import contextlib
import math
import sys
import time

from ..errors import WarpskinError
from ._common import DeviceError, resolve_device  # noqa: F401 - DeviceError re-exported

ORDER = 1


def register(subparsers: argparse._SubParsersAction) -> None:
    from ..character import WEIGHT_SOURCES

    parser = subparsers.add_parser(
        "bake",
        help="evaluate a scene and write it as time-sampled USD",
        description="Evaluate every frame of a scene on a Warp device and write a USD point cache, "
        "a UsdSkel rig, or both. SCENE is a path to a scene file or the name of a bundled scene "
        "(see `warpskin scenes`), or a rig file (.glb, .gltf, .bvh, .usd, .usda, .usdc) whose "
        "clip is baked: frame k at clip time k/FPS from the clip's start, frames "
        "0..round(duration*FPS) by default, the file's coordinates and units kept.",
    )
    parser.add_argument("scene", help="scene file (.py), bundled scene name or rig file")
    parser.add_argument("-o", "--output", required=True,
                        help="output file, .usda (text), .usdc or .usd (binary)")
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
    parser.add_argument("--clip", help="rig files: the clip to bake (default: the first)")
    parser.add_argument("--weights", choices=WEIGHT_SOURCES,
                        help="rig files: skinning weights, the file's own (default) or computed")
    parser.add_argument("--meters-per-unit", type=float,
                        help="the stage's metersPerUnit (default: the scene's or the file's "
                        "units; BVH files are often in centimetres: 0.01)")
    parser.add_argument("--weld", action="store_true",
                        help="weld coincident vertices of the meshes the scene reads (load_mesh "
                        "/ Mesh.load inside build_scene)")
    parser.add_argument("--preview", action="store_true",
                        help="also render a PNG preview next to the output")
    parser.add_argument("--no-progress", action="store_true", help="never show a progress bar")
    parser.add_argument("--allow-outside-uris", action="store_true",
                        help="rigs: read glTF buffers and USD layers outside the file's "
                        "folder (absolute paths, ..); refused by default (docs/IMPORT.md)")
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


def _check_frames_and_fps(frames: int | None, fps: float | None) -> None:
    """Refuse a non-finite or non-positive ``--fps`` and an absurd ``--frames``."""
    from ..batch.jobs import MAX_FRAMES

    if fps is not None and not (math.isfinite(fps) and fps > 0):
        raise WarpskinError(f"--fps must be a finite number > 0, got {fps}")
    if frames is not None and frames > MAX_FRAMES:  # below 1: the Timeline's own error
        raise WarpskinError(f"--frames must be at most {MAX_FRAMES}, got {frames}")


def _check_disk_space(scene, output, fmt: str | None) -> None:
    """Refuse a bake whose estimated output does not fit the output folder's free space."""
    import shutil
    from pathlib import Path

    from ..errors import OutputError
    from ..usd.bake import choose_format, estimate_frame_bytes

    path = Path(output)
    frames = scene.timeline.frame_count
    need = estimate_frame_bytes(scene, choose_format(scene, fmt), path.suffix) * frames
    folder = path.parent  # "." for a bare file name
    try:
        free = shutil.disk_usage(folder).free
    except OSError:
        return
    if need > free:
        raise OutputError(f"{path}: {frames} frames of {scene.vertex_count} vertices need about "
                          f"{_size(need)}, but {folder} has only {_size(free)} free")


def run(args: argparse.Namespace) -> int:
    from ..scenes import load_scene, scene_errors, scene_options
    from ..timeline import Timeline
    from ..usd import check_usd_path

    check_usd_path(args.output)
    _check_frames_and_fps(args.frames, args.fps)
    device = resolve_device(args.device)
    meters = args.meters_per_unit
    if meters is not None and not (math.isfinite(meters) and meters > 0):
        raise WarpskinError(f"--meters-per-unit must be a finite number > 0, got {meters}")
    from ..character import is_rig_path

    if is_rig_path(args.scene):
        return _run_rig(args, device, meters)
    for option in ("clip", "weights"):
        if getattr(args, option) is not None:
            raise WarpskinError(f"--{option} applies to rig files (.glb, .gltf, .bvh, .usd*), "
                                f"not to scene {args.scene!r}")
    options = parse_options(args.options)
    if args.method is not None:
        if "method" not in scene_options(args.scene):
            raise WarpskinError(
                f"scene {args.scene!r} has no skinning method option; drop --method")
        options["method"] = args.method
    from ..io import weld_on_load

    # --weld: the scene's meshes welded as build_scene reads them
    with weld_on_load() if args.weld else contextlib.nullcontext():
        scene = load_scene(args.scene, **options)
    if args.frames is not None or args.fps is not None:
        try:
            scene.timeline = Timeline(
                args.frames if args.frames is not None else scene.timeline.frame_count,
                args.fps if args.fps is not None else scene.timeline.fps,
            )
        except ValueError as exc:
            raise WarpskinError(str(exc)) from None
    if meters is not None:
        scene.meters_per_unit = meters
    with scene_errors(args.scene):  # the scene's own code failing mid-bake: file:line, exit 2
        return _bake_and_report(args, scene, device)


def _run_rig(args: argparse.Namespace, device, meters: float | None) -> int:
    """Bake a clip of a rig file (see the module docstring)."""
    from ..character import load_character

    if args.options:
        raise WarpskinError("--set applies to scene files, not to rig files")
    character = load_character(args.scene, allow_outside_uris=args.allow_outside_uris)
    if not character.meshes:
        if args.format not in (None, "skel"):
            raise WarpskinError(
                f"{args.scene}: has no mesh (motion only); --format {args.format} needs one: "
                "use --format skel"
            )
        return _write_motion(args, character, meters)
    scene = character.scene(
        args.clip,
        fps=args.fps,
        frames=args.frames,
        method=args.method,  # None: the file's skel:skinningMethod, else LBS
        weights=args.weights or "file",
    )
    if meters is not None:
        scene.meters_per_unit = meters
    return _bake_and_report(args, scene, device)


def _write_motion(args: argparse.Namespace, character, meters: float | None) -> int:
    """``--format skel`` of a character without mesh: Skeleton + SkelAnimation (+ bones)."""
    try:
        from ..usd.skel_only import write_skeleton_animation
    except ImportError as exc:
        raise WarpskinError(f"writing a skeleton without mesh is unavailable: {exc}") from None
    clip = character.clip(args.clip)
    fps = args.fps if args.fps is not None else (clip.frame_rate or 24.0)
    result = write_skeleton_animation(character, args.output, clip=clip.name, fps=fps,
                                      frames=args.frames, meters_per_unit=meters)
    print(f"wrote {result.path} (skel, clip {clip.name!r}, {result.frames} frames at {fps:g} fps, "
          f"{character.joint_count} joints, no mesh)")
    return 0


def _bake_and_report(args: argparse.Namespace, scene, device) -> int:
    from ..usd import bake_scene

    _check_disk_space(scene, args.output, args.format)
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
