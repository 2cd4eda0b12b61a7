"""BVH (Biovision hierarchy) motion capture → :class:`~warpskin.character.Character`.

What is read:

* ``HIERARCHY``: ``ROOT`` / ``JOINT`` blocks (several roots are allowed), each with ``OFFSET
  x y z`` (the joint's rest translation from its parent, file units) and ``CHANNELS n name …``
  in any order and count (position channels ``Xposition Yposition Zposition``, rotation
  channels ``Xrotation Yrotation Zrotation``; 6 channels on any joint, not only the root).
  ``End Site`` blocks are not joints: their offset is kept in :attr:`Character.end_sites`
  and drawn as the end of a bone curve (the CMU file keeps its 31 joints).
* ``MOTION``: ``Frames: N``, ``Frame Time: dt`` and ``N`` lines of one number per channel,
  parsed by numpy's C reader (``np.loadtxt`` on the open file: no per-value Python string;
  a bad line is located afterwards, on the error path only). Values must fit float32.
  Euler angles are degrees, applied in the listed order to column vectors: ``CHANNELS 3
  Zrotation Yrotation Xrotation`` means ``R = Rz · Ry · Rx``. Position channels add to the
  ``OFFSET`` (the Biovision convention, also three.js's): translation = offset + channel.

The rest pose is the ``OFFSET`` hierarchy with identity rotations. Each joint with channels
gets a :class:`~warpskin.animation.JointTrack` with one key per frame (rotations interpolated
by slerp, translations linearly), so sampling at frame ``k``'s time returns frame ``k``
exactly. Frame ``k`` is at ``k / frame_rate`` seconds; a frame rate within 1e-4 (relative) of
an integer is taken as that integer (``Frame Time: .0083333`` is 120 frames per second).

Joint names that are not identifiers (``mixamorig:Hips``, ``Left Arm``) are sanitized to
unique identifiers (``mixamorig_Hips``, ``Left_Arm``). The file is read as UTF-8 with an
optional byte-order mark (``utf-8-sig``). Errors name the file and line.
"""

from __future__ import annotations

import math
import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import TextIO

import numpy as np

from ..animation import JointTrack, RotationKeys, SkeletonAnimation, _quat_multiply_rows
from ..character import Character, CharacterError, Clip
from ..errors import WarpskinError
from ..params import Keyframes
from ..skeleton import Skeleton
from ._float32 import FLOAT32_MAX, first_beyond_float32
from ._names import sanitize_names

__all__ = ["load_bvh", "sanitize_names"]

_POSITION = {"xposition": 0, "yposition": 1, "zposition": 2}
_ROTATION = {"xrotation": 0, "yrotation": 1, "zrotation": 2}
#: A frame rate this close (relative) to an integer is that integer.
RATE_SNAP = 1e-4


@dataclass
class _Joint:
    name: str
    parent: int
    line: int
    offset: np.ndarray = field(default_factory=lambda: np.zeros(3))
    channels: list[str] = field(default_factory=list)
    end_site: np.ndarray | None = None


class _Lines:
    """Token lines of an open text stream with their 1-based line numbers, skipping blanks.

    Lines are read one at a time, so the frame block after the header is never split into
    Python strings (:func:`_read_frames` hands the rest of the stream to numpy).
    """

    def __init__(self, path: Path, stream: TextIO):
        self.path = path
        self.stream = stream
        self.k = 0

    def error(self, line: int, message: str) -> CharacterError:
        return CharacterError(f"{self.path}:{line}: {message}")

    def next(self, what: str) -> tuple[int, list[str]]:
        while True:
            text = self.stream.readline()
            if not text:
                raise self.error(self.k, f"unexpected end of file (expected {what})")
            self.k += 1
            tokens = text.split()
            if tokens:
                return self.k, tokens


def _numbers(src: _Lines, line: int, tokens: list[str], count: int, what: str) -> np.ndarray:
    if len(tokens) != count:
        raise src.error(line, f"{what} needs {count} numbers, got {len(tokens)}")
    try:
        values = np.array([float(t) for t in tokens])
    except ValueError:
        bad = next(t for t in tokens if not _is_number(t))
        raise src.error(line, f"{what}: {bad!r} is not a number") from None
    if not np.isfinite(values).all():
        raise src.error(line, f"{what}: values must be finite, got {' '.join(tokens)}")
    if first_beyond_float32(values) is not None:
        raise src.error(line, f"{what}: {' '.join(tokens)} is beyond the float32 range "
                        f"(±{FLOAT32_MAX:.4g})")
    return values


