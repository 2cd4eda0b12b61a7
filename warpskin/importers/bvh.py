"""BVH (Biovision hierarchy) motion capture → :class:`~warpskin.character.Character`.

What is read:

* ``HIERARCHY``: ``ROOT`` / ``JOINT`` blocks (several roots are allowed), each with ``OFFSET
  x y z`` (the joint's rest translation from its parent, file units) and ``CHANNELS n name …``
  in any order and count (position channels ``Xposition Yposition Zposition``, rotation
  channels ``Xrotation Yrotation Zrotation``; 6 channels on any joint, not only the root).
  ``End Site`` blocks are not joints: their offset is kept in :attr:`Character.end_sites`
  and drawn as the end of a bone curve (the CMU file keeps its 31 joints).
* ``MOTION``: ``Frames: N``, ``Frame Time: dt`` and ``N`` lines of one number per channel.
  Euler angles are degrees, applied in the listed order to column vectors: ``CHANNELS 3
  Zrotation Yrotation Xrotation`` means ``R = Rz · Ry · Rx``. Position channels add to the
  ``OFFSET`` (the Biovision convention, also three.js's): translation = offset + channel.

The rest pose is the ``OFFSET`` hierarchy with identity rotations. Each joint with channels
gets a :class:`~warpskin.animation.JointTrack` with one key per frame (rotations interpolated
by slerp, translations linearly), so sampling at frame ``k``'s time returns frame ``k``
exactly. Frame ``k`` is at ``k / frame_rate`` seconds; a frame rate within 1e-4 (relative) of
an integer is taken as that integer (``Frame Time: .0083333`` is 120 frames per second).

Joint names that are not identifiers (``mixamorig:Hips``, ``Left Arm``) are sanitized to
unique identifiers (``mixamorig_Hips``, ``Left_Arm``). Errors name the file and line.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..animation import JointTrack, RotationKeys, SkeletonAnimation, _quat_multiply_rows
from ..character import Character, CharacterError, Clip
from ..errors import WarpskinError
from ..params import Keyframes
from ..skeleton import Skeleton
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
    """Token lines of the file with their 1-based line numbers, skipping blank lines."""

    def __init__(self, path: Path, lines: list[str]):
        self.path = path
        self.lines = lines
        self.k = 0

    def error(self, line: int, message: str) -> CharacterError:
        return CharacterError(f"{self.path}:{line}: {message}")

    def next(self, what: str) -> tuple[int, list[str]]:
        while self.k < len(self.lines):
            self.k += 1
            tokens = self.lines[self.k - 1].split()
            if tokens:
                return self.k, tokens
        raise self.error(len(self.lines), f"unexpected end of file (expected {what})")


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
    rest = src.lines[src.k :]
    numbers = [k for k, text in enumerate(rest) if text.strip()]
    if len(numbers) != frame_count:
        where = first + (numbers[frame_count] if len(numbers) > frame_count else len(rest))
        raise src.error(
            where, f"Frames: {frame_count} but the file has {len(numbers)} frame lines"
        )
    if frame_count == 0:
        return np.zeros((0, channel_count)), frame_time, first
    counts = [len(rest[k].split()) for k in numbers]
    wrong = [n for n, c in zip(numbers, counts, strict=True) if c != channel_count]
    if wrong:
        n = wrong[0]
        raise src.error(
            first + n,
            f"frame line has {len(rest[n].split())} values, expected {channel_count} "
            "(one per channel)",
        )
    text = " ".join(rest[k] for k in numbers)
    try:
        data = np.array(text.split(), dtype=np.float64)
    except ValueError:
        for n in numbers:
            for token in rest[n].split():
                if not _is_number(token):
                    raise src.error(first + n, f"{token!r} is not a number") from None
        raise  # pragma: no cover - some token failed above
    data = data.reshape(frame_count, channel_count)
    finite = np.isfinite(data).all(axis=1)
    if not finite.all():
        n = numbers[int(np.argmin(finite))]
        raise src.error(first + n, "frame line has a non-finite value")
    return data, frame_time, first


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
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise CharacterError(f"{path}: cannot read: {exc.strerror or exc}") from None
    src = _Lines(path, text.splitlines())
    joints = _parse_hierarchy(src)
    channel_count = sum(len(j.channels) for j in joints)
    data, frame_time, _ = _parse_motion(src, channel_count)

    names = sanitize_names([j.name for j in joints])
    rest = np.repeat(np.eye(4)[None], len(joints), axis=0)
    for k, joint in enumerate(joints):
        rest[k, :3, 3] = joint.offset
    parents = [j.parent for j in joints]
    try:
        skeleton = Skeleton(names, parents, rest, single_root=False)
    except WarpskinError as exc:
        raise CharacterError(f"{path}: {exc}") from None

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
                translation = Keyframes(times, joint.offset + position)
            rotation_channels = [c for c, ch in enumerate(joint.channels) if ch in _ROTATION]
            if rotation_channels:
                q = np.zeros((frame_count, 4))
                q[:, 3] = 1.0
                for c in rotation_channels:  # R = R_first · R_second · …
                    axis = _axis_quats(_ROTATION[joint.channels[c]], values[:, c])
                    q = _quat_multiply_rows(q, axis)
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
