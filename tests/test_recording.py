"""Recording one demonstration: kept only when the evaluator agrees; failed seeds are skipped."""

import numpy as np
import pytest
from conftest import make

from lerobot_cyclemanip.recording import episode_seed, record_expert_episode


def test_recorded_frames_and_labels():
    env = make("block_hammering", obs_type="state")
    ep = record_expert_episode(env, index=3, target_cycles=2, base_seed=7)
    assert ep.report["success"] and ep.report["counted_cycles"] == 2
    t = ep.length
    assert ep.frames["observation.state"].shape == (t, 14) and ep.frames["action"].shape == (t, 14)
    counts = ep.frames["cycle.count"][:, 0]
    assert counts[0] == 0 and counts[-1] == 2 and np.all(np.diff(counts) >= 0)
    np.testing.assert_allclose(ep.frames["cycle.progress"][:, 0], np.arange(t) / t, rtol=1e-6)
    assert np.all(ep.frames["cycle.target"] == 2)
    assert ep.seed == episode_seed(7, 3, 0) and ep.skipped == []
    again = record_expert_episode(make("block_hammering", obs_type="state"), 3, 2, 7)
    np.testing.assert_array_equal(again.frames["action"], ep.frames["action"])


def test_failed_demonstrations_are_skipped_never_kept():
    # An episode limit far shorter than the expert: every attempt fails and is reported, none is kept.
    env = make("bottle_shaking", obs_type="state", max_episode_steps=60)
    with pytest.raises(RuntimeError, match="failed 3 seeds in a row") as err:
        record_expert_episode(env, index=0, target_cycles=2, base_seed=0, max_attempts=3)
    assert "not finished after 60 steps" in str(err.value)
