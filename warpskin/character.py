"""One model of a rigged character, whatever file it came from.

A :class:`Character` is meshes + one skeleton + a skin binding per mesh + named clips. The
importers (glTF 2.0, UsdSkel, BVH: :func:`warpskin.importers.load_character`) all return one, and
:meth:`Character.scene` turns it into a :class:`~warpskin.scene.Scene` for a clip at an fps,
so that Python users and ``warpskin bake RIG`` run the same code.

Conventions:
    - Clip time is in seconds from the clip's start: an imported clip whose keys start at
      ``t0`` is stored with its keys shifted by ``−t0`` (``Clip.start`` keeps ``t0``), and
      frame ``k`` of a bake at ``fps`` samples clip time ``k / fps``.
    - The file's coordinates and units are kept (glTF: Y-up, metres); ``up_axis`` and
      ``meters_per_unit`` go to the USD stage.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .animation import SkeletonAnimation
from .blendshapes import BlendShape, MorphWeights
from .errors import ParamError, WarpskinError
from .mesh import Mesh
from .skeleton import Skeleton
from .timeline import MAX_FRAMES, Timeline
from .weights import SkinWeights

__all__ = [
    "Character",
    "CharacterError",
    "CharacterWarning",
    "Clip",
    "NoRigError",
    "SkinBinding",
]

#: Weight sources a bake can use: the file's own, or warpskin's automatic ones.
WEIGHT_SOURCES = ("file", "distance", "heat")


class CharacterError(WarpskinError, ValueError):
    """A rig file that cannot be imported, or a request it cannot serve (unknown clip ...)."""


class NoRigError(CharacterError):
    """A valid file that holds no rig (a glTF without skins): read it as a plain mesh."""


class CharacterWarning(UserWarning):
    """An import that goes on without part of the file (morph targets, materials ...)."""


@dataclass(eq=False)
class SkinBinding:
    """One mesh of a character and how it is bound to the skeleton.

    Attributes:
        name: Prim name of the mesh.
        mesh: The mesh in bind pose, in skeleton space.
        weights: The file's skin weights (``(V, K)``, stored joint indices), or None when the
            file has none (automatic weights are then computed at bind time).
        transform: ``(4, 4)`` placement of the mesh prim (identity for glTF skinned meshes:
            the spec ignores a skinned mesh node's own transform).
        attributes: The file's custom vertex attributes (glTF ``_NAME``), ``(V,)`` or
            ``(V, C)`` float64, e.g. a painted jiggle weight map
            (:func:`warpskin.dynamics.add_jiggle`).
        method: The file's skinning method (``"lbs"``/``"dqs"``: UsdSkel
            ``skel:skinningMethod``), or None when the file does not say (glTF: LBS).
        blend_shapes: The mesh's blend shapes (glTF morph targets), applied before skinning.
        default_weights: ``(S,)`` their weights where a clip does not animate them (glTF's
            mesh or node ``weights``; zeros when the file gives none).
    """

    name: str
    mesh: Mesh
    weights: SkinWeights | None = None
    transform: np.ndarray = field(default_factory=lambda: np.eye(4))
    attributes: dict[str, np.ndarray] = field(default_factory=dict)
    method: str | None = None
    blend_shapes: list[BlendShape] = field(default_factory=list)
    default_weights: np.ndarray | None = None


@dataclass(eq=False)
class Clip:
    """A named animation of the character's skeleton.

    Attributes:
        name: Clip name (unique within the character).
        animation: Joint tracks with ``time_unit="seconds"``, time from the clip's start.
        duration: Length in seconds (the last key's time from the start; 0 for a pose).
        start: Time of the clip's first key in the source file (seconds).
        frame_rate: The source's own sample rate (frames per second), when it has one.
        morph_weights: ``{mesh name: MorphWeights}``: the blend-shape weights the clip
            animates, per :class:`SkinBinding` name (time from the clip's start).
    """

    name: str
    animation: SkeletonAnimation
    duration: float
    start: float = 0.0
    frame_rate: float | None = None
    morph_weights: dict[str, MorphWeights] = field(default_factory=dict)

    def default_frames(self, fps: float) -> int:
        """Frames ``0 .. round(duration · fps)``: that count plus one."""
        return int(round(self.duration * fps)) + 1

    def timeline(self, fps: float | None = None, frames: int | None = None) -> Timeline:
        """The bake timeline: frame ``k`` samples clip time ``k / fps``.

        Args:
            fps: Frames per second (the clip's own rate, else 24).
            frames: Frame count (default :meth:`default_frames`).

        Raises:
            CharacterError: For an fps or frame count :class:`~warpskin.timeline.Timeline`
                refuses, or more than :data:`~warpskin.timeline.MAX_FRAMES` frames (given, or
                the default of a long clip).
        """
        try:
            rate = Timeline(1, (self.frame_rate or 24.0) if fps is None else fps).fps
        except ParamError as exc:
            raise CharacterError(str(exc)) from None
        if frames is None:
            span = self.duration * rate
            if not (math.isfinite(span) and span < MAX_FRAMES):
                count = f"{int(round(span)) + 1} frames" if math.isfinite(span) else "no end"
                raise CharacterError(
                    f"clip {self.name!r} lasts {self.duration:g} s: {count} at {rate:g} fps, more "
                    f"than a bake takes (at most {MAX_FRAMES}); give --frames or a lower --fps"
                )
            frames = self.default_frames(rate)
        elif isinstance(frames, numbers.Real) and not isinstance(frames, bool) and \
                frames > MAX_FRAMES:  # other bad counts: the Timeline's own errors
            raise CharacterError(f"frame count must be at most {MAX_FRAMES}, got {frames}")
        try:
            return Timeline(frames, rate)
        except ParamError as exc:
            raise CharacterError(str(exc)) from None


@dataclass(eq=False)
class Character:
    """Meshes on one skeleton with named clips.

    Attributes:
        name: Character name (the USD default prim).
        skeleton: The skeleton (bind pose = rest pose of its joints).
        meshes: One :class:`SkinBinding` per mesh (empty for motion capture: BVH).
        clips: Named clips in file order.
        source: The file it came from.
        up_axis: ``"Y"`` or ``"Z"``.
        meters_per_unit: Units of the file, in metres.
        end_sites: ``{joint name: (3,) offset}`` of bone ends that are not joints (BVH
            ``End Site``), in the joint's frame; drawn as bone curves only.
        source_names: ``{joint name: name in the file}`` where the file's names were not
            unique identifiers (glTF node names may be anything; unnamed nodes are
            ``"node <index>"``).
        springs: Spring bones (:class:`warpskin.dynamics.SpringSet`, from a file's
            ``VRMC_springBone`` extension or set by hand), or None.
    """

    name: str
    skeleton: Skeleton
    meshes: list[SkinBinding] = field(default_factory=list)
    clips: list[Clip] = field(default_factory=list)
    source: Path | None = None
    up_axis: str = "Y"
    meters_per_unit: float = 1.0
    end_sites: dict[str, np.ndarray] = field(default_factory=dict)
    source_names: dict[str, str] = field(default_factory=dict)
    springs: Any = None

    @property
    def joint_count(self) -> int:
        return self.skeleton.joint_count

    @property
    def vertex_count(self) -> int:
        return sum(b.mesh.vertex_count for b in self.meshes)

    @property
    def max_influences(self) -> int:
        """Largest number of non-zero influences on one vertex over all meshes (0 if none)."""
        best = 0
        for binding in self.meshes:
            if binding.weights is not None and binding.weights.vertex_count:
                best = max(best, int((binding.weights.joint_weights > 0).sum(axis=1).max()))
        return best

    def _where(self) -> str:
        return str(self.source) if self.source is not None else self.name

    def clip_timeline(self, clip: str | Clip | None = None, fps: float | None = None,
                      frames: int | None = None) -> Timeline:
        """:meth:`Clip.timeline` of ``clip`` (a :class:`Clip` or a name); errors name the file.

        Raises:
            CharacterError: For an unknown clip, or what :meth:`Clip.timeline` refuses.
        """
        chosen = clip if isinstance(clip, Clip) else self.clip(clip)
        try:
            return chosen.timeline(fps, frames)
        except CharacterError as exc:
            raise CharacterError(f"{self._where()}: {exc}") from None

    def clip(self, name: str | None = None) -> Clip:
        """The clip called ``name`` (the first clip when None).

        Raises:
            CharacterError: If there is no such clip; the message lists the clips.
        """
        if not self.clips:
            if name is None:
                return Clip("rest", SkeletonAnimation(self.skeleton, time_unit="seconds"), 0.0)
            raise CharacterError(f"{self._where()}: has no animation clip (asked for {name!r})")
        if name is None:
            return self.clips[0]
        for clip in self.clips:
            if clip.name == name:
                return clip
        names = ", ".join(repr(c.name) for c in self.clips)
        raise CharacterError(f"{self._where()}: no clip named {name!r}; clips: {names}")

    def info(self) -> dict:
        """The ``"rig"`` block of ``warpskin info --json``."""
        return {
            "joints": self.joint_count,
            "max_influences": self.max_influences,
            "clips": [{"name": c.name, "duration": c.duration} for c in self.clips],
            "blend_shapes": [{"mesh": b.name, "name": shape.name, "vertices": len(shape.indices)}
                             for b in self.meshes for shape in b.blend_shapes],
        }

    def scene(
        self,
        clip: str | None = None,
        *,
        fps: float | None = None,
        frames: int | None = None,
        method: str | None = None,
        weights: str = "file",
        weight_options: dict | None = None,
    ):
        """A :class:`~warpskin.scene.Scene` playing ``clip`` at ``fps``.

        Args:
            clip: Clip name (first clip by default).
            fps: Frames per second (the clip's own rate, else 24).
            frames: Frame count (default ``round(duration · fps) + 1``).
            method: ``"lbs"`` or ``"dqs"``; None: each mesh's file method, else ``"lbs"``.
            weights: ``"file"`` (the file's weights) or an automatic method (``"distance"``,
                ``"heat"``: bone heat, :func:`warpskin.heat.compute_heat_weights`).
            weight_options: Extra keyword arguments for the automatic weights.

        Raises:
            CharacterError: For an unknown clip or weight source, or a character without mesh.
        """
        from .deform.skin import Skinning
        from .scene import Scene

        if not self.meshes:
            raise CharacterError(
                f"{self._where()}: has no mesh (motion only): write it with --format skel"
            )
        chosen = self.clip(clip)
        if weights not in WEIGHT_SOURCES:
            raise CharacterError(
                f"unknown weight source {weights!r}; expected one of {list(WEIGHT_SOURCES)}"
            )
        timeline = self.clip_timeline(chosen, fps, frames)
        scene = Scene(
            f"{self.name}_{chosen.name}" if self.clips else self.name,
            timeline=timeline,
            description=f"{self.name}: clip {chosen.name!r} imported from {self._where()}",
            up_axis=self.up_axis,
            meters_per_unit=self.meters_per_unit,
        )
        shared = [None] * len(self.meshes)
        if weights == "heat":  # one surface: seams between the meshes welded for the solve
            from .heat import compute_shared_heat_weights

            shared = compute_shared_heat_weights(
                [b.mesh for b in self.meshes], self.skeleton, **dict(weight_options or {})
            )
        for binding, computed in zip(self.meshes, shared, strict=True):
            use_file = weights == "file" and binding.weights is not None
            shape_weights = chosen.morph_weights.get(binding.name, binding.default_weights)
            skinning = Skinning(
                self.skeleton,
                chosen.animation,
                binding.weights if use_file else computed,
                method=method or binding.method or "lbs",
                weight_options=weight_options,
                blend_shapes=binding.blend_shapes,
                blend_weights=shape_weights if binding.blend_shapes else None,
            )
            scene.add(binding.mesh, skinning=skinning, name=binding.name,
                      transform=binding.transform)
        return scene
