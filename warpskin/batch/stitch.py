"""Stitch a job's chunk files into one take: a value-clip manifest stage, or one flat file.

Layout of a chunked job writing ``out/walk.usda``::

    out/walk.usda                          the stage to open: metadata, sublayers the topology,
                                           value clips (clip set "default") on the root prim
    out/walk.chunks/walk.topology.<h>.usdc every time-independent opinion of the chunks
                                           (mesh topology, rest points, rig, helpers)
    out/walk.chunks/walk.manifest.<h>.usda the clip manifest: which attributes the clips serve
    out/walk.chunks/walk.<first>-<last>.<h>.usdc   one chunk: frames first .. last (+ the next
                                           chunk's first frame, for interpolation) at their own
                                           time codes

The clips' ``times`` map stage time to the same clip time (one identity mapping over the take,
no jumps: the stitched take has the time samples of one file), ``active`` switches to chunk
``i`` at its first frame. ``<h>`` is a prefix of the chunk's (or job's) input hash, so a
re-bake from changed inputs writes new files and the old take stays readable until the new
manifest replaces it. Every file is written through :func:`~warpskin.atomic.atomic_write_path`.
"""

from __future__ import annotations

import os
from pathlib import Path

from ..atomic import atomic_write_path, deferred_signals
from ..errors import OutputError
from .jobs import Chunk

__all__ = ["CLIP_SET", "assemble_take", "chunk_folder", "chunk_path", "flatten_take",
           "remove_stale", "stitch_take"]

#: Name of the clip set the manifest authors.
CLIP_SET = "default"
_HASH = 12


def chunk_folder(output: Path) -> Path:
    """The folder holding the chunks of the job writing ``output``."""
    return output.parent / f"{output.stem}.chunks"


def chunk_path(output: Path, chunk: Chunk, digest: str) -> Path:
    """The chunk file of ``chunk`` (always binary .usdc: compact and fast to write)."""
    return chunk_folder(output) / f"{output.stem}.{chunk.first:06d}-{chunk.last:06d}." \
        f"{digest[:_HASH]}.usdc"


def _relative(path: Path, start: Path) -> str:
    return "./" + os.path.relpath(path, start).replace(os.sep, "/")


def _export(layer, path: Path) -> None:
    with atomic_write_path(path) as tmp, deferred_signals():
        if not layer.Export(str(tmp)):
            raise OutputError(f"{path}: USD could not write the file")


def stitch_take(
    output: Path,
    chunk_files: list[tuple[Chunk, Path]],
    *,
    digest: str,
    scene_name: str,
    fps: float,
    first: int,
    last: int,
    folder: Path | None = None,
    stem: str | None = None,
) -> list[Path]:
    """Write the topology layer, the clip manifest and the stage ``output`` over the chunks.

    Args:
        output: The stage to write (.usda, .usdc or .usd).
        chunk_files: ``(chunk, file)`` in frame order.
        digest: The job's input hash (names the topology and manifest layers).
        scene_name: The default prim (the root prim of every chunk).
        fps: Frames (time codes) per second.
        first: First frame of the take.
        last: Last frame of the take.
        folder: Where the topology and manifest layers go (default: the chunk folder).
        stem: Their name's start (default: ``output``'s stem).

    Returns:
        The files ``output`` reads (topology, manifest, chunks).

    Raises:
        OutputError: If a file cannot be written.
    """
    from pxr import Sdf, Usd, UsdGeom, UsdUtils

    folder = folder if folder is not None else chunk_folder(output)
    stem = stem if stem is not None else output.stem
    tag = digest[:_HASH]
    # binary: a big mesh's faces, rest points and weights as text take seconds to write and read
    topology_path = folder / f"{stem}.topology.{tag}.usdc"
    manifest_path = folder / f"{stem}.manifest.{tag}.usda"
    files = [str(path) for _, path in chunk_files]
    root = Sdf.Path.absoluteRootPath.AppendChild(scene_name)

    with atomic_write_path(topology_path) as tmp:
        topology = Sdf.Layer.CreateNew(str(tmp))
        if topology is None or not UsdUtils.StitchClipsTopology(topology, files):
            raise OutputError(f"{topology_path}: USD could not gather the chunks' topology")
        del topology
    clip_layers = [Sdf.Layer.FindOrOpen(f) for f in files]
    manifest = Usd.ClipsAPI.GenerateClipManifestFromLayers(clip_layers, root)
    _export(manifest, manifest_path)

    first_chunk = Sdf.Layer.FindOrOpen(files[0])
    with atomic_write_path(output) as tmp:
        # The stage is created beside the output, so its relative asset paths resolve alike.
        stage = Usd.Stage.CreateNew(str(tmp))
        stage.GetRootLayer().subLayerPaths.append(_relative(topology_path, output.parent))
        up = first_chunk.pseudoRoot.GetInfo("upAxis") if first_chunk.pseudoRoot.HasInfo(
            "upAxis") else "Y"
        UsdGeom.SetStageUpAxis(stage, up)
        meters = first_chunk.pseudoRoot.GetInfo("metersPerUnit") if \
            first_chunk.pseudoRoot.HasInfo("metersPerUnit") else 1.0
        UsdGeom.SetStageMetersPerUnit(stage, meters)
        stage.SetTimeCodesPerSecond(fps)
        stage.SetFramesPerSecond(fps)
        stage.SetStartTimeCode(first)
        stage.SetEndTimeCode(last)
        prim = stage.OverridePrim(root)
        stage.SetDefaultPrim(prim)
        clips = Usd.ClipsAPI(prim)
        clips.SetClipSets(Sdf.StringListOp.CreateExplicit([CLIP_SET]))
        clips.SetClipPrimPath(str(root), CLIP_SET)
        clips.SetClipAssetPaths([_relative(p, output.parent) for _, p in chunk_files], CLIP_SET)
        clips.SetClipManifestAssetPath(_relative(manifest_path, output.parent), CLIP_SET)
        clips.SetClipActive([(c.first, i) for i, (c, _) in enumerate(chunk_files)], CLIP_SET)
        # one identity mapping over the whole take: no jump at a chunk boundary, so USD adds
        # no sample just before it and the take has the single file's time samples
        times = [(first, first)] if last == first else [(first, first), (last, last)]
        clips.SetClipTimes(times, CLIP_SET)
        with deferred_signals():
            saved = stage.GetRootLayer().Save()
        if not saved:
            raise OutputError(f"{output}: USD could not write the file")
        del stage
        _check_clips(tmp, manifest, root, output)
    return [topology_path, manifest_path, *(p for _, p in chunk_files)]


