"""The skeletal skinning deformer: animation → forward kinematics → LBS or DQS, per frame.

:meth:`Skinning.bind` computes the automatic weights when none were given, uploads the
skeleton, the weights and every per-frame buffer; :meth:`Skinning.apply` samples the animation
on the host into a preallocated (pinned, for CUDA) array, copies it to the device and launches
FK, (for DQS) the dual quaternion conversion and the skinning kernel — no device allocation.
On CUDA an event recorded after the copy keeps the next frame from overwriting the pinned
array before the copy has read it.

Blend shapes (``blend_shapes=``, glTF morph targets) move the rest points first: the frame's
weights are uploaded the same way and :class:`~warpskin.blendshapes.DeviceBlendShapes`
rewrites the moved vertices of a shaped copy of the rest points, which is then skinned.

Four influences per vertex run the ``wp.vec4i`` / ``wp.vec4`` kernels
(:func:`warpskin.skinning.influence_views`). DQS checks per frame whether every skinning matrix
is rigid and then runs the pure dual quaternion kernel (no stretch blend): on the CPU from the
per-joint flags the conversion kernel writes (read in place), on CUDA from the host-side local
and inverse bind transforms (all rigid ⇒ every product rigid), so no device → host copy is
needed. On the CPU, four-influence DQS also skips the pivot search when no two joints'
quaternions have a negative dot product (:func:`warpskin.skinning.quats_aligned`; the result
is the same).

Under a ``wp.ScopedCapture`` (CPU or CUDA) neither shortcut is taken: a capture only records
the kernels (the flags read on the host would be the previous frame's) and the kernel chosen
is frozen into the graph, which may later replay any pose. A captured :meth:`apply` therefore
always records the general DQS kernel (stretch blend and pivot search), which is correct for
every pose; :attr:`Skinning.last_rigid` is then False.

DQS of mirrored skinning matrices (negative determinant, e.g. a negative scale) blends
differently from OpenUSD's ``dualQuaternion`` skinning wherever a vertex mixes a mirrored and
an unmirrored joint (a vertex bound to one joint is exact in both): :meth:`Skinning.apply`
warns once (:class:`MirroredJointWarning`) when a DQS pose has one; use LBS for such rigs.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
import warp as wp

from ..animation import SkeletonAnimation
from ..blendshapes import BlendShape, DeviceBlendShapes, MorphWeights
from ..errors import SkeletonError
from ..kernels import skinning as skinning_kernels
from ..launch import launch_elements
from ..mesh import Mesh
from ..skeleton import DeviceSkeleton, Skeleton, sum_up_chain
from ..skinning import (
    RIGID_TOLERANCE,
    DualQuatBuffers,
    check_method,
    influence_views,
    launch_skin,
    matrices_are_rigid,
    quats_aligned,
)
from ..timeline import FrameTime
from ..weights import SkinWeights, compute_skin_weights
from .base import Deformer, SphereHelper

__all__ = ["MirroredJointWarning", "Skinning"]


class MirroredJointWarning(UserWarning):
    """DQS of a pose with mirrored skinning matrices (they blend unlike OpenUSD's DQS)."""


class _HostUpload:
    """A host array copied into a device array every frame, without allocation.

    On the CPU the host array is the device array itself. On CUDA it is a pinned buffer, and
    an event recorded after each copy keeps the next frame from overwriting the buffer before
    the copy has read it (not under a capture, which only records the copy).
    """

    def __init__(self, target: wp.array):
        self.target = target
        self.done: wp.Event | None = None
        if target.device.is_cpu:
            self.staging = target
        else:
            self.staging = wp.empty(target.shape, dtype=target.dtype, device="cpu", pinned=True)
            self.done = wp.Event(target.device)
        self.view = self.staging.numpy()

    def send(self, values: np.ndarray) -> None:
        tracked = self.done is not None and not self.target.device.is_capturing
        if tracked:  # the previous frame's copy must have read the pinned buffer
            wp.synchronize_event(self.done)
        self.view[...] = values
        if self.staging is not self.target:
            wp.copy(self.target, self.staging)
            if tracked:
                wp.record_event(self.done)


class Skinning(Deformer):
    """Skin the mesh with a skeleton, its animation and skinning weights.

    Args:
        skeleton: The skeleton (bind pose = rest pose, in mesh coordinates).
        animation: Joint tracks; the rest pose throughout when None.
        weights: Skinning weights; computed in :meth:`bind` by
            :func:`warpskin.weights.compute_skin_weights` when None.
        method: ``"lbs"`` (linear blend) or ``"dqs"`` (dual quaternion).
        weight_options: Keyword arguments for ``compute_skin_weights`` (``influences``,
            ``falloff``, ``power``, ``radius``, ``leaf_length``, ``deforming`` ...).
        joint_helper_radius: Radius (metres) of the spheres :meth:`helpers` draws at the posed
            joints; none are drawn when None.
        blend_shapes: The mesh's blend shapes (:class:`~warpskin.blendshapes.BlendShape`),
            applied to the rest points before skinning.
        blend_weights: Their weights: a :class:`~warpskin.blendshapes.MorphWeights`
            (sampled at the animation's time value: seconds for imported clips), a function
            of that time returning ``(S,)``, or ``(S,)`` constants (default: zeros).

    Attributes:
        weights: The :class:`SkinWeights` in use (set by :meth:`bind` when computed).
        device_skeleton: FK buffers on the bound device (``local``, ``world``, ``skin``).
    """

    name = "skinning"

    def __init__(
        self,
        skeleton: Skeleton,
        animation: SkeletonAnimation | None = None,
        weights: SkinWeights | None = None,
        *,
        method: str = "lbs",
        weight_options: Mapping[str, Any] | None = None,
        joint_helper_radius: float | None = None,
        blend_shapes: Sequence[BlendShape] = (),
        blend_weights: MorphWeights | Callable[[float], Any] | Any = None,
    ):
        if not isinstance(skeleton, Skeleton):
            raise SkeletonError("Skinning needs a warpskin.skeleton.Skeleton")
        if animation is not None and animation.skeleton is not skeleton:
            raise SkeletonError("the animation belongs to another skeleton")
        self.skeleton = skeleton
        self.animation = animation if animation is not None else SkeletonAnimation(skeleton)
        self.weights = weights
        self.method = check_method(method)
        self.weight_options = dict(weight_options or {})
        self.joint_helper_radius = joint_helper_radius
        self.device_skeleton: DeviceSkeleton | None = None
        self.blend_shapes = list(blend_shapes)
        self.blend_weights = blend_weights
        self._blend: DeviceBlendShapes | None = None
        if self.blend_shapes and not isinstance(blend_weights, MorphWeights) and not callable(
                blend_weights):
            constant = self.shape_weights(0.0)  # checks the count now
            self.blend_weights = constant
        elif isinstance(blend_weights, MorphWeights) and (
                blend_weights.shape_count != len(self.blend_shapes)):
            raise SkeletonError(f"{blend_weights.shape_count} animated weights for "
                                f"{len(self.blend_shapes)} blend shapes")

    def shape_weights(self, time_value: float) -> np.ndarray:
        """``(S,)`` float64 blend-shape weights at the animation's time value ``time_value``."""
        source = self.blend_weights
        count = len(self.blend_shapes)
        if isinstance(source, MorphWeights):
            return source.sample(time_value)
        values = source(time_value) if callable(source) else (
            np.zeros(count) if source is None else source)
        values = np.asarray(values, dtype=np.float64).reshape(-1)
        if values.shape != (count,) or not np.isfinite(values).all():
            raise SkeletonError(f"blend-shape weights must be {count} finite numbers, got "
                                f"{values.tolist()}")
        return values

    def bind(self, mesh: Mesh, device: wp.context.Device | str | None = None) -> None:
        super().bind(mesh, device)
        if self.weights is None:
            self.weights = compute_skin_weights(
                mesh, self.skeleton, device=self.device, **self.weight_options
            )
        self.weights.check(mesh.vertex_count, self.skeleton.joint_count)
        self.device_skeleton = self.skeleton.to_device(self.device)
        self._joint_indices, self._joint_weights = self.weights.to_device(self.device)
        count = self.skeleton.joint_count
        self._dual_quats = DualQuatBuffers.allocate(count, self.device)
        self._indices_view, self._weights_view = influence_views(
            self._joint_indices, self._joint_weights
        )
        self._bind_rigid = matrices_are_rigid(self.skeleton.inverse_bind)
        cpu = self.device.is_cpu
        self._rigid_view = self._dual_quats.rigid.numpy() if cpu else None
        self._real_view = self._dual_quats.real.numpy() if cpu else None
        #: Whether the last :meth:`apply` with DQS ran the rigid (no stretch) kernel.
        self.last_rigid: bool | None = None
        self._local64 = np.empty((count, 4, 4))
        bind_negative = np.linalg.det(np.asarray(self.skeleton.bind_world)[:, :3, :3]) < 0
        self._bind_parity = bind_negative.astype(np.int64)
        self._mirror_warned = False
        self._local_upload = _HostUpload(self.device_skeleton.local)
        if self.blend_shapes:
            rest = wp.array(np.asarray(mesh.points, dtype=np.float32), dtype=wp.vec3,
                            device=self.device)
            self._blend = DeviceBlendShapes(self.blend_shapes, rest)
            self._weight_upload = _HostUpload(self._blend.weights)

    def pose(self, time: FrameTime) -> None:
        """Sample the animation at ``time``; run FK into :attr:`device_skeleton` (no allocation)."""
        if self.device_skeleton is None:
            raise SkeletonError("Skinning.bind must be called before apply")
        self.animation.sample_local(time, out=self._local64)
        self._local_upload.send(self._local64)
        self.device_skeleton.update()

    def _skin_is_rigid(self) -> bool:
        """Whether every current skinning matrix is rigid (host check, no device copy)."""
        if self._rigid_view is not None:  # CPU: the conversion has run, read its flags in place
            return bool(self._rigid_view.all())
        return self._bind_rigid and matrices_are_rigid(self._local64)

    def _warn_mirrored(self) -> None:
        """Warn once when a skinning matrix of the current pose is mirrored (DQS only)."""
        if self._mirror_warned:
            return
        local_negative = np.linalg.det(self._local64[:, :3, :3]) < 0
        parity = sum_up_chain(self.skeleton.parents, local_negative) % 2  # world det < 0
        mirrored = np.flatnonzero(parity != self._bind_parity)
        if len(mirrored):
            self._mirror_warned = True
            names = ", ".join(repr(self.skeleton.names[j]) for j in mirrored[:5])
            warnings.warn(
                f"DQS of mirrored joints ({names}: skinning matrix with a negative determinant) "
                "differs from OpenUSD's dualQuaternion skinning where a vertex blends mirrored "
                "and unmirrored joints; use method='lbs' for mirrored rigs",
                MirroredJointWarning,
                stacklevel=3,
            )

    def apply(self, points_in: wp.array, points_out: wp.array, time: FrameTime) -> None:
        self.pose(time)
        if self._blend is not None:  # blend shapes move the rest points before skinning
            self._weight_upload.send(self.shape_weights(self.animation.time_value(time)))
            points_in = self._blend.apply()
        skin = self.device_skeleton.skin
        dq = None
        rigid = aligned = False
        capturing = self.device.is_capturing
        if self.method == "dqs":
            dq = self._dual_quats
            launch_elements(
                skinning_kernels.convert_skin_dual_quats_kernel,
                self.skeleton.joint_count,
                inputs=[skin, RIGID_TOLERANCE],
                outputs=[dq.real, dq.dual, dq.stretch, dq.rigid, dq.packed],
                device=self.device,
            )
            self._warn_mirrored()
            # Under capture the kernels have not run yet and the choice would be frozen into
            # the graph: always record the general kernel (see the module docstring).
            rigid = self.last_rigid = not capturing and self._skin_is_rigid()
            # On the CPU the pivot search is skipped when no joint can be flipped (host check
            # of the J quaternions in place); on CUDA it always runs (no device → host copy).
            aligned = (
                not capturing and self._real_view is not None and quats_aligned(self._real_view)
            )
        launch_skin(
            points_in,
            self._indices_view,
            self._weights_view,
            skin,
            points_out,
            method=self.method,
            dual_quats=dq,
            rigid=rigid,
            aligned=aligned,
        )

    def joint_positions(self, time: FrameTime) -> np.ndarray:
        """``(J, 3)`` float64 posed joint positions at ``time`` (host FK, for display)."""
        local = self.animation.sample_local(time)
        return self.skeleton.world_transforms(local)[:, :3, 3]

    def helpers(self, time: FrameTime) -> list[SphereHelper]:
        if self.joint_helper_radius is None:
            return []
        positions = self.joint_positions(time)
        return [
            SphereHelper(name=f"joint_{name}", center=p, radius=float(self.joint_helper_radius))
            for name, p in zip(self.skeleton.names, positions, strict=True)
        ]
