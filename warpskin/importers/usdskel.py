"""UsdSkel rigs (``.usd``/``.usda``/``.usdc``/``.usdz``) → :class:`~warpskin.character.Character`.

Everything is read through UsdSkel's own queries (``UsdSkel.Cache``, ``SkeletonQuery``,
``SkinningQuery``, ``AnimQuery``), so the file means what OpenUSD says it means:

* the skeleton: joint order (``joints``; parents from the joint paths, ``a/b`` is the child of
  ``a``), ``restTransforms`` (local rest; derived from the bind pose where absent) and
  ``bindTransforms`` (world bind, kept as an explicit bind: it may differ from the rest pose);
  joint names are the last path element, sanitized to unique identifiers;
* every mesh bound to it (``SkelBindingAPI`` skinning targets): points with
  ``primvars:skel:geomBindTransform`` folded in (the mesh is stored in skeleton space),
  polygons as triangle fans, joint influences (``vertex`` interpolation: K per vertex;
  ``constant``: rigid, every vertex the same K), through the mesh's own ``skel:joints``
  order when it has one, normalized (UsdSkel does not normalize; warpskin does), and
  ``skel:skinningMethod`` (:attr:`SkinBinding.method`); the binding's transform is the
  Skeleton prim's local-to-world (UsdSkel poses skinned points in skeleton space);
* the skeleton's ``skel:animationSource`` as one clip named after the SkelAnimation prim:
  translations, rotations and scales at each of its time samples (time code ÷
  ``timeCodesPerSecond`` → seconds, from the first sample), linear between samples (slerp for
  rotations) like UsdSkel; joints the animation does not cover keep their rest transform.

Not read: blend shapes (warned once), non-mesh skinning targets, animated geomBind or skeleton
placement (the default time is used), several skeletons at once (pick one with
``skeleton=``).
"""

from __future__ import annotations

import os
import re
import warnings
from pathlib import Path

import numpy as np

from ..animation import JointTrack, RotationKeys, SkeletonAnimation
from ..character import Character, CharacterError, CharacterWarning, Clip, SkinBinding
from ..errors import MeshWarning, WarpskinError
from ..mesh import Mesh
from ..params import Keyframes
from ..skeleton import Skeleton
from ..weights import MAX_INFLUENCES, SkinWeights
from ._float32 import FLOAT32_MAX, first_beyond_float32
from ._names import sanitize_names
from ._uris import check_usd_layers

__all__ = ["load_usdskel"]

#: ``skel:skinningMethod`` token → warpskin method.
METHODS = {"classicLinear": "lbs", "dualQuaternion": "dqs"}


def _matrices(values) -> np.ndarray:
    """``Vt.Matrix4dArray`` (row-vector) → ``(N, 4, 4)`` column-vector float64."""
    return np.transpose(np.asarray(values, dtype=np.float64).reshape(-1, 4, 4), (0, 2, 1))


def _parents(joint_order) -> list[int]:
    from pxr import Sdf

    index = {str(p): k for k, p in enumerate(joint_order)}
    parents = []
    for path in joint_order:
        parent = Sdf.Path(str(path)).GetParentPath()
        k = -1
        while not parent.isEmpty and str(parent) not in ("", ".", "/"):
            if str(parent) in index:
                k = index[str(parent)]
                break
            parent = parent.GetParentPath()
        parents.append(k)
    return parents


#: A relative (or absolute) prim path: identifiers joined by "/", no "..", ".", or "//".
_JOINT_PATH = re.compile(r"/?(?!\d)\w+(/(?!\d)\w+)*")


