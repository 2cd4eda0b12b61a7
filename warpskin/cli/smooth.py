"""``warpskin smooth IN OUT``: Laplacian smoothing of a mesh file (vertex order and faces kept)."""

from __future__ import annotations

import argparse
import warnings

from ..devices import get_device
from ..errors import StabilityWarning
from ._common import add_weld_option, read_mesh

ORDER = 40

#: A smoothed mesh more than this many times the input's size (bounding-box diagonal) is
#: reported as diverged: smoothing shrinks a mesh (Taubin's inflating step by a few percent).
DIVERGED_GROWTH = 2.0


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "smooth",
        help="Laplacian-smooth a mesh file",
        description="Smooth the vertices of IN and write OUT (format from its extension) with the "
        "same vertex order and faces. Explicit methods are stable for 0 <= lambda <= 1 (Taubin: "
        "0 < lambda < -mu); implicit is stable for any lambda >= 0.",
    )
    parser.add_argument("input", metavar="IN", help="mesh file (.off, .obj, .ply, .stl, .glb)")
    parser.add_argument("output", metavar="OUT", help="output mesh file")
    parser.add_argument("--method", choices=("uniform", "cotan", "taubin", "implicit"),
                        default="uniform", help="smoothing operator (default: uniform)")
    parser.add_argument("--lambda", dest="lam", type=float, default=0.5,
                        help="step size lambda (default: 0.5)")
    parser.add_argument("--mu", type=float, default=None,
                        help="Taubin's second step (default: 1 / (0.1 - 1/lambda), pass band "
                        "0.1; -0.526 for lambda 0.5)")
    parser.add_argument("--iterations", type=int, default=10,
                        help="number of steps (default: 10, for a visible effect from the "
                        "command line; the Python API smooth_points / Smooth default to 1)")
    parser.add_argument("--weights", choices=("uniform", "cotan"), default=None,
                        help="edge weights of taubin and implicit (default: uniform)")
    parser.add_argument("--pin-boundary", action="store_true",
                        help="keep boundary vertices in place (uniform method); without it an "
                        "open boundary shrinks")
    add_weld_option(parser)
    parser.add_argument("--device", default="cpu", help="Warp device: cpu (default) or cuda:0")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..io import save_mesh
    from ..measures import enclosed_volume
    from ..smoothing import smooth_mesh

    device = get_device(args.device)
    mesh, merged = read_mesh(args.input, weld=args.weld)
    options = {"pin_boundary": True} if args.pin_boundary else {}
    smoothed = smooth_mesh(mesh, method=args.method, lam=args.lam, iterations=args.iterations,
                           mu=args.mu, weights=args.weights, device=device, **options)
    growth = smoothed.diagonal / mesh.diagonal if mesh.diagonal > 0 else 1.0
    diverged = not growth <= DIVERGED_GROWTH
    if diverged:  # smoothing shrinks: a result this much larger is an unstable λ's blow-up
        warnings.warn(f"smoothing diverged: the result is {growth:.3g} times the size of "
                      f"{args.input} (λ {args.lam:g} outside the stable range?); written as "
                      "computed", StabilityWarning, stacklevel=1)
    save_mesh(smoothed, args.output)
    if diverged:
        change = f" (diverged: {growth:.3g} times the input's size; no volume change reported)"
    elif mesh.topology.is_closed:
        before, after = enclosed_volume(mesh), enclosed_volume(smoothed)
        change = f" (volume {100 * (after / before - 1):+.2f} %)" if before else ""
    else:  # the "enclosed" volume of an open mesh depends on the origin: not reported
        change = " (open mesh: no volume change reported)"
    welded = f", welded {merged} coincident vertices" if args.weld else ""
    pinned = ", boundary pinned" if args.pin_boundary else ""
    print(f"{args.output}: {args.method} smoothing, lambda {args.lam:g}, "
          f"{args.iterations} iteration(s), {mesh.vertex_count} vertices{welded}{pinned}"
          f"{change}")
    return 0
