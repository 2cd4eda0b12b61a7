"""Retargeting: a clip of one skeleton played by another of other names, proportions and rest.

Rotations are transferred in world-aligned bone frames, relative to each skeleton's rest pose
(the FK of its ``rest_local``):

1. Rest alignment. For a target joint ``j`` played by source joint ``s``, its bones are the
   segments to its nearest mapped descendants ``k`` (``u_k`` in the target's rest, ``v_k`` =
   ``s`` to ``source(k)`` in the source's rest). ``A_j`` is the rotation best turning the
   ``u_k`` onto the ``v_k``: the shortest arc for one bone, the least-squares rotation of the
   unit directions (Kabsch) for several (hips: thighs and spine), identity for none (a leaf).
   A T-pose arm onto an A-pose arm is a 45° ``A_j``.
2. Per frame. With ``R_s(t)`` the source joint's world rotation and ``R⁰`` the rest world
   rotations, the target joint's world rotation is ``R_j(t) = C⁻¹ · R_s(t) · R⁰_s⁻¹ · A_j ·
   C · R⁰_j`` (``C`` turns the target's up axis onto the source's): each mapped bone turns
   away from its rest exactly as its source bone does, so it points where the source bone
   points. Local rotations follow from the target's own parents.
3. Intermediate target joints the source lacks (the target's joints between a mapped joint
   and its one mapped descendant, e.g. a second spine joint) share the rotation: their world
   change from rest is the slerp of the two mapped joints' changes, by depth.
4. Unmapped joints keep their rest local transforms; every joint keeps its rest translation
   (the target's proportions) except the hips: their world position is the target's rest
   position plus the source hips' displacement from rest times ``root_scale``, the ratio of
   the hip heights (hips above the lowest rest joint or BVH End Site, along each up axis).

The map is symmetric: retargeting back (B → A with the inverse map) gives ``A_j⁻¹`` and
``1 / root_scale``, so A → B → A returns A's clip (the round trip test, ``docs/MOTION.md``).
Everything is vectorized over frames (numpy float64): the CMU walk's 2,752 frames onto the
shared human take about 0.1 s (``docs/BENCHMARKS.md``).
"""

from __future__ import annotations

import dataclasses
import os

import numpy as np

from ..character import Character, Clip
from ..transforms import quat_from_matrix, quat_sign_continuous
from .errors import MotionError
from .joints import is_ancestor, up_vector
from .mapping import JointMapping, joint_roles, load_joint_map, map_joints
from .quats import qconj, qmul, qrotate, qslerp, rotation_between
from .sampling import ClipSamples, clip_from_samples, sample_clip, world_poses

__all__ = ["Retargeter", "character_with_clip", "hip_height", "retarget"]

def _up(character: Character) -> np.ndarray:
    return up_vector(character.up_axis)


def _rest_world(character: Character, rest_trs=None) -> tuple[np.ndarray, np.ndarray]:
    """Rest world rotations ``(J, 4)`` (scales left out) and positions ``(J, 3)``."""
    skel = character.skeleton
    t, r, _ = skel.rest_trs() if rest_trs is None else rest_trs
    rotations, _ = world_poses(skel, r[None], t[None])
    positions = skel.world_transforms(skel.rest_local)[:, :3, 3]
    return rotations[0], positions


def _end_site_positions(character: Character) -> np.ndarray:
    skel = character.skeleton
    world = skel.world_transforms(skel.rest_local)
    points = [world[skel.index(n)] @ np.append(np.asarray(v, float), 1.0)
              for n, v in character.end_sites.items() if n in skel.names]
    return np.array(points)[:, :3] if points else np.zeros((0, 3))


def hip_height(character: Character, hips: int, positions: np.ndarray | None = None) -> float:
    """Rest height of joint ``hips`` above the lowest rest joint or End Site (up axis).

    Falls back to the skeleton's rest height when the hips are its lowest point, and to 1.

    Args:
        character: The character.
        hips: Stored index of its hips joint.
        positions: ``(J, 3)`` rest world joint positions, if known.
    """
    up = _up(character)
    if positions is None:
        _, positions = _rest_world(character)
    heights = np.concatenate([positions, _end_site_positions(character)]) @ up
    height = float(positions[hips] @ up - heights.min())
    if height <= 1e-9 * max(1.0, float(np.abs(heights).max())):
        height = float(heights.max() - heights.min())
    return height if height > 0 else 1.0


