"""What a bake wrote, and the file plumbing every baker shares (scenes, crowds, skeletons).

:func:`warpskin.usd.bake.bake_scene`, :func:`warpskin.usd.crowd.bake_crowd` and
:func:`warpskin.usd.skel_only.write_skeleton_animation` all return a :class:`BakeResult`, write
it inside :func:`writing_result`, save through :func:`save_stage` and take their frames from
:func:`frames_to_bake`; the per-frame byte sizes size their disk and memory estimates.
"""

from __future__ import annotations

import time as _time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from ..atomic import deferred_signals
from ..errors import OutputError, SceneError
from .stage import Float32RangeError

if TYPE_CHECKING:
    from ..scene import Scene

__all__ = [
    "JOINT_FRAME_BYTES",
    "POINT_FRAME_BYTES",
    "BakeResult",
    "frames_to_bake",
    "save_stage",
    "writing_result",
]


@dataclass
class BakeResult:
    """What a bake wrote and how long it took.

    Attributes:
        path: The written file.
        format: ``"points"``, ``"skel"`` or ``"both"``.
        frames: Frames written.
        vertices: Vertices over all objects.
        device: Warp device the frames were evaluated on.
        write_seconds: Time copying frames into USD (``Vt`` arrays, time samples).
        save_seconds: Time serializing the stage to disk.
        setup_seconds: Binding the scene and a first, untimed step (kernel loading/compiling).
        total_seconds: Wall time of the whole bake (including binding the scene).
        file_size: Bytes of the written file.
        notes: Remarks for the user (e.g. a rig that does not reproduce the scene alone).
        evaluated: False when only UsdSkel rigs were written: they need no evaluated points
            (USD skins them at playback), so frames were not evaluated on the device.
        chunks: Layers the take was written as (1: ``path`` holds it all).
        files: The files a chunked ``path`` reads (topology, manifest, chunks); empty for one
            file (flattened too).
        frame_source: ``"scene"`` (the scene's evaluator) or ``"device"`` (device frames).
        rig_scale_deviation: Largest distance (scene units) by which a rig's points, as USD
            plays them from ``half3`` scales, leave the exact points (0: none rounded); a note
            tells where it exceeds 1e-6 of the diagonal.
        evaluate_seconds: Time evaluating and gathering frames (in a worker thread on the CPU,
            overlapping ``write_seconds``).
    """

    path: Path
    format: str
    frames: int
    vertices: int
    device: str
    evaluate_seconds: float = 0.0
    write_seconds: float = 0.0
    save_seconds: float = 0.0
    setup_seconds: float = 0.0
    total_seconds: float = 0.0
    file_size: int = 0
    notes: list[str] = field(default_factory=list)
    evaluated: bool = True
    chunks: int = 1
    files: list[Path] = field(default_factory=list)
    frame_source: str = "scene"
    rig_scale_deviation: float = 0.0

    @property
    def ms_per_frame(self) -> float:
        """Wall milliseconds per frame of the whole bake."""
        return 1000.0 * self.total_seconds / max(self.frames, 1)


#: Bytes one vertex adds to a frame of a point cache (points + normals, 3 float32 each) in a
#: binary (.usdc) and a text (.usda) file; measured on the pig (text: ~13 characters a number).
POINT_FRAME_BYTES = {"usdc": 25, "usda": 82}
#: Bytes one joint adds to a frame of a SkelAnimation (translation float3, rotation quatf,
#: scale half3), binary and text.
JOINT_FRAME_BYTES = {"usdc": 34, "usda": 120}


@contextmanager
def writing_result(path: Path, result: BakeResult, start: float) -> Iterator[None]:
    """Wrap the writing of ``result``'s file (a bake's last step).

    An ``OSError`` or values beyond float32 become a one-line ``OutputError`` naming
    ``path``; on success the file's size and the wall time since ``start``
    (``time.perf_counter()`` seconds) go into ``result.file_size`` and
    ``result.total_seconds``.
    """
    try:
        yield
    except OSError as exc:
        raise OutputError(f"{path}: cannot write: {exc.strerror or exc}") from None
    except Float32RangeError as exc:  # name the file it was not written to
        raise OutputError(f"{path}: {exc}") from None
    result.file_size = path.stat().st_size + sum(
        f.stat().st_size for f in result.files if f.is_file())
    result.total_seconds = _time.perf_counter() - start


def frames_to_bake(scene: Scene, frame_range: tuple[int, int] | None) -> range:
    """The frames to bake: all of the timeline, or ``frame_range`` checked against it."""
    count = scene.timeline.frame_count
    if frame_range is None:
        return range(count)
    first, stop = (int(v) for v in frame_range)
    if not 0 <= first < stop <= count:
        raise SceneError(
            f"{scene.name}: frame range {first}..{stop - 1} is outside the timeline's "
            f"frames 0..{count - 1} (or empty)"
        )
    return range(first, stop)


def save_stage(stage, path: Path, result: BakeResult) -> None:
    """Save ``stage``'s root layer (``path`` names it in errors), timed in ``result.save_seconds``.

    SIGINT and SIGTERM are held back over USD's save (:func:`~warpskin.atomic.deferred_signals`)
    and raised right after it, so they never cut USD's own temporary file and rename short.

    Raises:
        OutputError: If USD cannot write the file.
    """
    from pxr import Tf

    t0 = _time.perf_counter()
    try:
        with deferred_signals():
            saved = stage.GetRootLayer().Save()
    except Tf.ErrorException as exc:
        raise OutputError(f"{path}: USD could not write the file: {exc}") from None
    if not saved:
        raise OutputError(f"{path}: USD could not write the file")
    result.save_seconds += _time.perf_counter() - t0
