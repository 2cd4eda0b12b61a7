"""``warpskin bake SCENE|RIG -o OUT.usda|.usdc``: evaluate a scene and write time-sampled USD.

RIG is a rigged character or motion capture (``.glb``/``.gltf``, ``.bvh``, ``.usd*``): it is
imported by :func:`warpskin.importers.load_character` and one of its clips is baked through
:meth:`warpskin.character.Character.scene`, the same code as in Python.
"""

from __future__ import annotations

import argparse
import ast
import contextlib
import json
import math
import os
import sys

from ..devices import get_device
from ..errors import WarpskinError
from ..exporters import is_gltf_path
from ..report import ProgressBar, format_bytes, require_free_space  # noqa: F401 - re-exported
from ._common import add_outside_uris_option

ORDER = 1


def register(subparsers: argparse._SubParsersAction) -> None:
    from ..character import WEIGHT_SOURCES

    parser = subparsers.add_parser(
        "bake",
        help="evaluate a scene and write it as time-sampled USD or glTF",
        description="Evaluate every frame of a scene on a Warp device and write a USD point cache, "
        "a UsdSkel rig, or both. SCENE is a path to a scene file or the name of a bundled scene "
        "(see `warpskin scenes`), or a rig file (.glb, .gltf, .bvh, .usd, .usda, .usdc) whose "
        "clip is baked: frame k at clip time k/FPS from the clip's start, frames "
        "0..round(duration*FPS) by default, the file's coordinates and units kept.",
    )
    parser.add_argument("scene", help="scene file (.py), bundled scene name or rig file")
    parser.add_argument("-o", "--output", required=True,
                        help="output file, .usda (text), .usdc or .usd (binary); .glb or "
                        ".gltf: glTF 2.0 (docs/GLTF.md)")
    parser.add_argument("--frames", type=int,
                        help="number of frames (default: the scene's, or a rig clip's whole "
                             "length up to 50,000 frames)")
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
    parser.add_argument("--then", action="append", metavar="CLIP",
                        help="rig files: a clip that follows (repeatable; root motion continues)")
    parser.add_argument("--crossfade", type=float, metavar="SECONDS",
                        help="with --then: seconds each clip blends into the next (default 0.25)")
    parser.add_argument("--weights", choices=WEIGHT_SOURCES,
                        help="rig files: skinning weights, the file's own (default) or computed")
    parser.add_argument("--no-dynamics", action="store_true",
                        help="rig files: play the clip without simulating the file's spring "
                        "bones (VRMC_springBone)")
    parser.add_argument("--substeps", type=int, default=1,
                        help="rig files with springs: simulation steps per frame (default 1: "
                        "dt = 1/FPS)")
    parser.add_argument("--settle", type=float, default=0.0, metavar="SECONDS",
                        help="rig files with springs: seconds simulated on the clip's first pose "
                        "before frame 0 (default 0)")
    parser.add_argument("--meters-per-unit", type=float,
                        help="the stage's metersPerUnit (default: the scene's or the file's "
                        "units; BVH files are often in centimetres: 0.01)")
    parser.add_argument("--weld", action="store_true",
                        help="weld coincident vertices of the meshes the scene reads (load_mesh "
                        "/ Mesh.load inside build_scene)")
    parser.add_argument("--preview", action="store_true",
                        help="also render a PNG preview next to the output")
    parser.add_argument("--memory-budget", metavar="BYTES",
                        help="most bytes of frames held in memory (default 1G; k, M, G: 10^3, "
                        "10^6, 10^9): a longer take is written as value-clip chunks in "
                        "OUTPUT_STEM.chunks/ beside the output, which opens them (docs/BAKE.md)")
    parser.add_argument("--flatten", action="store_true",
                        help="a chunked take is flattened into the one output file at the end "
                        "(holding the whole take in memory while it is written)")
    parser.add_argument("--no-progress", action="store_true", help="never show a progress bar")
    parser.add_argument("--instancing", choices=("instanceable", "none"),
                        help="crowds, skel format: instanceable references of the shared rig "
                             "(default; usdview, Omniverse) or none (per-instance bindings, "
                             "which Blender plays)")
    parser.add_argument("--json", action="store_true",
                        help="print the summary as one JSON object (path, format, frames, "
                             "timings, notes, rig_scale_deviation) instead of text")
    add_outside_uris_option(parser)
    from ..exporters.command import add_arguments as add_gltf_arguments

    add_gltf_arguments(parser)
    parser.set_defaults(func=run)


