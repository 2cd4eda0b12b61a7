"""Test VRM 1.0 spring files (``VRMC_springBone`` + extended colliders) built with GltfBuilder.

The rig: ``root`` (animated: sways and turns) → ``hips`` → ``head`` → ``hair1..hair4`` (a
spring of four joints, hair4 the tail) and ``hips`` → ``tail1..tail3`` (a second spring, in
the space of a center node). Colliders: a sphere on the head, a capsule on the hips, an
extended plane under the hips and an extended inside-sphere around the tail. The head is
scaled by 1.25: its collider's offset scales, its radius (and the hair's hit radius) does not.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from gltf_builder import GltfBuilder

from warpskin import transforms

NODES = ["root", "hips", "head", "hair1", "hair2", "hair3", "hair4", "tail1", "tail2", "tail3"]
HAIR = ["hair1", "hair2", "hair3", "hair4"]
TAIL = ["tail1", "tail2", "tail3"]
#: Length of the hair chain (hair1 → hair4, under the head's scale 1.25), metres.
HAIR_LENGTH = 0.34 * 1.25


def root_motion(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(translations (K, 3), rotations (K, 4))`` of the root at times ``t`` (moves until 3 s)."""
    t = np.asarray(t, np.float64)
    active = np.clip(t, 0.0, 3.0)
    translation = np.stack([0.25 * np.sin(2.2 * active), 0.05 * np.sin(5.0 * active),
                            0.2 * np.sin(1.3 * active)], axis=1)
    rotation = np.stack([transforms.quat_from_axis_angle((0, 1, 0), 0.9 * np.sin(1.7 * a))
                         for a in active])
    return translation, rotation


def write_spring_file(path: Path, *, frames: int = 301, fps: float = 60.0,
                      colliders: bool = True, extended: bool = True, center: bool = True,
                      mesh: bool = False, hair: dict | None = None) -> Path:
    """Write the spring rig (see the module docstring) with a root clip sampled every frame."""
    b = GltfBuilder()
    root = b.node("root")
    hips = b.node("hips", parent=root, translation=(0, 1.0, 0))
    head = b.node("head", parent=hips, translation=(0, 0.5, 0), scale=(1.25, 1.25, 1.25))
    h1 = b.node("hair1", parent=head, translation=(0, 0.08, -0.1),
                rotation=transforms.quat_from_axis_angle((1, 0, 0), 2.4))
    h2 = b.node("hair2", parent=h1, translation=(0, 0.12, 0),
                rotation=transforms.quat_from_axis_angle((0, 0, 1), 0.15))
    h3 = b.node("hair3", parent=h2, translation=(0, 0.12, 0), scale=(1.0, 1.2, 1.0))
    b.node("hair4", parent=h3, translation=(0, 0.1 / 1.2, 0))
    t1 = b.node("tail1", parent=hips, translation=(0, -0.1, -0.15),
                rotation=transforms.quat_from_axis_angle((1, 0, 0), -2.0))
    t2 = b.node("tail2", parent=t1, translation=(0, 0.15, 0))
    b.node("tail3", parent=t2, translation=(0, 0.15, 0))
    if mesh:
        box = np.array([[x, y, z] for x in (-0.02, 0.02) for y in (0.0, 0.1)
                        for z in (-0.02, 0.02)])
        head_world = transforms.compose(transforms.translation_matrix((0, 1.5, 0)),
                                        transforms.scale_matrix(1.25))
        world = transforms.compose(head_world, transforms.translation_matrix((0, 0.08, -0.1)),
                                   transforms.axis_angle_matrix4((1, 0, 0), 2.4))
        points = transforms.transform_points(world, box)
        faces = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                          [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
        joints = np.zeros((8, 4), np.uint16)
        joints[:, 0] = 1  # skin joint 1 = hair1
        weights = np.zeros((8, 4))
        weights[:, 0] = 1.0
        m = b.mesh(points, faces, joints=[joints], weights=[weights], name="hairbox")
        inverse_bind = np.stack([np.linalg.inv(head_world), np.linalg.inv(world)])
        skin = b.skin([head, h1], inverse_bind)
        b.node("hairbox", mesh=m, skin=skin)
    times = np.arange(frames) / fps
    translation, rotation = root_motion(times)
    b.animation([(root, "translation", times, translation, "LINEAR"),
                 (root, "rotation", times, rotation, "LINEAR")], name="sway")
    hair_settings = {"stiffness": 0.6, "dragForce": 0.25, "gravityPower": 0.8,
                     "gravityDir": [0.0, -1.0, 0.0], "hitRadius": 0.03}
    hair_settings.update(hair or {})
    ext: dict = {
        "specVersion": "1.0",
        "springs": [
            {"name": "hair", "joints": [{"node": NODES.index(n), **hair_settings} for n in HAIR],
             "colliderGroups": [0] if colliders else []},
        ],
    }
    tail_spring = {"name": "tail",
                   "joints": [{"node": NODES.index(n), "stiffness": 1.5, "dragForce": 0.5,
                               "gravityPower": 0.3, "gravityDir": [0.0, -0.7, 0.3],
                               "hitRadius": 0.02} for n in TAIL],
                   "colliderGroups": [1] if colliders else []}
    if center:
        tail_spring["center"] = NODES.index("hips")
    ext["springs"].append(tail_spring)
    if colliders:
        ext["colliders"] = [
            {"node": head, "shape": {"sphere": {"offset": [0, 0.02, -0.02], "radius": 0.12}}},
            {"node": hips, "shape": {"capsule": {"offset": [0, 0.0, -0.12], "radius": 0.08,
                                                 "tail": [0, 0.45, -0.12]}}},
        ]
        if extended:
            ext["colliders"] += [
                {"node": hips, "shape": {"sphere": {"radius": 0.0}},
                 "extensions": {"VRMC_springBone_extended_collider": {
                     "specVersion": "1.0",
                     "shape": {"plane": {"offset": [0, -0.32, 0], "normal": [0, 1, 0.2]}}}}},
                {"node": hips, "shape": {"sphere": {"radius": 0.0}},
                 "extensions": {"VRMC_springBone_extended_collider": {
                     "specVersion": "1.0",
                     "shape": {"sphere": {"offset": [0, -0.2, -0.2], "radius": 0.3,
                                          "inside": True}}}}},
            ]
        ext["colliderGroups"] = [{"name": "body", "colliders": [0, 1]},
                                 {"name": "seat", "colliders": [2, 3] if extended else [1]}]
    b.doc["extensionsUsed"] = ["VRMC_springBone"] + (
        ["VRMC_springBone_extended_collider"] if colliders and extended else [])
    b.doc["extensions"] = {"VRMC_springBone": ext}
    return b.write(path)
