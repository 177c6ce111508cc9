"""Evaluation bookkeeping: counts spread over seeds and one cycle report per evaluated episode, from the
real env and its scripted expert; `cyclemanip eval` itself runs in tests/test_policy.py on a trained
checkpoint."""

import json

from conftest import make

from gym_cyclemanip.wrappers import CycleEvalRecorder
from lerobot_cyclemanip.evaluate import cycle_metrics, load_reports


def test_recorder_spreads_counts_and_writes_one_report_per_seeded_episode(tmp_path):
    path = tmp_path / "reports.jsonl"
    env = CycleEvalRecorder(make("bottle_shaking", obs_type="state"), report_path=str(path), cycles=(1, 8))
    for seed in (1000, 1001, 1002):
        env.reset(seed=seed)
        expert = env.unwrapped.expert()
        while True:
            *_, terminated, truncated, _ = env.step(expert.act())
            if terminated or truncated:
                break
    env.reset()  # an autoreset-style episode: no seed, so it is not an evaluation episode
    expert = env.unwrapped.expert()
    for _ in range(env.spec.max_episode_steps if env.spec else 400):
        *_, terminated, truncated, _ = env.step(expert.act())
        if terminated or truncated:
            break
    rows = load_reports(path)
    assert [r["seed"] for r in rows] == [1000, 1001, 1002]
    assert [r["target_cycles"] for r in rows] == [1, 2, 3]  # 1 + seed mod 8
    assert all(r["success"] and r["counted_cycles"] == r["target_cycles"] for r in rows)
    assert all(r["instruction"] and not r["truncated"] for r in rows)
    m = cycle_metrics(rows)
    assert m["overall"] == {"episodes": 3, "success_rate": 100.0, "cycle_deviation": 0.0, "exact_count_rate": 100.0}
    assert sorted(m["per_n"]) == [1, 2, 3]
    json.dumps(m)


def test_explicit_count_wins_and_bad_ranges_are_errors(tmp_path):
    import pytest

    env = CycleEvalRecorder(make("bottle_shaking", obs_type="state"), cycles=(2, 4))
    env.reset(seed=5, options={"target_cycles": 7})
    assert env.unwrapped.target_cycles == 7
    env.reset(seed=5)
    assert env.unwrapped.target_cycles == 2 + 5 % 3
    with pytest.raises(ValueError, match="cycles"):
        CycleEvalRecorder(make("bottle_shaking", obs_type="state"), cycles=(3, 1))