_UNITS = {"": 1, "b": 1, "k": 10**3, "kb": 10**3, "m": 10**6, "mb": 10**6, "g": 10**9,
          "gb": 10**9, "t": 10**12, "tb": 10**12}


def parse_bytes(text: str) -> int:
    """``"1G"``, ``"500M"``, ``"2.5GB"``, ``"64k"``, ``"1e9"`` as bytes (decimal units).

    Raises:
        WarpskinError: For anything else or a value below one byte.
    """
    import re

    match = re.fullmatch(r"\s*([0-9]*\.?[0-9]+(?:[eE][+-]?[0-9]+)?)\s*([a-zA-Z]*)\s*", text)
    unit = match.group(2).lower() if match else None
    if unit not in _UNITS:
        raise WarpskinError(f"--memory-budget expects a size such as 500M or 2G, got {text!r}")
    value = float(match.group(1)) * _UNITS[unit]
    if not (math.isfinite(value) and value >= 1):
        raise WarpskinError(f"--memory-budget must be at least 1 byte, got {text!r}")
    return int(value)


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


def _check_frames_and_fps(frames: int | None, fps: float | None) -> None:
    """Refuse a non-finite or non-positive ``--fps`` and an absurd ``--frames``."""
    from ..timeline import MAX_FRAMES

    if fps is not None and not (math.isfinite(fps) and fps > 0):
        raise WarpskinError(f"--fps must be a finite number > 0, got {fps}")
    if frames is not None and frames > MAX_FRAMES:  # below 1: the Timeline's own error
        raise WarpskinError(f"--frames must be at most {MAX_FRAMES}, got {frames}")


def _check_disk_space(scene, output, fmt: str | None) -> None:
    """Refuse a bake whose estimated output does not fit the output folder's free space."""
    from pathlib import Path

    from ..usd.bake import choose_format, estimate_frame_bytes

    frames = scene.timeline.frame_count
    need = estimate_frame_bytes(scene, choose_format(scene, fmt), Path(output).suffix) * frames
    require_free_space(output, need, f"{frames} frames of {scene.vertex_count} vertices")


def run(args: argparse.Namespace) -> int:
    from ..exporters.command import check_gltf_options
    from ..scenes import load_scene, scene_errors, scene_options
    from ..timeline import Timeline
    from ..usd import check_usd_path

    if not check_gltf_options(args):  # glTF output: warpskin.exporters.command
        check_usd_path(args.output)
    _check_frames_and_fps(args.frames, args.fps)
    if args.memory_budget is not None:
        args.memory_budget = parse_bytes(args.memory_budget)
    device = get_device(args.device)
    meters = args.meters_per_unit
    if meters is not None and not (math.isfinite(meters) and meters > 0):
        raise WarpskinError(f"--meters-per-unit must be a finite number > 0, got {meters}")
    from ..importers import is_rig_path

    if is_rig_path(args.scene):
        return _run_rig(args, device, meters)
    for option in ("clip", "weights", "then", "crossfade"):
        if getattr(args, option) is not None:
            raise WarpskinError(f"--{option} applies to rig files (.glb, .gltf, .bvh, .usd*), "
                                f"not to scene {args.scene!r}")
    if args.no_dynamics or args.substeps != 1 or args.settle != 0:
        raise WarpskinError("--no-dynamics, --substeps and --settle apply to rig files with "
                            f"spring bones, not to scene {args.scene!r}")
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


