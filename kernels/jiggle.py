"""Soft-tissue jiggle: each vertex a damped spring pulled toward its skinned position.

Per vertex, with the skinned (target) position moving linearly from ``s0`` to ``s1`` over a
frame cut into ``n`` substeps of ``h`` seconds, every substep is one implicit Euler step of

    x'' = k (s − x) + c (s' − x')

(``k`` stiffness in 1/s², ``c`` damping in 1/s, damping relative to the target's velocity so
that a vertex carried at constant velocity is not dragged):

    v ← (v + h k (s − x) + h c s') / (1 + h c + h² k),    x ← x + h v.

Implicit Euler is unconditionally stable and never adds energy: with the target at rest the
energy ``½|v|² + ½ k |x − s|²`` decreases every substep. The output blends the skinned and the
simulated positions by the vertex's weight: ``s1 + w (x − s1)``.
"""

import warp as wp


@wp.kernel
def jiggle_vertices_kernel(
    element_offset: int,
    substeps: int,
    h: float,
    stiffness: float,
    damping: float,
    target_prev: wp.array(dtype=wp.vec3),
    target: wp.array(dtype=wp.vec3),
    weight: wp.array(dtype=float),
    position: wp.array(dtype=wp.vec3),
    velocity: wp.array(dtype=wp.vec3),
    points_out: wp.array(dtype=wp.vec3),
):
    """One thread per vertex: ``substeps`` implicit steps, then the weighted blend.

    Args:
        element_offset: First vertex of this launch.
        substeps: Steps this frame (>= 1).
        h: Seconds per step.
        stiffness: ``k`` (1/s²).
        damping: ``c`` (1/s).
        target_prev: ``(V,)`` skinned positions of the previous frame.
        target: ``(V,)`` skinned positions of this frame.
        weight: ``(V,)`` jiggle weight in ``[0, 1]`` (0: exactly skinned).
        position: ``(V,)`` simulated positions, updated in place.
        velocity: ``(V,)`` simulated velocities, updated in place.
        points_out: ``(V,)`` blended output positions.
    """
    i = element_offset + wp.tid()
    s0 = target_prev[i]
    s1 = target[i]
    x = position[i]
    v = velocity[i]
    target_velocity = (s1 - s0) / (h * float(substeps))
    denominator = 1.0 + h * damping + h * h * stiffness
    for n in range(substeps):
        s = s0 + (s1 - s0) * (float(n + 1) / float(substeps))
        v = (v + (s - x) * (h * stiffness) + target_velocity * (h * damping)) / denominator
        x = x + v * h
    position[i] = x
    velocity[i] = v
    points_out[i] = s1 + (x - s1) * weight[i]


@wp.kernel
def reset_jiggle_kernel(
    element_offset: int,
    target: wp.array(dtype=wp.vec3),
    position_out: wp.array(dtype=wp.vec3),
    velocity_out: wp.array(dtype=wp.vec3),
    target_prev_out: wp.array(dtype=wp.vec3),
    points_out: wp.array(dtype=wp.vec3),
):
    """One thread per vertex: rest state on the target (no velocity), output = target."""
    i = element_offset + wp.tid()
    s = target[i]
    position_out[i] = s
    velocity_out[i] = wp.vec3(0.0)
    target_prev_out[i] = s
    points_out[i] = s
