"""Run by a Python that has ``bpy`` (Blender as a module): import a USD file, print every
visible mesh's evaluated world-space points at the given frames as one JSON line.

    python evaluated_points.py FILE.usd 1,6

Output: ``{"armatures": n, "with_action": n, "instancers": n,
"frames": {"1": [[[x, y, z], ...], ...], ...}}`` (Blender's Z-up world coordinates).
"""

import json
import sys

import bpy
import numpy as np


def main(path: str, frames: list[int]) -> None:
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.wm.usd_import(filepath=path)
    scene = bpy.context.scene
    objects = list(scene.objects)
    armatures = [o for o in objects if o.type == "ARMATURE"]
    out = {
        "armatures": len(armatures),
        "with_action": sum(1 for o in armatures if o.animation_data and o.animation_data.action),
        "instancers": sum(1 for o in objects if o.instance_type == "COLLECTION"),
        "frames": {},
    }
    for frame in frames:
        scene.frame_set(frame)
        graph = bpy.context.evaluated_depsgraph_get()
        meshes = []
        for instance in graph.object_instances:
            obj = instance.object
            if obj.type != "MESH":
                continue
            mesh = obj.to_mesh()
            co = np.empty(len(mesh.vertices) * 3)
            mesh.vertices.foreach_get("co", co)
            world = np.array(instance.matrix_world)
            meshes.append((co.reshape(-1, 3) @ world[:3, :3].T + world[:3, 3]).tolist())
            obj.to_mesh_clear()
        out["frames"][str(frame)] = meshes
    print("JSON" + json.dumps(out))


if __name__ == "__main__":
    main(sys.argv[1], [int(f) for f in sys.argv[2].split(",")])
