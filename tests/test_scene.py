"""Scene / Model / State / Evaluator: results against numpy references, no per-frame allocation."""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp
from conftest import PROJECT_DATA, count_allocations
from scipy.spatial.transform import Rotation

from warpskin import Mesh
from warpskin.deform.rigid import Rotate
from warpskin.errors import SceneError
from warpskin.launch import single_threaded
from warpskin.scene import Evaluator, Scene, SceneObject, prim_name
from warpskin.timeline import Timeline


def area_normals_reference(points: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted vertex normals in float64: normalized sum of the faces' cross products."""
    p = points.astype(np.float64)
    cross = np.cross(p[faces[:, 1]] - p[faces[:, 0]], p[faces[:, 2]] - p[faces[:, 0]])
    normals = np.zeros_like(p)
    for corner in range(3):
        np.add.at(normals, faces[:, corner], cross)
    return normals / np.linalg.norm(normals, axis=1, keepdims=True)


class Spin(Rotate):
    """Rotation by 2πt about +z that records the normalized times it is applied at."""

    def __init__(self):
        super().__init__(lambda t: 2 * np.pi * t, (0.0, 0.0, 1.0), name="spin")
        self.seen: list[float] = []

    def apply(self, points_in, points_out, time):
        self.seen.append(time.t)
        super().apply(points_in, points_out, time)


@pytest.fixture
def sphere() -> Mesh:
    return Mesh.load(PROJECT_DATA / "sphere.off")


def rotate_reference(points: np.ndarray, t: float) -> np.ndarray:
    """Points rotated by 2πt about +z (scipy, independent of warpskin.transforms)."""
    return points @ Rotation.from_rotvec([0.0, 0.0, 2 * np.pi * t]).as_matrix().T


def tip_skin_matrices(angle: float) -> np.ndarray:
    """(2, 4, 4) skinning matrices of the root (0, −0.5, 0) → tip (0, 0, 0) chain below.

    The root is not animated (identity); the tip rotates by ``angle`` about +x through its own
    rest position, the origin, so its skinning matrix is that rotation.
    """
    skin = np.tile(np.eye(4), (2, 1, 1))
    skin[1, :3, :3] = Rotation.from_rotvec([angle, 0.0, 0.0]).as_matrix()
    return skin


def test_step_matches_reference_points_and_normals(device, sphere):
    scene = Scene("s", timeline=Timeline(5, 24.0))
    spin = Spin()
    scene.add(sphere, deformers=[spin])
    model = scene.finalize(device)
    state = model.state()
    evaluator = Evaluator(model)
    for time in scene.timeline:
        evaluator.step(state, time)
        expected = rotate_reference(sphere.points, time.t)
        points = state.objects[0].points.numpy()
        np.testing.assert_allclose(points, expected, atol=1e-5)
        normals = state.objects[0].normals.numpy()
        reference = area_normals_reference(expected, sphere.faces)
        np.testing.assert_allclose(normals, reference, atol=1e-5)
    assert spin.seen == pytest.approx([0.0, 0.25, 0.5, 0.75, 1.0])
    assert state.time.frame == 4


def test_empty_stack_copies_rest_points(device, sphere):
    scene = Scene("rest", timeline=Timeline(2))
    scene.add(sphere)
    model = scene.finalize(device)
    state = model.state()
    Evaluator(model).step(state, scene.timeline.at(1))
    np.testing.assert_array_equal(state.objects[0].points.numpy(), sphere.points.astype(np.float32))


def test_finalize_uploads_static_data_once(device, sphere):
    scene = Scene("once", timeline=Timeline(3))
    scene.add(sphere, deformers=[Spin()])
    model = scene.finalize(device)
    assert model.objects[0].device_mesh is sphere.to_device(device)
    state = model.state()
    evaluator = Evaluator(model)
    before = model.objects[0].device_mesh.points.ptr
    for _ in evaluator.frames(state):
        pass
    assert model.objects[0].device_mesh.points.ptr == before


def test_step_allocates_nothing_and_replays_under_cpu_capture(sphere, monkeypatch):
    scene = Scene("capture", timeline=Timeline(9, 24.0))
    scene.add(sphere, deformers=[Spin()])
    model = scene.finalize("cpu")
    state = model.state()
    evaluator = Evaluator(model)
    evaluator.step(state, scene.timeline.at(0))  # loads the kernels before the capture
    allocations = count_allocations(monkeypatch)
    with single_threaded(), wp.ScopedCapture(device="cpu") as capture:
        evaluator.step(state, scene.timeline.at(6))
    assert allocations == []
    monkeypatch.undo()
    expected = rotate_reference(sphere.points, 0.75)
    evaluator.step(state, scene.timeline.at(1))
    assert not np.allclose(state.objects[0].points.numpy(), expected, atol=1e-3)
    wp.capture_launch(capture.graph)
    np.testing.assert_allclose(state.objects[0].points.numpy(), expected, atol=1e-5)
    np.testing.assert_allclose(
        state.objects[0].normals.numpy(), area_normals_reference(expected, sphere.faces), atol=1e-5
    )


def test_several_objects_keep_their_own_buffers(device, sphere):
    other = Mesh.load(PROJECT_DATA / "cube_quad.off")
    scene = Scene("two", timeline=Timeline(3))
    scene.add(sphere, deformers=[Spin()], name="a")
    scene.add(other, name="b", transform=np.diag([1.0, 1.0, 1.0, 1.0]))
    model = scene.finalize(device)
    state = model.state()
    Evaluator(model).step(state, scene.timeline.at(2))
    expected = rotate_reference(sphere.points, 1.0)
    np.testing.assert_allclose(state.objects[0].points.numpy(), expected, atol=1e-5)
    np.testing.assert_array_equal(state.objects[1].points.numpy(), other.points.astype(np.float32))
    assert scene.vertex_count == sphere.vertex_count + other.vertex_count


def test_scene_errors(sphere):
    scene = Scene("bad")
    with pytest.raises(SceneError, match="no object"):
        scene.finalize("cpu")
    scene.add(sphere, name="pig")
    with pytest.raises(SceneError, match="two objects are named 'pig'"):
        scene.add(sphere, name="pig")
    with pytest.raises(SceneError, match="deformer 0 is a str"):
        SceneObject("x", sphere, deformers=["rotate"])
    with pytest.raises(SceneError, match="transform"):
        SceneObject("x", sphere, transform=np.eye(3))
    with pytest.raises(SceneError, match="display_color"):
        SceneObject("x", sphere, display_color=np.zeros((3, 3)))
    with pytest.raises(SceneError, match="up axis"):
        Scene("s", up_axis="X")
    with pytest.raises(SceneError, match="meters per unit"):
        Scene("s", meters_per_unit=0.0)


def test_prim_name():
    assert prim_name("pig head") == "pig_head"
    assert prim_name("3torus") == "_3torus"
    assert prim_name("a/b.c") == "a_b_c"


def lbs_reference(points: np.ndarray, weights, skin: np.ndarray) -> np.ndarray:
    """Σ_k w_k M_k [p, 1] in float64, over the (V, K) influences."""
    homogeneous = np.column_stack([points, np.ones(len(points))])
    out = np.zeros((len(points), 3))
    for k in range(weights.influence_count):
        m = skin[weights.joint_indices[:, k]]  # (V, 4, 4)
        out += weights.joint_weights[:, k, None] * np.einsum("vij,vj->vi", m, homogeneous)[:, :3]
    return out


def test_skinning_runs_before_the_stack(device, sphere):
    from warpskin.animation import JointTrack, SkeletonAnimation, axis_angle_rotation
    from warpskin.deform.skin import Skinning
    from warpskin.skeleton import Skeleton

    skeleton = Skeleton.from_positions(["root", "tip"], [None, "root"], [(0, -0.5, 0), (0, 0.0, 0)])
    animation = SkeletonAnimation(skeleton, {
        "tip": JointTrack(rotation=axis_angle_rotation((1, 0, 0), lambda t: 0.8 * t))})
    skinning = Skinning(skeleton, animation, weight_options={"leaf_length": 0.5})
    scene = Scene("skinned", timeline=Timeline(3))
    scene.add(sphere, skinning=skinning, deformers=[Spin()])
    model = scene.finalize(device)
    state = model.state()
    assert state.objects[0].skinned is not None
    evaluator = Evaluator(model)
    for time in scene.timeline:
        evaluator.step(state, time)
        skinned = lbs_reference(sphere.points, skinning.weights, tip_skin_matrices(0.8 * time.t))
        np.testing.assert_allclose(state.objects[0].skinned.numpy(), skinned, atol=1e-5)
        np.testing.assert_allclose(state.objects[0].points.numpy(),
                                   rotate_reference(skinned, time.t), atol=1e-5)

    only_skin = Scene("skin_only", timeline=Timeline(3))
    only_skin.add(sphere.copy(), skinning=Skinning(skeleton, animation,
                                                   weights=skinning.weights))
    model = only_skin.finalize(device)
    state = model.state()
    assert state.objects[0].skinned is None and only_skin.objects[0].skin_only
    Evaluator(model).step(state, only_skin.timeline.at(2))
    expected = lbs_reference(sphere.points, skinning.weights, tip_skin_matrices(0.8))
    np.testing.assert_allclose(state.objects[0].points.numpy(), expected, atol=1e-5)


def test_model_helpers_include_the_skinning_joints_then_the_stack(sphere):
    from warpskin.animation import JointTrack, SkeletonAnimation, axis_angle_rotation
    from warpskin.deform.influence import InfluenceSphere
    from warpskin.deform.skin import Skinning
    from warpskin.skeleton import Skeleton

    skeleton = Skeleton.from_positions(["root", "tip"], [None, "root"], [(0, -0.5, 0), (0, 0.5, 0)])
    animation = SkeletonAnimation(skeleton, {
        "root": JointTrack(rotation=axis_angle_rotation((0, 0, 1), lambda t: 0.5 * np.pi * t))})
    skinning = Skinning(skeleton, animation, weight_options={"leaf_length": 0.5},
                        joint_helper_radius=0.05)
    scene = Scene("helpers", timeline=Timeline(3))
    scene.add(sphere, skinning=skinning,
              deformers=[InfluenceSphere((0.1, 0.2, 0.3), 0.4, 0.5, name="bump")])
    model = scene.finalize("cpu")
    helpers = model.helpers(scene.timeline.at(2))
    assert [(obj.object.name, h.name) for obj, h in helpers] == [
        (model.objects[0].object.name, name) for name in ("joint_root", "joint_tip", "bump")]
    # t = 1: the root turns the tip by 90° about +z through the root (0, −0.5, 0).
    np.testing.assert_allclose(helpers[0][1].center, (0, -0.5, 0), atol=1e-12)
    np.testing.assert_allclose(helpers[1][1].center, (-1.0, -0.5, 0), atol=1e-9)
    np.testing.assert_allclose(helpers[2][1].center, (0.1, 0.2, 0.3))
    assert [h.radius for _, h in helpers] == pytest.approx([0.05, 0.05, 0.4])
    assert model.objects[0].helpers(scene.timeline.at(2))[2].name == "bump"


def test_a_deformer_belongs_to_one_object(sphere):
    spin = Spin()
    scene = Scene("shared")
    scene.add(sphere, deformers=[spin], name="a")
    scene.add(sphere.copy(), deformers=[spin], name="b")
    with pytest.raises(SceneError, match="used by objects 'a' and 'b'"):
        scene.finalize("cpu")
