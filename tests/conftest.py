"""Shared helpers: run scripted (or deliberately wrong) joint-space plans through the real envs."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import gym_cyclemanip  # noqa: E402
from gym_cyclemanip.expert import SegmentExpert  # noqa: E402
from gym_cyclemanip.workcell import home_joint_vector  # noqa: E402


def make(task: str, **kwargs):
    return gym.make(gym_cyclemanip.gym_id(task), **kwargs)


def run_actions(env, actions, extra_hold: int = 0):
    """Step the unwrapped env through an iterable of 14-D actions until it terminates; return the
    final report and the number of steps taken."""
    base = env.unwrapped
    last = None
    for a in actions:
        last = a
        _, _, terminated, _, _ = base.step(a)
        if terminated:
            return base.cycle_report()
    for _ in range(extra_hold):
        _, _, terminated, _, _ = base.step(last)
        if terminated:
            break
    return base.cycle_report()


def play(env, segments, extra_hold: int = 40):
    """Run a list of Segments (starting from home) through the env."""
    expert = SegmentExpert(home_joint_vector(), segments)
    return run_actions(env, (expert.act() for _ in range(len(expert))), extra_hold)


@pytest.fixture
def rng():
    return np.random.default_rng(0)