def _best_rotation(us: list[np.ndarray], vs: list[np.ndarray]) -> np.ndarray:
    """Unit quaternion best turning directions ``us`` onto ``vs`` (see the module doc)."""
    if not us:
        return np.array([0.0, 0.0, 0.0, 1.0])
    if len(us) == 1:
        return rotation_between(us[0], vs[0])
    a = np.array([u / np.linalg.norm(u) for u in us])
    b = np.array([v / np.linalg.norm(v) for v in vs])
    h = a.T @ b
    w, sing, vt = np.linalg.svd(h)
    if sing[1] < 1e-9 * max(sing[0], 1e-300):  # all bones on one line: the shortest arc
        return rotation_between(a.sum(0), b.sum(0))
    d = np.sign(np.linalg.det(vt.T @ w.T)) or 1.0
    rot = vt.T @ np.diag([1.0, 1.0, d]) @ w.T
    return quat_from_matrix(rot)


def _up_conversion(source: Character, target: Character) -> np.ndarray:
    """Quaternion ``C`` turning the target's up axis onto the source's."""
    return rotation_between(_up(target), _up(source))


def _nearest_mapped_descendants(parents: np.ndarray, mapped: np.ndarray) -> list[list[int]]:
    """For each joint, the first mapped joints below it on every branch."""
    count = len(parents)
    children: list[list[int]] = [[] for _ in range(count)]
    for j, p in enumerate(parents):
        if p >= 0:
            children[p].append(j)
    out: list[list[int]] = [[] for _ in range(count)]
    for j in range(count - 1, -1, -1):  # children after parents: fill bottom-up
        for c in children[j]:
            out[j].extend([c] if mapped[c] else out[c])
    return out


def character_with_clip(character: Character, clip: Clip) -> Character:
    """A shallow copy of ``character`` whose only clip is ``clip`` (for bakes and writers)."""
    return dataclasses.replace(character, clips=[clip])


