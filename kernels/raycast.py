"""Ray casting a triangle mesh into an image (headless previews).

One thread per pixel: a pinhole camera ray is cast against a ``wp.Mesh`` (its BVH), the hit's
barycentric coordinates interpolate per-corner normals and colours, and a key + fill light
(fixed to the camera) shades it. Misses get the background colour.
"""

from __future__ import annotations

import warp as wp


@wp.struct
class PinholeCamera:
    """A pinhole camera in world space (metres).

    Attributes:
        eye: Centre of projection.
        forward: Unit viewing direction.
        right: Unit image x axis (world direction of increasing pixel column).
        up: Unit image up axis (world direction of decreasing pixel row).
        focal: Focal length in pixels.
        width: Image width in pixels.
        height: Image height in pixels.
    """

    eye: wp.vec3
    forward: wp.vec3
    right: wp.vec3
    up: wp.vec3
    focal: float
    width: int
    height: int


@wp.struct
class Lighting:
    """Two directional lights and an ambient term (linear RGB, directions toward the lights).

    Attributes:
        key_dir: Unit direction from the surface toward the key light.
        fill_dir: Unit direction toward the fill light.
        key: Key light intensity.
        fill: Fill light intensity.
        ambient: Ambient intensity.
        specular: Strength of the key light's Blinn-Phong highlight.
        background: Colour of pixels that hit nothing (display, not linear).
    """

    key_dir: wp.vec3
    fill_dir: wp.vec3
    key: float
    fill: float
    ambient: float
    specular: float
    background: wp.vec3


@wp.func
def camera_ray_dir(camera: PinholeCamera, x: int, y: int) -> wp.vec3:
    """Unit world direction of the ray through the centre of pixel column ``x``, row ``y``."""
    px = float(x) + 0.5 - 0.5 * float(camera.width)
    py = 0.5 * float(camera.height) - (float(y) + 0.5)
    return wp.normalize(camera.forward * camera.focal + camera.right * px + camera.up * py)


@wp.func
def interpolate_corners(
    values: wp.array(dtype=wp.vec3),
    corner_index: wp.array(dtype=wp.int32),
    face: int,
    u: float,
    v: float,
) -> wp.vec3:
    """``u·a + v·b + (1 − u − v)·c`` of the values at the three corners of ``face``."""
    a = values[corner_index[face * 3 + 0]]
    b = values[corner_index[face * 3 + 1]]
    c = values[corner_index[face * 3 + 2]]
    return a * u + b * v + c * (1.0 - u - v)


@wp.func
def to_display(c: float) -> float:
    """Linear intensity to display value in [0, 1] (gamma 2.2)."""
    return wp.pow(wp.clamp(c, 0.0, 1.0), 1.0 / 2.2)


@wp.kernel
def render_pixels_kernel(
    element_offset: int,
    mesh_id: wp.uint64,
    normals: wp.array(dtype=wp.vec3),
    normal_corner_index: wp.array(dtype=wp.int32),
    colors: wp.array(dtype=wp.vec3),
    color_corner_index: wp.array(dtype=wp.int32),
    row_order: wp.array(dtype=wp.int32),
    camera: PinholeCamera,
    lighting: Lighting,
    rgb_out: wp.array(dtype=wp.vec3),
    face_out: wp.array(dtype=wp.int32),
):
    """Shade one pixel: element ``i`` is column ``i % width`` of row ``row_order[i // width]``.

    Args:
        mesh_id: The ``wp.Mesh`` to cast against (world-space points).
        normals: ``(N,)`` normals (need not be unit); a zero one falls back to the face normal.
        normal_corner_index: ``(3F,)`` index into ``normals`` of each triangle corner.
        colors: ``(C,)`` linear RGB base colours.
        color_corner_index: ``(3F,)`` index into ``colors`` of each triangle corner.
        row_order: ``(height,)`` permutation of image rows (interleaved, so that contiguous
            element ranges cover the image evenly).
        camera: The pinhole camera.
        lighting: Lights and background.
        rgb_out: ``(width·height,)`` display RGB in [0, 1], row-major.
        face_out: ``(width·height,)`` index of the triangle seen, -1 for background.
    """
    i = element_offset + wp.tid()
    x = i % camera.width
    y = row_order[i / camera.width]
    pixel = y * camera.width + x
    direction = camera_ray_dir(camera, x, y)
    hit = wp.mesh_query_ray(mesh_id, camera.eye, direction, 1.0e30)
    if not hit.result:
        rgb_out[pixel] = lighting.background
        face_out[pixel] = -1
        return
    n = interpolate_corners(normals, normal_corner_index, hit.face, hit.u, hit.v)
    if wp.length(n) < 1.0e-12:
        n = hit.normal
    n = wp.normalize(n)
    view = -direction
    if wp.dot(n, view) < 0.0:  # two-sided: light the side facing the camera
        n = -n
    base = interpolate_corners(colors, color_corner_index, hit.face, hit.u, hit.v)
    diffuse = (
        lighting.ambient
        + lighting.key * wp.max(wp.dot(n, lighting.key_dir), 0.0)
        + lighting.fill * wp.max(wp.dot(n, lighting.fill_dir), 0.0)
    )
    half = wp.normalize(lighting.key_dir + view)
    highlight = lighting.specular * wp.pow(wp.max(wp.dot(n, half), 0.0), 40.0)
    rgb_out[pixel] = wp.vec3(
        to_display(base[0] * diffuse + highlight),
        to_display(base[1] * diffuse + highlight),
        to_display(base[2] * diffuse + highlight),
    )
    face_out[pixel] = hit.face
