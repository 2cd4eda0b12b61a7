"""The UsdSkel rig of skinned objects: SkelRoot → Skeleton + SkelAnimation + bound Mesh(es).

One rig per skeleton: the objects skinned by the same ``Skeleton`` with the same animation and
placement (a character's meshes) share one ``SkelRoot``, one ``skeleton`` and one
``animation``, each object's mesh bound to it under its own name (one object alone: ``mesh``).

What is written (all under the ``SkelRoot``, which carries the objects' placement):

* ``skeleton`` (``UsdSkel.Skeleton``): ``joints`` (paths such as ``hip/spine/neck``, parents
  before children), ``jointNames``, ``bindTransforms`` (world rest ``bind_world``) and
  ``restTransforms`` (local rest), with ``skel:animationSource`` → ``animation``;
* ``animation`` (``UsdSkel.Animation``): ``translations``, ``rotations`` and ``scales`` of every
  joint time-sampled at every frame (a missing ``scales`` makes UsdSkel fall back to the rest
  pose, so all three are always written). ``scales`` is ``half3[]`` in the schema, while
  warpskin samples (and a point cache stores) every scale exact. A constant uniform scale
  (constant to float32 jitter; ``1.4547``, its reciprocal, with or without mirrored axes:
  :meth:`~warpskin.animation.SkeletonAnimation.fixed_scales`) is *folded*
  (:func:`scale_folds`): joint ``j`` gets a uniform factor ``E_j``
  (its scale over the float16 written, times its parent's factor), the skeleton is written
  with world transforms ``W_j · E_j⁻¹``: translations ``E_parent · t``, scales
  ``E_parent · s / E_j`` (exactly the float16 value), rest ``E_parent · L_j · E_j⁻¹`` and
  bind ``B_j · E_j⁻¹``. The skinning matrices ``W_j · E_j⁻¹ · (B_j · E_j⁻¹)⁻¹ = W_j · B_j⁻¹``
  are unchanged, so USD plays the source's own skinning to float precision (LBS and DQS).
  Any other scale (animated, non-uniform) is stored rounded through float16; the writer
  measures, at every frame where that rounding changes a value, how far it moves the rig's
  skinned points from the exact ones (:attr:`SkelRigWriter.scale_deviation`; the bake reports
  it, advising ``--format both`` to keep the exact points beside the rig);
* ``mesh``, or one mesh per object named after it (``UsdGeom.Mesh`` +
  ``UsdSkel.BindingAPI``): rest points and normals without time
  samples, ``primvars:skel:jointIndices`` / ``jointWeights`` (vertex interpolation, elementSize
  K, weights normalized), ``primvars:skel:geomBindTransform`` (identity: the mesh is in the
  skeleton's space), ``skel:skinningMethod`` ``classicLinear`` (LBS) or ``dualQuaternion``
  (DQS), and ``skel:skeleton`` → ``skeleton``;
* blend shapes (glTF morph targets, :class:`~warpskin.blendshapes.BlendShape`): one
  ``UsdSkel.BlendShape`` child of the mesh per shape (``offsets``, ``pointIndices``,
  ``normalOffsets`` when the shape has them), listed in the mesh's ``skel:blendShapes`` /
  ``skel:blendShapeTargets``; the ``animation`` gets ``blendShapes`` (the same tokens: the
  shape's name, prefixed ``<mesh>_`` when several meshes of the rig have shapes) and
  ``blendShapeWeights`` at every frame, so UsdSkel applies them before skinning as warpskin
  does.

USD's own skinning of this rig (``UsdSkel.BakeSkinning``, ``UsdSkelSkinningQuery``) reproduces
warpskin's skinned points; ``tests/test_usd_skel.py`` checks it at every frame.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from pxr import Gf, Sdf, Usd, UsdGeom, UsdSkel, Vt

from ..animation import _trs_matrices, half_scales
from ..errors import SceneError
from ..scene import SceneObject
from ..timeline import FrameTime
from ..transforms import quat_sign_continuous
from .helpers import BoneCurvesWriter, bone_curve_points
from .stage import define_mesh, gf_matrix_array, set_transform, vec3f_array

__all__ = ["SCALE_DEVIATION_NOTED", "SKINNING_METHOD_TOKENS", "JointSampler", "RigSampler",
           "SkelAnimationWriter", "SkelRigWriter", "folded_skeleton", "rig_parts", "scale_folds",
           "skinned_point_deviation"]

#: warpskin skinning method → UsdSkel ``skel:skinningMethod`` token.
SKINNING_METHOD_TOKENS = {"lbs": "classicLinear", "dqs": "dualQuaternion"}


def rig_parts(skinning: Any) -> tuple[Any, Any, Any, str]:
    """``(skeleton, animation, weights, method)`` of a skinning deformer.

    The deformer (``warpskin.deform.skin.Skinning``) exposes a ``skeleton``
    (:class:`~warpskin.skeleton.Skeleton`), an ``animation``
    (:class:`~warpskin.animation.SkeletonAnimation`), ``weights``
    (:class:`~warpskin.weights.SkinWeights`) and ``method`` (``"lbs"`` or ``"dqs"``).

    Raises:
        SceneError: If one of them is missing.
    """
    parts = []
    for attribute in ("skeleton", "animation", "weights", "method"):
        value = getattr(skinning, attribute, None)
        if value is None:
            raise SceneError(
                f"skinning deformer {type(skinning).__name__} has no {attribute!r}; "
                "cannot export a UsdSkel rig"
            )
        parts.append(value)
    return tuple(parts)  # type: ignore[return-value]


def scale_folds(skeleton: Any, animation: Any) -> np.ndarray:
    """Per-joint uniform factors ``E`` that fold exact scales out of the ``half3`` scales.

    ``E_j = E_parent · |s_j| / |h_j|`` for a joint whose scale ``s_j`` is fixed (constant,
    uniform magnitude: :meth:`~warpskin.animation.SkeletonAnimation.fixed_scales`) and not a
    float16 value, where ``h_j`` is its float16 rounding (or ``±1`` where float16 overflows or
    underflows); ``E_j = E_parent`` otherwise (roots: 1). See the module docstring.

    Returns:
        ``(J,)`` float64 factors, all 1 when nothing needs folding.
    """
    fixed = animation.fixed_scales()
    parents = np.asarray(skeleton.parents)
    folds = np.ones(len(parents))
    for j, p in enumerate(parents):
        inherited = folds[p] if p >= 0 else 1.0
        folds[j] = inherited
        s = fixed[j]
        if not np.isfinite(s).all():
            continue
        h = half_scales(s)
        if np.array_equal(h, s):
            continue
        if not (np.isfinite(h).all() and (h != 0).all()):
            h = np.sign(s)
        folds[j] = inherited * abs(s[0]) / abs(h[0])
    return folds


def folded_skeleton(skeleton: Any, folds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(bind (J, 4, 4), rest (J, 4, 4))`` to write for ``folds`` (:func:`scale_folds`).

    ``bind_j · E_j⁻¹`` and ``E_parent · rest_j · E_j⁻¹`` (uniform ``E`` on the 3×3 block).
    """
    folds = np.asarray(folds, dtype=np.float64)
    parents = np.asarray(skeleton.parents)
    inherited = np.where(parents >= 0, folds[np.maximum(parents, 0)], 1.0)
    bind = np.array(skeleton.bind_world, dtype=np.float64)
    bind[:, :3, :3] /= folds[:, None, None]
    rest = np.array(skeleton.rest_local, dtype=np.float64)
    rest[:, :3, :3] *= (inherited / folds)[:, None, None]
    rest[:, :3, 3] *= inherited[:, None]
    return bind, rest


