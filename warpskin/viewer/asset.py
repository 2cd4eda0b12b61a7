"""What ``warpskin view`` serves as the page's model: a glTF file and the files it names.

* ``.glb``: the file itself.
* ``.gltf``: the file and the external buffers and images its JSON names (URIs relative to
  its folder; one that leaves the folder is refused), nothing else of the folder.
* ``.usd``/``.usda``/``.usdc``: converted to a GLB in a temporary folder: a UsdSkel rig
  through the importer (:func:`warpskin.importers.load_character`) as a skinned glTF with every
  clip (morph targets where it skins with dual quaternions), any other baked file (a point
  cache) through :mod:`warpskin.usd.read` as morph targets, one per time code.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import unquote

from ..errors import WarpskinError

__all__ = ["USD_SUFFIXES", "ViewerAsset", "ViewerError", "prepare_asset"]

USD_SUFFIXES = (".usd", ".usda", ".usdc")


class ViewerError(WarpskinError, ValueError):
    """A file ``warpskin view`` cannot show."""


@dataclass
class ViewerAsset:
    """The model of the page.

    Attributes:
        name: Shown in the page title (the input file's name).
        main: URL name of the glTF under ``/asset/`` (``model.glb`` or ``model.gltf``).
        files: ``{URL name under /asset/: file}``: the only files the server reads.
    """

    name: str
    main: str
    files: dict[str, Path] = field(default_factory=dict)


def prepare_asset(path: str | os.PathLike, workdir: Path) -> ViewerAsset:
    """The asset for ``path``; a USD file is converted into ``workdir`` (a temporary folder).

    Raises:
        ViewerError: For a missing file, an unknown suffix or a ``.gltf`` naming a file
            outside its folder.
        WarpskinError: From the USD reader or the exporter (a file that cannot be converted).
    """
    path = Path(path)
    if not path.is_file():
        raise ViewerError(f"{path}: no such file")
    suffix = path.suffix.lower()
    if suffix in (".glb", ".vrm"):  # a VRM file is a GLB
        return ViewerAsset(path.name, "model.glb", {"model.glb": path})
    if suffix == ".gltf":
        return _gltf_asset(path)
    if suffix in USD_SUFFIXES:
        out = workdir / "model.glb"
        usd_to_gltf(path, out)
        return ViewerAsset(path.name, "model.glb", {"model.glb": out})
    raise ViewerError(f"{path}: cannot view {suffix or 'a file without suffix'}; expected .glb, "
                      ".vrm, .gltf, .usd, .usda or .usdc")


def _gltf_asset(path: Path) -> ViewerAsset:
    try:
        document = json.loads(path.read_text(encoding="utf-8-sig"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ViewerError(f"{path}: not a readable glTF JSON file: {exc}") from None
    folder = path.parent.resolve()
    files = {"model.gltf": path}
    for kind in ("buffers", "images"):
        for k, item in enumerate(document.get(kind) or []):
            uri = item.get("uri") if isinstance(item, dict) else None
            if not isinstance(uri, str) or uri.startswith("data:"):
                continue
            name = unquote(uri)
            target = (folder / name).resolve()
            if not target.is_relative_to(folder) or "://" in uri:
                raise ViewerError(f"{path}: {kind}[{k}] uri {uri!r} is outside the file's folder")
            files[name] = target
    return ViewerAsset(path.name, "model.gltf", files)


def usd_to_gltf(path: Path, out: Path) -> None:
    """Convert a baked USD file to a GLB (see the module docstring)."""
    from ..character import CharacterError
    from ..exporters.gltf import export_gltf
    from ..importers import load_character

    try:
        character = load_character(path)
    except CharacterError:  # no UsdSkel rig: a point cache
        character = None
    if character is not None and character.meshes:
        names = [c.name for c in character.clips] or [None]
        scenes = [character.scene(name) for name in names]
        dqs = any(b.method == "dqs" for b in character.meshes)
        export_gltf(scenes, out, morph=dqs,
                    clip_names=[s.name for s in scenes] if names == [None] else names)
        return
    _point_cache_to_gltf(path, out)


def _point_cache_to_gltf(path: Path, out: Path) -> None:
    import numpy as np

    from ..exporters.gltf import export_point_cache_gltf
    from ..mesh import Mesh
    from ..usd.read import (
        SkinnedMeshes,
        find_mesh_prims,
        make_xform_cache,
        open_stage,
        read_mesh_topology,
        read_points,
        read_world_transform,
        stage_time_range,
        stage_up_axis,
    )

    stage = open_stage(path)
    prims = find_mesh_prims(stage)
    if not prims:
        raise ViewerError(f"{path}: has no visible mesh to show")
    start, end, fps = stage_time_range(stage, prims)
    codes = np.arange(start, end + 0.5)
    skinned = SkinnedMeshes(stage)
    cache = make_xform_cache(start)
    meshes = []
    frames: list[list[np.ndarray]] = [[] for _ in prims]
    for code in codes:
        cache.SetTime(code)
        for k, prim in enumerate(prims):
            if skinned.is_skinned(prim):
                points = skinned.world_points(prim, cache, code)
            else:
                m = read_world_transform(cache, prim)
                points = read_points(prim, code) @ m[:3, :3].T + m[:3, 3]
            frames[k].append(points)
    for k, prim in enumerate(prims):
        topology = read_mesh_topology(prim, start)
        rest = Mesh(frames[k][0], topology.corner_vertices, name=prim.GetName())
        meshes.append((prim.GetName(), rest, np.stack(frames[k])))
    export_point_cache_gltf(meshes, out, fps=fps, name=path.stem, up_axis=stage_up_axis(stage))