def _check_joint_paths(order, where: str) -> None:
    """Refuse joint paths UsdSkel would read as something else (duplicates, ``..``, ``//``).

    An ill-formed path is an empty ``Sdf.Path`` to OpenUSD (a second root, silently), and a
    duplicate path loses its animation to the other joint of the same path.
    """
    seen: dict[str, int] = {}
    for k, joint in enumerate(str(p) for p in order):
        if not _JOINT_PATH.fullmatch(joint):
            raise CharacterError(f"{where}: joint {k} path {joint!r} is not a relative prim path "
                                 "(names joined by '/', without '.', '..' or '//')")
        if joint in seen:
            raise CharacterError(f"{where}: joint path {joint!r} is listed twice (joints "
                                 f"{seen[joint]} and {k})")
        seen[joint] = k


def _check_float32(matrices: np.ndarray, order, what: str) -> None:
    """Refuse ``(J, 4, 4)`` matrices (file order) with a value beyond float32's range."""
    bad = first_beyond_float32(matrices)
    if bad is not None:
        raise CharacterError(f"{what} of joint {str(order[bad[0]])!r} hold "
                             f"{matrices[bad]:.4g}, beyond the float32 range "
                             f"(±{FLOAT32_MAX:.4g})")


def _find_skeletons(stage, cache, predicate):
    """``[(skeleton prim, [SkinningQuery])]`` bound under every SkelRoot, in stage order."""
    from pxr import UsdSkel

    found: dict[str, tuple] = {}
    for prim in stage.Traverse():
        if prim.IsA(UsdSkel.Root):
            root = UsdSkel.Root(prim)
            cache.Populate(root, predicate)
            for binding in cache.ComputeSkelBindings(root, predicate):
                skel = binding.GetSkeleton()
                key = str(skel.GetPrim().GetPath())
                entry = found.setdefault(key, (skel, []))
                entry[1].extend(binding.GetSkinningTargets())
    if not found:  # a Skeleton without SkelRoot or meshes (motion only)
        for prim in stage.Traverse():
            if prim.IsA(UsdSkel.Skeleton):
                found[str(prim.GetPath())] = (UsdSkel.Skeleton(prim), [])
    return list(found.values())