class JointSampler:
    """The joint values a rig stores per frame, sampled off the stage (any thread, any layer).

    Translations ``E_parent · t`` and scales ``E_parent · s / E_j`` of the exact constant
    scales folded out (module docstring), rotations with signs continuous from the previous
    :meth:`sample` (so a take written as several layers, value-clip chunks, has the signs of
    one file).

    Args:
        skeleton: The skeleton.
        animation: Its animation.
    """

    def __init__(self, skeleton: Any, animation: Any):
        self.skeleton = skeleton
        self.animation = animation
        self.folds = scale_folds(skeleton, animation)
        self._folded = bool((self.folds != 1.0).any())
        parents = np.asarray(skeleton.parents)
        self._inherited = np.where(parents >= 0, self.folds[np.maximum(parents, 0)], 1.0)
        self._previous_rotations: np.ndarray | None = None
        self._played_inverse_bind: np.ndarray | None = None

    def played_skinning(self, stored: tuple[np.ndarray, ...],
                        scales: np.ndarray) -> np.ndarray | None:
        """``(J, 4, 4)`` skinning matrices USD plays from ``stored``, or None.

        None where the ``half3`` scales of ``stored`` equal the folded exact ``scales`` (USD
        then plays the exact skinning to float precision).
        """
        played_scales = stored[2].astype(np.float64)
        if np.array_equal(played_scales, scales):
            return None
        if self._played_inverse_bind is None:
            self._played_inverse_bind = np.linalg.inv(folded_skeleton(self.skeleton,
                                                                      self.folds)[0])
        local = np.empty((len(played_scales), 4, 4))
        _trs_matrices(stored[0].astype(np.float64), stored[1].astype(np.float64), played_scales,
                      local)
        return self.skeleton.world_transforms(local) @ self._played_inverse_bind

    def sample(self, time: FrameTime) -> tuple[tuple[np.ndarray, ...], tuple[np.ndarray, ...]]:
        """``(raw, stored)`` joint values at ``time``.

        Returns:
            ``raw``: the sampled ``(translations, rotations, scales)``
            (:meth:`~warpskin.animation.SkeletonAnimation.sample_trs`, before folding);
            ``stored``: ``(translations (J, 3) float32, rotations (J, 4) float32 (x, y, z, w),
            scales (J, 3) float16)`` as the ``SkelAnimation`` holds them.
        """
        raw = translations, rotations, scales = self.animation.sample_trs(time)
        rotations = self._continue_signs(rotations[None])[0]
        scales, stored = self._store(translations, rotations, scales)
        self.folded_scales = scales
        return raw, stored

    def sample_many(self, times: Sequence[FrameTime]
                    ) -> tuple[tuple[np.ndarray, ...], tuple[np.ndarray, ...]]:
        """:meth:`sample` at each of ``times`` at once: ``(raw, stored)`` stacked ``(F, J, ·)``.

        The values and signs :meth:`sample` gives frame by frame, bit for bit (signs continuous
        from the previous sample of either method), for a fraction of the cost on long takes
        (:meth:`~warpskin.animation.SkeletonAnimation.sample_trs_many`).
        """
        raw = translations, rotations, scales = self.animation.sample_trs_many(times)
        if len(times) == 0:
            return raw, raw
        rotations = self._continue_signs(rotations)
        scales, stored = self._store(translations, rotations, scales)
        self.folded_scales = scales[-1]
        return raw, stored

    def _continue_signs(self, rotations: np.ndarray) -> np.ndarray:
        """``(F, J, 4)`` rotations with signs continuous from the previous sample's."""
        if self._previous_rotations is not None:
            rotations = np.concatenate([self._previous_rotations[None], rotations])
            rotations = quat_sign_continuous(rotations)[1:]
        else:
            rotations = quat_sign_continuous(rotations)
        self._previous_rotations = rotations[-1]
        return rotations

    def _store(self, translations: np.ndarray, rotations: np.ndarray,
               scales: np.ndarray) -> tuple[np.ndarray, tuple[np.ndarray, ...]]:
        """``(folded scales, stored values)`` of sampled ``(..., J, ·)`` joint values.

        Folded: ``E_parent · t`` and ``E_parent · s / E_j`` (module docstring); stored: the
        float32 translations and rotations and float16 scales the ``SkelAnimation`` holds.
        """
        if self._folded:
            translations = translations * self._inherited[:, None]
            scales = scales * (self._inherited / self.folds)[:, None]
        return scales, (np.ascontiguousarray(translations, np.float32),
                        np.ascontiguousarray(rotations, np.float32),
                        np.ascontiguousarray(scales, np.float16))


