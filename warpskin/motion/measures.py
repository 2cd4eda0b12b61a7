"""Measures of a retarget: how well bones follow their sources, and how much feet slide.

* :func:`bone_direction_angles`: per mapped bone (a mapped target joint to its nearest mapped
  descendant, whose sources are parent and descendant too) and per frame, the angle between
  the target's world bone direction and the source's (in the target's axes).
* :func:`foot_contacts` / :func:`foot_sliding`: frames where a foot joint is planted (low
  and slow), and the ground-plane distance it travels during them, to be divided by leg
  length so that skeletons of any size compare.
"""

from __future__ import annotations

import numpy as np

from .quats import qconj, qrotate
from .retarget import Retargeter, _is_descendant, _nearest_mapped_descendants, _up
from .sampling import ClipSamples, world_poses

__all__ = ["bone_direction_angles", "foot_contacts", "foot_sliding", "leg_length"]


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
            if not _is_descendant(src.parents, sk, s):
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


def leg_length(positions: np.ndarray, chain: list[int]) -> float:
    """Rest length of a joint chain (hip → knee → ankle): the sum of its segments."""
    return float(sum(np.linalg.norm(positions[b] - positions[a])
                     for a, b in zip(chain[:-1], chain[1:], strict=True)))


def foot_contacts(path: np.ndarray, up, dt: float, length: float, *,
                  height: float = 0.05, speed: float = 0.5) -> np.ndarray:
    """Frames where a foot is planted.

    Args:
        path: ``(F, 3)`` world positions of the foot joint.
        up: ``(3,)`` unit up vector.
        dt: Seconds between frames.
        length: Leg length (the unit of the thresholds).
        height: Highest height above the foot's lowest point, in leg lengths.
        speed: Highest ground-plane speed, in leg lengths per second.

    Returns:
        ``(F,)`` bool.
    """
    up = np.asarray(up, np.float64)
    h = path @ up
    ground = path - h[:, None] * up
    step = np.linalg.norm(np.diff(ground, axis=0), axis=1) / dt
    v = np.concatenate([step[:1], np.minimum(step[1:], step[:-1]), step[-1:]])
    return (h - h.min() <= height * length) & (v <= speed * length)


def foot_sliding(path: np.ndarray, contacts: np.ndarray, up) -> float:
    """Ground-plane distance the foot travels between consecutive contact frames (sum)."""
    up = np.asarray(up, np.float64)
    ground = path - (path @ up)[:, None] * up
    both = contacts[1:] & contacts[:-1]
    return float(np.linalg.norm(np.diff(ground, axis=0), axis=1)[both].sum())


def character_up(character) -> np.ndarray:
    """The character's unit up vector."""
    return _up(character)
