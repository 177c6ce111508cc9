"""The high-overhead history sampler: the authors' published table, the edge cases, the ablations."""

import numpy as np
import pytest

from lerobot_cyclemanip.history_sampling import history_indices

# notes/reference-implementation.md §4.3: long_short_sample_indices(0, t, 6)
REFERENCE = {
    1: [0, 0, 0, 0, 0, 0], 2: [0, 0, 1, 0, 1, 1], 3: [0, 1, 2, 0, 1, 2], 4: [0, 1, 2, 1, 2, 3],
    5: [0, 2, 3, 1, 3, 4], 6: [0, 2, 4, 2, 4, 5], 8: [0, 3, 5, 4, 6, 7], 10: [0, 4, 7, 6, 8, 9],
    16: [0, 7, 11, 12, 14, 15], 33: [0, 16, 24, 29, 31, 32], 100: [0, 49, 74, 96, 98, 99],
    500: [0, 249, 374, 496, 498, 499],
}


@pytest.mark.parametrize("t", sorted(REFERENCE))
def test_binary_matches_the_reference_table(t):
    assert history_indices(t).tolist() == REFERENCE[t]


@pytest.mark.parametrize("strategy", ["binary", "uniform", "recent"])
@pytest.mark.parametrize("k", [1, 2, 5, 6, 9])
def test_always_k_valid_indices_with_the_current_frame(strategy, k):
    for t in range(1, 300):
        idx = history_indices(t, k, strategy)
        assert idx.shape == (k,) and idx.min() >= 0 and idx.max() == t - 1


def test_binary_reaches_the_episode_start_and_the_recent_past():
    for t in (50, 400, 5000):
        idx = history_indices(t)
        assert idx[0] == 0 and idx[1] == (t - 1) // 2  # long half: back to the start
        assert idx[3:].tolist() == [t - 4, t - 2, t - 1]  # short half: c - 3, c - 1, c


def test_ablations():
    assert history_indices(3, 6, "recent").tolist() == [0, 1, 2, 2, 2, 2]
    assert history_indices(20, 4, "recent").tolist() == [16, 17, 18, 19]
    assert history_indices(11, 6, "uniform").tolist() == [0, 2, 4, 6, 8, 10]
    assert history_indices(1, 3, "uniform").tolist() == [0, 0, 0]


def test_bad_input():
    with pytest.raises(ValueError, match="at least one frame"):
        history_indices(0)
    with pytest.raises(ValueError, match="unknown history strategy"):
        history_indices(5, strategy="random")
    with pytest.raises(ValueError, match="k must be"):
        history_indices(5, k=0)


def test_progress_bins():
    from lerobot_cyclemanip.history_sampling import progress_bins

    assert progress_bins(np.arange(10), 10).tolist() == [1, 2, 3, 4, 5, 6, 7, 8, 9, 9]
    bins = progress_bins(np.arange(200), 200)
    assert bins[0] == 0 and bins[-1] == 9 and np.all(np.diff(bins) >= 0)
    assert np.bincount(bins).tolist() == [19, 20, 20, 20, 20, 20, 20, 20, 20, 21]
    with pytest.raises(ValueError):
        progress_bins(5, 5)


def test_pose_differences():
    from lerobot_cyclemanip.history_sampling import pose_differences

    poses = np.cumsum(np.ones((5, 3)), axis=0) + 7.0
    d = pose_differences(poses)
    assert d.shape == (5, 3) and np.all(d[0] == 0) and np.all(d[1:] == 1)
    np.testing.assert_allclose(np.cumsum(d, axis=0) + poses[0], poses)
    with pytest.raises(ValueError):
        pose_differences(np.zeros((0, 3)))
