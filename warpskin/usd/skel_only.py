"""A skeleton and its clip without a mesh (motion capture): ``Skeleton`` + ``SkelAnimation``.

``warpskin bake x.bvh --format skel`` writes this. Layout (``/<character>`` is the default
prim)::

    /<character>            Xform
        /rig                SkelRoot
            /skeleton       Skeleton: joints, bind (= rest world) and rest transforms,
                            skel:animationSource → animation
            /animation      SkelAnimation: translations, rotations, scales at every frame
            /helpers        Xform, purpose guide
                /bones      BasisCurves: one 2-point curve per bone (parent → child joint)
                            and per BVH End Site (joint → site), time-sampled

Frame ``k`` samples clip time ``k / fps`` from the clip's start. Scales follow the rig writer
(:mod:`warpskin.usd.skel`): constant uniform scales float16 cannot hold are folded into the
translations and bind transforms, so the written skeleton poses exactly as warpskin's.
"""

from __future__ import annotations

import math
import os
import time as _time

import numpy as np
from pxr import Sdf, UsdGeom, UsdSkel

from ..atomic import atomic_write_path
from ..character import Character, CharacterError
from ..scene import prim_name
from .helpers import BoneCurvesWriter, bone_curve_points
from .result import BakeResult, save_stage, writing_result
from .skel import SkelAnimationWriter
from .stage import check_usd_path, create_stage

__all__ = ["write_skeleton_animation"]


def _positive(name: str, value) -> float:
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)
    if not (ok and math.isfinite(float(value)) and value > 0):
        raise CharacterError(f"{name} must be a finite number > 0, got {value!r}")
    return float(value)


def _end_site_points(character: Character, world: np.ndarray) -> np.ndarray:
    """``(..., E, 2, 3)`` segments joint → End Site for ``world`` ``(..., J, 4, 4)``."""
    sites = character.end_sites
    if not sites:
        return np.zeros(world.shape[:-3] + (0, 2, 3))
    joints = np.array([character.skeleton.index(name) for name in sites])
    offsets = np.array([np.append(np.asarray(v, float), 1.0) for v in sites.values()])
    at = world[..., joints, :, :]
    tips = np.einsum("...eab,eb->...ea", at, offsets)[..., :3]
    return np.stack([at[..., :3, 3], tips], axis=-2)


def write_skeleton_animation(
    character: Character,
    path: str | os.PathLike,
    *,
    clip: str | None = None,
    fps: float | None = None,
    frames: int | None = None,
    meters_per_unit: float | None = None,
    bones: bool = True,
) -> BakeResult:
    """Write ``character``'s skeleton and one clip as UsdSkel, atomically (no mesh).

    Args:
        character: The character (a BVH import has no mesh; meshes, if any, are not written).
        path: Output ``.usda`` / ``.usdc``.
        clip: Clip name (the first clip by default).
        fps: Frames per second (the clip's own rate, else 24).
        frames: Frame count (default ``round(duration · fps) + 1``).
        meters_per_unit: Stage ``metersPerUnit`` (default the character's; BVH files are often
            in centimetres, 0.01, or inches, 0.0254).
        bones: Also write the bones as guide curves (with BVH End Sites).

    Returns:
        A :class:`~warpskin.usd.result.BakeResult` (``format="skel"``, ``vertices=0``,
        ``evaluated=False``: nothing runs on a device).

    Raises:
        CharacterError: For an unknown clip or a bad fps, frame count or unit.
        OutputError: If the file cannot be written.
    """
    start = _time.perf_counter()
    path = check_usd_path(path)
    chosen = character.clip(clip)
    timeline = chosen.timeline(fps, frames)
    fps, frames = timeline.fps, timeline.frame_count
    units = _positive("meters_per_unit",
                      character.meters_per_unit if meters_per_unit is None else meters_per_unit)
    animation = chosen.animation
    result = BakeResult(path=path, format="skel", frames=frames, vertices=0, device="cpu",
                        evaluated=False, setup_seconds=_time.perf_counter() - start)
    if not character.meshes:
        result.notes.append(f"{character.name}: no mesh; skeleton and animation only")
    with writing_result(path, result, start), atomic_write_path(path) as tmp:
        name = prim_name(character.name)
        stage, root = create_stage(tmp, default_prim=name, fps=fps, start=0, end=frames - 1,
                                   up_axis=character.up_axis, meters_per_unit=units)
        root.SetDocumentation(f"{character.name}: clip {chosen.name!r} from "
                              f"{character.source or character.name}")
        _write(stage, root.GetPath().AppendChild("rig"), character, animation, timeline,
               bones, result)
        save_stage(stage, path, result)
        del stage
    return result


def _write(stage, path: Sdf.Path, character, animation, timeline, bones, result) -> None:
    skeleton = character.skeleton
    UsdSkel.Root.Define(stage, path)
    joints = SkelAnimationWriter(stage, path, skeleton, animation, constant_scales_once=True)
    parents = np.asarray(skeleton.parents)

    curves = None
    bone_count = int(np.count_nonzero(parents >= 0)) + len(character.end_sites)
    if bones and bone_count:
        helpers = UsdGeom.Xform.Define(stage, path.AppendChild("helpers"))
        helpers.CreatePurposeAttr(UsdGeom.Tokens.guide)
        rest_points = np.concatenate([
            bone_curve_points(skeleton.bind_world, parents).reshape(-1, 3),
            _end_site_points(character, skeleton.bind_world).reshape(-1, 3),
            skeleton.bind_positions,
        ])
        diagonal = float(np.linalg.norm(rest_points.max(axis=0) - rest_points.min(axis=0)))
        curves = BoneCurvesWriter(stage, helpers.GetPath().AppendChild("bones"), bone_count,
                                  width=0.004 * diagonal if diagonal > 0 else 0.01)

    frames = list(timeline)
    for first in range(0, len(frames), _BLOCK):
        t0 = _time.perf_counter()
        block = frames[first:first + _BLOCK]
        raw, stored = joints.sampler.sample_many(block)
        segments = None
        if curves is not None:  # FK of the block from the same sampled (t, r, s)
            world = skeleton.world_transforms(animation.local_matrices(*raw))
            segments = np.concatenate([bone_curve_points(world, parents),
                                       _end_site_points(character, world)], axis=-3)
        for k, time in enumerate(block):
            joints.write_sample(time.frame, tuple(values[k] for values in stored))
            if segments is not None:
                curves.write_frame(time.frame, segments[k])
        result.write_seconds += _time.perf_counter() - t0


#: Frames sampled at once (vectorized over the block: 1,024 frames of 31 joints hold 2 MB of
#: float64 world matrices).
_BLOCK = 1024
