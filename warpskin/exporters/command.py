"""``warpskin bake … -o OUT.glb|OUT.gltf``: the glTF side of the bake command.

:mod:`warpskin.cli.bake` adds these options (:func:`add_arguments`) and hands a glTF output
here: a scene or a crowd (:func:`bake_scene_gltf`), the clips of a rig file
(:func:`bake_rig_gltf`) or a character without mesh (:func:`write_motion_gltf`: joint nodes and
animations only). Options this module adds are read with defaults, so a command that reuses the
bake's reporting with its own arguments (``warpskin retarget``) gets glTF output too.
"""

from __future__ import annotations

import argparse
import json

from ..errors import WarpskinError
from . import is_gltf_path

__all__ = ["add_arguments", "bake_rig_gltf", "bake_scene_gltf", "check_gltf_options",
           "write_motion_gltf"]

_GLTF_ONLY = ("all_clips", "gltf_morph", "gltf_embed")
_USD_ONLY = ("format", "preview", "instancing", "memory_budget", "flatten")


def add_arguments(parser: argparse.ArgumentParser, *, all_clips: bool = True) -> None:
    """The bake options that apply to glTF output only (``all_clips``: ``--all-clips`` too)."""
    if all_clips:
        parser.add_argument("--all-clips", action="store_true",
                            help="glTF output of a rig file: every clip as its own animation")
    parser.add_argument("--gltf-morph", action="store_true",
                        help="glTF output: write every object as morph targets (one per frame), "
                        "skinned ones too (the way to keep dual-quaternion skinning)")
    parser.add_argument("--gltf-embed", action="store_true",
                        help=".gltf output: embed the buffer as a data URI (default: OUT.bin "
                        "beside it)")


def check_gltf_options(args: argparse.Namespace) -> bool:
    """True when ``args.output`` is glTF; refuses options of the other kind of output.

    Raises:
        WarpskinError: For a glTF-only option with USD output or the reverse.
    """
    gltf = is_gltf_path(args.output)
    wrong = _USD_ONLY if gltf else _GLTF_ONLY
    for option in wrong:
        if getattr(args, option, None) not in (None, False):
            kind = "USD" if gltf else "glTF (.glb, .gltf)"
            raise WarpskinError(f"--{option.replace('_', '-')} applies to {kind} output only, "
                                f"not to {args.output}")
    if gltf and getattr(args, "gltf_embed", False) and not args.output.lower().endswith(".gltf"):
        raise WarpskinError(f"--gltf-embed applies to .gltf output; {args.output} is a GLB")
    return gltf


def _summary(result, fps: float) -> dict:
    """A glTF export's summary as JSON-ready values (``--json``: what the text tells)."""
    return {"path": str(result.path), "format": "gltf", "files": [str(f) for f in result.files],
            "bytes": result.file_size, "clips": list(result.clips), "frames": result.frames,
            "fps": fps, "skinned_meshes": result.skinned_meshes, "joints": result.joints,
            "morph_meshes": result.morph_meshes, "morph_targets": result.morph_targets,
            "instances": result.instances, "seconds": result.seconds, "notes": []}


def bake_scene_gltf(args: argparse.Namespace, scene, device, *, clip_names=None) -> int:
    """Export ``scene`` (or several clip scenes) to ``args.output`` and report it."""
    from ..report import ProgressBar, format_bytes
    from .gltf import export_gltf

    scenes = scene if isinstance(scene, list) else [scene]
    if getattr(args, "all_clips", False) and clip_names is None:
        raise WarpskinError("--all-clips applies to rig files (.glb, .gltf, .bvh, .usd*)")
    as_json = getattr(args, "json", False)
    progress = ProgressBar(f"baking {scenes[0].name}",
                           enabled=not (getattr(args, "no_progress", False) or as_json))
    result = export_gltf(scenes, args.output, device=device,
                         morph=getattr(args, "gltf_morph", False),
                         embed=getattr(args, "gltf_embed", False), clip_names=clip_names,
                         progress=progress)
    parts = [f"{result.instances} crowd instances"] if result.instances else []
    if result.skinned_meshes:
        parts.append(f"{result.skinned_meshes} skinned meshes, {result.joints} joints")
    if result.morph_meshes:
        parts.append(f"{result.morph_meshes} morph meshes, {result.morph_targets} targets")
    if as_json:
        print(json.dumps(_summary(result, scenes[0].timeline.fps)))
        return 0
    clips = ", ".join(repr(c) for c in result.clips)
    print(f"wrote {result.path} (glTF, {'; '.join(parts)}; clips {clips}, {result.frames} "
          f"frames at {scenes[0].timeline.fps:g} fps, {format_bytes(result.file_size)}, "
          f"{result.seconds:.2f} s)")
    for extra in result.files[1:]:
        print(f"  buffer: {extra}")
    return 0


def bake_rig_gltf(args: argparse.Namespace, character, device, meters: float | None) -> int:
    """Export one clip (``--clip``) or every clip (``--all-clips``) of a rig file.

    ``meters``: ``--meters-per-unit`` (None: the file's units).
    """
    all_clips = getattr(args, "all_clips", False)
    if all_clips and args.clip is not None:
        raise WarpskinError("give --clip or --all-clips, not both")
    if meters is not None:
        character.meters_per_unit = meters
    if not character.meshes:
        return write_motion_gltf(args, character, None)
    clips = [c.name for c in character.clips] if all_clips and character.clips else [args.clip]
    scenes = [character.scene(name, fps=args.fps, frames=args.frames, method=args.method,
                              weights=getattr(args, "weights", None) or "file")
              for name in clips]
    names = [character.clip(name).name for name in clips]
    return bake_scene_gltf(args, scenes, device, clip_names=names)


def write_motion_gltf(args: argparse.Namespace, character, meters: float | None) -> int:
    """A character without mesh (BVH): joint nodes and its clip(s) as animations."""
    from .gltf import export_motion_gltf

    if meters is not None:
        character.meters_per_unit = meters
    all_clips = getattr(args, "all_clips", False)
    clips = [c.name for c in character.clips] if all_clips and character.clips else [args.clip]
    result = export_motion_gltf(character, args.output, clips=clips, fps=args.fps,
                                frames=args.frames, embed=getattr(args, "gltf_embed", False))
    if getattr(args, "json", False):
        fps = args.fps if args.fps is not None else character.clip(clips[0]).frame_rate
        print(json.dumps(_summary(result, fps)))
        return 0
    print(f"wrote {result.path} (glTF, {result.joints} joints, no mesh; clips "
          f"{', '.join(repr(c) for c in result.clips)}, {result.frames} frames)")
    return 0
