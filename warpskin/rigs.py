"""Ready-made rigs: the lab's pig, and the candy wrapper (LBS collapses, DQS does not).

The pig has a body → spine → head → snout skeleton with ears and legs; the candy wrapper is a
cylinder twisted by two bones.

Each function returns plain :class:`~warpskin.skeleton.Skeleton` and
:class:`~warpskin.animation.SkeletonAnimation` objects; weights come from
:func:`warpskin.weights.compute_skin_weights` (or the scene's ``Skinning`` deformer).
"""

from __future__ import annotations

import numpy as np

from .animation import JointTrack, SkeletonAnimation, axis_angle_rotation
from .mesh import Mesh
from .skeleton import Skeleton

__all__ = [
    "PIG_JOINTS",
    "candy_wrapper_weight_options",
    "cylinder_mesh",
    "make_candy_wrapper",
    "make_pig_rig",
]

#: Pig joints: name, parent, bind position in ``pig.off`` coordinates. The pig faces −z (snout
#: at z ≈ −0.5), its back is at −y and its feet at +y ≈ 0.22; its left is +x.
PIG_JOINTS: tuple[tuple[str, str | None, tuple[float, float, float]], ...] = (
    ("body", None, (0.0, 0.0, 0.2)),
    ("spine", "body", (0.0, 0.0, -0.1)),
    ("head", "spine", (0.0, 0.0, -0.27)),
    ("snout", "head", (0.0, 0.15, -0.43)),
    ("snout_tip", "snout", (0.0, 0.2, -0.5)),
    ("ear_l", "head", (0.13, -0.01, -0.35)),
    ("ear_l_tip", "ear_l", (0.28, -0.01, -0.36)),
    ("ear_r", "head", (-0.13, -0.01, -0.35)),
    ("ear_r_tip", "ear_r", (-0.28, -0.01, -0.36)),
    ("leg_fl", "spine", (0.11, 0.08, -0.11)),
    ("foot_fl", "leg_fl", (0.12, 0.22, -0.11)),
    ("leg_fr", "spine", (-0.11, 0.08, -0.11)),
    ("foot_fr", "leg_fr", (-0.12, 0.22, -0.11)),
    ("leg_rl", "body", (0.11, 0.08, 0.21)),
    ("foot_rl", "leg_rl", (0.12, 0.22, 0.21)),
    ("leg_rr", "body", (-0.11, 0.08, 0.21)),
    ("foot_rr", "leg_rr", (-0.12, 0.22, 0.21)),
)


def make_pig_rig(*, amplitude: float = 1.0) -> tuple[Skeleton, SkeletonAnimation]:
    """A 5-level skeleton for ``pig.off`` and a looping animation over ``t ∈ [0, 1]``.

    Levels: body → spine → head → snout → snout_tip, plus ears on the head and a two-joint leg
    at each corner. Animation: the head nods (±0.35 rad about x), the snout wiggles, the ears
    flap, the legs swing in a trot (diagonal pairs together) and the spine sways.

    Args:
        amplitude: Multiplies every angle (0 gives the rest pose at all times).

    Returns:
        ``(skeleton, animation)``; rotations are local, relative to identity rest rotations.
    """
    names = [j[0] for j in PIG_JOINTS]
    parents = [j[1] for j in PIG_JOINTS]
    positions = np.array([j[2] for j in PIG_JOINTS])
    skeleton = Skeleton.from_positions(names, parents, positions)
    a = float(amplitude)
    two_pi = 2.0 * np.pi

    def wave(scale: float, cycles: float, phase: float = 0.0):
        return lambda t: a * scale * np.sin(two_pi * (cycles * t + phase))

    x, y, z = (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)
    tracks = {
        "spine": JointTrack(rotation=axis_angle_rotation(y, wave(0.12, 1.0))),
        "head": JointTrack(rotation=axis_angle_rotation(x, wave(0.35, 1.0))),
        "snout": JointTrack(rotation=axis_angle_rotation(y, wave(0.3, 3.0))),
        "ear_l": JointTrack(rotation=axis_angle_rotation(z, wave(0.4, 2.0))),
        "ear_r": JointTrack(rotation=axis_angle_rotation(z, wave(-0.4, 2.0))),
        "leg_fl": JointTrack(rotation=axis_angle_rotation(x, wave(0.4, 2.0))),
        "leg_rr": JointTrack(rotation=axis_angle_rotation(x, wave(0.4, 2.0))),
        "leg_fr": JointTrack(rotation=axis_angle_rotation(x, wave(-0.4, 2.0))),
        "leg_rl": JointTrack(rotation=axis_angle_rotation(x, wave(-0.4, 2.0))),
    }
    return skeleton, SkeletonAnimation(skeleton, tracks)


