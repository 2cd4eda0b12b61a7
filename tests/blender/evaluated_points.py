"""Run by a Python that has ``bpy`` (Blender as a module): import a USD or glTF file, print every
visible mesh's evaluated world-space points at the given frames as one JSON line.

    python evaluated_points.py FILE.usd|FILE.glb|FILE.gltf 1,6 [FPS]

USD goes through Blender's USD importer, ``.glb``/``.gltf`` through its glTF importer (with the
scene's frame rate set to FPS first, when given, so that the importer keys glTF seconds at that
rate).

Output: ``{"armatures": n, "with_action": n, "instancers": n, "fps": f,
"frames": {"1": [[[x, y, z], ...], ...], ...}, "names": {"1": [name, ...], ...}}`` (Blender's
Z-up world coordinates; ``names[f][k]`` is the object of mesh ``frames[f][k]``).
"""

import json
import sys

import bpy
import numpy as np


def import_file(path: str, fps: float | None) -> None:
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    if fps is not None:
        scene.render.fps = round(fps)
        scene.render.fps_base = round(fps) / fps
    if path.lower().endswith((".glb", ".gltf")):
        assert bpy.ops.import_scene.gltf(filepath=path) == {"FINISHED"}
    else:
        bpy.ops.wm.usd_import(filepath=path)


def main(path: str, frames: list[int], fps: float | None) -> None:
    import_file(path, fps)
    scene = bpy.context.scene
    objects = list(scene.objects)
    armatures = [o for o in objects if o.type == "ARMATURE"]
    out = {
        "armatures": len(armatures),
        "with_action": sum(1 for o in armatures if o.animation_data and o.animation_data.action),
        "instancers": sum(1 for o in objects if o.instance_type == "COLLECTION"),
        "fps": scene.render.fps / scene.render.fps_base,
        "frames": {},
        "names": {},
    }
    for frame in frames:
        scene.frame_set(frame)
        graph = bpy.context.evaluated_depsgraph_get()
        meshes, names = [], []
        for instance in graph.object_instances:
            obj = instance.object
            if obj.type != "MESH":
                continue
            mesh = obj.to_mesh()
            co = np.empty(len(mesh.vertices) * 3)
            mesh.vertices.foreach_get("co", co)
            world = np.array(instance.matrix_world)
            meshes.append((co.reshape(-1, 3) @ world[:3, :3].T + world[:3, 3]).tolist())
            names.append(obj.name)
            obj.to_mesh_clear()
        out["frames"][str(frame)] = meshes
        out["names"][str(frame)] = names
    print("JSON" + json.dumps(out))


if __name__ == "__main__":
    main(sys.argv[1], [int(f) for f in sys.argv[2].split(",")],
         float(sys.argv[3]) if len(sys.argv) > 3 else None)