#: Most frames a rig file's clip is baked to by default (no ``--frames``): a 50,000-frame
#: motion-capture take (about 7 minutes at 120 fps) writes in about 10 s; a longer clip is
#: refused in one line until ``--frames`` asks for it (docs/IMPORT.md, "Limits").
DEFAULT_TAKE_FRAMES = 50_000


def _check_default_take(args: argparse.Namespace, character, path) -> None:
    """Refuse, without ``--frames``, a clip of ``path`` longer than the default take.

    The default take is :data:`DEFAULT_TAKE_FRAMES`; the message names the file and clip.
    """
    if args.frames is not None:
        return
    clip = character.clip(args.clip)
    timeline = character.clip_timeline(clip, args.fps, None)
    count = timeline.frame_count
    if count > DEFAULT_TAKE_FRAMES:
        raise WarpskinError(
            f"{path}: clip {clip.name!r} is {count} frames at {timeline.fps:g} fps "
            f"({clip.duration / 60:.1f} min), over the {DEFAULT_TAKE_FRAMES} frames a bake "
            f"takes unless asked: give --frames {count} to bake all of it, or fewer frames or "
            "a lower --fps")


def _run_rig(args: argparse.Namespace, device, meters: float | None) -> int:
    """Bake a clip of a rig file (see the module docstring)."""
    from ..importers import load_character

    if args.options:
        raise WarpskinError("--set applies to scene files, not to rig files")
    character = load_character(args.scene, allow_outside_uris=args.allow_outside_uris)
    if not character.springs and (args.no_dynamics or args.substeps != 1 or args.settle != 0):
        raise WarpskinError(f"{args.scene}: has no spring bones; --no-dynamics, --substeps and "
                            "--settle apply to rigs with springs (VRMC_springBone)")
    if args.then or args.crossfade is not None:  # the sequence first: springs simulate it all
        character = _sequence(args, character)
    _check_default_take(args, character, args.scene)
    if character.springs and not args.no_dynamics:  # the clip with its springs simulated
        from ..dynamics import simulate_clip

        chains = character.springs.chains
        print(f"springs: {len(chains)} simulated ({sum(c.link_count for c in chains)} joints, "
              f"{args.substeps} step(s) per frame, settled {args.settle:g} s; --no-dynamics: "
              "the clip alone)", file=sys.stderr if args.json else sys.stdout)
        character = simulate_clip(character, args.clip, fps=args.fps, frames=args.frames,
                                  substeps=args.substeps, settle=args.settle, device=device)
    if is_gltf_path(args.output):
        from ..exporters.command import bake_rig_gltf

        return bake_rig_gltf(args, character, device, meters)
    if not character.meshes:
        if args.format not in (None, "skel"):
            raise WarpskinError(
                f"{args.scene}: has no mesh (motion only); --format {args.format} needs one: "
                "use --format skel"
            )
        for option in ("method", "weights"):
            if getattr(args, option, None) is not None:
                raise WarpskinError(f"{args.scene}: has no mesh (motion only); --{option} "
                                    "applies to skinned meshes")
        return _write_motion(args, character, meters)
    scene = character.scene(
        args.clip,
        fps=args.fps,
        frames=args.frames,
        method=args.method,  # None: the file's skel:skinningMethod, else LBS
        weights=args.weights or "file",
    )
    from ..usd.bake import choose_format

    if choose_format(scene, args.format) != "points":  # UsdSkel names joints by full paths
        character.skeleton.check_joint_path_depth(str(character.source or character.name))
    if meters is not None:
        scene.meters_per_unit = meters
    return _bake_and_report(args, scene, device)