def _is_number(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


def _parse_hierarchy(src: _Lines) -> list[_Joint]:
    line, tokens = src.next("HIERARCHY")
    if tokens[0].upper() != "HIERARCHY":
        raise src.error(line, f"expected HIERARCHY, got {tokens[0]!r} (not a BVH file?)")
    joints: list[_Joint] = []
    stack: list[int] = []  # open joint blocks; -2 marks an End Site block
    pending: _Joint | None = None  # ROOT/JOINT/End Site seen, waiting for its "{"
    end_owner = -1  # the joint of the open End Site block

    def open_block(joint: _Joint) -> None:
        if joint.parent == -2:  # End Site
            stack.append(-2)
        else:
            joints.append(joint)
            stack.append(len(joints) - 1)

    while True:
        line, tokens = src.next("MOTION")
        word = tokens[0]
        key = word.upper()
        opens = key in ("ROOT", "JOINT", "END") and len(tokens) > 1 and tokens[-1] == "{"
        if opens:  # "JOINT name {" on one line
            tokens = tokens[:-1]
        if key == "MOTION" and not stack and pending is None:
            if not joints:
                raise src.error(line, "MOTION before any ROOT joint")
            return joints
        if pending is not None and word != "{":
            raise src.error(line, f"expected '{{' after {pending.name!r}, got {word!r}")
        if word == "{":
            if pending is None:
                raise src.error(line, "unexpected '{'")
            open_block(pending)
            pending = None
            if len(tokens) > 1:
                raise src.error(line, f"unexpected {tokens[1]!r} after '{{'")
        elif word == "}":
            if not stack:
                raise src.error(line, "unbalanced '}'")
            stack.pop()
        elif key in ("ROOT", "JOINT"):
            if key == "ROOT" and stack:
                raise src.error(line, "ROOT inside another joint")
            if key == "JOINT" and (not stack or stack[-1] == -2):
                raise src.error(line, "JOINT outside a joint block")
            name = " ".join(tokens[1:])
            if not name:
                raise src.error(line, f"{word} without a name")
            pending = _Joint(name, stack[-1] if stack else -1, line)
            if opens:
                open_block(pending)
                pending = None
        elif key == "END":
            if len(tokens) < 2 or tokens[1].upper() != "SITE" or not stack or stack[-1] == -2:
                raise src.error(line, f"bad End Site line: {' '.join(tokens)!r}")
            pending = _Joint("End Site", -2, line)
            end_owner = stack[-1]
            if opens:
                open_block(pending)
                pending = None
        elif key == "OFFSET":
            if not stack:
                raise src.error(line, "OFFSET outside a joint block")
            offset = _numbers(src, line, tokens[1:], 3, "OFFSET")
            if stack[-1] == -2:
                joints[end_owner].end_site = offset
            else:
                joints[stack[-1]].offset = offset
        elif key == "CHANNELS":
            if not stack or stack[-1] == -2:
                raise src.error(line, "CHANNELS outside a joint block")
            joint = joints[stack[-1]]
            if len(tokens) < 2 or not tokens[1].isdigit():
                raise src.error(line, f"CHANNELS needs a count, got {' '.join(tokens[1:])!r}")
            count = int(tokens[1])
            names = tokens[2:]
            if len(names) != count:
                raise src.error(
                    line, f"CHANNELS {count} lists {len(names)} channel names for {joint.name!r}"
                )
            for channel in names:
                if channel.lower() not in _POSITION and channel.lower() not in _ROTATION:
                    raise src.error(
                        line,
                        f"unknown channel {channel!r} on joint {joint.name!r} (expected "
                        "Xposition, Yposition, Zposition, Xrotation, Yrotation or Zrotation)",
                    )
            positions = [c.lower() for c in names if c.lower() in _POSITION]
            if len(set(positions)) != len(positions):
                raise src.error(line, f"repeated position channel on joint {joint.name!r}")
            joint.channels = [c.lower() for c in names]
        elif key == "MOTION":
            raise src.error(line, f"MOTION inside an open block ({len(stack)} unclosed '{{')")
        else:
            raise src.error(line, f"unknown keyword {word!r} in HIERARCHY")


def _parse_motion(src: _Lines, channel_count: int) -> tuple[np.ndarray, float, int]:
    """``(frames (F, C) float64, frame time seconds, line of the first frame)``."""
    line, tokens = src.next("Frames:")
    if tokens[0].lower() != "frames:" or len(tokens) != 2 or not tokens[1].isdigit():
        raise src.error(line, f"expected 'Frames: N', got {' '.join(tokens)!r}")
    frame_count = int(tokens[1])
    line, tokens = src.next("Frame Time:")
    if [t.lower() for t in tokens[:2]] != ["frame", "time:"] or len(tokens) != 3:
        raise src.error(line, f"expected 'Frame Time: seconds', got {' '.join(tokens)!r}")
    try:
        frame_time = float(tokens[2])
    except ValueError:
        raise src.error(line, f"Frame Time: {tokens[2]!r} is not a number") from None
    if not (math.isfinite(frame_time) and frame_time > 0):
        raise src.error(line, f"Frame Time must be > 0 seconds, got {tokens[2]}")
    first = src.k + 1
    return _read_frames(src, first, frame_count, channel_count), frame_time, first


def _read_frames(src: _Lines, first: int, frame_count: int, channel_count: int) -> np.ndarray:
    """The frame block, parsed by numpy's C reader straight from the stream.

    No per-value Python strings; any problem is located line by line, on the error path only.
    """
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "loadtxt: input contained no data"
        try:
            data = np.loadtxt(src.stream, dtype=np.float64, comments=None, ndmin=2)
        except ValueError:
            data = None
    if data is not None and frame_count == 0 and data.size == 0:
        return np.zeros((0, channel_count))
    if data is None or data.shape != (frame_count, channel_count) \
            or first_beyond_float32(data) is not None:
        raise _frame_error(src, first, frame_count, channel_count)
    return data


def _frame_error(src: _Lines, first: int, frame_count: int, channel_count: int
                 ) -> CharacterError:
    """The first bad frame line, found by reading the frame block again line by line."""
    def frame_lines(blank: bool = False):  # (line number, tokens) of the lines from ``first``
        with open(src.path, encoding="utf-8-sig", errors="replace") as stream:
            for k, text in enumerate(stream, start=1):
                tokens = text.split() if k >= first else None
                if tokens or (blank and k >= first):
                    yield k, tokens

    count, last, extra = 0, first - 1, None
    for k, tokens in frame_lines(blank=True):
        last = k
        if tokens:
            count += 1
            if count == frame_count + 1:
                extra = k
    if count != frame_count:
        where = extra if extra is not None else last + 1
        return src.error(where, f"Frames: {frame_count} but the file has {count} frame lines")
    for k, tokens in frame_lines():
        if len(tokens) != channel_count:
            return src.error(k, f"frame line has {len(tokens)} values, expected "
                             f"{channel_count} (one per channel)")
    for k, tokens in frame_lines():
        for token in tokens:
            if not _is_number(token):
                return src.error(k, f"{token!r} is not a number")
        values = np.array([float(t) for t in tokens])
        if not np.isfinite(values).all():
            return src.error(k, "frame line has a non-finite value")
        bad = first_beyond_float32(values)
        if bad is not None:
            return src.error(k, f"frame line value {tokens[bad[0]]} is beyond the float32 "
                             f"range (±{FLOAT32_MAX:.4g})")
    return src.error(first, "frame block cannot be read")  # pragma: no cover


def _axis_quats(axis: int, degrees: np.ndarray) -> np.ndarray:
    """``(F, 4)`` quaternions ``(x, y, z, w)`` of rotations by ``degrees`` about one axis."""
    half = np.radians(degrees) * 0.5
    q = np.zeros((len(degrees), 4))
    q[:, axis] = np.sin(half)
    q[:, 3] = np.cos(half)
    return q


def frame_rate_of(frame_time: float) -> float:
    """Frames per second of a BVH ``Frame Time`` (snapped to an integer within 1e-4)."""
    rate = 1.0 / frame_time
    nearest = round(rate)
    if nearest > 0 and abs(rate - nearest) <= RATE_SNAP * nearest:
        return float(nearest)
    return rate


def load_bvh(path: str | os.PathLike) -> Character:
    """Read a BVH file: a skeleton and one clip (named after the file), no mesh.

    Args:
        path: The ``.bvh`` file.

    Returns:
        A :class:`~warpskin.character.Character` with no meshes, one clip (when ``Frames`` >
        0) whose animation is in seconds, ``frame_rate`` = the file's rate, and
        ``end_sites`` = ``{joint name: (3,) End Site offset}`` in file units.

    Raises:
        CharacterError: For an unreadable or malformed file (``file:line: problem``).
    """
    path = Path(path)
    try:  # utf-8-sig: a byte-order mark is not part of "HIERARCHY"
        with open(path, encoding="utf-8-sig", errors="replace") as stream:
            src = _Lines(path, stream)
            joints = _parse_hierarchy(src)
            channel_count = sum(len(j.channels) for j in joints)
            data, frame_time, _ = _parse_motion(src, channel_count)
    except OSError as exc:
        raise CharacterError(f"{path}: cannot read: {exc.strerror or exc}") from None

    names = sanitize_names([j.name for j in joints])
    rest = np.repeat(np.eye(4)[None], len(joints), axis=0)
    for k, joint in enumerate(joints):
        rest[k, :3, 3] = joint.offset
    parents = [j.parent for j in joints]
    try:
        skeleton = Skeleton(names, parents, rest, single_root=False)
    except WarpskinError as exc:
        raise CharacterError(f"{path}: {exc}") from None
    with np.errstate(over="ignore", invalid="ignore"):
        bad = first_beyond_float32(skeleton.bind_world[:, :3, 3])
    if bad is not None:
        joint = joints[int(skeleton.source_index[bad[0]])]
        raise CharacterError(f"{path}:{joint.line}: joint {joint.name!r}: its OFFSETs add up to "
                             f"a rest position beyond the float32 range (±{FLOAT32_MAX:.4g})")

    rate = frame_rate_of(frame_time)
    frame_count = data.shape[0]
    clips: list[Clip] = []
    if frame_count:
        times = np.arange(frame_count) / rate
        tracks: dict[str, JointTrack] = {}
        column = 0
        for name, joint in zip(names, joints, strict=True):
            if not joint.channels:
                continue
            values = data[:, column : column + len(joint.channels)]
            column += len(joint.channels)
            translation = None
            rotation = None
            if any(c in _POSITION for c in joint.channels):
                position = np.zeros((frame_count, 3))
                for c, channel in enumerate(joint.channels):
                    if channel in _POSITION:
                        position[:, _POSITION[channel]] = values[:, c]
                position += joint.offset
                bad = first_beyond_float32(position)
                if bad is not None:
                    raise CharacterError(
                        f"{path}: joint {joint.name!r}: OFFSET + position channels at frame "
                        f"{bad[0]} are beyond the float32 range (±{FLOAT32_MAX:.4g})"
                    )
                translation = Keyframes(times, position)
            rotation_channels = [c for c, ch in enumerate(joint.channels) if ch in _ROTATION]
            if rotation_channels:
                q = None
                for c in rotation_channels:  # R = R_first · R_second · …
                    axis = _axis_quats(_ROTATION[joint.channels[c]], values[:, c])
                    q = axis if q is None else _quat_multiply_rows(q, axis)
                rotation = RotationKeys(times, q)
            tracks[name] = JointTrack(translation=translation, rotation=rotation)
        animation = SkeletonAnimation(skeleton, tracks, time_unit="seconds")
        clips.append(
            Clip(path.stem, animation, float(times[-1]), start=0.0, frame_rate=rate)
        )
    end_sites = {
        name: joint.end_site
        for name, joint in zip(names, joints, strict=True)
        if joint.end_site is not None
    }
    character = Character(
        name=sanitize_names([path.stem])[0],
        skeleton=skeleton,
        clips=clips,
        source=path,
        up_axis="Y",
        meters_per_unit=1.0,
        end_sites=end_sites,
        source_names={n: j.name for n, j in zip(names, joints, strict=True) if n != j.name},
    )
    return character