class Retargeter:
    """The constant part of a retarget: joint map, rest alignments, root scale.

    Args:
        source: The character whose clips are retargeted (anything
            :func:`~warpskin.importers.load_character` reads).
        target: The character that plays them (meshes optional: a bare skeleton works).
        mapping: None (automatic, :func:`~warpskin.motion.auto_map`), a ``{target: source}``
            dict applied over the automatic map, a TOML map file path (the same) or a
            :class:`~warpskin.motion.mapping.JointMapping` used as is.

    Attributes:
        mapping: The :class:`~warpskin.motion.mapping.JointMapping` (mapped, left out, why).
        root_scale: Target hip height / source hip height.
        hips: ``(target joint, source joint)`` names of the pair carrying the root motion.
        shared: Target joints that share their neighbours' rotations (intermediates).

    Raises:
        MotionError: For a bad map, or a map with no joint in common.
    """

    def __init__(self, source: Character, target: Character, mapping=None):
        self.source, self.target = source, target
        src, dst = source.skeleton, target.skeleton
        if isinstance(mapping, JointMapping):
            self.mapping = mapping
        elif mapping is None or isinstance(mapping, dict):
            self.mapping = map_joints(src, dst, mapping)
        elif isinstance(mapping, (str, os.PathLike)):
            self.mapping = map_joints(src, dst, load_joint_map(mapping), where=str(mapping))
        else:
            raise MotionError(f"mapping must be None, a dict, a TOML path or a JointMapping, "
                              f"got {type(mapping).__name__}")
        if not self.mapping.mapped:
            raise MotionError(f"no joint of {source.name!r} maps onto {target.name!r}; give a "
                              "joint map ([joints] target = \"source\")")
        count = dst.joint_count
        self.pairs = np.full(count, -1, dtype=np.int64)
        for t, s in self.mapping.mapped.items():
            self.pairs[dst.index(t)] = src.index(s)
        mapped = self.pairs >= 0
        self._c = _up_conversion(source, target)
        self._dst_rest_trs = dst.rest_trs()
        src_rot, src_pos = _rest_world(source)
        dst_rot, dst_pos = _rest_world(target, self._dst_rest_trs)
        self._src_rest_rot, self._src_rest_pos = src_rot, src_pos
        self._dst_rest_rot, self._dst_rest_pos = dst_rot, dst_pos
        below = _nearest_mapped_descendants(dst.parents, mapped)
        c_dst_pos = qrotate(self._c, dst_pos)
        self._offset = np.tile([0.0, 0.0, 0.0, 1.0], (count, 1))
        for j in np.flatnonzero(mapped):
            s = int(self.pairs[j])
            us, vs = [], []
            for k in below[j]:
                sk = int(self.pairs[k])
                if not is_ancestor(src.parents, s, sk):
                    continue
                u, v = c_dst_pos[k] - c_dst_pos[j], src_pos[sk] - src_pos[s]
                if np.linalg.norm(u) > 1e-12 and np.linalg.norm(v) > 1e-12:
                    us.append(u)
                    vs.append(v)
            align = _best_rotation(us, vs)
            self._offset[j] = qmul(qmul(qconj(src_rot[s]), align), qmul(self._c, dst_rot[j]))
        # intermediates: an unmapped joint between a mapped ancestor and one mapped descendant
        depth = dst.depths
        self._shared: dict[int, tuple[int, int, float]] = {}
        ancestor = np.full(count, -1, dtype=np.int64)
        for j, p in enumerate(dst.parents):
            if p >= 0:
                ancestor[j] = p if mapped[p] else ancestor[p]
        for j in np.flatnonzero(~mapped):
            a = int(ancestor[j])
            if a >= 0 and len(below[j]) == 1:
                k = below[j][0]
                w = (depth[j] - depth[a]) / (depth[k] - depth[a])
                self._shared[int(j)] = (a, int(k), float(w))
            elif a >= 0 and len(below[j]) > 1:
                self.mapping.unmapped_target[dst.names[j]] = (
                    "a branch between mapped joints: keeps its rest under its parent")
        self.shared = [dst.names[j] for j in self._shared]
        for name in self.shared:
            self.mapping.unmapped_target[name] = "between mapped joints: shares their rotation"
        # the root motion pair: the target's hips slot if mapped, else the top mapped joint
        roles = joint_roles(dst)
        hips = [j for j in np.flatnonzero(mapped) if roles.get(j) and roles[j].role == "hips"]
        h = min(hips or np.flatnonzero(mapped).tolist(), key=lambda j: (depth[j], j))
        self._hips = (int(h), int(self.pairs[h]))
        self.hips = (dst.names[h], src.names[self._hips[1]])
        self._needs_world = np.zeros(count, bool)  # animated joints and their ancestors
        for j in self.animated_joints():
            while j >= 0 and not self._needs_world[j]:
                self._needs_world[j] = True
                j = int(dst.parents[j])
        self._hips_chain = np.zeros(count, bool)
        a = int(dst.parents[h])
        while a >= 0:
            self._hips_chain[a] = True
            a = int(dst.parents[a])
        self.root_scale = (hip_height(target, self._hips[0], dst_pos)
                           / hip_height(source, self._hips[1], src_pos))

    def report(self) -> dict:
        """JSON-ready: ``mapped``, ``unmapped_target``, ``unmapped_source``, ``root_scale``."""
        out = self.mapping.report()
        out["root_scale"] = self.root_scale
        return out

    def target_samples(self, samples: ClipSamples) -> ClipSamples:
        """The target's local poses for source poses ``samples`` (same times)."""
        src, dst = self.source.skeleton, self.target.skeleton
        frames = samples.frame_count
        h, hs = self._hips
        src_rot, src_pos = world_poses(src, samples.rotations, samples.translations,
                                       positions_of=[hs])
        rest_t, rest_r, rest_s = self._dst_rest_trs
        c_inv = qconj(self._c)
        world_r = np.empty((frames, dst.joint_count, 4))
        world_p = np.empty((frames, dst.joint_count, 3))
        local_r = np.repeat(rest_r[None], frames, axis=0)
        local_t = np.repeat(rest_t[None], frames, axis=0)
        hips_pos = self._dst_rest_pos[h] + self.root_scale * qrotate(
            c_inv, src_pos[:, hs] - self._src_rest_pos[hs])
        identity_c = bool(np.allclose(self._c, (0.0, 0.0, 0.0, 1.0), rtol=0, atol=0))
        mapped_world: dict[int, np.ndarray] = {}

        def mapped_rotation(j: int) -> np.ndarray:
            """World rotation of mapped joint ``j`` (module docstring, step 2)."""
            if j not in mapped_world:
                rot = qmul(src_rot[:, int(self.pairs[j])], self._offset[j])
                mapped_world[j] = rot if identity_c else qmul(c_inv, rot)
            return mapped_world[j]

        def change(j: int) -> np.ndarray:
            return qmul(mapped_rotation(j), qconj(self._dst_rest_rot[j]))

        for j, p in enumerate(dst.parents):
            if not self._needs_world[j]:
                continue  # a rest joint with nothing animated below it
            animated = self.pairs[j] >= 0 or j in self._shared
            if self.pairs[j] >= 0:
                world_r[:, j] = mapped_rotation(j)
            elif j in self._shared:
                a, k, w = self._shared[j]
                world_r[:, j] = qmul(qslerp(change(a), change(k), w), self._dst_rest_rot[j])
            else:
                world_r[:, j] = qmul(world_r[:, p], rest_r[j]) if p >= 0 else rest_r[j]
            if animated:
                local_r[:, j] = world_r[:, j] if p < 0 else qmul(qconj(world_r[:, p]),
                                                                 world_r[:, j])
            if j == h:
                if p < 0:
                    local_t[:, j] = hips_pos
                else:
                    local_t[:, j] = qrotate(qconj(world_r[:, p]), hips_pos - world_p[:, p])
            elif self._hips_chain[j]:  # only the hips' ancestors' positions are needed
                world_p[:, j] = local_t[:, j] if p < 0 else (
                    world_p[:, p] + qrotate(world_r[:, p], local_t[:, j]))
        scales = np.repeat(rest_s[None], frames, axis=0)
        return ClipSamples(dst, samples.times, local_t, quat_sign_continuous(local_r), scales)

    def animated_joints(self) -> list[int]:
        """Stored indices of the target joints the retargeted clip animates."""
        return sorted(set(np.flatnonzero(self.pairs >= 0).tolist()) | set(self._shared)
                      | {self._hips[0]})

    def clip(self, clip: str | Clip | None = None, *, fps: float | None = None,
             frames: int | None = None, name: str | None = None) -> Clip:
        """The source ``clip`` (name, Clip, None: the first) retargeted onto the target.

        Args:
            clip: A clip of the source.
            fps: Samples per second (default the clip's own rate, else 24).
            frames: Sample count (default ``round(duration · fps) + 1``).
            name: Name of the result (default the source clip's).

        Returns:
            A :class:`~warpskin.character.Clip` of the target's skeleton, one key per sample.
        """
        chosen = clip if isinstance(clip, Clip) else self.source.clip(clip)
        if chosen.animation.skeleton is not self.source.skeleton:
            raise MotionError(f"clip {chosen.name!r} animates another skeleton than the "
                              f"source {self.source.name!r}")
        samples = sample_clip(chosen, fps=fps, frames=frames)
        out = self.target_samples(samples)
        timeline = chosen.timeline(fps, frames)
        return clip_from_samples(name or chosen.name, out, joints=self.animated_joints(),
                                 translated=[self._hips[0]], frame_rate=timeline.fps)


def retarget(source: Character, target: Character, clip: str | Clip | None = None,
             mapping=None, *, fps: float | None = None, frames: int | None = None) -> Clip:
    """``source``'s ``clip`` retargeted onto ``target``'s skeleton (see the module docstring).

    Args:
        source: The character the motion comes from (BVH, glTF, UsdSkel ...).
        target: The character that plays it; ``target.scene(...)``, bakes and crowds take the
            result (``character_with_clip(target, clip)``).
        clip: The source clip (name or :class:`Clip`; the first by default).
        mapping: None (automatic), ``{target: source}`` overrides, a TOML map path or a
            :class:`~warpskin.motion.mapping.JointMapping`.
        fps: Samples per second (the clip's own rate by default).
        frames: Sample count (default: the clip's whole duration).

    Returns:
        A :class:`~warpskin.character.Clip` of ``target.skeleton``.
    """
    return Retargeter(source, target, mapping).clip(clip, fps=fps, frames=frames)

