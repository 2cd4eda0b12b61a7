"""Blend shapes (glTF morph targets, UsdSkel BlendShapes) applied before skinning.

The offsets of every shape are gathered per moved vertex in a CSR layout: vertex ``v =
moved_vertex[m]`` holds entries ``row_start[m] .. row_start[m + 1] − 1``, each a shape index
and that shape's offset of ``v``. One thread per moved vertex sums ``w_shape · offset`` over
its entries in a fixed order (no atomics), so the cost is proportional to the vertices the
shapes move, and CPU and CUDA add the same terms in the same order.
"""

import warp as wp

from .indexing import NON_NEGATIVE

wp.set_module_options({"enable_backward": False})


@wp.kernel
def apply_blend_shapes_kernel(
    element_offset: int,
    rest_points: wp.array(dtype=wp.vec3),
    moved_vertex: wp.array(dtype=wp.int32),
    row_start: wp.array(dtype=wp.int32),
    entry_shape: wp.array(dtype=wp.int32),
    entry_offset: wp.array(dtype=wp.vec3),
    shape_weights: wp.array(dtype=wp.float32),
    points_out: wp.array(dtype=wp.vec3),
):
    """One thread per moved vertex: ``p = rest + Σ_e w[shape_e] · offset_e``.

    Args:
        element_offset: First moved vertex of this launch.
        rest_points: ``(V,)`` rest positions.
        moved_vertex: ``(M,)`` vertices some shape moves (each once).
        row_start: ``(M + 1,)`` CSR row starts into the entries.
        entry_shape: ``(E,)`` shape index of each entry.
        entry_offset: ``(E,)`` that shape's offset of the row's vertex.
        shape_weights: ``(S,)`` weight of each shape this frame.
        points_out: ``(V,)`` shaped positions; only the moved vertices are written (the others
            hold the rest positions, written once when the buffer was made).
    """
    m = element_offset + wp.tid()
    v = moved_vertex[m] & NON_NEGATIVE
    p = rest_points[v]
    for e in range(row_start[m], row_start[m + 1]):
        p = p + shape_weights[entry_shape[e] & NON_NEGATIVE] * entry_offset[e]
    points_out[v] = p
