"""Counts beyond the trained range (issue 13): `--env.cycles=9-12` commands N = 9..12 with episode limits
that grow with N, and is refused, with the reason, on tasks that cannot make more cycles."""

import gymnasium as gym
import pytest

import gym_cyclemanip  # noqa: F401
from gym_cyclemanip import gym_id
from gym_cyclemanip.episode_limits import episode_limit, extrapolation_refusal
from gym_cyclemanip.tasks import TASKS

EXTRAPOLATABLE = sorted(t for t, cls in TASKS.items() if extrapolation_refusal(cls, 12) is None)


def test_which_tasks_allow_twelve_cycles_and_why_not():
    assert EXTRAPOLATABLE == ["block_hammering", "bottle_shaking", "chemical_mixing", "dual_knife_chopping",
                              "egg_beating", "roller_rolling"]
    assert "at most 8 cycles" in extrapolation_refusal(TASKS["carrot_cutting"], 9)
    assert "fixed" in extrapolation_refusal(TASKS["morse_tapping"], 12)
    assert extrapolation_refusal(TASKS["carrot_cutting"], 8) is None  # the trained range is always allowed
    env = gym.make(gym_id("carrot_cutting"), obs_type="state")
    with pytest.raises(ValueError, match="at most 8 cycles"):
        env.reset(seed=0, options={"target_cycles": 9})


@pytest.mark.parametrize("task", EXTRAPOLATABLE)
def test_the_expert_makes_twelve_cycles_within_the_grown_limit(task):
    limit = episode_limit(task, 12)
    assert limit > TASKS[task].max_episode_steps == episode_limit(task, 8)
    env = gym.make(gym_id(task), obs_type="state", max_episode_steps=limit)
    base = env.unwrapped
    env.reset(seed=7, options={"target_cycles": 12})
    expert = base.expert()
    assert len(expert) * 1.5 <= limit
    for _ in range(limit):
        *_, terminated, truncated, info = env.step(expert.act())
        if terminated or truncated:
            break
    report = base.cycle_report()
    assert terminated and report.success and report.counted_cycles == 12, report


def test_lerobot_env_config_grows_the_limit_and_refuses_with_the_reason():
    from lerobot_cyclemanip.lerobot_env import CycleManipEnvConfig

    cfg = CycleManipEnvConfig(task="BottleShaking-v0", obs_type="state", cycles="9-12")
    assert cfg.gym_kwargs["max_episode_steps"] == episode_limit("bottle_shaking", 12)
    assert "max_episode_steps" not in CycleManipEnvConfig(task="BottleShaking-v0", cycles="1-8").gym_kwargs
    with pytest.raises(ValueError, match="--env.cycles=9-12: carrot_cutting allows at most 8 cycles"):
        CycleManipEnvConfig(task="CarrotCutting-v0", cycles="9-12")
    with pytest.raises(ValueError, match="morse_tapping always makes 9 cycles"):
        CycleManipEnvConfig(task="MorseTapping-v0", cycles="9-12")
