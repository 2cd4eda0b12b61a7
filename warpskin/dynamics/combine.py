"""Several characters' springs in one model: one launch per stage over every chain of all of them.

:func:`simulate_animations` joins the characters' skeletons into one (every joint renamed
``r<k>_<name>``, each character's roots kept as roots), their clips into one animation and
their springs into one :class:`~.springs.SpringSet`, runs :func:`~.simulate.simulate_animation`
once and hands each character its own simulated animation back. Each chain only reads its own
character's joints, so the result equals simulating each character alone.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from ..animation import SkeletonAnimation
from ..skeleton import Skeleton
from ..timeline import Timeline
from .simulate import simulate_animation
from .springs import SpringError, SpringSet

__all__ = ["simulate_animations"]


def _prefixed(k: int, name: str | None) -> str | None:
    return None if name is None else f"r{k}_{name}"


def _combined(rigs: Sequence[tuple[Skeleton, SkeletonAnimation, SpringSet]]):
    names, parents, rest, tracks, chains, colliders, groups = [], [], [], {}, [], [], []
    units = {animation.time_unit for _, animation, _ in rigs}
    if len(units) != 1:
        raise SpringError(f"the clips mix time units {sorted(units)}; give them all in seconds")
    for k, (skeleton, animation, springs) in enumerate(rigs):
        if animation.skeleton is not skeleton:
            raise SpringError(f"rig {k}: the animation belongs to another skeleton")
        offset = len(names)
        names += [_prefixed(k, n) for n in skeleton.names]
        parents += [p + offset if p >= 0 else -1 for p in skeleton.parents]
        rest.append(skeleton.rest_local)
        for j, track in animation.tracks.items():
            tracks[_prefixed(k, skeleton.names[j])] = track
        first_collider, first_group = len(colliders), len(groups)
        colliders += [dataclasses.replace(c, joint=_prefixed(k, c.joint))
                      for c in springs.colliders]
        groups += [dataclasses.replace(g, colliders=[i + first_collider for i in g.colliders])
                   for g in springs.groups]
        for chain in springs.chains:
            chains.append(dataclasses.replace(
                chain, joints=[_prefixed(k, n) for n in chain.joints],
                center=_prefixed(k, chain.center),
                collider_groups=[g + first_group for g in chain.collider_groups]))
    skeleton = Skeleton(names, parents, np.concatenate(rest), single_root=False)
    animation = SkeletonAnimation(skeleton, tracks, time_unit=units.pop())
    return skeleton, animation, SpringSet(chains, colliders, groups)


def simulate_animations(
    rigs: Sequence[tuple[Skeleton, SkeletonAnimation, SpringSet]],
    timeline: Timeline,
    *,
    substeps: int = 1,
    settle: float = 0.0,
    device=None,
) -> list[SkeletonAnimation]:
    """Simulate every rig's springs in one model (see the module docstring).

    Args:
        rigs: ``(skeleton, animation, springs)`` per character (clips in one time unit).
        timeline: Frames and fps shared by all.
        substeps: Steps per frame.
        settle: Seconds simulated on the first pose before frame 0.
        device: Warp device.

    Returns:
        One simulated :class:`~warpskin.animation.SkeletonAnimation` per rig, on its own
        skeleton (as :func:`~.simulate.simulate_animation` returns for one).
    """
    if not rigs:
        return []
    skeleton, animation, springs = _combined(rigs)
    joined = simulate_animation(skeleton, animation, springs, timeline, substeps=substeps,
                                settle=settle, device=device)
    out = []
    for k, (own, clip, _) in enumerate(rigs):
        tracks = {}
        for name in own.names:
            track = joined.tracks.get(skeleton.index(_prefixed(k, name)))
            if track is not None:  # the clip's own track, or the simulated rotation keys
                tracks[name] = track
        out.append(SkeletonAnimation(own, tracks, time_unit=clip.time_unit))
    return out
