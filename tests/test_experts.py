"""Scripted experts over N = 1..8, validated by the physical evaluator, on fixed seeds.

The statistics the first issue asked for (>= 95% success per N, counted == N on >= 99% of >= 200 episodes per
task) are measured by benchmarks/sim_bench.py (docs/benchmarks.md) and benchmarks/rest_bench.py
(docs/rest_test.md, 48 episodes x 3 noise levels); this test runs 4 episodes per N and task and allows one
failure per N (two miscounts per task), so that a regression in any expert or in the evaluator fails it
without the suite replaying 1,600 episodes (8 per N cost the suite's two workers about 2 minutes more)."""

from collections import defaultdict

import pytest
from conftest import make

from gym_cyclemanip.expert import ExpertPlanningError
from gym_cyclemanip.tasks import TASKS

EPISODES_PER_N = 4


@pytest.mark.parametrize("task", sorted(TASKS))
def test_experts_succeed_and_evaluator_agrees(task):
    env = make(task)
    base = env.unwrapped
    success, exact, planned = defaultdict(int), 0, 0
    total = 8 * EPISODES_PER_N
    for i in range(total):
        n = 1 + i % 8
        base.reset(seed=10_000 + i, options={"target_cycles": n})
        try:
            expert = base.expert()
        except ExpertPlanningError:
            continue  # counts as a failure of this seed
        planned += 1
        for _ in range(env.spec.max_episode_steps):
            *_, terminated, _, info = base.step(expert.act())
            if terminated:
                break
        report = base.cycle_report()
        success[n] += report.success
        exact += report.counted_cycles == (TASKS[task].fixed_cycles or n)
    for n in range(1, 9):
        assert success[n] >= EPISODES_PER_N - 1, f"N={n}: {success[n]}/{EPISODES_PER_N} expert successes"
    assert exact >= total - 2, f"counted == N in {exact}/{total} episodes"
    assert planned / total >= 0.95
