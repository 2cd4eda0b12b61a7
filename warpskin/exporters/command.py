"""``warpskin bake … -o OUT.glb|OUT.gltf``: the glTF side of the bake command.

:mod:`warpskin.cli.bake` adds these options (:func:`add_arguments`) and hands a glTF output
here: a scene (:func:`bake_scene_gltf`), the clips of a rig file (:func:`bake_rig_gltf`) or a
character without mesh (joint nodes and animations only).
"""

from __future__ import annotations

import argparse

from ..errors import WarpskinError
from . import is_gltf_path

__all__ = ["add_arguments", "bake_rig_gltf", "bake_scene_gltf", "check_gltf_options"]

_GLTF_ONLY = ("all_clips", "gltf_morph", "gltf_embed")
_USD_ONLY = ("format", "preview")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The bake options that apply to glTF output only."""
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
    if gltf and args.gltf_embed and not args.output.lower().endswith(".gltf"):
        raise WarpskinError(f"--gltf-embed applies to .gltf output; {args.output} is a GLB")
    return gltf


def bake_scene_gltf(args: argparse.Namespace, scene, device, *, clip_names=None) -> int:
    """Export ``scene`` (or several clip scenes) to ``args.output`` and report it."""
    from ..cli.bake import ProgressBar, _size
    from .gltf import export_gltf

    scenes = scene if isinstance(scene, list) else [scene]
    if args.all_clips and clip_names is None:
        raise WarpskinError("--all-clips applies to rig files (.glb, .gltf, .bvh, .usd*)")
    progress = ProgressBar(f"baking {scenes[0].name}", enabled=not args.no_progress)
    result = export_gltf(scenes, args.output, device=device, morph=args.gltf_morph,
                         embed=args.gltf_embed, clip_names=clip_names, progress=progress)
    parts = []
    if result.skinned_meshes:
        parts.append(f"{result.skinned_meshes} skinned meshes, {result.joints} joints")
    if result.morph_meshes:
        parts.append(f"{result.morph_meshes} morph meshes, {result.morph_targets} targets")
    clips = ", ".join(repr(c) for c in result.clips)
    print(f"wrote {result.path} (glTF, {'; '.join(parts)}; clips {clips}, {result.frames} "
          f"frames at {scenes[0].timeline.fps:g} fps, {_size(result.file_size)}, "
          f"{result.seconds:.2f} s)")
    for extra in result.files[1:]:
        print(f"  buffer: {extra}")
    return 0


def bake_rig_gltf(args: argparse.Namespace, character, device, meters: float | None) -> int:
    """Export one clip (``--clip``) or every clip (``--all-clips``) of a rig file.

    ``meters``: ``--meters-per-unit`` (None: the file's units).
    """
    from .gltf import export_motion_gltf

    if args.all_clips and args.clip is not None:
        raise WarpskinError("give --clip or --all-clips, not both")
    clips = [c.name for c in character.clips] if args.all_clips and character.clips \
        else [args.clip]
    if meters is not None:
        character.meters_per_unit = meters
    if not character.meshes:
        result = export_motion_gltf(character, args.output, clips=clips, fps=args.fps,
                                    frames=args.frames, embed=args.gltf_embed)
        print(f"wrote {result.path} (glTF, {result.joints} joints, no mesh; clips "
              f"{', '.join(repr(c) for c in result.clips)}, {result.frames} frames)")
        return 0
    scenes = [character.scene(name, fps=args.fps, frames=args.frames, method=args.method,
                              weights=args.weights or "file") for name in clips]
    names = [character.clip(name).name for name in clips]
    return bake_scene_gltf(args, scenes, device, clip_names=names)