def _summary(result, scene) -> dict:
    """The bake's summary as JSON-ready values (what the text summary prints)."""
    return {
        "path": str(result.path), "format": result.format, "frames": result.frames,
        "fps": scene.timeline.fps, "vertices": result.vertices, "bytes": result.file_size,
        "device": result.device, "evaluated": result.evaluated,
        "seconds": {"total": result.total_seconds, "setup": result.setup_seconds,
                    "evaluate": result.evaluate_seconds, "write": result.write_seconds,
                    "save": result.save_seconds},
        "notes": list(result.notes), "rig_scale_deviation": result.rig_scale_deviation,
    }


def _sequence(args: argparse.Namespace, character):
    """``--clip A --then B [--crossfade S]``: the character with the sequence as its clip."""
    from ..motion import sequence_clips

    if not args.then:
        raise WarpskinError("--crossfade applies with --then (a clip that follows --clip)")
    character, joined = sequence_clips(character, args.clip, args.then,
                                       crossfade=0.25 if args.crossfade is None else
                                       args.crossfade)
    args.clip = joined.name
    return character


def _write_motion(args: argparse.Namespace, character, meters: float | None) -> int:
    """``--format skel`` of a character without mesh: Skeleton + SkelAnimation (+ bones)."""
    if is_gltf_path(args.output):
        from ..exporters.command import write_motion_gltf

        return write_motion_gltf(args, character, meters)
    for option in ("memory_budget", "flatten"):
        if getattr(args, option, None) not in (None, False):
            raise WarpskinError(f"--{option.replace('_', '-')} applies to bakes of meshes; "
                                "motion without mesh is written as one file")
    try:
        from ..usd.skel_only import write_skeleton_animation
    except ImportError as exc:
        raise WarpskinError(f"writing a skeleton without mesh is unavailable: {exc}") from None
    from pathlib import Path

    from ..usd.bake import JOINT_FRAME_BYTES

    clip = character.clip(args.clip)
    timeline = character.clip_timeline(clip, args.fps, args.frames)
    character.skeleton.check_joint_path_depth(str(character.source or character.name))
    joints = character.joint_count
    kind = "usda" if Path(args.output).suffix.lower() == ".usda" else "usdc"
    require_free_space(args.output, JOINT_FRAME_BYTES[kind] * joints * timeline.frame_count,
                       f"{timeline.frame_count} frames of {joints} joints")
    fps = timeline.fps
    result = write_skeleton_animation(character, args.output, clip=clip.name, fps=fps,
                                      frames=timeline.frame_count, meters_per_unit=meters)
    if getattr(args, "json", False):
        print(json.dumps({"path": str(result.path), "format": "skel", "clip": clip.name,
                          "frames": result.frames, "fps": fps, "joints": character.joint_count,
                          "bytes": Path(result.path).stat().st_size, "notes": []}))
        return 0
    print(f"wrote {result.path} (skel, clip {clip.name!r}, {result.frames} frames at {fps:g} fps, "
          f"{character.joint_count} joints, no mesh)")
    return 0


def _bake_and_report(args: argparse.Namespace, scene, device) -> int:
    if is_gltf_path(args.output):
        from ..exporters.command import bake_scene_gltf

        return bake_scene_gltf(args, scene, device)
    from ..usd import bake_scene

    _check_disk_space(scene, args.output, args.format)
    progress = ProgressBar(f"baking {scene.name}", enabled=not (args.no_progress or args.json))
    # retarget bakes through here too, without bake's take and crowd options
    result = bake_scene(scene, args.output, device=device, format=args.format, progress=progress,
                        memory_budget=getattr(args, "memory_budget", None),
                        flatten=getattr(args, "flatten", False),
                        instancing=getattr(args, "instancing", None))
    frames = result.frames
    if args.json:
        print(json.dumps(_summary(result, scene)))
        return 0
    print(f"wrote {result.path} ({result.format}, {frames} frames at {scene.timeline.fps:g} fps, "
          f"{result.vertices} vertices, {format_bytes(result.file_size)})")
    if result.files:
        folder = result.files[-1].parent
        print(f"  {result.chunks} value-clip chunks in {folder}{os.sep} (the output opens them; "
              "--flatten for one file)")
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
