"""``warpskin retarget MOTION --onto CHARACTER -o OUT.usd*|.glb|.gltf``: one rig's clip on another.

MOTION and CHARACTER are anything :func:`warpskin.importers.load_character` reads (BVH, glTF,
UsdSkel, the skeleton-only USD this command writes for a bare skeleton). The clip is retargeted
by :func:`warpskin.motion.retarget` (joints mapped by name unless ``--map MAP.toml`` says
otherwise) and written like ``warpskin bake`` writes a rig's clip: a point cache, a UsdSkel
rig or both for a character with meshes, a Skeleton + SkelAnimation for a bare skeleton
(``--format skel``); a ``.glb``/``.gltf`` output goes through the glTF exporter as ``warpskin
bake`` sends it (:mod:`warpskin.exporters.command`: a skinned character, or joint nodes and the
animation for a bare skeleton). ``--json`` prints one JSON object: the joint map (``mapped``
{target: source}, ``unmapped_target`` and ``unmapped_source`` {joint: reason}), ``root_scale``,
the output and its frames.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys

from ..devices import get_device
from ..errors import WarpskinError
from ._common import add_outside_uris_option

ORDER = 2


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "retarget",
        help="play a clip of one rig (BVH, glTF, UsdSkel) on another character",
        description="Retarget a clip of MOTION onto CHARACTER's skeleton (joints mapped by "
        "name: Left/L/_l/.L sides; hips/pelvis, spine/back/chest, neck, head, shoulder/clavicle, "
        "arm/upperarm, forearm/elbow, hand/wrist, upleg/thigh/hip, leg/knee/shin/calf, "
        "foot/ankle, toe/toebase; a TOML [joints] table target = \"source\" overrides) and "
        "write it as time-sampled USD or glTF 2.0 (.glb, .gltf). Frame k samples the source "
        "clip at k/FPS.",
    )
    parser.add_argument("motion", help="rig file with the clip (.bvh, .glb, .gltf, .usd*)")
    parser.add_argument("--onto", required=True, metavar="CHARACTER",
                        help="rig file that plays it (a mesh-less one, e.g. a BVH: --format skel)")
    parser.add_argument("-o", "--output", required=True,
                        help="output file, .usda (text), .usdc or .usd (binary); .glb or "
                        ".gltf: glTF 2.0 (docs/GLTF.md)")
    parser.add_argument("--clip", help="the source clip (default: the first)")
    parser.add_argument("--map", metavar="MAP.toml",
                        help="joint map overriding the automatic one: [joints] target = \"source\"")
    parser.add_argument("--format", choices=("points", "skel", "both"),
                        help="as in `warpskin bake` (default: skel for a skinned character)")
    parser.add_argument("--method", choices=("lbs", "dqs"),
                        help="skinning method (default: the character's own, else lbs)")
    parser.add_argument("--fps", type=float,
                        help="frames per second (default: the source clip's rate)")
    parser.add_argument("--frames", type=int,
                        help="number of frames (default: the whole clip, up to 50,000 frames)")
    parser.add_argument("--device", default="cpu", help="Warp device: cpu (default) or cuda:0")
    add_outside_uris_option(parser)
    parser.add_argument("--json", action="store_true",
                        help="print one JSON object (joint map, root scale, output) on stdout")
    parser.add_argument("--preview", action="store_true",
                        help="also render a PNG preview next to the output")
    parser.add_argument("--no-progress", action="store_true", help="never show a progress bar")
    from ..exporters.command import add_arguments as add_gltf_arguments

    add_gltf_arguments(parser, all_clips=False)  # one clip: --gltf-morph, --gltf-embed
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..exporters.command import check_gltf_options
    from ..importers import load_character
    from ..motion import Retargeter, character_with_clip
    from .bake import _bake_and_report, _check_default_take, _check_frames_and_fps, _write_motion

    gltf = check_gltf_options(args)
    if not gltf:  # glTF output goes to the exporter (warpskin.exporters.command)
        from ..usd import check_usd_path

        check_usd_path(args.output)
    _check_frames_and_fps(args.frames, args.fps)
    device = get_device(args.device)
    source = load_character(args.motion, allow_outside_uris=args.allow_outside_uris)
    _check_default_take(args, source, args.motion)
    target = load_character(args.onto, allow_outside_uris=args.allow_outside_uris)
    if not target.meshes and args.format not in (None, "skel"):
        raise WarpskinError(f"{args.onto}: has no mesh (a bare skeleton); --format "
                            f"{args.format} needs one: use --format skel")
    retargeter = Retargeter(source, target, args.map)
    clip = retargeter.clip(args.clip, fps=args.fps, frames=args.frames)
    played = character_with_clip(target, clip)
    args.clip = clip.name
    out = sys.stderr if args.json else sys.stdout
    mapping = retargeter.mapping
    print(f"retargeted {clip.name!r} from {source.name} onto {target.name}: "
          f"{len(mapping.mapped)} joints mapped, {len(mapping.unmapped_target)} target and "
          f"{len(mapping.unmapped_source)} source joints left out (--json says why), hips "
          f"{retargeter.hips[0]} <- {retargeter.hips[1]}, root scale "
          f"{retargeter.root_scale:.4g}", file=out)
    with contextlib.redirect_stdout(out):
        if not target.meshes:
            _write_motion(args, played, None)
        elif gltf:  # the animation named after the clip, as `bake RIG -o OUT.glb` names it
            from ..exporters.command import bake_scene_gltf

            bake_scene_gltf(args, played.scene(clip.name, fps=clip.frame_rate,
                                               method=args.method), device,
                            clip_names=[clip.name])
        else:
            scene = played.scene(clip.name, fps=clip.frame_rate, method=args.method)
            # the bake's text summary (its --json is this command's report, printed below)
            bake_args = argparse.Namespace(**{**vars(args), "json": False})
            _bake_and_report(bake_args, scene, device)
    if args.json:
        report = retargeter.report()
        report.update(output=str(args.output), clip=clip.name, frames=clip.default_frames(
            clip.frame_rate), fps=clip.frame_rate, hips=list(retargeter.hips))
        print(json.dumps(report))
    return 0
