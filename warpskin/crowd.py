"""Crowds: many instances of one or several rigs, each frame evaluated in three launches.

A :class:`Crowd` holds rigs (:class:`CrowdRig`: a skeleton, its skinned meshes, named clips)
and instances (:class:`CrowdInstance`: a rig, a clip, a clip-time offset, a speed and a root
transform). :meth:`Crowd.finalize` uploads each rig's bind points and weights once (shared by
all its instances), samples each clip into a table of joint poses and returns a
:class:`CrowdModel`; :meth:`CrowdModel.step` evaluates one frame of every instance with one
pose-sampling launch and one forward-kinematics launch over all instances' joints, and one
skinning launch over all instances' vertices (:mod:`warpskin.kernels.crowd`); crowds with
dual quaternion rigs add one launch over the joints (the dual quaternions). Nothing is
allocated per frame and there is no Python loop over instances.

Clips are sampled on the host once (:meth:`SkeletonAnimation.sample_trs` at ``S`` clip times
evenly spaced over the clip's duration, procedural tracks included) and interpolated on the
device: translations and scales linearly, rotations by slerp. At the sample times the pose is
the clip's own; between them it is the interpolation of the table (raise
:attr:`CrowdClip.samples` to follow fast procedural motion more closely). Instance ``i`` plays
clip time ``offset_i + speed_i · seconds``, wrapped into ``[0, duration)`` for looping clips.

Points are in the crowd's (world) space. Skinning uses at most four influences per vertex,
linear blend (LBS, ``method="lbs"``: the root transform is part of each skinning matrix) or
dual quaternion (DQS, ``method="dqs"``, as :class:`~warpskin.deform.skin.Skinning` and
UsdSkel's ``dualQuaternion`` method: in skeleton space, then the instance's root transform,
so that UsdSkel's skinning of an instanced SkelRoot reproduces it for any root transform).
The method is chosen per rig (:class:`CrowdRig` ``method``) or for the whole crowd
(:class:`Crowd` ``method``: the rigs that do not say).

A sampled joint rotation's sign depends only on the instance's clip time (see
:mod:`warpskin.kernels.crowd`): any frame is evaluated alone, so a frame range of a bake
(``bake_scene(crowd, path, frame_range=...)``, the chunks of ``warpskin batch``) writes
exactly what the whole bake writes for those frames.

Typical use::

    skeleton, animation = make_pig_rig()
    pig = CrowdRig("pig", skeleton, [load_pig()], clips=[CrowdClip("trot", animation, 1.0)])
    crowd = Crowd("herd", [pig], [("pig", "trot", 0.1 * k, translation_matrix((k, 0, 0)))
                                  for k in range(100)])
    model = crowd.finalize("cuda:0")
    for time in crowd.timeline:
        model.step(time)
        points = model.instance_points(7)      # (V, 3) numpy copy of instance 7
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import warp as wp

from .animation import SkeletonAnimation
from .errors import SceneError
from .kernels import crowd as crowd_kernels
from .kernels import skinning as skinning_kernels
from .launch import launch_elements
from .mesh import Mesh
from .scene import Scene, prim_name
from .skeleton import Skeleton
from .skinning import METHODS, RIGID_TOLERANCE, DualQuatBuffers
from .timeline import FrameTime, Timeline
from .transforms import quat_sign_continuous
from .weights import SkinWeights

__all__ = [
    "DEFAULT_SAMPLE_RATE",
    "Crowd",
    "CrowdClip",
    "CrowdError",
    "CrowdInstance",
    "CrowdModel",
    "CrowdRig",
    "MAX_CROWD_INFLUENCES",
]

#: Influences per vertex the crowd skinning kernel reads (fewer are padded with zero weights).
MAX_CROWD_INFLUENCES = 4
#: Vertices per thread of the CPU skinning launch (:attr:`CrowdModel.vertex_run`).
VERTEX_RUN = 64
#: Samples per clip time unit of a clip's pose table when :attr:`CrowdClip.samples` is None.
DEFAULT_SAMPLE_RATE = 120.0


class CrowdError(SceneError):
    """A crowd that cannot be built: unknown rig or clip, bad offset, speed or transform."""


@dataclass(eq=False)
class CrowdClip:
    """A named animation of a rig's skeleton, as instances play it.

    Attributes:
        name: Clip name (unique within its rig).
        animation: The joint tracks (their own time unit: ``t`` or seconds).
        duration: Length in the animation's time unit (0 for a still pose).
        loop: Wrap clip time into ``[0, duration)`` (else clamp to ``[0, duration]``).
        samples: Poses in the device table, at clip times ``k · duration / (samples − 1)``;
            ``ceil(duration · DEFAULT_SAMPLE_RATE) + 1`` when None (2 for a pose).
    """

    name: str
    animation: SkeletonAnimation
    duration: float
    loop: bool = True
    samples: int | None = None
    #: The :class:`~warpskin.character.Clip` it was made from by :meth:`CrowdRig.add_clip`.
    source_clip: Any = field(default=None, repr=False)

    def sample_count(self) -> int:
        if self.samples is not None:
            return int(self.samples)
        return max(2, int(math.ceil(self.duration * DEFAULT_SAMPLE_RATE)) + 1)

    def sample_times(self) -> np.ndarray:
        """``(S,)`` float64 clip times of the table's samples."""
        return np.linspace(0.0, float(self.duration), self.sample_count())