def load_usdskel(path: str | os.PathLike, *, skeleton: str | None = None,
                 allow_outside_uris: bool = False) -> Character:
    """Read a UsdSkel rig: one skeleton, the meshes bound to it and its animation.

    Args:
        path: The USD file.
        skeleton: Prim path of the Skeleton to import when the file has several.
        allow_outside_uris: Follow sublayers, references and payloads outside the file's
            folder (refused by default: :func:`~warpskin.importers._uris.check_usd_layers`).

    Returns:
        A :class:`~warpskin.character.Character` (meshes in skeleton space, ``up_axis`` and
        ``meters_per_unit`` of the stage, at most one clip).

    Raises:
        CharacterError: For an unreadable file, no or several skeletons, a joint index out of
            range, a vertex whose weights sum to 0, or a skeleton warpskin cannot hold.
    """
    from pxr import Usd, UsdGeom, UsdSkel

    from ..usd.read import UsdReadError, open_stage, read_mesh_topology, read_points

    path = Path(path)
    layers = check_usd_layers(path, allow_outside=allow_outside_uris)
    try:
        stage = open_stage(path)
    except UsdReadError as exc:
        raise CharacterError(str(exc)) from None
    del layers  # the stage holds them now
    predicate = Usd.PrimDefaultPredicate
    cache = UsdSkel.Cache()
    skeletons = _find_skeletons(stage, cache, predicate)
    if skeleton is not None:
        skeletons = [s for s in skeletons if str(s[0].GetPrim().GetPath()) == skeleton]
        if not skeletons:
            raise CharacterError(f"{path}: no Skeleton prim at {skeleton!r}")
    if not skeletons:
        raise CharacterError(f"{path}: no UsdSkel Skeleton in the file")
    if len(skeletons) > 1:
        names = ", ".join(str(s[0].GetPrim().GetPath()) for s in skeletons)
        raise CharacterError(
            f"{path}: {len(skeletons)} skeletons ({names}); warpskin imports one: pass "
            "skeleton=<prim path>"
        )
    skel, targets = skeletons[0]
    skel_path = skel.GetPrim().GetPath()
    query = cache.GetSkelQuery(skel)
    if not query:
        raise CharacterError(f"{path}: {skel_path}: UsdSkel cannot read this skeleton")
    order = list(query.GetJointOrder())
    if not order:
        raise CharacterError(f"{path}: {skel_path}: skeleton has no joints")
    _check_joint_paths(order, f"{path}: {skel_path}")
    parents = _parents(order)
    bind_value = skel.GetBindTransformsAttr().Get()
    if bind_value is None or len(bind_value) != len(order):
        got = 0 if bind_value is None else len(bind_value)
        raise CharacterError(
            f"{path}: {skel_path}: needs {len(order)} bindTransforms, has {got}"
        )
    bind = _matrices(bind_value)
    rest_value = skel.GetRestTransformsAttr().Get()
    if rest_value is not None and len(rest_value) == len(order):
        rest = _matrices(rest_value)
    else:  # no rest pose: the bind pose, made local
        rest = np.array([bind[k] if p < 0 else np.linalg.solve(bind[p], bind[k])
                         for k, p in enumerate(parents)])
    file_names = [str(p).rsplit("/", 1)[-1] for p in order]
    names = sanitize_names(file_names)
    _check_float32(bind, order, f"{path}: {skel_path}: bindTransforms")
    try:
        skeleton_model = Skeleton(names, parents, rest, bind_world=bind, single_root=False)
    except WarpskinError as exc:
        raise CharacterError(f"{path}: {skel_path}: {exc}") from None
    with np.errstate(over="ignore", invalid="ignore"):  # reported just below
        rest_world = skeleton_model.world_transforms(skeleton_model.rest_local)
    _check_float32(rest_world[skeleton_model.stored_index], order,
                   f"{path}: {skel_path}: restTransforms")
    placement = _matrices([UsdGeom.Xformable(skel.GetPrim()).ComputeLocalToWorldTransform(
        Usd.TimeCode.Default())])[0]
    joint_index = {str(p): k for k, p in enumerate(order)}

    meshes: list[SkinBinding] = []
    blend_warned = False
    taken: set[str] = set()
    for target in targets:
        prim = target.GetPrim()
        where = f"{path}: {prim.GetPath()}"
        if not prim.IsA(UsdGeom.Mesh):
            warnings.warn(f"{where}: skinned {prim.GetTypeName()} is not a mesh; skipped",
                          MeshWarning, stacklevel=2)
            continue
        if target.HasBlendShapes() and not blend_warned:
            warnings.warn(f"{where}: blend shapes are not imported", MeshWarning, stacklevel=2)
            blend_warned = True
        try:
            topology = read_mesh_topology(prim)
            points = read_points(prim)
        except UsdReadError as exc:
            raise CharacterError(str(exc)) from None
        geom_bind = _matrices([target.GetGeomBindTransform()])[0]
        det = np.linalg.det(geom_bind[:3, :3]) if np.isfinite(geom_bind).all() else np.nan
        if not abs(det) > 1e-12:
            warnings.warn(f"{where}: primvars:skel:geomBindTransform is singular (det {det:.3g}):"
                          " the mesh collapses where UsdSkel poses it", CharacterWarning,
                          stacklevel=2)
        with np.errstate(over="ignore", invalid="ignore"):  # reported just below
            points = points @ geom_bind[:3, :3].T + geom_bind[:3, 3]
        bad = first_beyond_float32(points)
        if bad is not None:
            raise CharacterError(f"{where}: point {bad[0]} with primvars:skel:geomBindTransform "
                                 f"folded in is beyond the float32 range (±{FLOAT32_MAX:.4g})")
        weights = _influences(target, len(points), order, joint_index, skeleton_model, where)
        method = METHODS.get(str(target.GetSkinningMethod()))
        if method is None:
            raise CharacterError(
                f"{where}: unknown skel:skinningMethod {target.GetSkinningMethod()!r}"
            )
        name = prim.GetName()
        if name == "mesh" and prim.GetParent().IsA(UsdSkel.Root):  # warpskin's own layout
            name = prim.GetParent().GetName()
        name = sanitize_names([name])[0]
        if name in taken:  # two meshes called "mesh" under different roots
            name = sanitize_names(sorted(taken) + [name])[-1]
        taken.add(name)
        try:
            mesh = Mesh(points, topology.corner_vertices, name=name)
        except WarpskinError as exc:
            raise CharacterError(f"{where}: {exc}") from None
        meshes.append(SkinBinding(name, mesh, weights, transform=placement, method=method))

    clips = []
    anim_query = query.GetAnimQuery()
    if anim_query:
        clips.append(_clip(stage, anim_query, order, skeleton_model, path))
    default = stage.GetDefaultPrim()
    return Character(
        name=sanitize_names([default.GetName() if default else path.stem])[0],
        skeleton=skeleton_model,
        meshes=meshes,
        clips=clips,
        source=path,
        up_axis="Z" if UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z else "Y",
        meters_per_unit=float(UsdGeom.GetStageMetersPerUnit(stage)),
        source_names={n: f for n, f in zip(names, file_names, strict=True) if n != f},
    )


