"""Clip layering: crossfades, sequences, additive layers and time warps of one skeleton's clips.

Every function samples its input clips at a rate (``fps``: the inputs' highest frame rate,
else 30), combines the poses per joint and returns a new :class:`~warpskin.character.Clip`
with one key per sample, which ``Character.scene``, bakes, crowds and the USD writers take like
an imported clip. Per joint, rotations blend by slerp (shortest arc), translations and scales
linearly.

Root motion: the translation of the skeleton's root joints is continuous across a seam. When
clip ``b`` starts after ``a`` (:func:`crossfade`, :func:`sequence`) or a looping clip starts a
new cycle (:func:`warp` with ``loop="loop"``), its root path is shifted in the ground plane
(perpendicular to ``up_axis``) so that it starts where the previous one is, instead of jumping
back to the clip's own start position; heights are kept.

* :func:`crossfade` ``(a, b, start, duration)``: ``a`` from 0; ``b`` starts at ``start``
  (seconds of ``a``) and blends in over ``duration`` with a smoothstep weight.
* :func:`sequence` ``([a, b, c], crossfade=0.3)``: one after the other, each crossfading into
  the next over its last ``crossfade`` seconds (0: a cut, still root-continuous).
* :func:`additive` ``(base, layer, reference=0.0)``: ``layer`` minus its reference pose
  (its pose at a time, the skeleton's rest, or another clip's first pose), added onto
  ``base``: ``q = q_base ⊗ (q_ref⁻¹ ⊗ q_layer)^weight``, ``t = t_base + weight (t_layer −
  t_ref)``, ``s = s_base · (s_layer / s_ref)^weight``.
* :func:`warp` ``(clip, speed=, offset=, loop=)``: clip time
  ``offset + speed · τ``, held at the ends, looped (``"loop"``) or played back and forth
  (``"pingpong"``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..character import Clip
from .errors import MotionError
from .joints import up_index
from .quats import qconj, qmul, qslerp
from .sampling import ClipSamples, clip_from_samples, sample_clip

__all__ = ["additive", "crossfade", "sequence", "sequence_clips", "smoothstep", "warp"]

LOOP_MODES = (None, "loop", "pingpong")


def smoothstep(u):
    """``3u² − 2u³`` on ``u`` clipped to ``[0, 1]``: a blend weight with zero slope at its ends."""
    u = np.clip(np.asarray(u, np.float64), 0.0, 1.0)
    return u * u * (3.0 - 2.0 * u)


def _rate(clips: Sequence[Clip], fps: float | None) -> float:
    if fps is not None:
        fps = float(fps)
        if not (np.isfinite(fps) and fps > 0):
            raise MotionError(f"fps must be a finite number > 0, got {fps}")
        return fps
    rates = [c.frame_rate for c in clips if c.frame_rate]
    return float(max(rates)) if rates else 30.0


def _times(duration: float, fps: float) -> np.ndarray:
    return np.arange(int(round(duration * fps)) + 1) / fps


def _same_skeleton(a: Clip, b: Clip) -> None:
    if a.animation.skeleton is not b.animation.skeleton:
        sa, sb = a.animation.skeleton, b.animation.skeleton
        if sa.names != sb.names or not np.array_equal(sa.parents, sb.parents):
            raise MotionError(f"clips {a.name!r} and {b.name!r} animate different skeletons")


def _ground(vectors: np.ndarray, up_axis: str) -> np.ndarray:
    """``vectors`` ``(..., 3)`` with the up component zeroed."""
    axis = up_index(up_axis)
    out = np.array(vectors, dtype=np.float64)
    out[..., axis] = 0.0
    return out


def _roots(samples: ClipSamples) -> np.ndarray:
    return np.flatnonzero(samples.skeleton.parents < 0)


def _check_number(name: str, value, *, positive: bool = False, nonnegative: bool = False):
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise MotionError(f"{name} must be a number, got {value!r}") from None
    if not np.isfinite(value) or (positive and value <= 0) or (nonnegative and value < 0):
        bound = " > 0" if positive else " >= 0" if nonnegative else ""
        raise MotionError(f"{name} must be a finite number{bound}, got {value}")
    return value


def _blend(a: ClipSamples, b: ClipSamples, w: np.ndarray) -> ClipSamples:
    """Per-joint blend from ``a`` (``w = 0``) to ``b`` (``w = 1``), ``w`` ``(F,)``."""
    wt = w[:, None, None]
    return ClipSamples(
        a.skeleton, a.times,
        a.translations + wt * (b.translations - a.translations),
        qslerp(a.rotations, b.rotations, np.broadcast_to(w[:, None], a.rotations.shape[:2])),
        a.scales + wt * (b.scales - a.scales),
    )


def crossfade(a: Clip, b: Clip, start: float, duration: float, *, fps: float | None = None,
              up_axis: str = "Y", root_motion: bool = True, name: str | None = None) -> Clip:
    """``a``, then ``b`` blended in from ``start`` over ``duration`` seconds.

    Args:
        a: The first clip.
        b: The clip that follows (same skeleton).
        start: Time of ``a`` (seconds) at which ``b`` starts (its time 0).
        duration: Blend length in seconds (0: a cut at ``start``).
        fps: Sample rate (default the clips' highest frame rate, else 30).
        up_axis: The skeleton's up axis (root motion is continued in the plane across it).
        root_motion: Shift ``b``'s root path to start where ``a``'s root is at ``start``.
        name: Result name (default ``"<a>_to_<b>"``).

    Returns:
        A clip of ``start + b.duration`` seconds; before ``start`` it is ``a``, after
        ``start + duration`` it is ``b`` (shifted), in between the smoothstep blend.
    """
    _same_skeleton(a, b)
    start = _check_number("crossfade start", start, nonnegative=True)
    duration = _check_number("crossfade duration", duration, nonnegative=True)
    rate = _rate([a, b], fps)
    times = _times(start + b.duration, rate)
    sa = sample_clip(a, times)
    sb = sample_clip(b, np.maximum(times - start, 0.0))
    if duration > 0:
        w = smoothstep((times - start) / duration)
        w_step = smoothstep((times[1:] + times[:-1] - 2 * start) / (2 * duration))
    else:
        w = (times >= start).astype(np.float64)
        w_step = w[1:]
    out = _blend(sa, sb, w)
    if root_motion:  # ground-plane root motion blended as velocities, then integrated
        roots = _roots(sa)
        step_a = _ground(np.diff(sa.translations[:, roots], axis=0), up_axis)
        step_b = _ground(np.diff(sb.translations[:, roots], axis=0), up_axis)
        steps = step_a + w_step[:, None, None] * (step_b - step_a)
        path = _ground(sa.translations[:1, roots], up_axis) + np.concatenate(
            [np.zeros_like(steps[:1]), np.cumsum(steps, axis=0)])
        height = out.translations[:, roots] - _ground(out.translations[:, roots], up_axis)
        out.translations[:, roots] = path + height
    return clip_from_samples(name or f"{a.name}_to_{b.name}", out, frame_rate=rate)


def sequence(clips: Sequence[Clip], *, crossfade: float = 0.0, fps: float | None = None,
             up_axis: str = "Y", root_motion: bool = True, name: str | None = None) -> Clip:
    """Clips one after the other, each crossfading into the next over ``crossfade`` seconds.

    Clip ``k + 1`` starts ``crossfade`` seconds before clip ``k`` ends (:func:`crossfade`).

    Raises:
        MotionError: Without clips, or for a crossfade longer than a clip it overlaps.
    """
    clips = list(clips)
    if not clips:
        raise MotionError("a sequence needs at least one clip")
    overlap = _check_number("crossfade", crossfade, nonnegative=True)
    rate = _rate(clips, fps)
    result = clips[0]
    for clip in clips[1:]:
        if overlap > min(result.duration, clip.duration) + 1e-12:
            raise MotionError(f"crossfade {overlap} s is longer than clip {clip.name!r} "
                              f"({clip.duration} s) or what comes before it "
                              f"({result.duration} s)")
        result = _crossfade_fn(result, clip, result.duration - overlap, overlap, fps=rate,
                               up_axis=up_axis, root_motion=root_motion)
    if len(clips) == 1:
        result = warp(result, fps=rate)
    result.name = name or "_then_".join(c.name for c in clips)
    return result


_crossfade_fn = crossfade


def _reference_pose(layer: Clip, reference) -> ClipSamples:
    if isinstance(reference, str):
        if reference != "rest":
            raise MotionError(f"reference must be a time, 'rest' or a Clip, got {reference!r}")
        skel = layer.animation.skeleton
        t, r, s = skel.rest_trs()
        return ClipSamples(skel, np.zeros(1), t[None], r[None], s[None])
    if isinstance(reference, Clip):
        _same_skeleton(layer, reference)
        return sample_clip(reference, [0.0])
    return sample_clip(layer, [_check_number("reference time", reference)])


def additive(base: Clip, layer: Clip, *, reference=0.0, weight: float = 1.0,
             loop: bool = False, fps: float | None = None, name: str | None = None) -> Clip:
    """``layer`` minus its reference pose, added onto ``base`` (formulas in the module doc).

    Args:
        base: The clip played underneath.
        layer: The clip whose difference from ``reference`` is added (same skeleton).
        reference: Time of ``layer`` whose pose is subtracted (seconds, default its first
            pose), ``"rest"`` (the skeleton's rest pose) or a :class:`Clip` (its first pose).
        weight: Strength of the layer (0: ``base``; 1: the full difference).
        loop: Repeat ``layer`` over ``base``'s length (else its last pose is held).
        fps: Sample rate (default the clips' highest frame rate, else 30).
        name: Result name (default ``"<base>_plus_<layer>"``).

    Returns:
        A clip as long as ``base``.
    """
    _same_skeleton(base, layer)
    weight = _check_number("additive weight", weight)
    rate = _rate([base, layer], fps)
    times = _times(base.duration, rate)
    sb = sample_clip(base, times)
    layer_times = np.mod(times, layer.duration) if loop and layer.duration > 0 else times
    sl = sample_clip(layer, layer_times)
    ref = _reference_pose(layer, reference)
    delta_r = qmul(qconj(ref.rotations), sl.rotations)
    if weight != 1.0:
        identity = np.zeros_like(delta_r)
        identity[..., 3] = 1.0
        delta_r = qslerp(identity, delta_r, np.full(delta_r.shape[:-1], weight))
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(ref.scales != 0, sl.scales / ref.scales, 1.0)
    out = ClipSamples(
        sb.skeleton, times,
        sb.translations + weight * (sl.translations - ref.translations),
        qmul(sb.rotations, delta_r),
        sb.scales * np.sign(ratio) * np.abs(ratio) ** weight,
    )
    return clip_from_samples(name or f"{base.name}_plus_{layer.name}", out, frame_rate=rate)


def warp(clip: Clip, *, speed: float = 1.0, offset: float = 0.0, loop: str | None = None,
         duration: float | None = None, fps: float | None = None, up_axis: str = "Y",
         root_motion: bool = True, name: str | None = None) -> Clip:
    """``clip`` with its time warped: clip time ``offset + speed · τ`` at output time ``τ``.

    Args:
        clip: The clip.
        speed: Clip seconds per output second (2: twice as fast; negative: backwards).
        offset: Clip time at output time 0.
        loop: None or False (clip time clamped to ``[0, duration]``), ``"loop"`` or True
            (wrapped; the root path continues cycle after cycle) or ``"pingpong"`` (forth and
            back).
        duration: Output length in seconds (default: until the clip's end without a loop,
            one clip length of output time with one).
        fps: Sample rate (default the clip's frame rate, else 30).
        up_axis: The skeleton's up axis (for the looping root path).
        root_motion: Continue the root path across loops (``"loop"`` only).
        name: Result name (default the clip's).

    Returns:
        A new clip. With ``fps`` the clip's rate and ``speed = 2``, frame ``k`` is the
        clip's frame ``2k``.

    Raises:
        MotionError: For an unknown loop mode, a non-finite speed or offset, or no duration
            with speed 0.
    """
    if loop is True or loop is False:  # warp(clip, loop=True): the plain loop
        loop = "loop" if loop else None
    if loop not in LOOP_MODES:
        raise MotionError(f"loop must be one of {list(LOOP_MODES)}, got {loop!r}")
    speed = _check_number("speed", speed)
    offset = _check_number("offset", offset)
    length = float(clip.duration)
    if duration is None:
        if speed == 0:
            raise MotionError("speed 0 needs a duration")
        if loop is None:
            end = length if speed > 0 else 0.0
            duration = max((end - offset) / speed, 0.0)
        else:
            duration = length / abs(speed)
    duration = _check_number("duration", duration, nonnegative=True)
    rate = _rate([clip], fps)
    times = _times(duration, rate)
    source = offset + speed * times
    cycles = np.zeros_like(source)
    if length <= 0:
        source = np.zeros_like(source)
    elif loop == "loop":
        cycles = np.floor(source / length)
        source = source - cycles * length
    elif loop == "pingpong":
        phase = np.mod(source, 2.0 * length)
        source = length - np.abs(length - phase)
    else:
        source = np.clip(source, 0.0, length)
    samples = sample_clip(clip, source)
    if loop == "loop" and root_motion and length > 0:
        roots = _roots(samples)
        ends = sample_clip(clip, [0.0, length]).translations[:, roots]
        step = _ground(ends[1] - ends[0], up_axis)
        samples.translations[:, roots] += cycles[:, None, None] * step[None]
    samples.times = times
    return clip_from_samples(name or clip.name, samples, frame_rate=rate)


def sequence_clips(character, first: str | None, then: Sequence[str], *,
                   crossfade: float = 0.25, fps: float | None = None):
    """A copy of ``character`` whose only clip is ``first`` followed by the ``then`` clips.

    What ``warpskin bake CHARACTER --clip walk --then run --crossfade 0.3`` bakes: the
    :func:`sequence` of the named clips, with the character's up axis for the root motion.

    Args:
        character: A :class:`~warpskin.character.Character`.
        first: The first clip's name (None: the character's first clip).
        then: Names of the clips that follow, in order.
        crossfade: Seconds each clip blends into the next.
        fps: Sample rate (default the clips' highest frame rate).

    Returns:
        ``(character copy, the sequence clip)``.
    """
    from .retarget import character_with_clip

    clips = [character.clip(first)] + [character.clip(name) for name in then]
    joined = sequence(clips, crossfade=crossfade, fps=fps, up_axis=character.up_axis)
    return character_with_clip(character, joined), joined