@dataclass(eq=False)
class CrowdPart:
    """One skinned mesh of a rig (a character may have several: body, head ...).

    Attributes:
        name: Prim name of the mesh (USD-safe).
        mesh: The mesh in bind pose, in skeleton space.
        weights: Its skin weights (``(V, K)``, ``K ≤ 4``), or None for automatic weights
            (computed at :meth:`Crowd.finalize` with ``compute_skin_weights``).
    """

    name: str
    mesh: Mesh
    weights: SkinWeights | None = None


class CrowdRig:
    """A skeleton, the meshes it skins and its clips: what the instances of a crowd share.

    Args:
        name: Rig name (made USD-safe; unique within the crowd).
        skeleton: The skeleton (bind pose = rest pose, in mesh coordinates).
        meshes: The skinned meshes: :class:`Mesh` objects (automatic weights), ``(mesh,
            weights)`` pairs or :class:`CrowdPart` objects.
        clips: The rig's clips (at least one).
        weight_options: Keyword arguments for the automatic weights (``influences`` ≤ 4 ...).
        method: ``"lbs"`` or ``"dqs"`` for every instance of this rig; None: the crowd's.

    Raises:
        CrowdError: Without meshes or clips, for a clip of another skeleton, a duplicate
            name, weights that do not fit a mesh, or an unknown method.
    """

    def __init__(
        self,
        name: str,
        skeleton: Skeleton,
        meshes: Sequence[Any],
        *,
        clips: Sequence[CrowdClip],
        weight_options: dict | None = None,
        method: str | None = None,
    ):
        self.name = prim_name(name)
        self.method = _check_method(method, f"rig {self.name!r}", allow_none=True)
        if not isinstance(skeleton, Skeleton):
            raise CrowdError(f"rig {self.name!r}: skeleton must be a warpskin Skeleton")
        self.skeleton = skeleton
        self.parts: list[CrowdPart] = []
        for k, item in enumerate(meshes):
            if isinstance(item, CrowdPart):
                part = item
            elif isinstance(item, Mesh):
                part = CrowdPart(item.name, item)
            elif isinstance(item, tuple) and len(item) == 2 and isinstance(item[0], Mesh):
                part = CrowdPart(item[0].name, item[0], item[1])
            else:
                raise CrowdError(
                    f"rig {self.name!r}: mesh {k} must be a Mesh, a (Mesh, SkinWeights) pair or "
                    f"a CrowdPart, got {type(item).__name__}"
                )
            part.name = prim_name(part.name)
            if any(p.name == part.name for p in self.parts):
                part.name = f"{part.name}_{k}"
            if part.weights is not None:
                part.weights.check(part.mesh.vertex_count, skeleton.joint_count)
                if part.weights.influence_count > MAX_CROWD_INFLUENCES:
                    raise CrowdError(
                        f"rig {self.name!r}, mesh {part.name!r}: {part.weights.influence_count} "
                        f"influences per vertex; crowds skin with at most {MAX_CROWD_INFLUENCES}"
                    )
            self.parts.append(part)
        if not self.parts:
            raise CrowdError(f"rig {self.name!r} has no mesh")
        self.clips: dict[str, CrowdClip] = {}
        for clip in clips:
            if clip.animation.skeleton is not skeleton:
                raise CrowdError(f"rig {self.name!r}: clip {clip.name!r} animates another skeleton")
            if clip.name in self.clips:
                raise CrowdError(f"rig {self.name!r}: two clips are named {clip.name!r}")
            if not (math.isfinite(clip.duration) and clip.duration >= 0):
                raise CrowdError(
                    f"rig {self.name!r}: clip {clip.name!r} duration must be finite and >= 0, "
                    f"got {clip.duration!r}"
                )
            if clip.sample_count() < 2:
                raise CrowdError(f"rig {self.name!r}: clip {clip.name!r} needs >= 2 samples")
            self.clips[clip.name] = clip
        if not self.clips:
            raise CrowdError(f"rig {self.name!r} has no clip")
        self.weight_options = dict(weight_options or {})
        influences = self.weight_options.get("influences", MAX_CROWD_INFLUENCES)
        if influences > MAX_CROWD_INFLUENCES:
            raise CrowdError(
                f"rig {self.name!r}: {influences} influences per vertex; crowds skin with at "
                f"most {MAX_CROWD_INFLUENCES}"
            )

    @classmethod
    def from_character(cls, character: Any, *, name: str | None = None,
                       clips: Sequence[str] | None = None,
                       samples_per_second: float = DEFAULT_SAMPLE_RATE,
                       method: str | None = None) -> CrowdRig:
        """A rig from an imported :class:`~warpskin.character.Character` (its own weights).

        Args:
            character: The character (``skeleton``, ``meshes``, ``clips``).
            name: Rig name (the character's by default).
            clips: Names of the clips to keep (all by default).
            samples_per_second: Pose table rate of each clip (seconds clips).
            method: Skinning method; None: the file's when all its meshes name the same one
                (UsdSkel ``skel:skinningMethod``), else the crowd's.
        """
        chosen = [character.clip(c) for c in clips] if clips else list(character.clips)
        if not chosen:
            chosen = [character.clip()]  # the rest pose
        for binding in character.meshes:
            if not np.allclose(binding.transform, np.eye(4)):
                raise CrowdError(
                    f"{character.name}: mesh {binding.name!r} has its own placement; crowds "
                    "need meshes in skeleton space"
                )
        parts = [CrowdPart(b.name, b.mesh, b.weights) for b in character.meshes]
        if method is None:
            named = {b.method for b in character.meshes} - {None}
            method = named.pop() if len(named) == 1 else None
        crowd_clips = [
            CrowdClip(c.name, c.animation, float(c.duration),
                      samples=max(2, int(math.ceil(c.duration * samples_per_second)) + 1))
            for c in chosen
        ]
        return cls(name or character.name, character.skeleton, parts, clips=crowd_clips,
                   method=method)

    def add_clip(self, clip: Any) -> str:
        """Register a clip made for some instances (a crossfade, a warp ...); returns its name.

        Args:
            clip: A :class:`CrowdClip`, or a :class:`~warpskin.character.Clip` (seconds;
                played looping, as :meth:`from_character` does) of this rig's skeleton.
                The same object registered twice is one clip; another clip of a taken name
                gets ``_2``, ``_3`` ...
        """
        for name, known in self.clips.items():
            if known is clip or known.source_clip is clip:
                return name
        if isinstance(clip, CrowdClip):
            clip = dataclasses.replace(clip, source_clip=clip)  # renamed below, not the caller's
        else:
            source = clip
            clip = CrowdClip(source.name, source.animation, float(source.duration),
                             source_clip=source)
        if clip.animation.skeleton is not self.skeleton:
            raise CrowdError(f"rig {self.name!r}: clip {clip.name!r} animates another skeleton")
        name, k = clip.name, 2
        while name in self.clips:
            name, k = f"{clip.name}_{k}", k + 1
        clip.name = name
        self.clips[name] = clip
        return name

    @property
    def vertex_count(self) -> int:
        return sum(p.mesh.vertex_count for p in self.parts)

    @property
    def joint_count(self) -> int:
        return self.skeleton.joint_count

    def part_weights(self, device: wp.context.Device | str | None = None) -> list[SkinWeights]:
        """Each part's weights, computing (and keeping) the automatic ones where missing."""
        from .weights import compute_skin_weights

        for part in self.parts:
            if part.weights is None:
                part.weights = compute_skin_weights(part.mesh, self.skeleton, device=device,
                                                    **self.weight_options)
        return [p.weights for p in self.parts]


