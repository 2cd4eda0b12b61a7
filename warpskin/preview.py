"""Headless previews: ray-cast renders of meshes and baked USD files, contact sheets and GIFs.

Everything runs on any Warp device, the CPU included (no display, no GPU, no OpenGL). A frame is
rendered by :func:`warpskin.kernels.raycast.render_pixels_kernel`, one thread per pixel, against
a ``wp.Mesh`` built on the first frame and refitted (``Mesh.refit``) on later ones. Shading uses
vertex (or authored per-corner) normals interpolated at the hit, a key and a fill light fixed
to the camera, and ``displayColor`` when present (grey otherwise).

The camera is fixed for a whole animation: a perspective 3/4 view from the front-right-above
fitted to the convex-hull vertices of every frame's points and aimed at the middle of their
image (:func:`frame_camera`, :func:`framing_points`), so the mesh fills the picture.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import warp as wp

from .atomic import atomic_write_path
from .errors import OutputError, WarpskinError
from .kernels import raycast
from .launch import launch_elements

__all__ = [
    "PreviewError",
    "Camera",
    "MeshRenderer",
    "frame_camera",
    "framing_points",
    "render_frames",
    "contact_sheet",
    "sheet_size",
    "write_gif",
    "select_frames",
    "preview_usd",
    "DEFAULT_COLOR",
    "BACKGROUND",
]

#: Linear RGB of meshes without ``displayColor``.
DEFAULT_COLOR = (0.42, 0.43, 0.45)
#: Display RGB (0..1) of pixels that hit nothing.
BACKGROUND = (0.93, 0.93, 0.92)
#: Contact sheet: space between tiles and around them, label strip height (pixels).
SHEET_PAD = 6
LABEL_HEIGHT = 22
LABEL_FONT_SIZE = 14
SHEET_BACKGROUND = (200, 200, 198)
LABEL_BACKGROUND = (250, 250, 248)
#: Frames a contact sheet / a GIF shows when none are asked for.
DEFAULT_SHEET_FRAMES = 9
DEFAULT_GIF_FRAMES = 100
#: Fewer points than this are fitted as they are, without a convex hull.
_HULL_MIN_POINTS = 16
#: Tile (contact sheet) or frame (GIF) size of :func:`preview_usd`, pixels (width, height).
DEFAULT_PREVIEW_SIZE = (320, 320)
_ROW_STRIDE = 8


class PreviewError(WarpskinError, ValueError):
    """A preview cannot be made from the given input (frames, size, output format, ...)."""


# -- camera ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class Camera:
    """A perspective pinhole camera.

    Attributes:
        eye: ``(3,)`` centre of projection (metres).
        target: ``(3,)`` point the camera looks at.
        up: ``(3,)`` world up hint (not parallel to ``target - eye``).
        fov_y: Vertical field of view in degrees.
    """

    eye: tuple[float, float, float]
    target: tuple[float, float, float]
    up: tuple[float, float, float]
    fov_y: float = 30.0

    def basis(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Unit ``forward``, ``right`` and ``up`` vectors (right-handed: right = forward × up)."""
        forward = np.asarray(self.target, float) - np.asarray(self.eye, float)
        length = np.linalg.norm(forward)
        if length == 0.0:
            raise PreviewError("camera eye and target coincide")
        forward /= length
        right = np.cross(forward, np.asarray(self.up, float))
        if np.linalg.norm(right) < 1e-9:
            raise PreviewError(f"camera up {self.up} is parallel to the viewing direction")
        right /= np.linalg.norm(right)
        return forward, right, np.cross(right, forward)

    def focal_pixels(self, height: int) -> float:
        """Focal length in pixels for an image ``height`` pixels tall."""
        return 0.5 * height / math.tan(math.radians(self.fov_y) / 2.0)


def _view_basis(up_axis: str, azimuth: float, elevation: float):
    """World ``up``, unit ``direction`` (target → eye), image ``side`` and image ``up``."""
    axis = str(up_axis).upper()
    if axis == "Y":
        up, front = np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0])
    elif axis == "Z":
        up, front = np.array([0.0, 0.0, 1.0]), np.array([0.0, -1.0, 0.0])
    else:
        raise PreviewError(f"up axis must be 'Y' or 'Z', got {up_axis!r}")
    right = np.cross(up, front)  # +X for both conventions
    az, el = math.radians(azimuth), math.radians(elevation)
    direction = math.cos(el) * (math.sin(az) * right + math.cos(az) * front) + math.sin(el) * up
    side = np.cross(-direction, up)
    side /= np.linalg.norm(side)
    return up, direction, side, np.cross(side, -direction)