def _check_clips(path: Path, manifest, root, output: Path) -> None:
    """USD ignores invalid clip metadata with a warning: make sure the clips serve samples."""
    from pxr import Sdf, Usd

    attribute = None

    def first_attribute(spec_path):
        nonlocal attribute
        if attribute is None and spec_path.IsPropertyPath():
            attribute = spec_path

    manifest.Traverse(Sdf.Path.absoluteRootPath, first_attribute)
    if attribute is None:
        return  # nothing is time-sampled: no clip has anything to serve
    stage = Usd.Stage.Open(str(path))
    served = stage.GetAttributeAtPath(attribute) if stage is not None else None
    if not served or not served.GetNumTimeSamples():
        raise OutputError(f"{output}: USD does not read the chunks through the value clips "
                          f"({attribute} has no samples)")


def flatten_take(output: Path, stage_path: Path) -> None:
    """Write the stage at ``stage_path`` (a stitched take) flattened into one file ``output``."""
    from pxr import Usd

    stage = Usd.Stage.Open(str(stage_path))
    if stage is None:
        raise OutputError(f"{stage_path}: USD cannot open the stitched take")
    _export(stage.Flatten(), output)


def assemble_take(output: Path, chunk_files: list[tuple[Chunk, Path]], *, digest: str,
                  scene_name: str, fps: float, first: int, last: int,
                  flatten: bool = False) -> list[Path]:
    """Stitch the chunks into ``output`` (or into a take stage flattened into ``output``).

    Arguments as :func:`stitch_take`'s. Chunk-folder files that the result does not read
    (earlier inputs' chunks, temporaries of killed writers) are removed (:func:`remove_stale`).

    Returns:
        The files ``output`` reads (topology, manifest, chunks); flattened: none (the chunk
        folder then keeps the take stage and what it reads, for a resumed batch).
    """
    folder = chunk_folder(output)
    if not flatten:
        files = stitch_take(output, chunk_files, digest=digest, scene_name=scene_name,
                            fps=fps, first=first, last=last)
        remove_stale(output, files)
        return files
    take = folder / f"{output.stem}.take.{digest[:_HASH]}.usda"
    files = stitch_take(take, chunk_files, digest=digest, scene_name=scene_name, fps=fps,
                        first=first, last=last, folder=folder, stem=output.stem)
    flatten_take(output, take)
    remove_stale(output, [take, *files])
    return []


def remove_stale(output: Path, keep: list[Path]) -> list[Path]:
    """Delete files in ``output``'s chunk folder that ``keep`` does not list.

    Those are chunks of earlier inputs and temporary files a killed worker left. Returns what
    was removed.
    """
    folder = chunk_folder(output)
    keep_set = {p.resolve() for p in keep}
    removed = []
    if not folder.is_dir():
        return removed
    for path in folder.iterdir():
        if path.is_file() and path.resolve() not in keep_set and (
                path.name.startswith(f"{output.stem}.") or path.name.startswith(
                    f".{output.stem}.")):
            path.unlink(missing_ok=True)
            removed.append(path)
    return removed
