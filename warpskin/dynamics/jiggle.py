"""Soft-tissue jiggle: a deformer of damped vertex springs behind the skinned surface.

Put :class:`Jiggle` in an object's deformer stack after its skinning: each frame it pulls
every vertex toward its skinned position with a damped spring (:mod:`warpskin.kernels.jiggle`,
implicit Euler, stable at any frame rate) and blends by a per-vertex weight (a painted map:
any ``(V,)`` array such as a vertex attribute, or :func:`joint_falloff`).

The state lives in the deformer and frames must come in order: a frame that is not the one
after the last (a jump, the first frame, a frame range starting mid-clip) restarts the springs
at rest on the skinned positions, so a bake split into chunks restarts at each chunk.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
import warp as wp

from ..deform.base import Deformer
from ..errors import DeformerError
from ..kernels import jiggle as kernels
from ..launch import launch_elements
from ..mesh import Mesh
from ..timeline import FrameTime

__all__ = ["Jiggle", "add_jiggle", "custom_vertex_attributes", "joint_falloff"]


def joint_falloff(points: Any, center: Any, radius: float, *, power: float = 2.0) -> np.ndarray:
    """Weights ``(1 − d / radius)^power`` (0 beyond ``radius``) of ``points`` around ``center``.

    Args:
        points: ``(V, 3)`` positions (the bind pose).
        center: ``(3,)`` the joint's bind position (``skeleton.bind_positions()[j]``).
        radius: Falloff radius (> 0), in the points' units.
        power: Falloff exponent (> 0).

    Returns:
        ``(V,)`` float64 weights in ``[0, 1]``.
    """
    if not (math.isfinite(radius) and radius > 0):
        raise DeformerError(f"joint falloff radius must be > 0, got {radius}")
    if not (math.isfinite(power) and power > 0):
        raise DeformerError(f"joint falloff power must be > 0, got {power}")
    d = np.linalg.norm(np.asarray(points, np.float64) - np.asarray(center, np.float64), axis=1)
    return np.clip(1.0 - d / radius, 0.0, 1.0) ** power


def custom_vertex_attributes(reader: Any, attributes: Any, count: int,
                             error: Callable[[str], Exception]) -> dict[str, np.ndarray]:
    """A glTF primitive's custom vertex attributes (names starting with ``_``), decoded.

    Args:
        reader: The file's accessor reader (``_gltf_accessors.AccessorReader``).
        attributes: The primitive's ``attributes`` (pygltflib object).
        count: The primitive's vertex count.
        error: Makes the importer's one-line error from a message.

    Returns:
        ``{name: (V,) or (V, C) float64}``.

    Raises:
        CharacterError: (through ``error``) for an accessor of another length.
    """
    out = {}
    for name, index in vars(attributes).items():
        if not name.startswith("_") or index is None:
            continue
        values = np.array(reader.read(index), dtype=np.float64)
        if values.shape[0] != count:
            raise error(f"attribute {name}: accessor {index} has {values.shape[0]} elements, "
                        f"the primitive {count} vertices")
        out[name] = values[:, 0] if values.shape[1] == 1 else values
    return out


def add_jiggle(scene: Any, character: Any, attribute: str = "_JIGGLE", **options) -> int:
    """Append a :class:`Jiggle` to every object of ``character.scene(...)`` painted with it.

    Args:
        scene: The scene :meth:`~warpskin.character.Character.scene` made (objects in mesh
            order).
        character: The character (its meshes' ``attributes`` hold the weight maps).
        attribute: The vertex attribute holding the weights (glTF ``_JIGGLE``).
        **options: :class:`Jiggle` options (``frequency``, ``damping_ratio``, ``substeps``).

    Returns:
        How many objects got a jiggle.
    """
    added = 0
    for obj, binding in zip(scene.objects, character.meshes, strict=True):
        weights = binding.attributes.get(attribute)
        if weights is not None:
            obj.deformers.append(Jiggle(np.clip(weights, 0.0, 1.0), **options))
            added += 1
    return added


class Jiggle(Deformer):
    """Damped springs from each vertex to its skinned position, blended by a weight map.

    Args:
        weights: ``(V,)`` weights in ``[0, 1]`` (0: the vertex stays skinned).
        frequency: Natural frequency of the springs (Hz): stiffness ``(2π f)²``.
        damping_ratio: 1 is critical damping (no overshoot), below 1 it wobbles.
        substeps: Steps per frame.

    Raises:
        DeformerError: For weights outside ``[0, 1]`` or non-positive parameters.
    """

    name = "jiggle"

    def __init__(self, weights: Any, *, frequency: float = 3.0, damping_ratio: float = 0.3,
                 substeps: int = 4):
        w = np.asarray(weights, dtype=np.float64)
        if w.ndim != 1 or not np.isfinite(w).all() or (w < 0).any() or (w > 1).any():
            raise DeformerError("jiggle weights must be a (V,) array of numbers in [0, 1]")
        if not (math.isfinite(frequency) and frequency > 0):
            raise DeformerError(f"jiggle frequency must be > 0 Hz, got {frequency}")
        if not (math.isfinite(damping_ratio) and damping_ratio >= 0):
            raise DeformerError(f"jiggle damping ratio must be >= 0, got {damping_ratio}")
        if isinstance(substeps, bool) or not isinstance(substeps, (int, np.integer)) \
                or substeps < 1:
            raise DeformerError(f"jiggle substeps must be a whole number >= 1, got {substeps!r}")
        self.weights = w
        omega = 2.0 * math.pi * frequency
        self.stiffness = omega * omega
        self.damping = 2.0 * damping_ratio * omega
        self.substeps = int(substeps)
        self._last: FrameTime | None = None

    def bind(self, mesh: Mesh, device=None) -> None:
        super().bind(mesh, device)
        v = mesh.vertex_count
        if self.weights.shape != (v,):
            raise DeformerError(f"jiggle weights: {self.weights.shape[0]} values for a mesh of "
                                f"{v} vertices")
        self._weight = wp.array(self.weights.astype(np.float32), dtype=float, device=self.device)
        self.position = wp.zeros(v, dtype=wp.vec3, device=self.device)
        self.velocity = wp.zeros(v, dtype=wp.vec3, device=self.device)
        self._target_prev = wp.zeros(v, dtype=wp.vec3, device=self.device)
        self._last = None

    def reset(self, points: wp.array, points_out: wp.array) -> None:
        """Rest on ``points`` (no velocity); ``points_out`` gets them unchanged."""
        launch_elements(kernels.reset_jiggle_kernel, points.shape[0], inputs=[points],
                        outputs=[self.position, self.velocity, self._target_prev, points_out],
                        device=self.device)

    def step(self, points: wp.array, points_out: wp.array, dt: float) -> None:
        """Advance ``dt`` seconds toward the skinned ``points``; the blend is ``points_out``."""
        launch_elements(
            kernels.jiggle_vertices_kernel, points.shape[0],
            inputs=[self.substeps, float(dt) / self.substeps, float(self.stiffness),
                    float(self.damping), self._target_prev, points, self._weight],
            outputs=[self.position, self.velocity, points_out],
            device=self.device,
        )
        wp.copy(self._target_prev, points)

    def apply(self, points_in: wp.array, points_out: wp.array, time: FrameTime) -> None:
        last = self._last
        self._last = time
        if last is None or time.frame != last.frame + 1 or not time.seconds > last.seconds:
            self.reset(points_in, points_out)
            return
        self.step(points_in, points_out, time.seconds - last.seconds)
