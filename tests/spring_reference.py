"""A float64 numpy reference of VRM spring bones, written from three-vrm-springbone 3.5.5's sources.

Readable, one joint at a time, straight from ``VRMSpringBoneJoint.update`` /
``setInitState``, ``VRMSpringBoneColliderShape*.calculateCollision`` and
``VRMSpringBoneManager.update`` (node_modules/@pixiv/three-vrm-springbone/lib): no warpskin
code. A rig is a list of nodes (parent index, rest T, R (x, y, z, w), S); springs and
colliders are plain dicts.
"""

from __future__ import annotations

import numpy as np
from gltf_builder import reference_quat_matrix


def compose(t, q, s) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = reference_quat_matrix(q) * np.asarray(s, float)[None, :]
    m[:3, 3] = t
    return m


def quat_mul(a, b) -> np.ndarray:
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array([aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz])


def from_unit_vectors(a, b) -> np.ndarray:
    """three.js Quaternion.setFromUnitVectors."""
    r = float(np.dot(a, b)) + 1.0
    if r < np.finfo(float).eps:
        q = np.array([-a[1], a[0], 0.0, 0.0]) if abs(a[0]) > abs(a[2]) else \
            np.array([0.0, -a[2], a[1], 0.0])
    else:
        c = np.cross(a, b)
        q = np.array([c[0], c[1], c[2], r])
    return q / np.linalg.norm(q)


def point(m, p) -> np.ndarray:
    return m[:3, :3] @ p + m[:3, 3]


def direction(m, d) -> np.ndarray:
    v = m[:3, :3] @ d
    return v / np.linalg.norm(v)


def collide(shape: dict, world: np.ndarray, tail: np.ndarray, hit_radius: float):
    """``(distance, push direction)`` of ``calculateCollision`` for the collider on ``world``."""
    head = point(world, shape.get("offset", np.zeros(3)))  # updateColliderMatrix
    kind = shape["kind"]
    if kind == "plane":
        normal = np.linalg.inv(world[:3, :3]).T @ shape["normal"]
        normal /= np.linalg.norm(normal)
        return float(np.dot(tail - head, normal)) - hit_radius, normal
    target = tail - head
    if kind == "capsule":
        axis = point(world, shape["tail"]) - head  # (tail − offset) through the collider matrix
        length_sq = float(np.dot(axis, axis))
        d = float(np.dot(axis, target))
        if d <= 0:
            pass
        elif length_sq <= d:
            target = target - axis
        else:
            target = target - axis * (d / length_sq)
    length = float(np.linalg.norm(target))
    inside = shape.get("inside", False)
    distance = (shape["radius"] - hit_radius - length) if inside else \
        (length - hit_radius - shape["radius"])
    if distance < 0:
        target = target / length
        if inside:
            target = -target
    return distance, target


