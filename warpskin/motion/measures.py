"""Measures of a retarget: how well bones follow their sources.

:func:`bone_direction_angles`: per mapped bone (a mapped target joint to its nearest mapped
descendant, whose sources are parent and descendant too) and per frame, the angle between the
target's world bone direction and the source's (in the target's axes).

Foot contacts and sliding (source vs target, before vs after foot locking) are measured by
:func:`warpskin.motion.footlock.detect_contacts` and :func:`~warpskin.motion.footlock.
foot_sliding`, the ones foot locking uses.
"""

from __future__ import annotations

import numpy as np

from .joints import is_ancestor
from .quats import qconj, qrotate
from .retarget import Retargeter, _nearest_mapped_descendants
from .sampling import ClipSamples, world_poses

__all__ = ["bone_direction_angles"]


def bone_direction_angles(retargeter: Retargeter, source: ClipSamples,
                          target: ClipSamples) -> tuple[list[str], np.ndarray]:
    """Angles between source and target world bone directions.

    Args:
        retargeter: The retarget that made ``target`` from ``source``.
        source: Source poses.
        target: Target poses at the same times.

    Returns:
        ``(bone names "joint->child", angles (F, B) radians)``.
    """
    src, dst = retargeter.source.skeleton, retargeter.target.skeleton
    pairs = retargeter.pairs
    _, ps = world_poses(src, source.rotations, source.translations)
    _, pt = world_poses(dst, target.rotations, target.translations)
    c_inv = qconj(retargeter._c)
    below = _nearest_mapped_descendants(dst.parents, pairs >= 0)
    names, angles = [], []
    for j in np.flatnonzero(pairs >= 0):
        for k in below[j]:
            s, sk = int(pairs[j]), int(pairs[k])
            if not is_ancestor(src.parents, s, sk):
                continue
            bt = pt[:, k] - pt[:, j]
            bs = qrotate(c_inv, ps[:, sk] - ps[:, s])
            nt, ns = np.linalg.norm(bt, axis=1), np.linalg.norm(bs, axis=1)
            if nt.min() < 1e-9 or ns.min() < 1e-9:
                continue
            cos = np.einsum("fk,fk->f", bt, bs) / (nt * ns)
            names.append(f"{dst.names[j]}->{dst.names[k]}")
            angles.append(np.arccos(np.clip(cos, -1.0, 1.0)))
    return names, np.stack(angles, axis=1) if angles else np.zeros((source.frame_count, 0))
