"""``warpskin info MESH|RIG [--json]``: counts and topology of a mesh file.

For a rig file (``.glb``/``.gltf`` with a skin, ``.bvh``, ``.usd*``) the counts are those of
its meshes together, plus a ``rig`` block: ``{"joints", "max_influences", "clips": [{"name",
"duration"}]}`` (durations in seconds), and for a file with spring bones (VRMC_springBone) a
``springs`` list: ``[{"joints": [joint names], "colliders": n}]``.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from ._common import add_outside_uris_option, add_weld_option

ORDER = 10


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("info", help="print counts and topology of a mesh file")
    parser.add_argument("mesh", help="mesh file (.off, .obj, .ply, .stl, .glb) or rig file "
                        "(.glb, .gltf, .bvh, .usd*)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    add_weld_option(parser)
    parser.add_argument("--curvature", action="store_true",
                        help="add Gaussian and mean curvature statistics and the total "
                        "angle defect")
    add_outside_uris_option(parser)
    parser.set_defaults(func=run)


def mesh_summary(mesh) -> dict:
    """The ``info`` keys for a mesh: counts, topology and bounds.

    ``components`` counts the pieces of the vertex graph of face edges (an unreferenced vertex
    is a piece of its own); ``manifold`` means no edge has more than two faces and no vertex
    joins several fans of faces (``nonmanifold_vertices`` counts those); ``oriented`` means
    no two faces run an edge the same way (consistent winding); ``coincident_vertices``
    counts vertices at the position of another (an unwelded mesh: ``--weld``); the Euler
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
        "nonmanifold_vertices": int(topo.nonmanifold_vertices.sum()),
        "oriented": topo.is_consistently_oriented,
        "coincident_vertices": mesh.coincident_vertex_count(),
        "euler_characteristic": topo.euler_characteristic,
        "bounds": mesh.bounds.tolist(),
    }


def _rig_summary(path: str, *, allow_outside_uris: bool = False):
    """``(merged mesh or None, rig block)`` of a rig file; None, None for a glTF without skin."""
    from ..character import NoRigError
    from ..importers import load_character
    from ..mesh import Mesh

    try:
        character = load_character(path, allow_outside_uris=allow_outside_uris)
    except NoRigError:
        return None, None
    mesh = None
    if character.meshes:
        points, faces, offset = [], [], 0
        for binding in character.meshes:
            points.append(binding.mesh.points)
            faces.append(binding.mesh.faces + offset)
            offset += binding.mesh.vertex_count
        mesh = Mesh(np.concatenate(points), np.concatenate(faces), name=character.name,
                    source=path)
    rig = character.info()
    if character.springs:
        rig["springs"] = character.springs.summary()
    return mesh, rig


def run(args: argparse.Namespace) -> int:
    from ..importers import is_rig_path
    from ._common import read_mesh

    rig = mesh = None
    if is_rig_path(args.mesh):
        mesh, rig = _rig_summary(args.mesh,
                                 allow_outside_uris=getattr(args, "allow_outside_uris", False))
    if rig is None:
        mesh, _ = read_mesh(args.mesh, weld=getattr(args, "weld", False))
    summary = mesh_summary(mesh) if mesh is not None else {}  # no mesh: motion capture
    if getattr(args, "curvature", False) and mesh is not None:
        from ..curvature import compute_curvature, curvature_statistics

        stats = curvature_statistics(compute_curvature(mesh, device="cpu"))
        if not args.json:
            stats = {key: "  ".join(f"{k} {v:.6g}" for k, v in value.items())
                     if isinstance(value, dict) else value for key, value in stats.items()}
        summary.update(stats)
    if rig is not None:
        springs = rig.pop("springs", None)
        summary["rig"] = rig
        if springs is not None:
            summary["springs"] = springs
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
        elif key == "rig":
            clips = ", ".join(f"{c['name']} ({c['duration']:.3g} s)" for c in value["clips"])
            value = (f"{value['joints']} joints, up to {value['max_influences']} influences, "
                     f"clips: {clips or 'none'}")
        elif key == "springs":
            value = "; ".join(f"{' > '.join(s['joints'])} ({s['colliders']} colliders)"
                              for s in value)
        print(f"  {key.replace('_', ' '):<{width}}  {value}")
    return 0