class SkelAnimationWriter:
    """The ``skeleton`` and ``animation`` prims of a rig under ``path``, and their time samples.

    Shared by :class:`SkelRigWriter` and :mod:`warpskin.usd.skel_only` (no mesh): ``joints``,
    ``jointNames``, bind and rest transforms with exact constant scales folded (module
    docstring), the ``skel:animationSource``, and per frame the folded translations, sign-
    continuous rotations and ``half3`` scales (:meth:`write_sample` of what
    :attr:`sampler`, a :class:`JointSampler`, gives).

    Args:
        stage: The stage.
        path: The rig's prim path (``skeleton`` and ``animation`` are made under it).
        skeleton: The skeleton.
        animation: Its animation.
        constant_scales_once: Scales that no track animates are authored once, as the
            attribute's default value, instead of a time sample per frame (one layer only:
            value-clip chunks ignore default values).
    """

    def __init__(self, stage: Usd.Stage, path: Sdf.Path, skeleton: Any, animation: Any, *,
                 constant_scales_once: bool = False):
        self.animation = animation
        self.sampler = JointSampler(skeleton, animation)
        # scales no track animates are the same every frame: one default value instead of a
        # sample per frame (not in value-clip chunks, whose default values USD ignores)
        self._scales_once = constant_scales_once and animation.scales_are_constant()
        self._scales_written = False
        joints = Vt.TokenArray(list(skeleton.joint_paths))
        skel = UsdSkel.Skeleton.Define(stage, path.AppendChild("skeleton"))
        skel.CreateJointsAttr(joints)
        skel.CreateJointNamesAttr(Vt.TokenArray(list(skeleton.names)))
        # exact constant scales folded into translations and bind transforms (module doc)
        bind, rest = folded_skeleton(skeleton, self.sampler.folds)
        skel.CreateBindTransformsAttr(gf_matrix_array(bind))
        skel.CreateRestTransformsAttr(gf_matrix_array(rest))
        # No guide purpose on the Skeleton: some importers (older Blender) drop guide prims and
        # would lose the armature. Only the bone curves under ``helpers`` are guides.

        anim = UsdSkel.Animation.Define(stage, path.AppendChild("animation"))
        anim.CreateJointsAttr(joints)
        self._translations = anim.CreateTranslationsAttr()
        self._rotations = anim.CreateRotationsAttr()
        self._scales = anim.CreateScalesAttr()
        UsdSkel.BindingAPI.Apply(skel.GetPrim()).CreateAnimationSourceRel().SetTargets(
            [anim.GetPath()]
        )
        self.skel = skel
        self.anim = anim

    def write_sample(self, frame: float, stored: tuple[np.ndarray, ...]) -> None:
        """Time-sample ``stored`` (:meth:`JointSampler.sample`'s second value) at ``frame``."""
        translations, rotations, scales = stored
        code = Usd.TimeCode(frame)
        values = (vec3f_array(translations),
                  # Gf.Quatf's memory layout is (x, y, z, w) (imaginary first), as warpskin's
                  Vt.QuatfArray.FromNumpy(rotations))
        with Sdf.ChangeBlock():  # one change notification for the three
            self._translations.Set(values[0], code)
            self._rotations.Set(values[1], code)
            if not self._scales_once:
                self._scales.Set(Vt.Vec3hArray.FromNumpy(scales), code)
            elif not self._scales_written:
                self._scales.Set(Vt.Vec3hArray.FromNumpy(scales))
                self._scales_written = True


