"""Scenes: meshes, deformer stacks and skeletons animated over a timeline.

A :class:`Scene` is a description on the host: one or more :class:`SceneObject` (a mesh, an
optional skinning deformer applied first, then a stack of deformers, a placement on its prim)
and a :class:`~warpskin.timeline.Timeline`. :meth:`Scene.finalize` binds every deformer on a
Warp device, uploading static data once, and returns a :class:`Model`; :meth:`Model.state`
allocates the per-frame buffers (a :class:`State`); :meth:`Evaluator.step` evaluates one frame
into a state and allocates nothing, so a frame can be captured with ``wp.ScopedCapture`` and
replayed.

Typical use::

    scene = Scene("wave", timeline=Timeline(48, 24.0))
    scene.add(Mesh.load("data/sphere.off"), deformers=[Wave(...)])
    model = scene.finalize("cpu")
    state = model.state()
    evaluator = Evaluator(model)
    for time in scene.timeline:
        evaluator.step(state, time)
        points = state.objects[0].points.numpy()
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import warp as wp

from .deform.base import Deformer, DeformerStack, SphereHelper
from .errors import SceneError
from .mesh import DeviceMesh, Mesh, get_device
from .names import identifier as prim_name  # re-exported: USD prim names of scene objects
from .timeline import FrameTime, Timeline

__all__ = [
    "Evaluator",
    "Model",
    "ModelObject",
    "ObjectState",
    "Scene",
    "SceneObject",
    "State",
    "prim_name",
]

_UP_AXES = ("Y", "Z")


@dataclass(eq=False)
class SceneObject:
    """One animated mesh of a scene.

    Attributes:
        name: Prim name (made USD-safe).
        mesh: The rest mesh, in its file's coordinates and vertex order.
        deformers: Deformers applied in order after the skinning (may be empty).
        skinning: A skeletal skinning deformer applied first (``warpskin.deform.skin.Skinning``),
            or None. Its ``skeleton``, ``weights`` and ``animation`` are exported as a UsdSkel rig.
        transform: ``(4, 4)`` placement of the mesh in the scene (column-vector convention),
            written on the prim, never applied to the points.
        display_color: Optional ``(V, 3)`` colours in ``[0, 1]`` (a ``displayColor`` primvar).
        normal_weighting: How vertex normals are weighted per frame (``"area"``, ``"angle"``,
            ``"uniform"``).
    """

    name: str
    mesh: Mesh
    deformers: list[Deformer] = field(default_factory=list)
    skinning: Deformer | None = None
    transform: np.ndarray = field(default_factory=lambda: np.eye(4))
    display_color: np.ndarray | None = None
    normal_weighting: str = "area"

    def __post_init__(self) -> None:
        self.name = prim_name(self.name)
        if not isinstance(self.mesh, Mesh):
            hint = (f" (load it first: Mesh.load({self.mesh!r}))"
                    if isinstance(self.mesh, (str, os.PathLike)) else "")
            raise SceneError(f"object {self.name!r}: mesh must be a warpskin Mesh, got "
                             f"{type(self.mesh).__name__}{hint}")
        if isinstance(self.deformers, (Deformer, str, bytes)) or not isinstance(
                self.deformers, Iterable):
            raise SceneError(
                f"object {self.name!r}: deformers must be a list of deformers, got a "
                f"{type(self.deformers).__name__} (wrap a single one: deformers=[...])"
            )
        self.deformers = list(self.deformers)
        for k, deformer in enumerate(self.deformers):
            if not isinstance(deformer, Deformer):
                raise SceneError(
                    f"object {self.name!r}: deformer {k} is a {type(deformer).__name__}, "
                    "not a warpskin Deformer"
                )
        if self.skinning is not None and not isinstance(self.skinning, Deformer):
            raise SceneError(f"object {self.name!r}: skinning must be a Deformer")
        transform = np.asarray(self.transform, dtype=np.float64)
        if transform.shape != (4, 4) or not np.isfinite(transform).all():
            raise SceneError(f"object {self.name!r}: transform must be a finite (4, 4) matrix")
        self.transform = transform
        if self.display_color is not None:
            color = np.asarray(self.display_color, dtype=np.float64)
            if color.shape != (self.mesh.vertex_count, 3):
                raise SceneError(
                    f"object {self.name!r}: display_color must have shape "
                    f"({self.mesh.vertex_count}, 3), got {color.shape}"
                )
            self.display_color = np.clip(color, 0.0, 1.0)

    @property
    def skin_only(self) -> bool:
        """True when the skinning is the only deformation (a UsdSkel rig reproduces it)."""
        return self.skinning is not None and not self.deformers


class Scene:
    """Meshes with deformers and skeletons, animated over a timeline.

    Args:
        name: Scene name (the USD default prim).
        timeline: Frames and fps; 48 frames at 24 fps by default.
        description: One line saying what the scene shows.
        up_axis: ``"Y"`` or ``"Z"`` (the USD stage's ``upAxis``).
        meters_per_unit: Scene units in metres (the USD stage's ``metersPerUnit``).
        objects: Initial objects; more with :meth:`add`.

    Raises:
        SceneError: On a bad up axis, unit or duplicate object name.
    """

    def __init__(
        self,
        name: str = "scene",
        *,
        timeline: Timeline | None = None,
        description: str = "",
        up_axis: str = "Y",
        meters_per_unit: float = 1.0,
        objects: Sequence[SceneObject] = (),
    ):
        if up_axis not in _UP_AXES:
            raise SceneError(f"up axis must be one of {_UP_AXES}, got {up_axis!r}")
        if not (np.isfinite(meters_per_unit) and meters_per_unit > 0):
            raise SceneError(f"meters per unit must be > 0, got {meters_per_unit}")
        self.name = prim_name(name)
        if timeline is not None and not isinstance(timeline, Timeline):
            raise SceneError(f"scene {self.name!r}: timeline must be a Timeline (e.g. "
                             f"Timeline(48, 24.0)), got {type(timeline).__name__}")
        self.timeline = timeline if timeline is not None else Timeline()
        self.description = description
        self.up_axis = up_axis
        self.meters_per_unit = float(meters_per_unit)
        self.objects: list[SceneObject] = []
        for obj in objects:
            self._append(obj)

    def add(
        self,
        mesh: Mesh,
        *,
        deformers: Sequence[Deformer] = (),
        skinning: Deformer | None = None,
        name: str | None = None,
        transform: np.ndarray | None = None,
        display_color: np.ndarray | None = None,
        normal_weighting: str = "area",
    ) -> SceneObject:
        """Add an animated mesh; see :class:`SceneObject` for the arguments. Returns it."""
        obj = SceneObject(
            name=name or getattr(mesh, "name", None) or "mesh",
            mesh=mesh,
            deformers=deformers,  # checked (and copied to a list) by SceneObject
            skinning=skinning,
            transform=np.eye(4) if transform is None else transform,
            display_color=display_color,
            normal_weighting=normal_weighting,
        )
        return self._append(obj)

    def _append(self, obj: SceneObject) -> SceneObject:
        if any(other.name == obj.name for other in self.objects):
            raise SceneError(f"scene {self.name!r}: two objects are named {obj.name!r}")
        self.objects.append(obj)
        return obj

    @property
    def vertex_count(self) -> int:
        """Total vertex count over all objects."""
        return sum(obj.mesh.vertex_count for obj in self.objects)

    @property
    def skeletal(self) -> bool:
        """True when at least one object is skinned by a skeleton."""
        return any(obj.skinning is not None for obj in self.objects)

    def finalize(self, device: wp.context.Device | str | None = None) -> Model:
        """Bind every deformer on ``device`` (static data uploaded once) and return the model.

        Raises:
            SceneError: If the scene has no object.
        """
        if not self.objects:
            raise SceneError(f"scene {self.name!r} has no object")
        owners: dict[int, str] = {}
        for obj in self.objects:
            for deformer in [obj.skinning, *obj.deformers]:
                if deformer is None:
                    continue
                other = owners.setdefault(id(deformer), obj.name)
                if other != obj.name:
                    raise SceneError(
                        f"scene {self.name!r}: one {type(deformer).__name__} deformer is used by "
                        f"objects {other!r} and {obj.name!r}; give each object its own"
                    )
        device = get_device(device)
        objects = []
        for obj in self.objects:
            device_mesh = obj.mesh.to_device(device)
            if obj.skinning is not None:
                obj.skinning.bind(obj.mesh, device)
            stack = DeformerStack(obj.deformers)
            stack.bind(obj.mesh, device)
            objects.append(ModelObject(obj, device_mesh, stack))
        return Model(self, device, objects)

    def __repr__(self) -> str:
        names = ", ".join(obj.name for obj in self.objects)
        return f"Scene({self.name!r}, objects=[{names}], frames={self.timeline.frame_count})"


@dataclass(eq=False)
class ModelObject:
    """A scene object bound on a device.

    Attributes:
        object: The host description.
        device_mesh: Rest points, faces and adjacency on the device.
        stack: The bound deformer stack.
    """

    object: SceneObject
    device_mesh: DeviceMesh
    stack: DeformerStack

    @property
    def skinning(self) -> Deformer | None:
        return self.object.skinning

    def helpers(self, time: FrameTime) -> list[SphereHelper]:
        """Every helper sphere of this object at ``time``: the skinning's, then the stack's.

        The one place listing an object's helpers (:meth:`Model.helpers` and the USD bake use
        it).
        """
        skinning = self.object.skinning
        own = skinning.helpers(time) if skinning is not None else []
        return list(own) + list(self.stack.helpers(time))


@dataclass(eq=False)
class ObjectState:
    """Per-frame device buffers of one object (allocated once by :meth:`Model.state`).

    Attributes:
        points: ``(V,)`` ``wp.vec3`` deformed positions of the current frame.
        normals: ``(V,)`` ``wp.vec3`` unit vertex normals of ``points``.
        skinned: ``(V,)`` ``wp.vec3`` skinned positions before the deformer stack, or None
            when the object has no skinning or no deformer after it.
    """

    points: wp.array
    normals: wp.array
    skinned: wp.array | None = None


@dataclass(eq=False)
class State:
    """Device buffers of every object for one frame.

    Attributes:
        objects: One :class:`ObjectState` per model object, in scene order.
        time: The frame last evaluated into this state, or None.
    """

    objects: list[ObjectState]
    time: FrameTime | None = None


class Model:
    """A scene bound on a device: static data uploaded, deformers bound.

    Built by :meth:`Scene.finalize`.
    """

    def __init__(self, scene: Scene, device: wp.context.Device, objects: list[ModelObject]):
        self.scene = scene
        self.device = device
        self.objects = objects

    @property
    def timeline(self) -> Timeline:
        return self.scene.timeline

    def state(self) -> State:
        """Allocate the per-frame buffers of every object."""
        states = []
        for obj in self.objects:
            v = obj.device_mesh.vertex_count
            skinned = None
            if obj.skinning is not None and obj.stack.deformers:
                skinned = wp.empty(v, dtype=wp.vec3, device=self.device)
            states.append(
                ObjectState(
                    points=wp.empty(v, dtype=wp.vec3, device=self.device),
                    normals=wp.empty(v, dtype=wp.vec3, device=self.device),
                    skinned=skinned,
                )
            )
        return State(states)

    def helpers(self, time: FrameTime) -> list[tuple[ModelObject, SphereHelper]]:
        """Helper spheres of every object at ``time`` (:meth:`ModelObject.helpers`), paired."""
        return [(obj, helper) for obj in self.objects for helper in obj.helpers(time)]


class Evaluator:
    """Evaluates frames of a model: skinning, then the deformer stack, then vertex normals.

    Args:
        model: The finalized scene.
    """

    def __init__(self, model: Model):
        self.model = model
        self._normals = [_normals_function(obj) for obj in model.objects]

    def step(self, state: State, time: FrameTime) -> None:
        """Evaluate ``time`` into ``state``; launches kernels only, allocates nothing."""
        for obj, buffers, normals in zip(self.model.objects, state.objects, self._normals):
            source = obj.device_mesh.points
            if obj.skinning is not None:
                target = buffers.skinned if buffers.skinned is not None else buffers.points
                obj.skinning.apply(source, target, time)
                source = target
            if obj.stack.deformers or obj.skinning is None:
                obj.stack.apply(source, buffers.points, time)
            normals(buffers.points, buffers.normals)
        state.time = time

    def frames(self, state: State, timeline: Timeline | None = None) -> Iterator[FrameTime]:
        """Step through every frame of ``timeline`` (the scene's by default), yielding each time.

        ``state`` holds the frame's result when the time is yielded.
        """
        for time in timeline or self.model.timeline:
            self.step(state, time)
            yield time


def _normals_function(obj: ModelObject) -> Any:
    """``f(points, normals_out)`` computing the object's vertex normals on its device."""
    from .normals import launch_vertex_normals, vertex_fans, weighting_code

    device_mesh = obj.device_mesh
    weighting = obj.object.normal_weighting
    weighting_code(weighting)  # reject an unknown weighting at finalize time, not per frame
    vertex_fans(device_mesh)  # built (and cached) now, so no step ever allocates, even captured

    def compute(points: wp.array, normals_out: wp.array) -> None:
        launch_vertex_normals(device_mesh, points, normals_out, weighting=weighting)

    return compute