#: Re-aiming passes of :func:`frame_camera` when it fits points (each shifts the target to
#: the middle of the points' image extent, then refits the distance).
_AIM_PASSES = 4


def frame_camera(
    bounds: np.ndarray,
    up_axis: str = "Y",
    *,
    aspect: float = 1.0,
    fov_y: float = 30.0,
    azimuth: float = 35.0,
    elevation: float = 25.0,
    margin: float = 1.06,
    points: np.ndarray | None = None,
) -> Camera:
    """A 3/4 view from the front-right-above that sees all of ``bounds`` (or of ``points``).

    The camera sits at the closest distance, along a fixed viewing direction, at which every
    fitted point, spread by ``margin`` about the image centre, lies inside the field of view.
    Without ``points`` the fitted points are the eight box corners and the camera looks at
    the box centre. With ``points`` (e.g. the convex-hull vertices of every frame of an
    animation, see :func:`framing_points`) those are fitted instead, and the target is moved,
    in the image plane, to the middle of the points' image extent (a few fixed-point passes),
    so the mesh itself, not its box, fills the picture.

    Args:
        bounds: ``(2, 3)`` minimum and maximum corner (metres).
        up_axis: ``"Y"`` (front is +Z) or ``"Z"`` (front is −Y).
        aspect: Image width / height.
        fov_y: Vertical field of view, degrees.
        azimuth: Degrees from the front toward the right (+X).
        elevation: Degrees above the horizontal plane.
        margin: Extra room around the image (1: the outermost point touches the border).
        points: Optional ``(N, 3)`` points to fit instead of the box corners (metres).

    Raises:
        PreviewError: For bounds or points that are not finite arrays of the right shape, or
            an unknown up axis.
    """
    bounds = np.asarray(bounds, dtype=np.float64)
    if bounds.shape != (2, 3) or not np.isfinite(bounds).all():
        raise PreviewError(f"bounds must be a finite (2, 3) array, got shape {bounds.shape}")
    up, direction, side, image_up = _view_basis(up_axis, azimuth, elevation)
    forward = -direction
    centre = bounds.mean(axis=0)
    extent = float(np.linalg.norm(bounds[1] - bounds[0]))
    if points is None:
        fitted = np.array([[bounds[i, 0], bounds[j, 1], bounds[k, 2]]
                           for i in (0, 1) for j in (0, 1) for k in (0, 1)])
    else:
        fitted = np.asarray(points, dtype=np.float64)
        if fitted.ndim != 2 or fitted.shape[1] != 3 or fitted.shape[0] == 0:
            raise PreviewError(f"points must be a non-empty (N, 3) array, got {fitted.shape}")
        if not np.isfinite(fitted).all():
            bad = int(np.argmin(np.isfinite(fitted).all(axis=1)))
            raise PreviewError(f"point {bad} is not finite: {fitted[bad].tolist()}")
    if extent == 0.0:
        return Camera(tuple(centre + direction), tuple(centre), tuple(up), fov_y)
    tan_y = math.tan(math.radians(fov_y) / 2.0)
    tan_x = aspect * tan_y

    def fit(target):
        q = fitted - target
        x, y, z = q @ side, q @ image_up, q @ forward
        # A point at depth d + z is inside when |x| <= tan_x (d + z) and |y| <= tan_y (d + z).
        d = float(np.max(np.maximum(margin * np.abs(x) / tan_x, margin * np.abs(y) / tan_y) - z))
        return max(d, float(np.max(-z)) + 1e-3 * extent), x, y, z

    if points is not None:
        for _ in range(_AIM_PASSES):
            d, x, y, z = fit(centre)
            u, v = x / (d + z), y / (d + z)  # image-plane tangents seen from the eye
            centre = centre + d * (0.5 * (u.min() + u.max()) * side
                                   + 0.5 * (v.min() + v.max()) * image_up)
    distance = fit(centre)[0]
    return Camera(tuple(centre + distance * direction), tuple(centre), tuple(up), fov_y)


def _hull_points(points: np.ndarray) -> np.ndarray:
    """The vertices of the convex hull of ``(N, 3)`` points (all of them when there is none).

    Framing is a convex constraint (a point set is inside a view frustum exactly when its
    hull is), so these suffice for :func:`frame_camera`. Meshes of fewer than
    :data:`_HULL_MIN_POINTS` points and flat or degenerate ones (qhull fails) return every
    point.

    Args:
        points: ``(N, 3)`` positions.

    Returns:
        ``(H, 3)`` float64 subset of ``points``.
    """
    points = np.asarray(points, dtype=np.float64)
    if points.shape[0] < _HULL_MIN_POINTS:
        return points
    from scipy.spatial import ConvexHull, QhullError

    try:
        return points[ConvexHull(points).vertices]
    except (QhullError, ValueError):
        return points