class RigSampler:
    """What a :class:`SkelRigWriter` writes per frame, sampled off the stage.

    Made by :meth:`SkelRigWriter.make_sampler`; one sampler serves the rig's writers of every
    layer of a take (value-clip chunks), so rotation signs stay continuous across them, and
    :attr:`scale_deviation` covers the whole take.

    Attributes:
        scale_deviation: Largest distance (scene units, skeleton space) by which the rig's
            linear-blend skinned points, as USD plays them from the ``half3`` scales, leave
            the exact ones (the point cache's), over the frames sampled so far (0: none
            rounded).
    """

    def __init__(self, skeleton: Any, animation: Any, bones: bool,
                 objects: Sequence[SceneObject] = ()):
        self.skeleton = skeleton
        self.animation = animation
        self.joints = JointSampler(skeleton, animation)
        self.bones = bones
        self.objects = list(objects)
        self._shaped = [obj for obj in self.objects if obj.skinning.blend_shapes]
        self._parents = np.asarray(skeleton.parents)
        self.scale_deviation = 0.0

    def sample(self, time: FrameTime) -> tuple:
        """``(stored joint values, bone segments or None, blend-shape weights or None)``."""
        _, stored = self.joints.sample(time)
        played = self.joints.played_skinning(stored, self.joints.folded_scales)
        segments = None
        if self.bones or played is not None:
            world = self.skeleton.world_transforms(self.animation.sample_local(time))
            if self.bones:
                segments = bone_curve_points(world, self._parents)
            if played is not None:
                delta = played - world @ self.skeleton.inverse_bind
                for obj in self.objects:
                    deviation = skinned_point_deviation(delta, obj.mesh.points,
                                                        obj.skinning.weights)
                    self.scale_deviation = max(self.scale_deviation, deviation)
        weights = None
        if self._shaped:
            value = self.animation.time_value(time)
            weights = np.concatenate([obj.skinning.shape_weights(value)
                                      for obj in self._shaped]).astype(np.float32)
        return stored, segments, weights

    def scale_note(self) -> str | None:
        """A remark for the user where the ``half3`` scales move the rig's points, else None.

        The deviation is given in scene units and relative to the meshes' diagonal; below
        :data:`SCALE_DEVIATION_NOTED` of the diagonal (float precision) there is nothing to
        say.
        """
        if not self.objects:
            return None
        lo = np.min([obj.mesh.bounds[0] for obj in self.objects], axis=0)
        hi = np.max([obj.mesh.bounds[1] for obj in self.objects], axis=0)
        diagonal = float(np.linalg.norm(hi - lo)) or 1.0
        relative = self.scale_deviation / diagonal
        if relative <= SCALE_DEVIATION_NOTED:
            return None
        names = ", ".join(obj.name for obj in self.objects)
        return (f"{names}: the rig stores animated or non-uniform joint scales as half3, which "
                f"moves its points up to {self.scale_deviation:.3g} ({relative:.2g} of the "
                "diagonal) from the exact point cache; bake with --format both to keep the "
                "exact points beside the rig")


