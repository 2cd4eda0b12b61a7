"""warpskin.launch: a split CPU launch covers each element once, with the bits of one launch."""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp
from test_skinning import random_influences, random_rigid, upload
from warpskin.kernels import skinning as skinning_kernels

import warpskin.launch as launch
from warpskin.skinning import influence_views


@pytest.fixture
def three_threads():
    before = launch.cpu_thread_count()
    launch.set_cpu_thread_count(3)
    yield 3
    launch.set_cpu_thread_count(before)


def test_pieces_tile_the_range_once_and_give_the_bits_of_one_launch(three_threads, rng,
                                                                    monkeypatch):
    count = 100_003  # not a multiple of the piece count
    points = rng.uniform(-1, 1, (count, 3))
    idx, w = random_influences(rng, count, 6, 4)
    p, ia, wa, mats = upload("cpu", points, idx, w, random_rigid(rng, 6))
    vi, vw = influence_views(ia, wa)
    whole = wp.empty_like(p)
    with launch.single_threaded():
        launch.launch_elements(skinning_kernels.skin_points_lbs4_kernel, count,
                               inputs=[p, vi, vw, mats], outputs=[whole], device="cpu")
    calls = []
    real_launch = wp.launch

    def recording_launch(kernel, dim, inputs, outputs, device):
        calls.append((inputs[0], dim))
        real_launch(kernel, dim=dim, inputs=inputs, outputs=outputs, device=device)

    monkeypatch.setattr(launch.wp, "launch", recording_launch)
    split = wp.array(np.full((count, 3), np.nan, np.float32), dtype=wp.vec3, device="cpu")
    launch.launch_elements(skinning_kernels.skin_points_lbs4_kernel, count,
                           inputs=[p, vi, vw, mats], outputs=[split], device="cpu")
    want_pieces = min(3 * launch.PIECES_PER_THREAD, count // (launch.SPLIT_THRESHOLD // 2))
    assert len(calls) == want_pieces == 12
    covered = np.zeros(count, dtype=np.int32)
    for start, dim in calls:
        covered[start:start + dim] += 1
    np.testing.assert_array_equal(covered, 1)  # every element exactly once
    np.testing.assert_array_equal(split.numpy(), whole.numpy())  # no NaN left, same bits
