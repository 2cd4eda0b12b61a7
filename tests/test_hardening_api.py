"""Issue 15, item 7: API argument hygiene (WarpskinError subclasses at the call that got them)."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from warpskin.deform.surface import Smooth, Wave
from warpskin.errors import MeshError, ParamError, SceneError, SkeletonError, WarpskinError
from warpskin.mesh import Mesh
from warpskin.scene import Scene
from warpskin.skeleton import Skeleton
from warpskin.smoothing import LaplacianSmoother, SmoothingError, smooth_points
from warpskin.timeline import Timeline
from warpskin.weights import bone_segments, compute_skin_weights


@pytest.fixture
def ball():
    ico = trimesh.creation.icosphere(1)
    return Mesh(ico.vertices, ico.faces, name="ball")


@pytest.mark.parametrize("args", [(4.5,), ("4",), (4, "24"), (4, float("inf")),
                                  (4, float("nan")), (True,), (0,), (4, 0), (4, -24.0),
                                  (None,), (4, None)])
def test_timeline_rejects(args):
    with pytest.raises(ParamError):
        Timeline(*args)


def test_timeline_accepts_numbers():
    assert Timeline(np.int64(4), np.float32(24)).frame_count == 4
    assert Timeline(4, 30).fps == 30.0 and isinstance(Timeline(4, 30).fps, float)
    assert Timeline(4.0).frame_count == 4 and isinstance(Timeline(4.0).frame_count, int)


def test_iterations_must_be_whole(ball):
    for bad in (2.5, "3", None, True):
        with pytest.raises(SmoothingError, match="iterations"):
            Smooth(0.5, iterations=bad)
        with pytest.raises(SmoothingError, match="iterations"):
            smooth_points(ball, iterations=bad, device="cpu")
    smoother = LaplacianSmoother(ball, device="cpu")
    points = ball.to_device("cpu").points
    with pytest.raises(SmoothingError, match="iterations"):
        smoother.smooth(points, smoother._buffers[0], lam=0.5, iterations=2.5)


def _two_joints():
    rest = np.tile(np.eye(4), (2, 1, 1))
    rest[1, 1, 3] = 1.0
    return Skeleton(["root", "tip"], [-1, 0], rest)


def test_influences_and_leaf_length(ball):
    skeleton = _two_joints()
    for bad in (3.7, "2", True):
        with pytest.raises(SkeletonError, match="influences"):
            compute_skin_weights(ball, skeleton, influences=bad, device="cpu")
    for bad in (-1, float("nan"), [0.1, -0.1]):
        with pytest.raises(SkeletonError, match="leaf_length"):
            bone_segments(skeleton, leaf_length=bad)
        with pytest.raises(SkeletonError, match="leaf_length"):
            compute_skin_weights(ball, skeleton, leaf_length=bad, device="cpu")


def test_scene_add_checks_its_arguments(ball):
    scene = Scene("s")
    with pytest.raises(SceneError, match=r"Mesh\.load\('hand\.off'\)"):
        scene.add("hand.off")
    with pytest.raises(SceneError, match="a list of deformers"):
        scene.add(ball, deformers=Wave())
    with pytest.raises(SceneError, match="a list of deformers"):
        scene.add(ball, deformers="wave")
    with pytest.raises(SceneError, match="timeline"):
        Scene("s", timeline=48)


@pytest.mark.parametrize("device", ["cuda:7", "gpu", "tpu:0"])
def test_unknown_device(ball, device):
    scene = Scene("s")
    scene.add(ball, deformers=[Wave()])
    with pytest.raises(WarpskinError, match=rf"no Warp device '{device}'.*available: cpu"):
        scene.finalize(device)
    with pytest.raises(WarpskinError, match="no Warp device"):
        ball.to_device(device)
    with pytest.raises(WarpskinError, match="no Warp device"):
        smooth_points(ball, device=device)


def test_coordinates_overflowing_float32_are_rejected():
    with pytest.raises(MeshError, match=r"vertex 1 .*float32"):
        Mesh([[0, 0, 0], [1e39, 0, 0], [0, 1, 0]], [[0, 1, 2]])
    Mesh([[0, 0, 0], [1e30, 0, 0], [0, 1, 0]], [[0, 1, 2]])  # large but representable


def test_unknown_device_in_normals_curvature_and_weights(ball):
    from warpskin.curvature import compute_curvature
    from warpskin.normals import compute_vertex_normals

    with pytest.raises(WarpskinError, match="no Warp device 'gpu'"):
        compute_vertex_normals(ball, device="gpu")
    with pytest.raises(WarpskinError, match="no Warp device 'gpu'"):
        compute_curvature(ball, device="gpu")
    with pytest.raises(WarpskinError, match="no Warp device 'cuda:7'"):
        compute_skin_weights(ball, _two_joints(), device="cuda:7")