#: Rig deviation (relative to the meshes' diagonal) above which the bake says so.
SCALE_DEVIATION_NOTED = 1e-6


def skinned_point_deviation(delta: np.ndarray, points: np.ndarray, weights: Any) -> float:
    """Largest ``‖Σ_k w_k · ΔM_{j_k} · [p, 1]‖`` over the vertices (LBS of a matrix change).

    The displacement linear-blend skinning gives the points for a change ``delta`` of the
    skinning matrices.

    Args:
        delta: ``(J, 4, 4)`` change of the skinning matrices (world · inverse bind).
        points: ``(V, 3)`` rest points in skeleton space.
        weights: :class:`~warpskin.weights.SkinWeights` (``joint_indices``, ``joint_weights``
            ``(V, K)``; normalized here, as the rig writes them).

    Returns:
        The largest point displacement, in the points' units.
    """
    points = np.asarray(points, dtype=np.float64)
    indices = np.asarray(weights.joint_indices)
    values = np.asarray(weights.joint_weights, dtype=np.float64)
    sums = values.sum(axis=1, keepdims=True)
    values = values / np.where(sums > 0, sums, 1.0)
    moved = np.zeros_like(points)
    for k in range(indices.shape[1]):
        m = delta[indices[:, k]]
        moved += values[:, k, None] * (np.einsum("vij,vj->vi", m[:, :3, :3], points)
                                       + m[:, :3, 3])
    return float(np.linalg.norm(moved, axis=1).max()) if len(points) else 0.0