def cylinder_mesh(
    *, length: float = 1.0, radius: float = 0.1, sides: int = 32, rings: int = 41
) -> Mesh:
    """A closed cylinder along +x from ``x = 0`` to ``length``, capped by triangle fans.

    Vertices: ``rings × sides`` on the side (ring ``r`` at ``x = r · length / (rings − 1)``,
    vertex ``r · sides + s`` at angle ``2π s / sides``), then the two cap centres. Outward
    normals, counter-clockwise faces.
    """
    xs = np.linspace(0.0, length, rings)
    angles = 2.0 * np.pi * np.arange(sides) / sides
    ring = np.stack([np.cos(angles), np.sin(angles)], axis=1) * radius
    side = np.concatenate([np.column_stack([np.full(sides, x), ring]) for x in xs])
    points = np.vstack([side, [[0.0, 0.0, 0.0], [length, 0.0, 0.0]]])
    faces = []
    for r in range(rings - 1):
        for s in range(sides):
            a, b = r * sides + s, r * sides + (s + 1) % sides
            c, d = a + sides, b + sides
            faces += [(a, b, d), (a, d, c)]
    start, end = rings * sides, rings * sides + 1
    last = (rings - 1) * sides
    for s in range(sides):
        faces.append((start, (s + 1) % sides, s))
        faces.append((end, last + s, last + (s + 1) % sides))
    return Mesh(points, np.asarray(faces, dtype=np.int32), name="candy_wrapper")


def make_candy_wrapper(
    *,
    length: float = 1.0,
    radius: float = 0.1,
    sides: int = 32,
    rings: int = 41,
    twist: float = np.pi,
) -> tuple[Mesh, Skeleton, SkeletonAnimation]:
    """The candy-wrapper test: a cylinder, two bones along it, the second twisted about x.

    Joint ``base`` sits at ``x = 0`` (bone to ``x = length / 2``); joint ``twist`` at
    ``length / 2`` is its child. ``twist`` is a leaf: give ``leaf_length = length / 2`` to the
    weights so its bone spans the second half (:func:`candy_wrapper_weight_options` gives the
    options used in ``docs/SKINNING.md``). The animation turns ``twist`` about +x by
    ``twist · t`` radians.

    Returns:
        ``(mesh, skeleton, animation)``.
    """
    mesh = cylinder_mesh(length=length, radius=radius, sides=sides, rings=rings)
    skeleton = Skeleton.from_positions(
        ["base", "twist"], [None, "base"], [[0.0, 0.0, 0.0], [length / 2.0, 0.0, 0.0]]
    )
    animation = SkeletonAnimation(
        skeleton,
        {"twist": JointTrack(rotation=axis_angle_rotation((1.0, 0.0, 0.0), lambda t: twist * t))},
    )
    return mesh, skeleton, animation


def candy_wrapper_weight_options(*, length: float = 1.0, radius: float = 0.1) -> dict:
    """Weight options for :func:`make_candy_wrapper`: compact falloff of radius ``3 · radius``.

    Each end is then bound to one bone only and the two blend over the middle
    ``|x − length / 2| < 2√2 · radius``. Pass as ``compute_skin_weights(mesh, skel, **options)``
    or ``Skinning(..., weight_options=options)``.
    """
    return {"leaf_length": length / 2.0, "falloff": "compact", "radius": 3.0 * radius}
