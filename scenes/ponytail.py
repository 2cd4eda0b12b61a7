"""Spring bones: the shared human's ponytail swinging on its clip (a stand-in tail without it)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from warpskin.animation import JointTrack, SkeletonAnimation, axis_angle_rotation
from warpskin.character import Character, Clip, SkinBinding
from warpskin.dynamics import SpringChain, SpringSet, simulate_clip
from warpskin.rigs import cylinder_mesh
from warpskin.skeleton import Skeleton
from warpskin.transforms import axis_angle_matrix4, transform_points

#: The shared human: ``$WARPSKIN_HUMAN``, else ``rigged/bcn_human.glb`` in
#: ``$WARPSKIN_SHARED_DATA`` or in ``../shared/data`` beside the checkout.
_SHARED = Path(os.environ.get("WARPSKIN_SHARED_DATA")
               or Path(__file__).resolve().parents[1].parent / "shared" / "data")
HUMAN = Path(os.environ.get("WARPSKIN_HUMAN") or _SHARED / "rigged" / "bcn_human.glb")
PONYTAIL = ["B_PTail1", "B_PTail2", "B_PTail3"]


def stand_in() -> Character:
    """A head bobbing and turning for 2 s with a 4-joint tail hanging from it (no shared data)."""
    joints = ["head", "tail1", "tail2", "tail3", "tail4"]
    positions = [[0.0, 0.0, 0.0]] + [[0.0, -0.02 - 0.08 * k, -0.1] for k in range(4)]
    skeleton = Skeleton.from_positions(joints, [None, "head", "tail1", "tail2", "tail3"],
                                       positions)
    mesh = cylinder_mesh(length=0.3, radius=0.02, sides=10, rings=13)
    down = axis_angle_matrix4((0.0, 0.0, 1.0), -np.pi / 2)  # +x → −y
    mesh = mesh.with_points(transform_points(down, mesh.points) + [0.0, -0.02, -0.1])
    animation = SkeletonAnimation(skeleton, {"head": JointTrack(
        translation=lambda t: (0.15 * np.sin(2 * np.pi * min(t, 1.5)), 0.0, 0.0),
        rotation=axis_angle_rotation((0.0, 1.0, 0.0),
                                     lambda t: 0.8 * np.sin(2 * np.pi * 0.7 * min(t, 1.5))))},
        time_unit="seconds")
    springs = SpringSet([SpringChain(joints[1:], tip=(0.0, -0.08, 0.0), stiffness=0.6,
                                     drag=0.2, gravity_power=0.4)])
    return Character("ponytail_stand_in", skeleton, [SkinBinding("tail", mesh)],
                     [Clip("sway", animation, 2.0)], springs=springs)


def one_mesh(character: Character) -> Character:
    """The character with its meshes merged into one (one prim: the scenes' USD layout)."""
    import dataclasses

    from warpskin.mesh import Mesh
    from warpskin.weights import SkinWeights

    bindings = character.meshes
    width = max(b.weights.joint_indices.shape[1] for b in bindings)

    def padded(a: np.ndarray, weights: bool) -> np.ndarray:  # unused: first joint, weight 0
        fill = np.zeros_like(a[:, :1]) if weights else a[:, :1]
        return np.concatenate([a, np.repeat(fill, width - a.shape[1], axis=1)], axis=1)

    offsets = np.cumsum([0] + [b.mesh.vertex_count for b in bindings])
    mesh = Mesh(np.concatenate([b.mesh.points for b in bindings]),
                np.concatenate([b.mesh.faces + offsets[k] for k, b in enumerate(bindings)]),
                name="human")
    weights = SkinWeights(
        np.concatenate([padded(b.weights.joint_indices, False) for b in bindings]),
        np.concatenate([padded(b.weights.joint_weights, True) for b in bindings]))
    return dataclasses.replace(character, meshes=[SkinBinding("human", mesh, weights)])


def build_scene(fps: float = 24.0, frames: int | None = None, substeps: int = 2,
                settle: float = 1.0, stiffness: float = 0.6, drag: float = 0.2,
                gravity: float = 0.4, human: str | None = None):
    """The human's clip with ``B_PTail1..3`` as a spring chain (the last with a 5 cm tip).

    Args:
        fps: Frames per second.
        frames: Frame count (default: the clip's length).
        substeps: Spring steps per frame.
        settle: Seconds simulated on the first pose before frame 0.
        stiffness, drag, gravity: The chain's spring settings.
        human: The human's file (default :data:`HUMAN`); without it a stand-in tail swings.
    """
    from warpskin.importers import load_character

    path = Path(human) if human else HUMAN
    if path.is_file():
        character = one_mesh(load_character(path))
        character.springs = SpringSet([SpringChain(
            PONYTAIL, tip=(0.05, 0.0, 0.0), stiffness=stiffness, drag=drag,
            gravity_power=gravity)])
    else:
        character = stand_in()
    simulated = simulate_clip(character, fps=fps, frames=frames, substeps=substeps,
                              settle=settle)
    scene = simulated.scene(fps=fps, frames=frames)
    scene.description = (f"{character.name}: a spring chain swings on the clip "
                         f"({substeps} substeps, settled {settle:g} s); docs/DYNAMICS.md")
    return scene