class SkelRigWriter:
    """Writes skinned :class:`~warpskin.scene.SceneObject` s as one UsdSkel rig.

    One object: its ``SkelRoot`` holds ``skeleton``, ``animation``, the bound ``mesh`` and
    ``helpers/bones``. Several objects skinned by the same skeleton with the same animation
    (the meshes of one character): one ``skeleton`` and one ``animation`` under the
    ``SkelRoot``, and one bound mesh per object, named ``mesh_names`` (each with its own joint
    influences, ``geomBindTransform`` and ``skel:skinningMethod``); the bones are drawn once.

    Args:
        stage: The stage.
        path: Path of the ``SkelRoot``.
        objects: The scene object, or several; their ``skinning`` deformers provide skeleton,
            animation, weights and method, and must share one skeleton and one animation
            (the same objects) and one placement (``transform``, written on the root).
        bones: Also draw the bones as guide curves (time-sampled world joint positions).
        mesh_names: Prim names of the meshes, one per object (default: ``["mesh"]`` for one
            object, else the object names).

    Raises:
        SceneError: If the objects do not share one skeleton, animation and placement, or a
            skinning method is unknown.
    """

    def __init__(self, stage: Usd.Stage, path: Sdf.Path,
                 objects: SceneObject | Sequence[SceneObject], *, bones: bool = True,
                 mesh_names: Sequence[str] | None = None):
        objects = [objects] if isinstance(objects, SceneObject) else list(objects)
        if not objects:
            raise SceneError(f"{path}: a rig needs at least one skinned object")
        if mesh_names is None:
            mesh_names = ["mesh"] if len(objects) == 1 else [obj.name for obj in objects]
        if len(mesh_names) != len(objects):
            raise SceneError(f"{path}: {len(mesh_names)} mesh names for {len(objects)} objects")
        first = objects[0]
        skeleton, animation, _, _ = rig_parts(first.skinning)
        for obj in objects[1:]:
            other_skeleton, other_animation, _, _ = rig_parts(obj.skinning)
            if other_skeleton is not skeleton or other_animation is not animation:
                raise SceneError(f"{obj.name}: not skinned by the skeleton and animation of "
                                 f"{first.name}; it needs a rig of its own")
            if not np.array_equal(obj.transform, first.transform):
                raise SceneError(f"{obj.name}: placed differently from {first.name}; UsdSkel "
                                 "skins every mesh of a rig in its skeleton's space")
        self.skeleton = skeleton
        self.animation = animation
        self.objects = objects
        root = UsdSkel.Root.Define(stage, path)
        set_transform(root, first.transform)
        self._joints = SkelAnimationWriter(stage, path, skeleton, animation)
        self.skel = self._joints.skel
        self.anim = self._joints.anim
        self.usd_meshes = [
            _bind_mesh(stage, path.AppendChild(name), obj, self.skel.GetPath())
            for obj, name in zip(objects, mesh_names, strict=True)
        ]
        self.usd_mesh = self.usd_meshes[0]
        self._blend_weights = None
        shaped = [obj for obj in objects if obj.skinning.blend_shapes]
        if shaped:
            prefix = len(shaped) > 1
            tokens = []
            for obj, name, usd_mesh in zip(objects, mesh_names, self.usd_meshes, strict=True):
                if obj.skinning.blend_shapes:
                    tokens += _bind_blend_shapes(stage, usd_mesh, obj.skinning.blend_shapes,
                                                 f"{name}_" if prefix else "")
            self.anim.CreateBlendShapesAttr(Vt.TokenArray(tokens))
            self._blend_weights = self.anim.CreateBlendShapeWeightsAttr()

        self.bones = None
        self._sampler: RigSampler | None = None
        self._parents = np.asarray(skeleton.parents)
        bone_count = int(np.count_nonzero(self._parents >= 0))
        if bones and bone_count:
            # the bounding box of all the meshes (one mesh: its own diagonal)
            lo = np.min([obj.mesh.bounds[0] for obj in objects], axis=0)
            hi = np.max([obj.mesh.bounds[1] for obj in objects], axis=0)
            size = float(np.linalg.norm(hi - lo))
            helpers = UsdGeom.Xform.Define(stage, path.AppendChild("helpers"))
            helpers.CreatePurposeAttr(UsdGeom.Tokens.guide)
            self.bones = BoneCurvesWriter(stage, helpers.GetPath().AppendChild("bones"), bone_count,
                                          width=0.004 * size)

    def make_sampler(self) -> RigSampler:
        """A :class:`RigSampler` of this rig (its joints, and its bones when drawn)."""
        return RigSampler(self.skeleton, self.animation, self.bones is not None, self.objects)

    def write_frame(self, frame: float, time: FrameTime) -> None:
        """Time-sample every joint's local translation, rotation and scale at ``time``."""
        if self._sampler is None:
            self._sampler = self.make_sampler()
        self.write_sample(frame, self._sampler.sample(time))

    def write_sample(self, frame: float, sample: tuple) -> None:
        """Time-sample what :meth:`RigSampler.sample` returned for ``frame``."""
        stored, segments, weights = sample
        self._joints.write_sample(frame, stored)
        if self.bones is not None and segments is not None:
            self.bones.write_frame(frame, segments)
        if self._blend_weights is not None and weights is not None:
            self._blend_weights.Set(Vt.FloatArray.FromNumpy(weights), Usd.TimeCode(frame))