class ReferenceRig:
    """Nodes with rest TRS; springs of node indices; three-vrm's update, in float64.

    Args:
        parents: ``(N,)`` parent node (-1 root), parents before children.
        rest: ``[(t, q, s)]`` rest local TRS per node.
        springs: ``[{"joints": [...], "stiffness", "drag", "gravity_power", "gravity_dir",
            "hit_radius", "colliders": [...], "center": node or None}]`` (settings per spring).
        colliders: ``[{"node", "kind", "offset", "radius", "tail", "normal", "inside"}]``.
        fixed_length: Keep each bone's rest length (the specification's pseudo-code) instead
            of re-measuring it every update (three-vrm).
    """

    def __init__(self, parents, rest, springs, colliders=(), *, fixed_length: bool = False):
        self.parents = list(parents)
        self.rest = [(np.asarray(t, float), np.asarray(q, float), np.asarray(s, float))
                     for t, q, s in rest]
        self.springs = springs
        self.colliders = list(colliders)
        self.fixed_length = fixed_length  # the spec's pseudo-code: the rest length, kept
        self.joints = []  # one per simulated link, in spring order (the manager's sort order)
        for spring in springs:
            nodes = spring["joints"]
            for a, b in zip(nodes, nodes[1:], strict=False):
                self.joints.append({"bone": a, "child": b, "spring": spring})

    def world(self, local) -> list[np.ndarray]:
        out = []
        for i, p in enumerate(self.parents):
            out.append(local[i] if p < 0 else out[p] @ local[i])
        return out

    def pose(self, overrides: dict) -> list[np.ndarray]:
        """Local matrices: rest, with ``{node: (t, q, s)}`` replacing some (the clip)."""
        local = []
        for i, trs in enumerate(self.rest):
            t, q, s = overrides.get(i, trs)
            local.append(compose(t, q, s))
        return local

    def init(self, overrides: dict) -> None:
        """``setInitState`` under the clip pose ``overrides``."""
        self.rotation = {j["bone"]: self.rest[j["bone"]][1].copy() for j in self.joints}
        local = self.pose(overrides)
        for bone, q in self.rotation.items():
            local[bone] = compose(self.rest[bone][0], q, self.rest[bone][2])
        world = self.world(local)
        for joint in self.joints:
            bone, child = joint["bone"], joint["child"]
            joint["child_local"] = self.rest[child][0].copy()
            joint["axis"] = joint["child_local"] / np.linalg.norm(joint["child_local"])
            center = joint["spring"].get("center")
            to_center = np.linalg.inv(world[center]) if center is not None else np.eye(4)
            tail = point(world[bone], joint["child_local"])
            joint["current"] = point(to_center, tail)
            joint["prev"] = joint["current"].copy()
            joint["child_world"] = tail  # the child's world position as of the last update
            joint["rest_length"] = float(np.linalg.norm(tail - world[bone][:3, 3]))
        self.last_world = world

    def update(self, overrides: dict, dt: float) -> list[np.ndarray]:
        """``VRMSpringBoneManager.update(dt)`` after the clip set ``overrides``; world matrices."""
        local = self.pose(overrides)
        for bone, q in self.rotation.items():  # spring bones keep their simulated rotation
            local[bone] = compose(self.rest[bone][0], q, self.rest[bone][2])
        world = self.world(local)  # ancestors and colliders (not below a spring bone)
        collider_world = [world[c["node"]] for c in self.colliders]
        for joint in self.joints:
            bone, spring = joint["bone"], joint["spring"]
            parent = world[self.parents[bone]] if self.parents[bone] >= 0 else np.eye(4)
            world[bone] = parent @ local[bone]
            position = world[bone][:3, 3]
            length = joint["rest_length"] if self.fixed_length else \
                np.linalg.norm(position - joint["child_world"])
            rest_local = compose(*self.rest[bone])
            axis_world = direction(parent, direction(rest_local, joint["axis"]))
            center = spring.get("center")
            center_world = world[center] if center is not None else np.eye(4)
            inertia = joint["current"] + (joint["current"] - joint["prev"]) * (1 - spring["drag"])
            tail = (point(center_world, inertia) + axis_world * spring["stiffness"] * dt
                    + np.asarray(spring["gravity_dir"], float) * spring["gravity_power"] * dt)
            tail = position + (tail - position) / np.linalg.norm(tail - position) * length
            for c in spring.get("colliders", []):
                distance, push = collide(self.colliders[c], collider_world[c], tail,
                                         spring["hit_radius"])
                if distance < 0:
                    tail = tail + push * -distance
                    tail = position + (tail - position) * (length / np.linalg.norm(tail - position))
            joint["prev"] = joint["current"]
            joint["current"] = point(np.linalg.inv(center_world), tail)
            initial_world_inv = np.linalg.inv(parent @ rest_local)
            d = point(initial_world_inv, tail)
            d = d / np.linalg.norm(d)
            q = quat_mul(self.rest[bone][1], from_unit_vectors(joint["axis"], d))
            self.rotation[bone] = q
            local[bone] = compose(self.rest[bone][0], q, self.rest[bone][2])
            world[bone] = parent @ local[bone]
            # descendants of the bone (its child first) follow
            for i in range(bone + 1, len(self.parents)):
                p = self.parents[i]
                if p >= 0 and (p == bone or self._below(i, bone)):
                    world[i] = world[p] @ local[i]
            joint["child_world"] = point(world[bone], joint["child_local"])
        self.last_world = world
        return world

    def _below(self, i: int, ancestor: int) -> bool:
        p = self.parents[i]
        while p >= 0:
            if p == ancestor:
                return True
            p = self.parents[p]
        return False
