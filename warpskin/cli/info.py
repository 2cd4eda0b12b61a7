"""``warpskin info MESH [--json]``: counts and topology of a mesh file."""

from __future__ import annotations

import argparse
import json

ORDER = 10


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("info", help="print counts and topology of a mesh file")
    parser.add_argument("mesh", help="mesh file (.off, .obj, .ply, .stl, .glb)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--curvature", action="store_true",
                        help="add Gaussian and mean curvature statistics and the total "
                        "angle defect")
    parser.set_defaults(func=run)


def mesh_summary(mesh) -> dict:
    """The ``info`` keys for a mesh: counts, topology and bounds.

    ``components`` counts the pieces of the vertex graph of face edges (an unreferenced vertex
    is a piece of its own); ``manifold`` means no edge has more than two faces; the Euler
    characteristic is ``V - E + F`` over the triangulated faces.
    """
    topo = mesh.topology
    return {
        "vertices": mesh.vertex_count,
        "faces": mesh.face_count,
        "edges": topo.edge_count,
        "boundary_edges": int(topo.boundary_edges.shape[0]),
        "components": topo.component_count,
        "manifold": topo.is_manifold,
        "euler_characteristic": topo.euler_characteristic,
        "bounds": mesh.bounds.tolist(),
    }


def run(args: argparse.Namespace) -> int:
    from ..io import load_mesh

    mesh = load_mesh(args.mesh)
    summary = mesh_summary(mesh)
    if getattr(args, "curvature", False):
        from ..curvature import compute_curvature, curvature_statistics

        stats = curvature_statistics(compute_curvature(mesh, device="cpu"))
        if not args.json:
            stats = {key: "  ".join(f"{k} {v:.6g}" for k, v in value.items())
                     if isinstance(value, dict) else value for key, value in stats.items()}
        summary.update(stats)
    if args.json:
        print(json.dumps(summary))
        return 0
    width = max(len(key) for key in summary)
    print(f"{args.mesh}")
    for key, value in summary.items():
        if key == "bounds":
            value = "min " + " ".join(f"{x:.6g}" for x in value[0]) + "  max " + " ".join(
                f"{x:.6g}" for x in value[1]
            )
        elif isinstance(value, bool):
            value = "yes" if value else "no"
        print(f"  {key.replace('_', ' '):<{width}}  {value}")
    return 0