def _influences(target, point_count, order, joint_index, skeleton, where) -> SkinWeights:
    """The mesh's joint influences as normalized :class:`SkinWeights` (stored joint indices)."""
    if not target.HasJointInfluences():
        raise CharacterError(f"{where}: bound to the skeleton but has no joint influences")
    result = target.ComputeVaryingJointInfluences(point_count)
    if not result or len(result) != 2 or result[0] is None:
        raise CharacterError(f"{where}: UsdSkel cannot read its joint influences")
    k = int(target.GetNumInfluencesPerComponent())
    indices = np.asarray(result[0], dtype=np.int64).reshape(point_count, k)
    weights = np.asarray(result[1], dtype=np.float64).reshape(point_count, k)
    mesh_order = target.GetJointOrder()
    if mesh_order:  # the mesh's own skel:joints: map its indices onto the skeleton's order
        mapping = []
        for joint in mesh_order:
            if str(joint) not in joint_index:
                raise CharacterError(f"{where}: skel:joints names {str(joint)!r}, not a joint "
                                     "of the skeleton")
            mapping.append(joint_index[str(joint)])
        count = len(mapping)
        mapping = np.asarray(mapping)
    else:
        count = len(order)
        mapping = np.arange(count)
    if not (np.isfinite(weights).all() and (weights >= 0).all()):
        v = int(np.argmax(~(np.isfinite(weights) & (weights >= 0)).all(axis=1)))
        raise CharacterError(f"{where}: vertex {v} has a negative or non-finite joint weight")
    used = weights > 0
    bad = used & ((indices < 0) | (indices >= count))
    if bad.any():
        v, c = np.argwhere(bad)[0]
        raise CharacterError(
            f"{where}: vertex {v} joint index {int(indices[v, c])} out of range [0, {count})"
        )
    sums = weights.sum(axis=1)
    if (sums <= 0).any():
        v = int(np.argmax(sums <= 0))
        raise CharacterError(f"{where}: vertex {v} has joint weights summing to 0")
    stored = skeleton.stored_index[mapping[np.where(used, indices, 0)]]
    weights = weights / sums[:, None]
    rank = np.argsort(-weights, axis=1, kind="stable")  # decreasing, as SkinWeights keeps them
    stored = np.take_along_axis(stored, rank, axis=1)
    weights = np.take_along_axis(weights, rank, axis=1)
    if k > MAX_INFLUENCES:  # keep the strongest, renormalized
        stored, weights = stored[:, :MAX_INFLUENCES], weights[:, :MAX_INFLUENCES]
        weights = weights / weights.sum(axis=1, keepdims=True)
        warnings.warn(f"{where}: {k} influences per vertex; the {MAX_INFLUENCES} strongest are "
                      "kept", MeshWarning, stacklevel=3)
    return SkinWeights(stored, weights)


