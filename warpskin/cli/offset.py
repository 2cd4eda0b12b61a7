"""``warpskin offset IN OUT --distance D``: move every vertex along its normal by D."""

from __future__ import annotations

import argparse

from ..devices import get_device
from ._common import add_weld_option, read_mesh

ORDER = 41


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "offset",
        help="offset a mesh file along its vertex normals",
        description="Write OUT with every vertex of IN moved to x + D n (n the unit vertex "
        "normal), keeping vertex order and faces. A negative D moves inwards.",
    )
    parser.add_argument("input", metavar="IN", help="mesh file (.off, .obj, .ply, .stl, .glb)")
    parser.add_argument("output", metavar="OUT", help="output mesh file")
    parser.add_argument("--distance", type=float, required=True,
                        help="offset D in the mesh's units (metres)")
    parser.add_argument("--weighting", choices=("uniform", "area", "angle"), default="area",
                        help="vertex-normal weighting (default: area)")
    add_weld_option(parser)
    parser.add_argument("--device", default="cpu", help="Warp device: cpu (default) or cuda:0")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from ..deform.surface import NormalOffset
    from ..io import save_mesh

    device = get_device(args.device)
    mesh, merged = read_mesh(args.input, weld=args.weld)
    # relative to the centre (float64), so float32 rounds to the mesh's size, not its position
    local, centre = mesh.centred()
    moved = NormalOffset(args.distance, weighting=args.weighting).deform(local, device=device)
    save_mesh(mesh.with_points(moved.astype(np.float64) + centre), args.output)
    print(f"{args.output}: offset {args.distance:g} along {args.weighting}-weighted normals, "
          f"{mesh.vertex_count} vertices" + (f", welded {merged} coincident vertices"
                                             if args.weld else ""))
    return 0