def framing_points(frames: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Bounds and hull vertices of every frame of an animation, for :func:`frame_camera`.

    Args:
        frames: ``T`` arrays of ``(V_t, 3)`` world positions.

    Returns:
        ``(bounds, points)``: ``(2, 3)`` union box and ``(N, 3)`` union of the frames'
        :func:`_hull_points`.

    Raises:
        PreviewError: If the frames hold no point at all.
    """
    hulls = [_hull_points(np.asarray(p, dtype=np.float64).reshape(-1, 3)) for p in frames]
    points = np.concatenate(hulls) if hulls else np.zeros((0, 3))
    if points.shape[0] == 0:
        raise PreviewError("no points to frame: every frame is empty")
    return np.stack([points.min(axis=0), points.max(axis=0)]), points


# -- rendering ------------------------------------------------------------------------------


def _host_vertex_normals(points: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted vertex normals on the host (unit; zero for unreferenced vertices).

    Previews shade meshes of any topology straight from USD prims or caller arrays (no
    :class:`~warpskin.mesh.Mesh`, no adjacency), per prim, and mix them with authored normals
    in one host buffer; :mod:`warpskin.normals` is the device implementation for meshes.

    Args:
        points: ``(V, 3)`` positions.
        faces: ``(F, 3)`` int triangles, counter-clockwise.

    Returns:
        ``(V, 3)`` float64 normals.
    """
    points = np.asarray(points, dtype=np.float64)
    faces = np.asarray(faces)
    p0, p1, p2 = (points[faces[:, k]] for k in range(3))
    face_normals = np.cross(p1 - p0, p2 - p0)  # length = twice the area
    count = points.shape[0]
    normals = np.stack(
        [np.bincount(faces.ravel(), np.repeat(face_normals[:, c], 3), minlength=count)
         for c in range(3)],
        axis=1,
    )
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    return np.divide(normals, length, out=np.zeros_like(normals), where=length > 0)


def _lighting(camera: Camera) -> raycast.Lighting:
    forward, right, up = camera.basis()
    back = -forward

    def unit(v):
        return wp.vec3(*(v / np.linalg.norm(v)))

    lighting = raycast.Lighting()
    lighting.key_dir = unit(0.6 * right + 0.8 * up + 0.45 * back)
    lighting.fill_dir = unit(-0.9 * right - 0.2 * up + 0.5 * back)
    lighting.key = 0.95
    lighting.fill = 0.22
    lighting.ambient = 0.05
    lighting.specular = 0.15
    lighting.background = wp.vec3(*BACKGROUND)
    return lighting


def _pinhole(camera: Camera, size: tuple[int, int]) -> raycast.PinholeCamera:
    forward, right, up = camera.basis()
    pinhole = raycast.PinholeCamera()
    pinhole.eye = wp.vec3(*np.asarray(camera.eye, float))
    pinhole.forward = wp.vec3(*forward)
    pinhole.right = wp.vec3(*right)
    pinhole.up = wp.vec3(*up)
    pinhole.focal = camera.focal_pixels(size[1])
    pinhole.width, pinhole.height = int(size[0]), int(size[1])
    return pinhole


#: Most pixels an image (after supersampling) may have: 64 Mpixel.
_MAX_PIXELS = 1 << 26


def _checked_size(size) -> tuple[int, int]:
    try:
        width, height = (int(v) for v in size)
    except (TypeError, ValueError):
        raise PreviewError(f"size must be (width, height), got {size!r}") from None
    if width < 1 or height < 1 or width * height > _MAX_PIXELS:
        raise PreviewError(f"image size {width}x{height} must be positive and at most 64 Mpixel")
    return width, height


def _corner_index(index, faces: np.ndarray, count: int, what: str) -> np.ndarray:
    index = faces if index is None else np.asarray(index)
    if index.shape != faces.shape:
        raise PreviewError(f"{what} corner indices must have shape {faces.shape}, "
                           f"got {index.shape}")
    if index.size and (index.min() < 0 or index.max() >= count):
        raise PreviewError(f"{what} corner index out of range [0, {count})")
    return np.ascontiguousarray(index, dtype=np.int32).ravel()


class MeshRenderer:
    """Renders frames of one triangle mesh (fixed topology) with a fixed camera.

    The first :meth:`render` builds a ``wp.Mesh``; later ones copy the new points into its
    buffer and refit its BVH, with no allocation on the device.

    Args:
        faces: ``(F, 3)`` int triangles.
        vertex_count: Number of points ``V`` each frame has.
        camera: The camera (e.g. from :func:`frame_camera`).
        size: Image ``(width, height)`` in pixels.
        colors: Linear RGB base colour: ``(3,)`` for the whole mesh, or ``(C, 3)`` values looked
            up through ``color_corner_index`` (default: per vertex, ``C = V``).
        color_corner_index: ``(F, 3)`` index into ``colors`` of every triangle corner.
        normal_corner_index: ``(F, 3)`` index into the per-frame ``normals`` of every corner
            (default: the faces, i.e. per-vertex normals).
        supersample: Rays per pixel along each axis (``s²`` rays averaged per pixel, smoother
            edges; the cost grows as ``s²``).
        device: Warp device; Warp's default when None.

    Raises:
        PreviewError: For empty or out-of-range faces, bad colours or a bad size.
    """

    def __init__(
        self,
        faces: np.ndarray,
        vertex_count: int,
        *,
        camera: Camera,
        size: tuple[int, int] = (512, 512),
        colors: np.ndarray | Sequence[float] | None = None,
        color_corner_index: np.ndarray | None = None,
        normal_corner_index: np.ndarray | None = None,
        supersample: int = 1,
        device: wp.context.Device | str | None = None,
    ):
        faces = np.asarray(faces)
        if faces.ndim != 2 or faces.shape[1] != 3 or faces.shape[0] == 0:
            raise PreviewError(f"faces must be a non-empty (F, 3) array, got shape {faces.shape}")
        bad = (faces < 0) | (faces >= vertex_count)
        if bad.any():
            face = int(np.argmax(bad.any(axis=1)))
            value = int(faces[face][bad[face]][0])
            raise PreviewError(f"face {face} has vertex index {value}, out of range "
                               f"[0, {vertex_count})")
        self.device = wp.get_device(device)
        self.size = _checked_size(size)
        if int(supersample) != supersample or not 1 <= supersample <= 8:
            raise PreviewError(f"supersample must be a whole number in [1, 8], got {supersample!r}")
        self.supersample = int(supersample)
        s = self.supersample
        if self.size[0] * s * self.size[1] * s > _MAX_PIXELS:  # name the size asked for
            raise PreviewError(
                f"image size {self.size[0]}x{self.size[1]} is too large: with {s}x{s} "
                f"supersampling it renders {self.size[0] * s}x{self.size[1] * s} pixels, more "
                "than 64 Mpixel"
            )
        self.render_size = (self.size[0] * s, self.size[1] * s)  # checked just above
        self.camera = camera
        self.faces = np.ascontiguousarray(faces, dtype=np.int32)
        self.vertex_count = int(vertex_count)
        normal_index = _corner_index(normal_corner_index, self.faces, 1 << 31, "normal")
        self._normals_needed = int(normal_index.max()) + 1
        if colors is None:
            colors = DEFAULT_COLOR
        colors = np.asarray(colors, dtype=np.float64)
        if colors.shape == (3,):
            colors = colors[None, :]
            color_corner_index = np.zeros_like(self.faces)
        if colors.ndim != 2 or colors.shape[1] not in (3, 4) or not np.isfinite(colors).all():
            raise PreviewError(f"colors must be (3,) or (C, 3) finite values, got {colors.shape}")
        color_index = _corner_index(color_corner_index, self.faces, colors.shape[0], "color")
        d = self.device
        self._colors = wp.array(colors[:, :3].astype(np.float32), dtype=wp.vec3, device=d)
        self._color_index = wp.array(color_index, dtype=wp.int32, device=d)
        self._normal_index = wp.array(normal_index, dtype=wp.int32, device=d)
        self._indices = wp.array(self.faces.ravel(), dtype=wp.int32, device=d)
        self._points = wp.zeros(self.vertex_count, dtype=wp.vec3, device=d)
        self._normals: wp.array | None = None
        self._mesh: wp.Mesh | None = None
        width, height = self.render_size
        order = np.concatenate([np.arange(s, height, _ROW_STRIDE) for s in range(_ROW_STRIDE)])
        self._row_order = wp.array(order.astype(np.int32), dtype=wp.int32, device=d)
        self._rgb = wp.zeros(width * height, dtype=wp.vec3, device=d)
        self._face = wp.zeros(width * height, dtype=wp.int32, device=d)
        self._pinhole = _pinhole(camera, self.render_size)
        self._lighting = _lighting(camera)

    def render(self, points: np.ndarray, normals: np.ndarray | None = None) -> np.ndarray:
        """Render one frame.

        Args:
            points: ``(V, 3)`` world positions (metres).
            normals: ``(N, 3)`` normals indexed by ``normal_corner_index``; computed from
                ``points`` (area-weighted vertex normals) when None.

        Returns:
            ``(height, width, 3)`` uint8 display RGB.
        """
        points = np.asarray(points, dtype=np.float64)
        if points.shape != (self.vertex_count, 3):
            raise PreviewError(f"expected points of shape {(self.vertex_count, 3)}, got "
                               f"{points.shape}")
        if not np.isfinite(points).all():
            bad = int(np.argmin(np.isfinite(points).all(axis=1)))
            raise PreviewError(f"point {bad} is not finite: {points[bad].tolist()}")
        if normals is None:
            normals = _host_vertex_normals(points, self.faces)
        normals = np.asarray(normals, dtype=np.float32)
        needed = self._normals_needed
        if normals.ndim != 2 or normals.shape[1] != 3 or normals.shape[0] < needed:
            raise PreviewError(f"normals must have shape (>= {needed}, 3), got {normals.shape}")
        if self._normals is None or self._normals.shape[0] != normals.shape[0]:
            self._normals = wp.zeros(normals.shape[0], dtype=wp.vec3, device=self.device)
        self._normals.assign(normals)
        self._points.assign(points.astype(np.float32))
        if self._mesh is None:
            self._mesh = wp.Mesh(points=self._points, indices=self._indices)
        else:
            self._mesh.refit()
        width, height = self.render_size
        launch_elements(
            raycast.render_pixels_kernel,
            width * height,
            inputs=[self._mesh.id, self._normals, self._normal_index, self._colors,
                    self._color_index, self._row_order, self._pinhole, self._lighting],
            outputs=[self._rgb, self._face],
            device=self.device,
        )
        s = self.supersample
        rgb = self._rgb.numpy().reshape(height // s, s, width // s, s, 3).mean(axis=(1, 3))
        return np.clip(np.rint(rgb * 255.0), 0, 255).astype(np.uint8)

    @property
    def face_ids(self) -> np.ndarray:
        """``(H·s, W·s)`` int32 triangle hit by each ray of the last frame, -1 for none."""
        width, height = self.render_size
        return self._face.numpy().reshape(height, width)


def render_frames(
    points_per_frame: Sequence[np.ndarray],
    faces: np.ndarray,
    *,
    normals: Sequence[np.ndarray] | None = None,
    colors: np.ndarray | Sequence[float] | None = None,
    size: tuple[int, int] = (512, 512),
    camera: Camera | None = None,
    supersample: int = 1,
    device: wp.context.Device | str | None = None,
) -> list[np.ndarray]:
    """Render every frame of an animated mesh with one fixed camera.

    Args:
        points_per_frame: ``T`` arrays of ``(V, 3)`` world positions (metres).
        faces: ``(F, 3)`` int triangles (fixed topology).
        normals: Optional ``T`` arrays of ``(V, 3)`` vertex normals; computed when None.
        colors: Linear RGB: ``(3,)`` or ``(V, 3)`` per vertex; grey when None.
        size: Image ``(width, height)`` in pixels.
        camera: Defaults to :func:`frame_camera` fitted to the convex-hull vertices of every
            frame (:func:`framing_points`, Y up).
        supersample: Rays per pixel along each axis (see :class:`MeshRenderer`).
        device: Warp device; Warp's default when None.

    Returns:
        ``T`` images of shape ``(height, width, 3)``, uint8.
    """
    frames = [np.asarray(p, dtype=np.float64) for p in points_per_frame]
    if not frames:
        raise PreviewError("no frames to render")
    if normals is not None and len(normals) != len(frames):
        raise PreviewError(f"got {len(normals)} normal arrays for {len(frames)} frames")
    size = _checked_size(size)
    if camera is None:
        bounds, hull = framing_points(frames)
        camera = frame_camera(bounds, "Y", aspect=size[0] / size[1], points=hull)
    renderer = MeshRenderer(faces, frames[0].shape[0], camera=camera, size=size, colors=colors,
                            supersample=supersample, device=device)
    return [renderer.render(p, None if normals is None else normals[k])
            for k, p in enumerate(frames)]


# -- contact sheets and GIFs ----------------------------------------------------------------


def _font():
    from PIL import ImageFont

    return ImageFont.load_default(size=LABEL_FONT_SIZE)


def sheet_size(count: int, tile: tuple[int, int], columns: int | None = None) -> tuple[int, int]:
    """``(width, height)`` in pixels of a contact sheet of ``count`` tiles of size ``tile``."""
    columns = columns or max(1, math.ceil(math.sqrt(count)))
    rows = math.ceil(count / columns)
    width = columns * tile[0] + (columns + 1) * SHEET_PAD
    height = rows * (tile[1] + LABEL_HEIGHT) + (rows + 1) * SHEET_PAD
    return width, height


def contact_sheet(
    images: Sequence[np.ndarray], labels: Sequence[str], *, columns: int | None = None
) -> np.ndarray:
    """Lay images out in a grid, each with its label centred in a strip under it.

    Args:
        images: ``N`` images of one shape ``(H, W, 3)``, uint8.
        labels: ``N`` texts (e.g. ``"frame 12"``).
        columns: Tiles per row; ``ceil(sqrt(N))`` when None.

    Returns:
        ``(sheet_height, sheet_width, 3)`` uint8, sized by :func:`sheet_size`.
    """
    from PIL import Image, ImageDraw

    if not images:
        raise PreviewError("contact sheet needs at least one image")
    if len(labels) != len(images):
        raise PreviewError(f"got {len(labels)} labels for {len(images)} images")
    shape = np.asarray(images[0]).shape
    if len(shape) != 3 or shape[2] != 3 or any(np.asarray(i).shape != shape for i in images):
        raise PreviewError("contact sheet images must all have one (H, W, 3) shape")
    height, width = shape[:2]
    columns = columns or max(1, math.ceil(math.sqrt(len(images))))
    sheet = Image.new("RGB", sheet_size(len(images), (width, height), columns), SHEET_BACKGROUND)
    draw = ImageDraw.Draw(sheet)
    font = _font()
    for k, (image, label) in enumerate(zip(images, labels)):
        row, col = divmod(k, columns)
        x = SHEET_PAD + col * (width + SHEET_PAD)
        y = SHEET_PAD + row * (height + LABEL_HEIGHT + SHEET_PAD)
        sheet.paste(Image.fromarray(np.asarray(image, dtype=np.uint8)), (x, y))
        draw.rectangle([x, y + height, x + width - 1, y + height + LABEL_HEIGHT - 1],
                       fill=LABEL_BACKGROUND)
        draw.text((x + width / 2, y + height + LABEL_HEIGHT / 2), label, fill=(30, 30, 30),
                  font=font, anchor="mm")
    return np.asarray(sheet)


def _stamp(image: np.ndarray, label: str) -> np.ndarray:
    from PIL import Image, ImageDraw

    frame = Image.fromarray(image)
    ImageDraw.Draw(frame).text((6, image.shape[0] - 6), label, fill=(40, 40, 40), font=_font(),
                               anchor="ld")
    return np.asarray(frame)


def write_gif(images: Sequence[np.ndarray], path: str | os.PathLike, *, fps: float) -> None:
    """Write an animated, looping GIF (atomically); identical consecutive frames are merged.

    Args:
        images: Frames, ``(H, W, 3)`` uint8.
        path: Output ``.gif`` path.
        fps: Playback frames per second (the delay is rounded to whole centiseconds, at
            least 2: browsers slow faster GIFs down).
    """
    from PIL import Image

    frames = [Image.fromarray(np.asarray(i, np.uint8)).quantize(256, dither=Image.Dither.NONE)
              for i in images]
    duration = 10 * max(2, int(round(100.0 / fps)))  # GIF delays are whole centiseconds
    with atomic_write_path(path) as tmp:
        frames[0].save(tmp, format="GIF", save_all=True, append_images=frames[1:],
                       duration=duration, loop=0, disposal=1)


def _write_png(image: np.ndarray, path: str | os.PathLike) -> None:
    from PIL import Image

    with atomic_write_path(path) as tmp:
        Image.fromarray(image).save(tmp, format="PNG")


# -- USD files ------------------------------------------------------------------------------


def select_frames(
    start: float, end: float, *, frames: Sequence[float] | None = None, every: int | None = None,
    default_count: int = DEFAULT_SHEET_FRAMES, source: str = "file",
) -> list[float]:
    """Time codes to render from an animation spanning ``[start, end]``.

    Args:
        start: First time code.
        end: Last time code.
        frames: Explicit time codes (each inside the range).
        every: Every ``every``-th time code from ``start``.
        default_count: When neither is given: this many evenly spaced whole time codes,
            first and last included (all of them for a shorter animation).
        source: Name used in messages.

    Raises:
        PreviewError: Both options, an empty list, ``every < 1`` or a frame out of range.
    """
    if frames is not None and every is not None:
        raise PreviewError("give either frames or every, not both")
    if frames is not None:
        frames = [float(f) for f in frames]
        if not frames:
            raise PreviewError("the frame list is empty")
        for f in frames:
            if not (start - 1e-9 <= f <= end + 1e-9):
                raise PreviewError(
                    f"frame {_frame_text(f)} is outside the time range "
                    f"[{_frame_text(start)}, {_frame_text(end)}] of {source}"
                )
        return frames
    if every is not None:
        if int(every) != every or every < 1:
            raise PreviewError(f"every must be a whole number >= 1, got {every!r}")
        return [float(t) for t in np.arange(start, end + 1e-9, int(every))]
    whole = np.arange(math.ceil(start), math.floor(end) + 1, dtype=np.float64)
    if whole.size == 0:
        return [float(start)]
    if whole.size <= default_count:
        return whole.tolist()
    picks = np.unique(np.rint(np.linspace(0, whole.size - 1, default_count)).astype(int))
    return whole[picks].tolist()


def _frame_text(t: float) -> str:
    return str(int(t)) if float(t).is_integer() else f"{t:g}"


@dataclass
class _PrimSource:
    prim: object
    topology: object
    normal_mode: str  # "authored" or "computed"
    normal_index: np.ndarray  # (F, 3) into this prim's normals
    normal_count: int  # normals this prim contributes per frame
    skinned: bool  # posed by UsdSkel (its points attribute is the rest pose)


def preview_usd(
    path: str | os.PathLike,
    out_path: str | os.PathLike,
    *,
    frames: Sequence[float] | None = None,
    every: int | None = None,
    size: tuple[int, int] = DEFAULT_PREVIEW_SIZE,
    supersample: int = 2,
    device: wp.context.Device | str | None = None,
) -> Path:
    """Render frames of a USD file into a contact sheet (``.png``) or an animated GIF (``.gif``).

    All visible mesh prims of purpose ``default``/``render`` are drawn with their world
    transforms, authored normals (computed from the points when absent) and ``displayColor``
    (read at the first frame); UsdSkel-skinned meshes are posed by OpenUSD's skinning (point
    caches and UsdSkel rigs both preview as they play). The camera is fitted to the world
    points of all prims at every whole time code in range (their convex hulls), so nothing
    leaves the picture and the mesh fills it.

    Args:
        path: A ``.usd``, ``.usda`` or ``.usdc`` file (e.g. a baked point cache).
        out_path: ``.png`` (contact sheet, frame number under each tile) or ``.gif``.
        frames: Time codes to render; default 9 evenly spaced (PNG), or every frame (GIF;
            every n-th for more than 100 frames).
        every: Render every ``every``-th time code instead.
        size: Tile (PNG) or frame (GIF) ``(width, height)`` in pixels.
        supersample: Rays per pixel along each axis (2: 4 rays, smooth edges).
        device: Warp device; Warp's default when None.

    Returns:
        ``out_path`` as a Path, written atomically (an existing file is replaced only on success).

    Raises:
        WarpskinError: Missing or unreadable file, no mesh, frame out of range, bad size or
            output format, missing output folder.
    """
    from .usd import read as usd

    path, out_path = Path(path), Path(out_path)
    kind = out_path.suffix.lower()
    if kind not in (".png", ".gif"):
        raise PreviewError(f"{out_path}: output must end in .png (contact sheet) or .gif, "
                           f"got {out_path.suffix or '(no extension)'!r}")
    size = _checked_size(size)
    out_folder = out_path.parent if str(out_path.parent) else Path(".")
    if not out_folder.is_dir():
        raise OutputError(f"{out_path}: output folder {out_folder} does not exist")

    stage = usd.open_stage(path)
    start, end, fps = usd.stage_time_range(stage, None)
    prims = usd.find_mesh_prims(stage, start)
    if not prims:
        raise usd.UsdReadError(f"{path}: no visible mesh prim to preview")
    start, end, fps = usd.stage_time_range(stage, prims)
    if kind == ".gif" and frames is None and every is None:  # evenly timed: every n-th frame
        every = max(1, math.ceil((math.floor(end) - math.ceil(start) + 1) / DEFAULT_GIF_FRAMES))
    times = select_frames(start, end, frames=frames, every=every,
                          default_count=DEFAULT_SHEET_FRAMES, source=str(path))

    skinning = usd.SkinnedMeshes(stage)
    sources: list[_PrimSource] = []
    for prim in prims:
        topology = usd.read_mesh_topology(prim, times[0])
        skinned = skinning.is_skinned(prim)
        normals = None if skinned else usd.read_normals(prim, times[0])
        mode, index = "computed", topology.corner_vertices
        if normals is not None:
            try:
                index, mode = usd.corner_indices(topology, normals), "authored"
            except usd.UsdReadError:
                mode = "computed"
        count = topology.point_count if mode == "computed" else int(index.max()) + 1
        sources.append(_PrimSource(prim, topology, mode, index, count, skinned))

    faces, normal_index, colors, color_index = _merge_static(sources, times[0])
    bounds, hull = _animation_framing(sources, skinning, start, end, times)
    camera = frame_camera(bounds, usd.stage_up_axis(stage), aspect=size[0] / size[1],
                          points=hull)
    vertex_count = sum(s.topology.point_count for s in sources)
    renderer = MeshRenderer(faces, vertex_count, camera=camera, size=size, colors=colors,
                            color_corner_index=color_index, normal_corner_index=normal_index,
                            supersample=supersample, device=device)
    cache = usd.make_xform_cache()
    images = []
    for t in times:
        cache.SetTime(t)
        points, normals = _frame_geometry(sources, skinning, cache, t)
        images.append(renderer.render(points, normals))

    labels = [f"frame {_frame_text(t)}" for t in times]
    if kind == ".png":
        _write_png(contact_sheet(images, labels), out_path)
    else:
        step = (times[1] - times[0]) if len(times) > 1 else 1.0
        write_gif([_stamp(i, s) for i, s in zip(images, labels)], out_path,
                  fps=fps / max(step, 1e-9))
    return out_path


def _merge_static(sources, time):
    """Faces, normal/colour corner indices and colours of all prims, as one mesh."""
    from .usd import read as usd

    faces, normal_index, color_values, color_index = [], [], [], []
    point_offset = normal_offset = color_offset = 0
    any_color = False
    for s in sources:
        topo = s.topology
        faces.append(topo.corner_vertices + point_offset)
        normal_index.append(s.normal_index + normal_offset)
        point_offset += topo.point_count
        normal_offset += s.normal_count
        color = usd.read_display_color(s.prim, time)
        index = None
        if color is not None:
            try:
                index = usd.corner_indices(topo, color)
            except usd.UsdReadError:
                index = None
        if index is None:
            values = np.asarray([DEFAULT_COLOR], dtype=np.float64)
            index = np.zeros_like(topo.corner_vertices)
        else:
            values, any_color = color.values, True
        color_values.append(values)
        color_index.append(index + color_offset)
        color_offset += values.shape[0]
    colors = np.concatenate(color_values) if any_color else None
    return (np.concatenate(faces), np.concatenate(normal_index), colors,
            np.concatenate(color_index) if any_color else None)


def _animation_framing(sources, skinning, start, end, times):
    """:func:`framing_points` of the world points at every whole time code in range and ``times``.

    Every frame counts (not only the rendered ones), so the camera does not depend on the frame
    selection; the point count is checked only on rendered frames (:func:`_frame_geometry`).
    """
    from .usd import read as usd

    codes = sorted(set(np.arange(math.ceil(start), math.floor(end) + 1).tolist()) | set(times))
    cache = usd.make_xform_cache()
    frames = []
    for t in codes:
        cache.SetTime(t)
        frames.append(np.concatenate([_world_points(s, skinning, cache, t)[0] for s in sources]))
    return framing_points(frames)


def _world_points(source, skinning, cache, t):
    """World points of one prim at time ``t`` and its local-to-world matrix (None if skinned)."""
    from .usd import read as usd

    if source.skinned:
        world, matrix = skinning.world_points(source.prim, cache, t), None
    else:
        local = usd.read_points(source.prim, t)
        matrix = usd.read_world_transform(cache, source.prim)
        world = local @ matrix[:3, :3].T + matrix[:3, 3]
    return world, matrix


def _frame_geometry(sources, skinning, cache, t):
    """World points and normals of all prims at time ``t``, concatenated."""
    from .usd import read as usd

    points, normals = [], []
    for s in sources:
        world, matrix = _world_points(s, skinning, cache, t)
        if world.shape[0] != s.topology.point_count:
            raise usd.UsdReadError(
                f"{s.topology.path}: {world.shape[0]} points at frame {_frame_text(t)}, "
                f"{s.topology.point_count} at the first frame (topology must not change)"
            )
        points.append(world)
        if s.normal_mode == "authored":
            data = usd.read_normals(s.prim, t)
            needed = s.normal_count
            if data is None or data.values.shape[0] < needed:
                raise usd.UsdReadError(
                    f"{s.topology.path}: normals missing or too few at frame {_frame_text(t)}"
                )
            linear = matrix[:3, :3]
            invertible = abs(np.linalg.det(linear)) > 1e-300
            normal_matrix = np.linalg.inv(linear).T if invertible else linear
            normals.append(data.values[:needed] @ normal_matrix.T)
        else:
            normals.append(_host_vertex_normals(world, s.topology.corner_vertices))
    return np.concatenate(points), np.concatenate(normals)