def _clip(stage, anim_query, order, skeleton: Skeleton, path: Path) -> Clip:
    """The skeleton's animation source as a clip in seconds from its first sample."""
    from pxr import Usd

    prim = anim_query.GetPrim()
    codes = [float(c) for c in anim_query.GetJointTransformTimeSamples()]
    per_second = float(stage.GetTimeCodesPerSecond())
    if codes and not (np.isfinite(per_second) and per_second > 0):
        raise CharacterError(f"{path}: timeCodesPerSecond is {per_second:g}; it must be a finite "
                             "number > 0 to time the animation")
    if not codes:
        codes = [Usd.TimeCode.Default()]
        times = np.zeros(1)
        rate = None
    else:
        times = (np.asarray(codes) - codes[0]) / per_second
        steps = np.diff(codes)
        rate = per_second / float(steps[0]) if len(steps) and np.allclose(steps, steps[0]) \
            else per_second
    anim_order = [str(j) for j in anim_query.GetJointOrder()]
    index = {str(p): k for k, p in enumerate(order)}
    rows = [(a, index[j]) for a, j in enumerate(anim_order) if j in index]
    translations = np.empty((len(codes), len(anim_order), 3))
    rotations = np.empty((len(codes), len(anim_order), 4))
    scales = np.empty((len(codes), len(anim_order), 3))
    for f, code in enumerate(codes):
        value = anim_query.ComputeJointLocalTransformComponents(code)
        if not value or len(value) != 3 or len(value[0]) != len(anim_order):
            raise CharacterError(f"{path}: {prim.GetPath()}: cannot read its joint transforms "
                                 f"at time {code}")
        translations[f] = np.asarray(value[0], dtype=np.float64)
        rotations[f] = np.asarray(value[1], dtype=np.float64)  # Gf.Quatf memory: (x, y, z, w)
        scales[f] = np.asarray(value[2], dtype=np.float64)
    where = f"{path}: {prim.GetPath()}"
    for name, values in (("translations", translations), ("rotations", rotations),
                         ("scales", scales)):
        bad = ~np.isfinite(values).all(axis=2)
        if bad.any():
            f, a = np.argwhere(bad)[0]
            raise CharacterError(f"{where}: {name} of joint {anim_order[a]!r} at time code "
                                 f"{codes[f]:g} are not finite")
    zero = np.linalg.norm(rotations, axis=2) < 1e-12
    if zero.any():
        f, a = np.argwhere(zero)[0]
        raise CharacterError(f"{where}: rotations of joint {anim_order[a]!r} at time code "
                             f"{codes[f]:g} is a zero quaternion")
    tracks = {}
    for a, k in rows:
        tracks[skeleton.names[skeleton.stored_index[k]]] = JointTrack(
            translation=_keys(times, translations[:, a]),
            rotation=_rotation_keys(times, rotations[:, a]),
            scale=_keys(times, scales[:, a]),
        )
    try:
        animation = SkeletonAnimation(skeleton, tracks, time_unit="seconds")
    except WarpskinError as exc:
        raise CharacterError(f"{path}: {prim.GetPath()}: {exc}") from None
    return Clip(prim.GetName(), animation, float(times[-1]),
                start=codes[0] / per_second if rate else 0.0, frame_rate=rate)


def _keys(times: np.ndarray, values: np.ndarray):
    """A constant where every sample holds one value, else linear keyframes."""
    if (values == values[0]).all():
        return values[0].copy()
    return Keyframes(times, values)


def _rotation_keys(times: np.ndarray, values: np.ndarray):
    if (values == values[0]).all():
        return values[0] / np.linalg.norm(values[0])
    return RotationKeys(times, values)