def _bind_mesh(stage: Usd.Stage, path: Sdf.Path, obj: SceneObject,
               skeleton_path: Sdf.Path) -> UsdGeom.Mesh:
    """``obj``'s rest mesh at ``path``, bound to the Skeleton at ``skeleton_path``.

    Joint indices index the skeleton's own joint order (no ``skel:joints`` subset), weights
    are normalized, ``geomBindTransform`` is the identity (the mesh is in skeleton space).
    """
    _, _, weights, method = rig_parts(obj.skinning)
    if method not in SKINNING_METHOD_TOKENS:
        raise SceneError(f"{obj.name}: unknown skinning method {method!r}")
    mesh = obj.mesh
    usd_mesh = define_mesh(stage, path, mesh, normals=_rest_normals(mesh),
                           display_color=obj.display_color)
    bind_skin_weights(usd_mesh, skeleton_path, weights, method)
    return usd_mesh


def _bind_blend_shapes(stage: Usd.Stage, usd_mesh: UsdGeom.Mesh, shapes: Sequence[Any],
                       prefix: str) -> list[str]:
    """One ``BlendShape`` child of ``usd_mesh`` per shape, bound to it; returns their tokens."""
    binding = UsdSkel.BindingAPI(usd_mesh.GetPrim())
    tokens, targets = [], []
    for shape in shapes:
        prim = UsdSkel.BlendShape.Define(stage, usd_mesh.GetPath().AppendChild(shape.name))
        prim.CreateOffsetsAttr(vec3f_array(shape.offsets))
        prim.CreatePointIndicesAttr(Vt.IntArray.FromNumpy(np.ascontiguousarray(shape.indices)))
        if shape.normal_offsets is not None:
            prim.CreateNormalOffsetsAttr(vec3f_array(shape.normal_offsets))
        tokens.append(prefix + shape.name)
        targets.append(prim.GetPath())
    binding.CreateBlendShapesAttr(Vt.TokenArray(tokens))
    binding.CreateBlendShapeTargetsRel().SetTargets(targets)
    return tokens


def bind_skin_weights(usd_mesh: UsdGeom.Mesh, skeleton_path: Sdf.Path, weights: Any,
                      method: str) -> None:
    """Bind ``usd_mesh`` to the Skeleton at ``skeleton_path`` with ``weights``.

    Args:
        usd_mesh: A mesh in skeleton space (``geomBindTransform`` is the identity).
        skeleton_path: The Skeleton prim.
        weights: :class:`~warpskin.weights.SkinWeights` indexing the skeleton's own joint
            order (no ``skel:joints`` subset); written normalized (UsdSkel does not normalize).
        method: ``"lbs"`` or ``"dqs"`` (``skel:skinningMethod``).
    """
    binding = UsdSkel.BindingAPI.Apply(usd_mesh.GetPrim())
    binding.CreateSkeletonRel().SetTargets([skeleton_path])
    k = weights.influence_count
    indices = np.ascontiguousarray(weights.joint_indices, dtype=np.int32)
    values = np.asarray(weights.joint_weights, dtype=np.float64)
    sums = values.sum(axis=1, keepdims=True)
    values = np.where(sums > 0, values / np.where(sums > 0, sums, 1.0), values)
    binding.CreateJointIndicesPrimvar(False, k).Set(Vt.IntArray.FromNumpy(indices.ravel()))
    binding.CreateJointWeightsPrimvar(False, k).Set(
        Vt.FloatArray.FromNumpy(np.ascontiguousarray(values.astype(np.float32).ravel()))
    )
    binding.CreateGeomBindTransformAttr(Gf.Matrix4d(1.0))
    binding.CreateSkinningMethodAttr(SKINNING_METHOD_TOKENS[method])


def _rest_normals(mesh) -> np.ndarray | None:
    try:
        from ..normals import vertex_normals
    except ImportError:  # pragma: no cover - normals are part of the package
        return None
    return vertex_normals(mesh, device="cpu")