@dataclass(eq=False)
class CrowdInstance:
    """One character of a crowd.

    Attributes:
        rig: Name of its :class:`CrowdRig`.
        clip: Name of the rig's clip it plays, or a clip of its own (a
            :class:`~warpskin.character.Clip` or :class:`CrowdClip` of the rig's skeleton, e.g.
            a :func:`warpskin.motion.crossfade`): registered with :meth:`CrowdRig.add_clip`.
        offset: Clip time at crowd time 0 (the clip's time unit).
        transform: ``(4, 4)`` root transform (column vectors), applied to the whole character.
        speed: Clip time units per crowd second.
        name: Prim name (``<rig>_<index>`` by default).
    """

    rig: str
    clip: str
    offset: float = 0.0
    transform: np.ndarray = field(default_factory=lambda: np.eye(4))
    speed: float = 1.0
    name: str | None = None


class Crowd(Scene):
    """Instances of rigs, each with its own clip, time offset, speed and root transform.

    A :class:`~warpskin.scene.Scene` (so bundled scene files may return one and ``warpskin
    bake`` writes it, see :mod:`warpskin.usd.crowd`) whose :meth:`finalize` returns a
    :class:`CrowdModel` instead of a scene model; it has no scene objects.

    Args:
        name: Crowd name (the USD default prim).
        rigs: The rigs (unique names).
        instances: :class:`CrowdInstance` objects or tuples ``(rig, clip, offset,
            transform)`` (``transform`` optional).
        timeline: Frames and fps of a bake (48 frames at 24 fps by default).
        description: One line saying what the crowd shows.
        up_axis: ``"Y"`` or ``"Z"``.
        meters_per_unit: Units in metres.
        normals: Also skin the bind normals each frame (point caches write them).
        method: ``"lbs"`` or ``"dqs"``: the skinning of the rigs whose own ``method`` is None.

    Raises:
        CrowdError: For unknown rigs or clips, non-finite offsets, speeds or transforms,
            duplicate names, no instance, or an unknown method.
    """

    def __init__(
        self,
        name: str,
        rigs: Sequence[CrowdRig],
        instances: Sequence[CrowdInstance | tuple],
        *,
        timeline: Timeline | None = None,
        description: str = "",
        up_axis: str = "Y",
        meters_per_unit: float = 1.0,
        normals: bool = True,
        method: str = "lbs",
    ):
        super().__init__(name, timeline=timeline, description=description, up_axis=up_axis,
                         meters_per_unit=meters_per_unit)
        self.rigs: dict[str, CrowdRig] = {}
        for rig in rigs:
            if not isinstance(rig, CrowdRig):
                raise CrowdError(f"crowd {self.name!r}: rigs must be CrowdRig objects")
            if rig.name in self.rigs:
                raise CrowdError(f"crowd {self.name!r}: two rigs are named {rig.name!r}")
            self.rigs[rig.name] = rig
        self.instances: list[CrowdInstance] = []
        names: set[str] = set()
        for k, item in enumerate(instances):
            inst = item if isinstance(item, CrowdInstance) else CrowdInstance(*item)
            self._check_instance(k, inst)
            inst.name = prim_name(inst.name or f"{inst.rig}_{k:04d}")
            if inst.name in names:
                raise CrowdError(f"crowd {self.name!r}: two instances are named {inst.name!r}")
            names.add(inst.name)
            self.instances.append(inst)
        if not self.instances:
            raise CrowdError(f"crowd {self.name!r} has no instance")
        self.normals = bool(normals)
        self.method = _check_method(method, f"crowd {self.name!r}")

    def rig_method(self, rig: str) -> str:
        """The skinning method (``"lbs"`` or ``"dqs"``) of rig ``rig``'s instances."""
        return self.rigs[rig].method or self.method

    def _check_instance(self, k: int, inst: CrowdInstance) -> None:
        rig = self.rigs.get(prim_name(inst.rig))
        if rig is None:
            known = ", ".join(self.rigs) or "none"
            raise CrowdError(f"instance {k}: unknown rig {inst.rig!r}; rigs: {known}")
        inst.rig = rig.name
        if not isinstance(inst.clip, str):  # a clip of its own (warpskin.motion layering)
            inst.clip = rig.add_clip(inst.clip)
        if inst.clip not in rig.clips:
            known = ", ".join(rig.clips)
            raise CrowdError(
                f"instance {k}: rig {rig.name!r} has no clip {inst.clip!r}; clips: {known}"
            )
        for what in ("offset", "speed"):
            value = getattr(inst, what)
            if not (isinstance(value, (int, float, np.floating, np.integer))
                    and math.isfinite(value)):
                raise CrowdError(f"instance {k}: {what} must be a finite number, got {value!r}")
        transform = np.asarray(inst.transform, dtype=np.float64)
        if transform.shape != (4, 4) or not np.isfinite(transform).all():
            raise CrowdError(f"instance {k}: transform must be a finite (4, 4) matrix")
        if not np.allclose(transform[3], (0.0, 0.0, 0.0, 1.0)):
            raise CrowdError(f"instance {k}: transform is not affine (last row "
                             f"{transform[3].tolist()})")
        inst.transform = transform

    @property
    def vertex_count(self) -> int:
        """Vertices over all instances."""
        return sum(self.rigs[i.rig].vertex_count for i in self.instances)

    @property
    def joint_count(self) -> int:
        """Joints over all instances."""
        return sum(self.rigs[i.rig].joint_count for i in self.instances)

    @property
    def skeletal(self) -> bool:
        return True

    def finalize(self, device: wp.context.Device | str | None = None) -> CrowdModel:
        """Upload rigs, clip tables and instances to ``device``; the per-frame buffers too."""
        return CrowdModel(self, wp.get_device(device))

    def __repr__(self) -> str:
        return (f"Crowd({self.name!r}, rigs={list(self.rigs)}, instances={len(self.instances)}, "
                f"vertices={self.vertex_count})")


