"""Shared test helpers: a tube mesh to skin, and OpenUSD's own skinning of a written rig.

Used by test_usd_skel.py, test_skel_scales.py and test_character.py to compare warpskin's baked
points with what UsdSkel (its skinning query) computes from the ``SkelRoot`` warpskin wrote; and
comparisons of two takes (a stitched or chunked take against a single-file bake: test_batch.py,
test_bake_stream.py).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from pxr import Usd, UsdGeom, UsdSkel

from warpskin import Mesh


def tube(*, rings: int = 13, segments: int = 16, radius: float = 0.2,
         length: float = 2.0) -> Mesh:
    """An open tube along +y from y = 0 to ``length``, counter-clockwise seen from outside.

    Args:
        rings: Rings of vertices along the axis (≥ 2).
        segments: Vertices per ring (≥ 3).
        radius: Tube radius (scene units).
        length: Tube length along +y (scene units).

    Returns:
        A ``Mesh`` named ``"tube"`` with ``rings · segments`` points and
        ``2 · (rings − 1) · segments`` triangles.
    """
    angles = 2 * np.pi * np.arange(segments) / segments
    heights = np.linspace(0.0, length, rings)
    points = np.array([[radius * np.cos(a), h, -radius * np.sin(a)]
                       for h in heights for a in angles])
    faces = []
    for r in range(rings - 1):
        for s in range(segments):
            a, b = r * segments + s, r * segments + (s + 1) % segments
            c, d = a + segments, b + segments
            faces += [[a, b, d], [a, d, c]]
    return Mesh(points, np.array(faces), name="tube")


def usd_skinned_points(path, root_path: str, frames: int | None = None, *,
                       mesh: str = "mesh") -> np.ndarray:
    """``(frames, V, 3)`` points OpenUSD's own skinning computes from a written rig.

    Args:
        path: The USD file.
        root_path: Prim path of the ``SkelRoot``; its children ``mesh`` and ``skeleton`` are
            the skinned mesh and its skeleton (the layout warpskin writes).
        frames: Time codes ``0 .. frames − 1``; None: ``0`` to the stage's end time code.
        mesh: Name of the skinned mesh under the root (a shared rig's meshes are named after
            their objects: ``Torso``, ``Head`` ...).

    Returns:
        The skinned points of each frame, float64.
    """
    stage = Usd.Stage.Open(str(path))
    cache = UsdSkel.Cache()
    root = UsdSkel.Root(stage.GetPrimAtPath(root_path))
    cache.Populate(root, Usd.PrimDefaultPredicate)
    prim = stage.GetPrimAtPath(f"{root_path}/{mesh}")
    query = cache.GetSkinningQuery(prim)
    skel_query = cache.GetSkelQuery(UsdSkel.Skeleton(stage.GetPrimAtPath(f"{root_path}/skeleton")))
    if frames is None:
        frames = int(stage.GetEndTimeCode()) + 1
    out = []
    for frame in range(frames):
        transforms = skel_query.ComputeSkinningTransforms(frame)
        points = UsdGeom.Mesh(prim).GetPointsAttr().Get()
        assert query.ComputeSkinnedPoints(transforms, points, frame)
        out.append(np.asarray(points, dtype=np.float64))
    return np.stack(out)


def attribute_values(stage: Usd.Stage, time: float) -> dict[str, object]:
    """Every authored attribute value of the stage at ``time``, by attribute path."""
    values = {}
    for prim in stage.Traverse():
        for attribute in prim.GetAttributes():
            if attribute.HasAuthoredValue():
                values[str(attribute.GetPath())] = attribute.Get(time)
    return values


def time_samples(stage: Usd.Stage) -> dict[str, list[float]]:
    """The time samples of every attribute of the stage that has any, by attribute path."""
    samples = {}
    for prim in stage.Traverse():
        for attribute in prim.GetAttributes():
            times = attribute.GetTimeSamples()
            if times:
                samples[str(attribute.GetPath())] = list(times)
    return samples


def assert_same_time_samples(stitched: Usd.Stage, single: Usd.Stage) -> None:
    """The same attributes carry time samples at the same times (no extra sample at a chunk
    boundary), on the stage and on its flattened layer."""
    want = time_samples(single)
    assert want
    flat = Usd.Stage.Open(stitched.Flatten())
    for stage in (stitched, flat):
        got = time_samples(stage)
        assert set(got) == set(want)
        for name, times in want.items():
            assert got[name] == times, f"{name}: {len(got[name])} samples, {len(times)} wanted"


def assert_same_take(stitched: Path, single: Path, frames: range, extra=()) -> None:
    """Every attribute of ``stitched`` equals ``single``'s, exactly, at every frame, with the
    same time samples (also after Flatten).

    At the ``extra`` times between frames (across chunk boundaries) values are interpolated;
    USD's value-clip interpolation of some types rounds differently (1e-8 on normals), so those
    compare to 1e-6.
    """
    a, b = Usd.Stage.Open(str(stitched)), Usd.Stage.Open(str(single))
    assert_same_time_samples(a, b)
    assert a.GetTimeCodesPerSecond() == b.GetTimeCodesPerSecond()
    assert (a.GetStartTimeCode(), a.GetEndTimeCode()) == (frames.start, frames.stop - 1)
    for time in frames:
        got, want = attribute_values(a, time), attribute_values(b, time)
        assert set(got) == set(want), time
        for name, value in want.items():
            assert got[name] == value, f"{name} at {time}"
    for time in extra:
        got, want = attribute_values(a, time), attribute_values(b, time)
        for name, value in want.items():
            if got[name] == value:
                continue
            np.testing.assert_allclose(np.asarray(got[name], dtype=float),
                                       np.asarray(value, dtype=float), atol=1e-6,
                                       err_msg=f"{name} at {time}")
    points = [p for p in want if p.endswith(".points")]
    assert points  # the comparison saw the point caches


def assert_same_samples(got_path, want_path) -> None:
    """Every attribute of ``want_path``'s stage has, in ``got_path``'s, the same time samples
    (the same times, the same values, exactly) and the same default value; and no other."""
    got, want = Usd.Stage.Open(str(got_path)), Usd.Stage.Open(str(want_path))
    assert (got.GetStartTimeCode(), got.GetEndTimeCode()) == (want.GetStartTimeCode(),
                                                              want.GetEndTimeCode())
    assert got.GetTimeCodesPerSecond() == want.GetTimeCodesPerSecond()
    seen = set()
    sampled = 0
    for prim in want.Traverse():
        for attribute in prim.GetAttributes():
            if not attribute.HasAuthoredValue():
                continue
            path = attribute.GetPath()
            seen.add(str(path))
            other = got.GetAttributeAtPath(path)
            assert other and other.HasAuthoredValue(), path
            times = attribute.GetTimeSamples()
            assert other.GetTimeSamples() == times, path
            sampled += bool(times)
            for time in times:
                assert other.Get(time) == attribute.Get(time), f"{path} at {time}"
            assert other.Get(Usd.TimeCode.Default()) == attribute.Get(Usd.TimeCode.Default()), path
    extra = {str(a.GetPath()) for prim in got.Traverse() for a in prim.GetAttributes()
             if a.HasAuthoredValue()} - seen
    assert not extra, sorted(extra)[:5]
    assert sampled  # the comparison saw time samples
