"""Shared fixtures: the Warp device(s) under test and the shared data folder."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
import warp as wp

from warpskin.deform.base import Deformer

ROOT = Path(__file__).resolve().parents[1]
#: ``../shared/data`` beside the checkout, or ``WARPSKIN_SHARED_DATA`` (a device machine, where
#: ``tools/device.sh`` carries a copy)
SHARED_DATA = Path(os.environ.get("WARPSKIN_SHARED_DATA") or ROOT.parent / "shared" / "data")
SHARED_MESHES = SHARED_DATA / "meshes"
PROJECT_DATA = ROOT / "data"

wp.config.log_level = max(wp.config.log_level, wp.LOG_WARNING)  # no banner, no load lines
wp.init()


def _devices() -> list[str]:
    devices = ["cpu"]
    if wp.is_cuda_available():
        devices.append("cuda:0")
    only = os.environ.get("WARPSKIN_TEST_DEVICE")
    return [only] if only else devices


@pytest.fixture(params=_devices())
def device(request) -> str:
    """Each test body runs once per Warp device: ``cpu``, plus ``cuda:0`` when present."""
    return request.param


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20261213)


def shared_file(*parts: str) -> Path:
    """Path of a file in ``../shared/data`` (e.g. ``shared_file("rigged", "bcn_human.glb")``).

    A checkout without that file skips the test with the reason; CI (``CI`` set) always has the
    shared data beside it, so there a missing file fails the test instead.
    """
    path = SHARED_DATA.joinpath(*parts)
    if not path.exists():
        _shared_data_missing(path)
    return path


def shared_mesh(name: str) -> Path:
    """Path of a mesh in ``../shared/data/meshes`` (see :func:`shared_file`)."""
    return shared_file("meshes", name)


def require_shared_data() -> None:
    """Skip (locally) or fail (in CI) when ``../shared/data/meshes`` is not there."""
    if SHARED_MESHES.exists() and any(SHARED_MESHES.iterdir()):
        return
    _shared_data_missing(SHARED_MESHES)


def _shared_data_missing(path: Path) -> None:
    """Skip the test (locally) or fail it (in CI, which always has the shared data)."""
    message = f"shared data not available: {path}"
    if os.environ.get("CI"):
        pytest.fail(message + " (CI must run with shared/ beside the checkout)")
    pytest.skip(message)


def cancelled_normal_count(mesh) -> int:
    """Numpy reference of the orientation report's ``cancelled_normals``: vertices in a face of
    non-zero area whose area-weighted face normals sum to ~0 (within ``CANCELLED_NORMALS``)."""
    from warpskin.normals import CANCELLED_NORMALS

    p, f = mesh.points, mesh.faces
    cross = np.cross(p[f[:, 1]] - p[f[:, 0]], p[f[:, 2]] - p[f[:, 0]])
    length = np.linalg.norm(cross, axis=1)
    corners = f.ravel()
    v = mesh.vertex_count
    total = np.bincount(corners, weights=np.repeat(length, 3), minlength=v)
    summed = np.stack([np.bincount(corners, weights=np.repeat(cross[:, k], 3), minlength=v)
                       for k in range(3)], axis=1)
    cancelled = (total > 0) & (np.linalg.norm(summed, axis=1) <= CANCELLED_NORMALS * total)
    return int(np.count_nonzero(cancelled))


def count_allocations(monkeypatch) -> list[str]:
    """Record every Warp array allocation from now on (the list it returns grows by one name
    per ``wp.array`` made); ``monkeypatch.undo()`` stops it."""
    allocations: list[str] = []
    for method in ("_init_new", "_init_from_data"):
        original = getattr(wp.array, method)

        def counting(self, *args, _original=original, _method=method, **kwargs):
            allocations.append(_method)
            return _original(self, *args, **kwargs)

        monkeypatch.setattr(wp.array, method, counting)
    return allocations


class FailAt(Deformer):
    """A test deformer: copies the points through, and raises ``RuntimeError(message)`` at
    one frame (a bake that fails part way)."""

    name = "fail"

    def __init__(self, frame: int, message: str = "failed"):
        self.frame = frame
        self.message = message

    def apply(self, points_in, points_out, time) -> None:
        if time.frame == self.frame:
            raise RuntimeError(self.message)
        wp.copy(points_out, points_in)