def _check_method(method: str | None, where: str, *, allow_none: bool = False) -> str | None:
    if method is None and allow_none:
        return None
    if method not in METHODS:
        raise CrowdError(f"{where}: unknown skinning method {method!r}; expected 'lbs' or 'dqs'")
    return method


def sample_clip_table(clip: CrowdClip) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A clip's pose table on the host.

    Returns:
        ``(translations (S, J, 3), rotations (S, J, 4), scales (S, J, 3))`` float64 at
        :meth:`CrowdClip.sample_times`; rotations sign-continuous along the samples, scales
        exact (:meth:`SkeletonAnimation.sample_trs_many`).
    """
    t, r, s = clip.animation.sample_trs_many(clip.sample_times())
    return t, quat_sign_continuous(r), s


def _pad4(weights: SkinWeights) -> tuple[np.ndarray, np.ndarray]:
    """``(V, 4)`` indices and weights (zero-weight padding on joint 0), weights normalized."""
    v, k = weights.joint_indices.shape
    idx = np.zeros((v, MAX_CROWD_INFLUENCES), dtype=np.int32)
    w = np.zeros((v, MAX_CROWD_INFLUENCES), dtype=np.float32)
    idx[:, :k] = weights.joint_indices
    values = np.asarray(weights.joint_weights, dtype=np.float64)
    sums = values.sum(axis=1, keepdims=True)
    w[:, :k] = values / np.where(sums > 0, sums, 1.0)  # as written to UsdSkel
    return idx, w


class CrowdModel:
    """A crowd bound on a device: shared rig data, clip tables and per-frame buffers.

    Built by :meth:`Crowd.finalize`. Array layout (``N`` instances, ``JN`` joints and ``VN``
    vertices over all instances): instance ``i`` owns joints ``joint_start[i] ..`` and
    vertices ``vertex_start[i] .. vertex_start[i + 1]``, in its rig's order (parts end to
    end, in rig order).

    Attributes:
        crowd: The host description.
        device: The Warp device.
        points: ``(VN,)`` ``wp.vec3`` skinned points of the last :meth:`step` (crowd space).
        normals: ``(VN,)`` ``wp.vec3`` skinned unit normals (empty when the crowd's
            ``normals`` is False).
        joint_translations / joint_rotations / joint_scales: ``(JN,)`` the sampled local
            joint poses (``wp.vec3``, ``wp.quat``, ``wp.vec3``) of the last step.
        joint_world: ``(JN,)`` ``wp.mat44`` world transforms (root transform included).
        vertex_start: ``(N + 1,)`` int64 host copy of the instance vertex offsets.
        joint_start: ``(N + 1,)`` int64 host copy of the instance joint offsets.
        dqs: Whether any instance skins with DQS (then a frame is four launches).
        joint_skeleton_skin: ``(JN,)`` ``wp.mat44`` skinning matrices without the root
            transforms (DQS crowds; empty otherwise).
        dual_quats: :class:`~warpskin.skinning.DualQuatBuffers` of
            :attr:`joint_skeleton_skin` (DQS crowds; empty otherwise).
    """

    def __init__(self, crowd: Crowd, device: wp.context.Device):
        from .normals import vertex_normals

        self.crowd = crowd
        self.device = device
        rig_names = list(crowd.rigs)
        rig_index = {name: k for k, name in enumerate(rig_names)}
        # rigs: bind points, normals, influences end to end
        rig_vertex_start, points, normals, indices, weights = [], [], [], [], []
        total = 0
        for name in rig_names:
            rig = crowd.rigs[name]
            rig_vertex_start.append(total)
            for part, w in zip(rig.parts, rig.part_weights(device), strict=True):
                idx, values = _pad4(w)
                points.append(np.asarray(part.mesh.points, dtype=np.float32))
                normals.append(vertex_normals(part.mesh, device="cpu") if crowd.normals
                               else np.zeros((0, 3), np.float32))
                indices.append(idx)
                weights.append(values)
                total += part.mesh.vertex_count
        # clips: one pose table each
        clip_index: dict[tuple[str, str], int] = {}
        tables = []
        clip_start, clip_samples, clip_joints, clip_duration, clip_loop = [], [], [], [], []
        rows = 0
        for name in rig_names:
            rig = crowd.rigs[name]
            for clip in rig.clips.values():
                if not any(i.rig == name and i.clip == clip.name for i in crowd.instances):
                    continue  # nobody plays it
                clip_index[(name, clip.name)] = len(clip_start)
                t, r, s = sample_clip_table(clip)
                tables.append((t.reshape(-1, 3), r.reshape(-1, 4), s.reshape(-1, 3)))
                clip_start.append(rows)
                clip_samples.append(t.shape[0])
                clip_joints.append(rig.joint_count)
                clip_duration.append(clip.duration)
                clip_loop.append(int(clip.loop))
                rows += t.shape[0] * rig.joint_count
        # instances
        n = len(crowd.instances)
        vertex_start = np.zeros(n + 1, dtype=np.int64)
        joint_start = np.zeros(n + 1, dtype=np.int64)
        for k, inst in enumerate(crowd.instances):
            rig = crowd.rigs[inst.rig]
            vertex_start[k + 1] = vertex_start[k] + rig.vertex_count
            joint_start[k + 1] = joint_start[k] + rig.joint_count
        if vertex_start[-1] > np.iinfo(np.int32).max or joint_start[-1] > np.iinfo(np.int32).max:
            raise CrowdError(f"crowd {crowd.name!r}: {vertex_start[-1]} vertices and "
                             f"{joint_start[-1]} joints exceed int32 indexing")
        self.vertex_start = vertex_start
        self.joint_start = joint_start
        joints = int(joint_start[-1])
        parent = np.empty(joints, dtype=np.int32)
        joint_instance = np.empty(joints, dtype=np.int32)
        inverse_bind = np.empty((joints, 4, 4), dtype=np.float32)
        for k, inst in enumerate(crowd.instances):
            skel = crowd.rigs[inst.rig].skeleton
            a, b = joint_start[k], joint_start[k + 1]
            parent[a:b] = np.where(skel.parents >= 0, skel.parents + a, -1)
            joint_instance[a:b] = k
            inverse_bind[a:b] = skel.inverse_bind
        instances = crowd.instances

        def dev(values, dtype):
            return wp.array(values, dtype=dtype, device=device)

        self.rig_points = dev(np.concatenate(points), wp.vec3)
        self.rig_normals = dev(np.concatenate(normals).astype(np.float32), wp.vec3)
        self.rig_joint_indices = dev(np.concatenate(indices), wp.vec4i)
        self.rig_joint_weights = dev(np.concatenate(weights), wp.vec4)
        self.sample_translation = dev(np.concatenate([t[0] for t in tables]), wp.vec3)
        self.sample_rotation = dev(np.concatenate([t[1] for t in tables]), wp.quat)
        self.sample_scale = dev(np.concatenate([t[2] for t in tables]), wp.vec3)
        self.clip_sample_start = dev(np.asarray(clip_start, np.int32), wp.int32)
        self.clip_sample_count = dev(np.asarray(clip_samples, np.int32), wp.int32)
        self.clip_joint_count = dev(np.asarray(clip_joints, np.int32), wp.int32)
        self.clip_duration = dev(np.asarray(clip_duration, np.float32), wp.float32)
        self.clip_loop = dev(np.asarray(clip_loop, np.int32), wp.int32)
        self.instance_clip = dev(
            np.array([clip_index[(i.rig, i.clip)] for i in instances], np.int32), wp.int32)
        self.instance_clip_offset = dev(np.array([i.offset for i in instances], np.float32),
                                        wp.float32)
        self.instance_speed = dev(np.array([i.speed for i in instances], np.float32), wp.float32)
        roots = np.stack([i.transform for i in instances])
        self.instance_root = dev(roots.astype(np.float32), wp.mat44)
        # normals of a DQS instance are placed by P⁻ᵀ (the root's 3×3 block)
        self.instance_root_normal = dev(
            np.linalg.inv(roots[:, :3, :3]).transpose(0, 2, 1).astype(np.float32), wp.mat33)
        methods = [crowd.rig_method(i.rig) for i in instances]
        self.dqs = "dqs" in methods
        self.instance_dqs = dev(np.array([m == "dqs" for m in methods], np.int32), wp.int32)
        self.instance_vertex_start = dev(vertex_start.astype(np.int32), wp.int32)
        self.instance_joint_start = dev(joint_start[:-1].astype(np.int32), wp.int32)
        self.instance_rig_vertex_start = dev(
            np.array([rig_vertex_start[rig_index[i.rig]] for i in instances], np.int32), wp.int32)
        self.joint_parent = dev(parent, wp.int32)
        self.joint_instance = dev(joint_instance, wp.int32)
        self.joint_inverse_bind = dev(inverse_bind, wp.mat44)
        # per-frame buffers
        self.joint_local = wp.empty(joints, dtype=wp.mat44, device=device)
        self.joint_world = wp.empty(joints, dtype=wp.mat44, device=device)
        self.joint_skin = wp.empty(joints, dtype=wp.mat44, device=device)
        dq_joints = joints if self.dqs else 0
        self.joint_skeleton_skin = wp.empty(dq_joints, dtype=wp.mat44, device=device)
        self.dual_quats = DualQuatBuffers.allocate(dq_joints, device)
        self.joint_translations = wp.empty(joints, dtype=wp.vec3, device=device)
        self.joint_rotations = wp.empty(joints, dtype=wp.quat, device=device)
        self.joint_scales = wp.empty(joints, dtype=wp.vec3, device=device)
        vertices = int(vertex_start[-1])
        self.points = wp.empty(vertices, dtype=wp.vec3, device=device)
        self.normals = wp.empty(vertices if crowd.normals else 0, dtype=wp.vec3, device=device)
        self.time: float | None = None
        #: Vertices per skinning thread: runs on the CPU (one instance search per run),
        #: single vertices on CUDA (neighbouring threads write neighbouring vertices).
        self.vertex_run = VERTEX_RUN if device.is_cpu else 1

    @property
    def instance_count(self) -> int:
        return len(self.crowd.instances)

    @property
    def vertex_count(self) -> int:
        return int(self.vertex_start[-1])

    @property
    def joint_count(self) -> int:
        return int(self.joint_start[-1])

    @property
    def timeline(self) -> Timeline:
        return self.crowd.timeline

    def pose(self, time: FrameTime | float) -> None:
        """Sample every instance's clip and run FK at ``time`` (seconds); no allocation.

        DQS crowds also split the skeleton-space skinning matrices into dual quaternions
        (:func:`warpskin.kernels.skinning.convert_skin_dual_quats_kernel`, one launch).
        """
        seconds = float(time.seconds if isinstance(time, FrameTime) else time)
        k = crowd_kernels
        launch_elements(
            k.sample_crowd_pose_kernel, self.joint_count,
            inputs=[seconds, self.joint_instance, self.instance_joint_start, self.instance_clip,
                    self.instance_clip_offset, self.instance_speed, self.clip_sample_start,
                    self.clip_sample_count, self.clip_joint_count, self.clip_duration,
                    self.clip_loop, self.sample_translation, self.sample_rotation,
                    self.sample_scale],
            outputs=[self.joint_local, self.joint_translations, self.joint_rotations,
                     self.joint_scales],
            device=self.device,
        )
        self.update_world()
        self.time = seconds

    def update_world(self) -> None:
        """FK of :attr:`joint_local` (one launch; DQS crowds: one more for the dual quaternions).

        :meth:`pose` calls it; call it again after changing the local poses (IK).
        """
        k = crowd_kernels
        launch_elements(
            k.compute_crowd_joint_world_kernel, self.joint_count,
            inputs=[self.joint_parent, self.joint_instance, self.instance_root, self.joint_local,
                    self.joint_inverse_bind, int(self.dqs)],
            outputs=[self.joint_world, self.joint_skin, self.joint_skeleton_skin],
            device=self.device,
        )
        if self.dqs:
            dq = self.dual_quats
            launch_elements(
                skinning_kernels.convert_skin_dual_quats_kernel, self.joint_count,
                inputs=[self.joint_skeleton_skin, RIGID_TOLERANCE],
                outputs=[dq.real, dq.dual, dq.stretch, dq.rigid, dq.packed],
                device=self.device,
            )

    def skin(self) -> None:
        """Skin every instance's vertices with the current pose (one launch).

        Normals are skinned while the crowd's ``normals`` is True and were allocated at
        finalize (a crowd finalized without normals never writes them).
        """
        run = self.vertex_run
        with_normals = int(self.crowd.normals and self.normals.shape[0] > 0)
        if self.dqs:
            dq = self.dual_quats
            launch_elements(
                crowd_kernels.skin_crowd_dqs4_kernel, -(-self.vertex_count // run),
                inputs=[run, self.vertex_count, self.instance_vertex_start, self.instance_count,
                        self.instance_rig_vertex_start, self.instance_joint_start,
                        self.instance_dqs, self.instance_root, self.instance_root_normal,
                        self.rig_points, self.rig_normals, self.rig_joint_indices,
                        self.rig_joint_weights, self.joint_skin, dq.packed, dq.stretch, dq.rigid,
                        with_normals],
                outputs=[self.points, self.normals],
                device=self.device,
            )
            return
        launch_elements(
            crowd_kernels.skin_crowd_lbs4_kernel, -(-self.vertex_count // run),
            inputs=[run, self.vertex_count, self.instance_vertex_start, self.instance_count,
                    self.instance_rig_vertex_start, self.instance_joint_start, self.rig_points,
                    self.rig_normals, self.rig_joint_indices, self.rig_joint_weights,
                    self.joint_skin, with_normals],
            outputs=[self.points, self.normals],
            device=self.device,
        )

    def step(self, time: FrameTime | float) -> None:
        """Evaluate every instance at ``time`` (a FrameTime or seconds): 3 launches, 4 with DQS."""
        self.pose(time)
        self.skin()

    def instance_slice(self, index: int) -> slice:
        """The rows of instance ``index`` in :attr:`points` / :attr:`normals`."""
        return slice(int(self.vertex_start[index]), int(self.vertex_start[index + 1]))

    def joint_slice(self, index: int) -> slice:
        """The rows of instance ``index`` in the joint arrays."""
        return slice(int(self.joint_start[index]), int(self.joint_start[index + 1]))

    def instance_points(self, index: int) -> np.ndarray:
        """``(V_i, 3)`` float32 host copy of instance ``index``'s points (crowd space)."""
        return np.array(self.points[self.instance_slice(index)].numpy())  # CPU: a view otherwise

    def all_points(self) -> np.ndarray:
        """``(VN, 3)`` float32 host copy of every instance's points."""
        return np.array(self.points.numpy())
