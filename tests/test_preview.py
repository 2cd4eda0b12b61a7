"""Headless previews: the ray-cast kernel, camera framing, contact sheets, GIFs, USD files, CLI."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh
import warp as wp
from conftest import PROJECT_DATA
from PIL import Image
from pxr import Gf, Usd, UsdGeom, UsdSkel, Vt
from warpskin.kernels import raycast

from warpskin import launch, preview
from warpskin.cli import main
from warpskin.errors import WarpskinError
from warpskin.mesh import Mesh
from warpskin.usd import read as usd_read

BACKGROUND = np.array(preview.BACKGROUND)


# -- numpy float64 reference of the kernel ----------------------------------------------------


def reference_render(points, faces, normals, normal_index, colors, color_index, cam, light):
    """Per pixel: closest triangle hit (Möller–Trumbore), interpolated normal/colour, shading."""
    width, height = cam["width"], cam["height"]
    ys, xs = np.mgrid[0:height, 0:width]
    px = xs + 0.5 - 0.5 * width
    py = 0.5 * height - (ys + 0.5)
    d = (cam["forward"] * cam["focal"] + cam["right"] * px[..., None] + cam["up"] * py[..., None])
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    d = d.reshape(-1, 3)
    eye = cam["eye"]
    best_t = np.full(d.shape[0], np.inf)
    best_face = np.full(d.shape[0], -1)
    best_w = np.zeros((d.shape[0], 3))
    ambiguous = np.zeros(d.shape[0], bool)
    for f, (a, b, c) in enumerate(faces):
        p0, p1, p2 = points[a], points[b], points[c]
        e1, e2 = p1 - p0, p2 - p0
        h = np.cross(d, e2)
        det = h @ e1
        s = eye - p0
        b1 = (h @ s) / det
        q = np.cross(s, e1)
        b2 = (d @ q) / det
        t = (q @ e2) / det
        w = np.stack([1 - b1 - b2, b1, b2], axis=1)
        inside = (w >= 0).all(axis=1) & (t > 0)
        ambiguous |= (np.abs(w) < 1e-4).any(axis=1) & (w > -1e-4).all(axis=1) & (t > 0)
        ambiguous |= inside & (np.abs(t - best_t) < 1e-4)
        closer = inside & (t < best_t)
        best_t[closer], best_face[closer], best_w[closer] = t[closer], f, w[closer]
    rgb = np.tile(light["background"], (d.shape[0], 1)).astype(np.float64)
    for i in np.flatnonzero(best_face >= 0):
        f, w = best_face[i], best_w[i]
        n = sum(w[k] * normals[normal_index[f, k]] for k in range(3))
        if np.linalg.norm(n) < 1e-12:
            p0, p1, p2 = points[faces[f]]
            n = np.cross(p1 - p0, p2 - p0)
        n = n / np.linalg.norm(n)
        view = -d[i]
        if n @ view < 0:
            n = -n
        base = sum(w[k] * colors[color_index[f, k]] for k in range(3))
        diffuse = (light["ambient"] + light["key"] * max(n @ light["key_dir"], 0.0)
                   + light["fill"] * max(n @ light["fill_dir"], 0.0))
        half = light["key_dir"] + view
        half /= np.linalg.norm(half)
        highlight = light["specular"] * max(n @ half, 0.0) ** 40
        rgb[i] = np.clip(base * diffuse + highlight, 0, 1) ** (1 / 2.2)
    shape = (height, width)
    return rgb.reshape(*shape, 3), best_face.reshape(shape), ambiguous.reshape(shape)


def unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


def test_render_pixels_kernel_matches_numpy_reference():
    # Two crossing triangles at different depths, one seen from the back, one with zero normals
    # (face-normal fallback), varied per-corner normals and colours.
    points = np.array([
        [-1.0, -0.8, 0.0], [1.2, -0.6, 0.3], [0.0, 1.0, -0.2],      # front-facing
        [-0.6, 0.5, -0.5], [0.9, 0.9, -0.6], [0.2, -1.0, 0.6],      # crosses the first one
        [-1.5, -1.2, -1.0], [-0.2, -1.3, -1.1], [-1.4, 0.2, -0.9],  # zero normals
    ])
    faces = np.array([[0, 1, 2], [3, 5, 4], [6, 7, 8]])  # the second is clockwise (back side)
    normals = np.array([unit([0.2, 0.1, 1]), unit([-0.3, 0.2, 1]), unit([0.1, -0.4, 1]),
                        unit([0.5, 0.5, 1]), [0, 0, 0]])
    normal_index = np.array([[0, 1, 2], [3, 1, 2], [4, 4, 4]])
    colors = np.array([[0.9, 0.2, 0.1], [0.1, 0.8, 0.3], [0.2, 0.3, 0.9], [0.5, 0.5, 0.5]])
    color_index = np.array([[0, 1, 2], [3, 3, 3], [2, 0, 1]])
    cam = dict(eye=np.array([0.3, 0.2, 4.0]), forward=unit([-0.05, -0.05, -1.0]), focal=28.0,
               width=40, height=30)
    cam["right"] = unit(np.cross(cam["forward"], [0, 1, 0]))
    cam["up"] = np.cross(cam["right"], cam["forward"])
    light = dict(key_dir=unit([0.6, 0.8, 0.45]), fill_dir=unit([-0.9, -0.2, 0.5]), key=0.9,
                 fill=0.25, ambient=0.07, specular=0.3, background=np.array([0.9, 0.92, 0.94]))

    pinhole = raycast.PinholeCamera()
    for name in ("eye", "forward", "right", "up"):
        setattr(pinhole, name, wp.vec3(*cam[name]))
    pinhole.focal, pinhole.width, pinhole.height = cam["focal"], cam["width"], cam["height"]
    lighting = raycast.Lighting()
    for name in ("key_dir", "fill_dir", "background"):
        setattr(lighting, name, wp.vec3(*light[name]))
    for name in ("key", "fill", "ambient", "specular"):
        setattr(lighting, name, light[name])
    device = "cpu"
    wp_points = wp.array(points.astype(np.float32), dtype=wp.vec3, device=device)
    mesh = wp.Mesh(points=wp_points, indices=wp.array(faces.ravel().astype(np.int32),
                                                          dtype=wp.int32, device=device))
    count = cam["width"] * cam["height"]
    rgb_out = wp.zeros(count, dtype=wp.vec3, device=device)
    face_out = wp.zeros(count, dtype=wp.int32, device=device)
    row_order = np.roll(np.arange(cam["height"]), 7).astype(np.int32)  # any permutation
    launch.launch_elements(
        raycast.render_pixels_kernel, count,
        inputs=[mesh.id, wp.array(normals.astype(np.float32), dtype=wp.vec3, device=device),
                wp.array(normal_index.ravel().astype(np.int32), dtype=wp.int32, device=device),
                wp.array(colors.astype(np.float32), dtype=wp.vec3, device=device),
                wp.array(color_index.ravel().astype(np.int32), dtype=wp.int32, device=device),
                wp.array(row_order, dtype=wp.int32, device=device), pinhole, lighting],
        outputs=[rgb_out, face_out], device=device,
    )
    rgb = rgb_out.numpy().reshape(cam["height"], cam["width"], 3)
    face = face_out.numpy().reshape(cam["height"], cam["width"])
    ref_rgb, ref_face, ambiguous = reference_render(points, faces, normals, normal_index, colors,
                                                    color_index, cam, light)
    clear = ~ambiguous
    assert clear.mean() > 0.9
    assert {0, 1, 2, -1} <= set(np.unique(ref_face[clear]).tolist())  # every case is exercised
    np.testing.assert_array_equal(face[clear], ref_face[clear])
    np.testing.assert_allclose(rgb[clear], ref_rgb[clear], atol=2e-4)


# -- the sphere: silhouette and shading -------------------------------------------------------


def sphere_mesh(radius=1.0, centre=(0.0, 0.0, 0.0)):
    ico = trimesh.creation.icosphere(subdivisions=3, radius=radius)
    return np.asarray(ico.vertices) + np.asarray(centre), np.asarray(ico.faces, dtype=np.int32)


@pytest.mark.parametrize("size", [(128, 96), (80, 120)])
def test_sphere_silhouette_matches_perspective_projection(device, size):
    radius, distance, fov_y = 0.7, 3.1, 40.0
    points, faces = sphere_mesh(radius, (0.2, -0.1, 0.3))
    centre = np.array([0.2, -0.1, 0.3])
    direction = unit([1.0, 0.5, 2.0])
    camera = preview.Camera(tuple(centre + distance * direction), tuple(centre), (0, 1, 0), fov_y)
    renderer = preview.MeshRenderer(faces, len(points), camera=camera, size=size, device=device)
    image = renderer.render(points)
    covered = renderer.face_ids >= 0
    focal = 0.5 * size[1] / math.tan(math.radians(fov_y) / 2)
    rho = focal * radius / math.sqrt(distance**2 - radius**2)  # projected radius, pixels
    assert covered.sum() == pytest.approx(math.pi * rho**2, rel=0.03)
    ys, xs = np.nonzero(covered)
    assert xs.mean() + 0.5 == pytest.approx(size[0] / 2, abs=0.5)
    assert ys.mean() + 0.5 == pytest.approx(size[1] / 2, abs=0.5)
    # background pixels are exactly the background, covered pixels are shaded with variety
    assert (image[~covered] == np.rint(BACKGROUND * 255)).all()
    luminance = image[covered].astype(float).mean(axis=1)
    assert luminance.std() > 15
    assert len(np.unique(luminance)) > 50
    # the key light is up and to the right of the camera: that side of the disc is brighter
    cx, cy = size[0] / 2, size[1] / 2
    upper_right = covered & (np.arange(size[0])[None] > cx) & (np.arange(size[1])[:, None] < cy)
    lower_left = covered & (np.arange(size[0])[None] < cx) & (np.arange(size[1])[:, None] > cy)
    gray = image.astype(float).mean(axis=2)
    assert gray[upper_right].mean() > gray[lower_left].mean() + 30


def test_vertex_normals_match_loop_reference_and_are_radial_on_a_sphere(rng):
    points, faces = sphere_mesh(2.0)
    points = np.vstack([points + rng.normal(0, 0.01, points.shape), [[5.0, 5, 5]]])  # + unused
    normals = preview._host_vertex_normals(points, faces)
    reference = np.zeros_like(points)
    for a, b, c in faces:  # sum of face normals weighted by twice the face area
        n = np.cross(points[b] - points[a], points[c] - points[a])
        for v in (a, b, c):
            reference[v] += n
    length = np.linalg.norm(reference, axis=1, keepdims=True)
    reference = np.divide(reference, length, out=np.zeros_like(reference), where=length > 0)
    np.testing.assert_allclose(normals, reference, atol=1e-12)
    assert (normals[-1] == 0).all()
    smooth = preview._host_vertex_normals(*sphere_mesh(2.0))
    np.testing.assert_allclose(smooth, sphere_mesh(2.0)[0] / 2.0, atol=2e-2)


def test_refit_frames_equal_fresh_renders():
    points, faces = sphere_mesh(0.5)
    camera = preview.frame_camera(np.array([[-1.5, -1, -1], [1.5, 1, 1.0]]), "Y")
    frames = [points + [x, 0.2 * x, 0] for x in (-0.9, 0.0, 0.9)]
    images = preview.render_frames(frames, faces, size=(64, 64), camera=camera, device="cpu")
    for frame, image in zip(frames, images):
        fresh = preview.render_frames([frame], faces, size=(64, 64), camera=camera, device="cpu")
        np.testing.assert_array_equal(image, fresh[0])
    assert not np.array_equal(images[0], images[2])  # the sphere moved


def test_split_cpu_launch_is_bit_identical():
    points, faces = sphere_mesh(1.0)
    camera = preview.frame_camera(np.array([[-1.0] * 3, [1.0] * 3]), "Z")
    before = launch.cpu_thread_count()
    try:
        launch.set_cpu_thread_count(1)
        single = preview.render_frames([points], faces, size=(160, 128), camera=camera,
                                       device="cpu")[0]
        launch.set_cpu_thread_count(2)
        split = preview.render_frames([points], faces, size=(160, 128), camera=camera,
                                      device="cpu")[0]
    finally:
        launch.set_cpu_thread_count(before)
    np.testing.assert_array_equal(single, split)


def test_supersampling_averages_a_finer_render():
    points, faces = sphere_mesh(1.0)
    camera = preview.frame_camera(np.array([[-1.0] * 3, [1.0] * 3]), "Y", aspect=64 / 48)
    smooth = preview.render_frames([points], faces, size=(64, 48), camera=camera, supersample=2)[0]
    fine = preview.render_frames([points], faces, size=(128, 96), camera=camera)[0]
    averaged = fine.astype(float).reshape(48, 2, 64, 2, 3).mean(axis=(1, 3))
    assert np.abs(smooth - averaged).max() <= 1.0  # 4 rays per pixel, averaged
    single = preview.render_frames([points], faces, size=(64, 48), camera=camera)[0]
    assert np.abs(single - averaged).max() > 20  # one ray per pixel differs on the silhouette
    with pytest.raises(WarpskinError, match="supersample"):
        preview.render_frames([points], faces, supersample=0)


def test_vertex_colors_are_shaded():
    points, faces = sphere_mesh(1.0)
    colors = np.where(points[:, :1] > 0, [[0.9, 0.05, 0.05]], [[0.05, 0.05, 0.9]])
    camera = preview.Camera((0.0, 0.0, 5.0), (0.0, 0.0, 0.0), (0.0, 1.0, 0.0), 30.0)
    image = preview.render_frames([points], faces, colors=colors, size=(64, 64),
                                  camera=camera)[0].astype(int)
    right, left = image[24:40, 40:50], image[24:40, 14:24]
    assert (right[..., 0] > right[..., 2] + 40).all()
    assert (left[..., 2] > left[..., 0] + 40).all()


# -- camera framing ---------------------------------------------------------------------------


def project(camera, size, p):
    forward, right, up = camera.basis()
    rel = np.asarray(p, float) - np.asarray(camera.eye)
    depth = rel @ forward
    f = camera.focal_pixels(size[1])
    return size[0] / 2 + f * (rel @ right) / depth, size[1] / 2 - f * (rel @ up) / depth, depth


@pytest.mark.parametrize("up_axis", ["Y", "Z"])
@pytest.mark.parametrize("size", [(200, 100), (100, 160)])
def test_frame_camera_sees_every_corner_from_front_right_above(up_axis, size):
    bounds = np.array([[-2.0, 0.0, -0.5], [1.0, 3.0, 0.25]])
    camera = preview.frame_camera(bounds, up_axis, aspect=size[0] / size[1])
    corners = np.array([[x, y, z] for x in bounds[:, 0] for y in bounds[:, 1]
                        for z in bounds[:, 2]])
    u, v, depth = (np.array(x) for x in zip(*(project(camera, size, c) for c in corners)))
    assert (depth > 0).all()
    assert (u >= 0).all() and (u <= size[0]).all() and (v >= 0).all() and (v <= size[1]).all()
    # tight: some corner comes within 8% of an image border
    slack = min(u.min(), size[0] - u.max()) / size[0], min(v.min(), size[1] - v.max()) / size[1]
    assert min(slack) < 0.08
    offset = np.asarray(camera.eye) - bounds.mean(axis=0)
    axis = {"Y": 1, "Z": 2}[up_axis]
    front = {"Y": offset[2], "Z": -offset[1]}[up_axis]
    assert offset[axis] > 0 and offset[0] > 0 and front > 0  # above, right, in front
    assert front > offset[0]  # a 3/4 view, nearer the front than the side


def half_turn(points):
    """``points`` turned 180° about +Y (a half-turn world transform)."""
    return points @ np.diag([-1.0, 1.0, -1.0])


def pig_points():
    return Mesh.load(PROJECT_DATA / "pig.off").points


def fill(camera, size, points):
    """Projected extent of ``points`` as fractions of the tile, and its middle, per axis."""
    u, v, depth = project(camera, size, points)
    assert (depth > 0).all()
    assert (u >= 0).all() and (u <= size[0]).all() and (v >= 0).all() and (v <= size[1]).all()
    span = np.array([(u.max() - u.min()) / size[0], (v.max() - v.min()) / size[1]])
    middle = np.array([0.5 * (u.min() + u.max()) / size[0], 0.5 * (v.min() + v.max()) / size[1]])
    return span, middle


@pytest.mark.parametrize("shape", ["pig", "pig turned", "sphere"])
@pytest.mark.parametrize("up_axis", ["Y", "Z"])
@pytest.mark.parametrize("size", [(200, 100), (100, 160), (64, 64)])
def test_frame_camera_fitted_to_points_fills_the_tile(shape, up_axis, size):
    points = {"pig": pig_points, "pig turned": lambda: half_turn(pig_points()),
              "sphere": lambda: sphere_mesh(0.8, (0.3, 1.0, -0.2))[0]}[shape]()
    bounds, hull = preview.framing_points([points])
    if shape != "sphere":  # only the hull vertices are fitted (all of a sphere's are on it)
        assert len(hull) < 0.5 * len(points)
    camera = preview.frame_camera(bounds, up_axis, aspect=size[0] / size[1], points=hull)
    span, middle = fill(camera, size, points)  # every point inside the tile
    assert span.max() >= 0.85  # tight in the limiting dimension (1 / margin = 0.943)
    assert span.max() <= 1 / 1.06 + 1e-6
    np.testing.assert_allclose(middle, 0.5, atol=0.01)  # aimed at the middle of the image
    if shape != "sphere":  # the box corners leave much empty space around the pig
        corners_only = preview.frame_camera(bounds, up_axis, aspect=size[0] / size[1])
        assert fill(corners_only, size, points)[0].max() < 0.8


def test_framing_points_union_over_frames_and_flat_meshes():
    pig = pig_points()
    frames = [pig, half_turn(pig) + [3.0, 0.0, 0.0]]
    bounds, hull = preview.framing_points(frames)
    np.testing.assert_allclose(bounds, [np.min(np.vstack(frames), axis=0),
                                        np.max(np.vstack(frames), axis=0)])
    camera = preview.frame_camera(bounds, "Y", aspect=1.5, points=hull)
    span, _ = fill(camera, (150, 100), np.vstack(frames))
    assert span.max() >= 0.85
    # a flat square (qhull fails) and a single triangle (too few points) keep every point
    square = np.array([[x, 0.0, z] for x in np.linspace(0, 1, 5) for z in np.linspace(0, 1, 5)])
    triangle = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    for flat in (square, triangle):
        bounds, hull = preview.framing_points([flat])
        assert len(hull) == len(flat)
        span, _ = fill(preview.frame_camera(bounds, "Y", points=hull), (80, 80), flat)
        assert span.max() >= 0.85
    with pytest.raises(WarpskinError, match="no points to frame"):
        preview.framing_points([np.zeros((0, 3))])


def test_render_frames_default_camera_fills_the_tile():
    pig = pig_points()
    faces = Mesh.load(PROJECT_DATA / "pig.off").faces
    size = (96, 64)
    for points in (pig, half_turn(pig)):
        image = preview.render_frames([points], faces, size=size, device="cpu")[0]
        covered = (image != np.rint(BACKGROUND * 255).astype(np.uint8)).any(axis=2)
        ys, xs = np.nonzero(covered)
        assert xs.min() > 0 and ys.min() > 0 and xs.max() < size[0] - 1 and ys.max() < size[1] - 1
        span = max((xs.max() - xs.min() + 1) / size[0], (ys.max() - ys.min() + 1) / size[1])
        assert span >= 0.85


def test_frame_camera_rejects_bad_input():
    with pytest.raises(WarpskinError, match="up axis"):
        preview.frame_camera(np.zeros((2, 3)), "X")
    with pytest.raises(WarpskinError, match="bounds"):
        preview.frame_camera(np.zeros(3))
    with pytest.raises(WarpskinError, match="points must be a non-empty"):
        preview.frame_camera(np.ones((2, 3)), points=np.zeros((0, 3)))
    with pytest.raises(WarpskinError, match=r"point 1 is not finite"):
        preview.frame_camera(np.ones((2, 3)), points=[[0, 0, 0], [np.nan, 0, 0]])


def test_renderer_names_out_of_range_face():
    camera = preview.Camera((0.0, 0.0, 5.0), (0.0, 0.0, 0.0), (0.0, 1.0, 0.0))
    with pytest.raises(WarpskinError, match=r"face 1 has vertex index 7, out of range \[0, 4\)"):
        preview.MeshRenderer([[0, 1, 2], [1, 7, 3]], 4, camera=camera, size=(8, 8))
    with pytest.raises(WarpskinError, match=r"face 0 has vertex index -1"):
        preview.MeshRenderer([[0, -1, 2]], 4, camera=camera, size=(8, 8))


# -- frames, sheets, GIFs ---------------------------------------------------------------------


def test_select_frames():
    assert preview.select_frames(0, 24, frames=[0, 12, 24]) == [0, 12, 24]
    assert preview.select_frames(1, 10, every=4) == [1, 5, 9]
    assert preview.select_frames(0, 4) == [0, 1, 2, 3, 4]
    default = preview.select_frames(0, 100)
    assert len(default) == preview.DEFAULT_SHEET_FRAMES and default[0] == 0 and default[-1] == 100
    assert preview.select_frames(0, 0) == [0]
    with pytest.raises(WarpskinError, match=r"frame 30 is outside the time range \[0, 24\]"):
        preview.select_frames(0, 24, frames=[0, 30])
    with pytest.raises(WarpskinError, match="every"):
        preview.select_frames(0, 24, every=0)
    with pytest.raises(WarpskinError, match="not both"):
        preview.select_frames(0, 24, frames=[1], every=2)


def test_contact_sheet_layout_and_labels():
    tiles = [np.full((30, 40, 3), 60 * k, np.uint8) for k in range(5)]
    labels = [f"frame {k}" for k in range(5)]
    sheet = preview.contact_sheet(tiles, labels)
    pad, label = preview.SHEET_PAD, preview.LABEL_HEIGHT
    assert sheet.shape == (2 * (30 + label) + 3 * pad, 3 * 40 + 4 * pad, 3)
    assert preview.sheet_size(5, (40, 30)) == (sheet.shape[1], sheet.shape[0])
    for k in range(5):
        row, col = divmod(k, 3)
        x, y = pad + col * (40 + pad), pad + row * (30 + label + pad)
        assert (sheet[y:y + 30, x:x + 40] == 60 * k).all()
        strip = sheet[y + 30:y + 30 + label, x:x + 40].astype(int)
        assert (strip.sum(axis=2) < 300).sum() > 20  # dark text in the label strip
    strips = [sheet[pad + 30:pad + 30 + label, pad + c * (40 + pad):pad + c * (40 + pad) + 40]
              for c in range(2)]
    assert not np.array_equal(strips[0], strips[1])  # "frame 0" differs from "frame 1"
    with pytest.raises(WarpskinError, match="labels"):
        preview.contact_sheet(tiles, labels[:2])


def test_gif_has_requested_frame_count(tmp_path):
    points, faces = sphere_mesh(0.4)
    frames = [points + [0.15 * k, 0, 0] for k in range(7)]
    images = preview.render_frames(frames, faces, size=(48, 40))
    out = tmp_path / "anim.gif"
    preview.write_gif(images, out, fps=12)
    with Image.open(out) as gif:
        assert gif.n_frames == 7
        assert gif.size == (48, 40)
        assert gif.info["duration"] == 80  # 1/12 s in whole centiseconds
        assert gif.info["loop"] == 0


# -- USD files ------------------------------------------------------------------------------


def write_usd(path, *, frames=3, start=1, up=UsdGeom.Tokens.y, color=(0.85, 0.1, 0.1),
              extra_hidden=True, change_topology_at=None):
    """A time-sampled sphere moving along +X, red, plus a hidden and a guide mesh far away."""
    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageUpAxis(stage, up)
    stage.SetStartTimeCode(start)
    stage.SetEndTimeCode(start + frames - 1)
    stage.SetTimeCodesPerSecond(24)
    stage.SetFramesPerSecond(24)
    UsdGeom.Xform.Define(stage, "/World")
    points, faces = sphere_mesh(1.0)

    def define(name, pts):
        mesh = UsdGeom.Mesh.Define(stage, f"/World/{name}")
        mesh.CreateFaceVertexCountsAttr(Vt.IntArray([3] * len(faces)))
        mesh.CreateFaceVertexIndicesAttr(Vt.IntArray(faces.ravel().tolist()))
        mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
        attr = mesh.CreatePointsAttr()
        for k in range(frames):
            p = pts + [0.5 * k, 0, 0]
            if change_topology_at is not None and k == change_topology_at:
                p = p[:-1]
            attr.Set(Vt.Vec3fArray.FromNumpy(p.astype(np.float32)), start + k)
        return mesh

    ball = define("ball", points)
    if color is not None:
        primvar = ball.CreateDisplayColorPrimvar(UsdGeom.Tokens.constant)
        primvar.Set(Vt.Vec3fArray([Gf.Vec3f(*color)]))
    if extra_hidden:
        define("hidden", points + [100, 0, 0]).MakeInvisible()
        define("guide", points - [0, 100, 0]).CreatePurposeAttr(UsdGeom.Tokens.guide)
    stage.GetRootLayer().Save()
    return path


def test_preview_usd_contact_sheet(tmp_path):
    path = write_usd(tmp_path / "ball.usda")
    out = preview.preview_usd(path, tmp_path / "ball.png", size=(64, 48), device="cpu")
    assert out == tmp_path / "ball.png"
    with Image.open(out) as image:
        sheet = np.asarray(image.convert("RGB")).astype(int)
    assert (sheet.shape[1], sheet.shape[0]) == preview.sheet_size(3, (64, 48))
    pad = preview.SHEET_PAD
    for k in range(3):
        row, col = divmod(k, 2)
        x, y = pad + col * (64 + pad), pad + row * (48 + preview.LABEL_HEIGHT + pad)
        tile = sheet[y:y + 48, x:x + 64]
        red = (tile[..., 0] > tile[..., 1] + 60) & (tile[..., 0] > tile[..., 2] + 60)
        # the ball (not framed away by the hidden and guide meshes 100 m off) is big and red
        assert red.mean() > 0.08
        if k == 0:
            first_x = np.nonzero(red)[1].mean()
        elif k == 2:
            assert np.nonzero(red)[1].mean() > first_x + 5  # it moved to the right


def test_preview_usd_gif_and_frames(tmp_path):
    path = write_usd(tmp_path / "ball.usdc", frames=5, start=0, up=UsdGeom.Tokens.z, color=None)
    out = preview.preview_usd(path, tmp_path / "ball.gif", frames=[0, 2, 4], size=(40, 40))
    with Image.open(out) as gif:
        assert gif.n_frames == 3
        assert gif.size == (40, 40)
        assert gif.info["duration"] == 80  # every 2nd frame of 24 fps: 1/12 s
    out = preview.preview_usd(path, tmp_path / "every.gif", every=2, size=(32, 32))
    with Image.open(out) as gif:
        assert gif.n_frames == 3
    out = preview.preview_usd(path, tmp_path / "all.gif", size=(32, 32))
    with Image.open(out) as gif:
        assert gif.n_frames == 5  # a GIF shows every frame by default
        assert gif.info["duration"] == 40  # 1/24 s in whole centiseconds


def test_preview_usd_bad_input(tmp_path):
    with pytest.raises(WarpskinError, match="missing.usda: no such file"):
        preview.preview_usd(tmp_path / "missing.usda", tmp_path / "out.png")
    empty = tmp_path / "empty.usda"
    stage = Usd.Stage.CreateNew(str(empty))
    UsdGeom.Xform.Define(stage, "/World")
    stage.GetRootLayer().Save()
    with pytest.raises(WarpskinError, match="no visible mesh prim"):
        preview.preview_usd(empty, tmp_path / "out.png")
    path = write_usd(tmp_path / "ball.usda")
    with pytest.raises(WarpskinError, match=r"frame 9 is outside the time range \[1, 3\]"):
        preview.preview_usd(path, tmp_path / "out.png", frames=[1, 9])
    with pytest.raises(WarpskinError, match=r"\.png .* or \.gif"):
        preview.preview_usd(path, tmp_path / "out.jpg")
    with pytest.raises(WarpskinError, match="does not exist"):
        preview.preview_usd(path, tmp_path / "nowhere" / "out.png")
    not_usd = tmp_path / "junk.usda"
    not_usd.write_text("this is not usd\n")
    with pytest.raises(WarpskinError, match="junk.usda: cannot open USD file"):
        preview.preview_usd(not_usd, tmp_path / "out.png")
    assert not (tmp_path / "out.png").exists()


def test_failed_render_leaves_existing_output_untouched(tmp_path):
    path = write_usd(tmp_path / "ball.usda", change_topology_at=2)
    out = tmp_path / "ball.png"
    out.write_bytes(b"previous picture")
    with pytest.raises(WarpskinError, match="topology must not change"):
        preview.preview_usd(path, out, size=(32, 32))  # fails at the last frame
    assert out.read_bytes() == b"previous picture"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ball.png", "ball.usda"]
    preview.preview_usd(path, out, frames=[1, 2], size=(32, 32))
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


# -- USD reading --------------------------------------------------------------------------------


def test_read_topology_triangulates_and_indexes_corners(tmp_path):
    stage = Usd.Stage.CreateInMemory()
    mesh = UsdGeom.Mesh.Define(stage, "/quad_and_pentagon")
    mesh.CreatePointsAttr([(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0), (2, 0, 0), (3, 0, 0),
                           (3, 1, 0), (2.5, 2, 0), (2, 1, 0)])
    mesh.CreateFaceVertexCountsAttr([4, 5])
    mesh.CreateFaceVertexIndicesAttr([0, 1, 2, 3, 4, 5, 6, 7, 8])
    topo = usd_read.read_mesh_topology(mesh.GetPrim())
    np.testing.assert_array_equal(topo.corner_vertices,
                                  [[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7], [4, 7, 8]])
    np.testing.assert_array_equal(topo.triangle_polygon, [0, 0, 1, 1, 1])
    np.testing.assert_array_equal(topo.corner_face_vertices, topo.corner_vertices)  # identity fvi
    uniform = usd_read.PrimvarData(np.array([[1.0, 0, 0], [0, 1.0, 0]]), "uniform")
    np.testing.assert_array_equal(usd_read.corner_indices(topo, uniform)[:, 0], [0, 0, 1, 1, 1])
    constant = usd_read.PrimvarData(np.ones((1, 3)), "constant")
    assert (usd_read.corner_indices(topo, constant) == 0).all()
    too_few = usd_read.PrimvarData(np.ones((4, 3)), "faceVarying")
    with pytest.raises(WarpskinError, match="faceVarying primvar has 4 values, needs 9"):
        usd_read.corner_indices(topo, too_few)
    mesh.CreateOrientationAttr(UsdGeom.Tokens.leftHanded)
    flipped = usd_read.read_mesh_topology(mesh.GetPrim())
    np.testing.assert_array_equal(flipped.corner_vertices[0], [2, 1, 0])
    mesh.GetFaceVertexIndicesAttr().Set([0, 1, 2, 3, 4, 5, 6, 7, 99])
    with pytest.raises(WarpskinError, match=r"faceVertexIndices\[8\] = 99 out of range"):
        usd_read.read_mesh_topology(mesh.GetPrim())


def test_read_world_transform_is_column_vector():
    stage = Usd.Stage.CreateInMemory()
    xform = UsdGeom.Xform.Define(stage, "/root")
    xform.AddTranslateOp().Set(Gf.Vec3d(1, 2, 3))
    xform.AddRotateZOp().Set(90.0)
    mesh = UsdGeom.Mesh.Define(stage, "/root/m")
    cache = UsdGeom.XformCache()
    matrix = usd_read.read_world_transform(cache, mesh.GetPrim())
    # translate then rotate about Z by 90°: (1, 0, 0) -> (0, 1, 0) -> + (1, 2, 3)
    np.testing.assert_allclose(matrix @ [1, 0, 0, 1], [1, 3, 3, 1], atol=1e-12)
    assert usd_read.stage_up_axis(stage) in ("Y", "Z")


def test_preview_applies_world_transform_and_authored_normals(tmp_path):
    # The same sphere baked at the origin, drawn through a parent Xform moved by +10 in X with
    # authored (inverted) normals: framing follows the transform; two-sided shading is unchanged.
    points, faces = sphere_mesh(1.0)
    path = tmp_path / "moved.usda"
    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.Xform.Define(stage, "/W").AddTranslateOp().Set(Gf.Vec3d(10, 0, 0))
    mesh = UsdGeom.Mesh.Define(stage, "/W/ball")
    mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(points.astype(np.float32)))
    mesh.CreateFaceVertexCountsAttr([3] * len(faces))
    mesh.CreateFaceVertexIndicesAttr(faces.ravel().tolist())
    stored = points.astype(np.float32).astype(np.float64)  # the file holds float32 points
    inverted = -preview._host_vertex_normals(stored, faces)  # exactly what is computed, negated
    mesh.CreateNormalsAttr(Vt.Vec3fArray.FromNumpy(inverted.astype(np.float32)))
    mesh.SetNormalsInterpolation(UsdGeom.Tokens.vertex)
    stage.GetRootLayer().Save()
    out = preview.preview_usd(path, tmp_path / "moved.png", size=(48, 48))
    with Image.open(out) as image:
        tile = np.asarray(image.convert("RGB"))[preview.SHEET_PAD:preview.SHEET_PAD + 48,
                                                 preview.SHEET_PAD:preview.SHEET_PAD + 48]
    expected = preview.render_frames([stored + [10, 0, 0]], faces, size=(48, 48),
                                     supersample=2)[0]  # camera fitted to the moved sphere
    assert np.abs(tile.astype(int) - expected.astype(int)).max() <= 2


def test_preview_usd_frames_the_turned_pig_tightly(tmp_path):
    # The pig under a parent Xform turned 180° about Y: the sheet's tile is filled by the mesh.
    pig = Mesh.load(PROJECT_DATA / "pig.off")
    path = tmp_path / "pig.usda"
    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.Xform.Define(stage, "/W").AddRotateYOp().Set(180.0)
    mesh = UsdGeom.Mesh.Define(stage, "/W/pig")
    mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(pig.points.astype(np.float32)))
    mesh.CreateFaceVertexCountsAttr([3] * pig.face_count)
    mesh.CreateFaceVertexIndicesAttr(pig.faces.ravel().tolist())
    stage.GetRootLayer().Save()
    size = 64
    out = preview.preview_usd(path, tmp_path / "pig.png", size=(size, size), supersample=1)
    with Image.open(out) as image:
        pad = preview.SHEET_PAD
        tile = np.asarray(image.convert("RGB"))[pad:pad + size, pad:pad + size]
    covered = (tile != np.rint(BACKGROUND * 255).astype(np.uint8)).any(axis=2)
    ys, xs = np.nonzero(covered)
    assert xs.min() > 0 and ys.min() > 0 and xs.max() < size - 1 and ys.max() < size - 1
    assert max(xs.max() - xs.min() + 1, ys.max() - ys.min() + 1) >= 0.85 * size
    # the same as rendering the turned points with the default camera
    expected = preview.render_frames([half_turn(pig.points)], pig.faces, size=(size, size))[0]
    assert (np.abs(tile.astype(int) - expected.astype(int)).max(axis=2) > 3).mean() < 0.01


def write_rotating_ball(path, *, skel):
    """A ball 1.5 m off a joint that turns 0°, 45°, 90° about Y: UsdSkel rig or point cache."""
    points, faces = sphere_mesh(0.6, (1.5, 0.0, 0.0))
    angles = np.radians([0.0, 45.0, 90.0])
    stage = Usd.Stage.CreateNew(str(path))
    stage.SetStartTimeCode(0)
    stage.SetEndTimeCode(2)
    root = UsdSkel.Root.Define(stage, "/Rig")
    UsdGeom.Xformable(root).AddTranslateOp().Set(Gf.Vec3d(0.0, 0.5, 0.0))
    mesh = UsdGeom.Mesh.Define(stage, "/Rig/ball")
    mesh.CreateFaceVertexCountsAttr([3] * len(faces))
    mesh.CreateFaceVertexIndicesAttr(faces.ravel().tolist())
    if skel:
        mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(points.astype(np.float32)))
        skeleton = UsdSkel.Skeleton.Define(stage, "/Rig/skeleton")
        skeleton.CreateJointsAttr(["hip"])
        skeleton.CreateBindTransformsAttr([Gf.Matrix4d(1.0)])
        skeleton.CreateRestTransformsAttr([Gf.Matrix4d(1.0)])
        anim = UsdSkel.Animation.Define(stage, "/Rig/animation")
        anim.CreateJointsAttr(["hip"])
        anim.CreateTranslationsAttr().Set([Gf.Vec3f(0.0)])
        anim.CreateScalesAttr().Set([Gf.Vec3h(1.0)])
        rotations = anim.CreateRotationsAttr()
        for k, a in enumerate(angles):
            rotations.Set([Gf.Quatf(math.cos(a / 2), 0.0, math.sin(a / 2), 0.0)], k)
        UsdSkel.BindingAPI.Apply(skeleton.GetPrim()).CreateAnimationSourceRel().SetTargets(
            [anim.GetPath()])
        binding = UsdSkel.BindingAPI.Apply(mesh.GetPrim())
        binding.CreateSkeletonRel().SetTargets([skeleton.GetPath()])
        binding.CreateJointIndicesPrimvar(False, 1).Set([0] * len(points))
        binding.CreateJointWeightsPrimvar(False, 1).Set([1.0] * len(points))
    else:
        attr = mesh.CreatePointsAttr()
        for k, a in enumerate(angles):
            c, s = math.cos(a), math.sin(a)
            turned = points @ np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]).T
            attr.Set(Vt.Vec3fArray.FromNumpy(turned.astype(np.float32)), k)
    stage.GetRootLayer().Save()
    return path


def test_preview_poses_usdskel_rigs_like_the_point_cache(tmp_path):
    rig = write_rotating_ball(tmp_path / "rig.usda", skel=True)
    cache = write_rotating_ball(tmp_path / "cache.usda", skel=False)
    sheets = []
    for path in (rig, cache):
        out = preview.preview_usd(path, path.with_suffix(".png"), size=(64, 64))
        with Image.open(out) as image:
            sheets.append(np.asarray(image.convert("RGB")).astype(int))
    assert sheets[0].shape == sheets[1].shape
    differ = np.abs(sheets[0] - sheets[1]).max(axis=2) > 3
    assert differ.mean() < 0.002  # float32 skinning vs float64 rotation: edge pixels at most
    pad = preview.SHEET_PAD
    first = sheets[0][pad:pad + 64, pad:pad + 64]
    last = sheets[0][pad + 64 + preview.LABEL_HEIGHT + pad:][:64, pad:pad + 64]  # frame 2
    assert (np.abs(first - last).max(axis=2) > 30).mean() > 0.05  # the rig is posed


# -- command line ---------------------------------------------------------------------------


def test_cli_preview(tmp_path, capsys):
    path = write_usd(tmp_path / "ball.usda")
    out = tmp_path / "sheet.png"
    assert main(["preview", str(path), "-o", str(out), "--frames", "1,3", "--size", "40x30"]) == 0
    assert capsys.readouterr().out.strip() == str(out)
    with Image.open(out) as image:
        assert image.size == preview.sheet_size(2, (40, 30))
    assert main(["preview", str(path), "-o", str(tmp_path / "a.gif"), "--every", "2",
                 "--size", "24x24"]) == 0
    with Image.open(tmp_path / "a.gif") as gif:
        assert gif.n_frames == 2


def test_cli_preview_renders_on_the_cpu_by_default(tmp_path, monkeypatch):
    seen = {}

    def fake_preview_usd(path, out, **options):
        seen.update(options)
        return out

    monkeypatch.setattr(preview, "preview_usd", fake_preview_usd)
    assert main(["preview", "ball.usda", "-o", str(tmp_path / "x.png")]) == 0
    assert seen["device"] == wp.get_device("cpu")
    assert main(["preview", "ball.usda", "-o", "x.png", "--device", "nowhere:9"]) == 2


@pytest.mark.parametrize("args, message", [
    (["missing.usda", "-o", "x.png"], "no such file"),
    (["EMPTY", "-o", "x.png"], "no visible mesh prim"),
    (["BALL", "-o", "x.png", "--frames", "0"], "frame 0 is outside the time range"),
    (["BALL", "-o", "x.png", "--frames", "a,b"], "--frames must be comma-separated numbers"),
    (["BALL", "-o", "x.png", "--size", "big"], "--size must be WxH"),
    (["BALL", "-o", "x.bmp"], "output must end in .png"),
])
def test_cli_preview_errors_exit_2(tmp_path, monkeypatch, capsys, args, message):
    write_usd(tmp_path / "ball.usda")
    stage = Usd.Stage.CreateNew(str(tmp_path / "empty.usda"))
    UsdGeom.Xform.Define(stage, "/World")
    stage.GetRootLayer().Save()
    monkeypatch.chdir(tmp_path)
    args = [{"BALL": "ball.usda", "EMPTY": "empty.usda"}.get(a, a) for a in args]
    assert main(["preview", *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("warpskin: error:") and message in err[0]
