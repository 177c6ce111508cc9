"""The registered gymnasium envs, driven through gym.make as a user would."""

import itertools
import re

import gymnasium as gym
import numpy as np
import pytest
from conftest import make

import gym_cyclemanip
from gym_cyclemanip.instructions import NUMBER_WORDS, count_phrase
from gym_cyclemanip.tasks import TASKS
from gym_cyclemanip.workcell import home_joint_vector

TASK_NAMES = sorted(TASKS)


@pytest.mark.parametrize("task", TASK_NAMES)
def test_registered_with_an_episode_limit(task):
    spec = gym.spec(gym_cyclemanip.gym_id(task))
    assert spec.max_episode_steps == TASKS[task].max_episode_steps
    with pytest.raises(ValueError, match="unknown task"):
        gym_cyclemanip.gym_id("juggling")


@pytest.mark.parametrize("task", TASK_NAMES)
def test_observation_types(task):
    env = make(task, obs_type="all", image_size=96, n_points=512)
    obs, info = env.reset(seed=3, options={"target_cycles": 2})
    assert obs["agent_pos"].shape == (14,) and obs["ee_pose"].shape == (16,)
    assert obs["pixels"]["head"].shape == (96, 96, 3) and obs["pixels"]["head"].dtype == np.uint8
    assert obs["point_cloud"].shape == (512, 6)
    assert env.observation_space.contains(obs)
    assert env.render().shape == (96, 96, 3)
    state = make(task, obs_type="state")
    obs, _ = state.reset(seed=3)
    assert set(obs) == {"agent_pos", "ee_pose", "environment_state"}
    env.close()


@pytest.mark.parametrize("task", TASK_NAMES)
def test_same_seed_same_episode(task):
    a, b = make(task, obs_type="point_cloud", n_points=256), make(task, obs_type="point_cloud", n_points=256)
    oa, ia = a.reset(seed=11)
    ob, ib = b.reset(seed=11)
    assert ia == ib and a.unwrapped.task_description == b.unwrapped.task_description
    np.testing.assert_array_equal(oa["point_cloud"], ob["point_cloud"])
    act = home_joint_vector()
    for _ in range(5):
        oa, *_ = a.step(act)
        ob, *_ = b.step(act)
    np.testing.assert_array_equal(oa["agent_pos"], ob["agent_pos"])
    oc, _ = a.reset(seed=12)
    assert not np.array_equal(oc["point_cloud"], ob["point_cloud"])


def test_the_policy_reads_the_commanded_count_from_every_instruction():
    """Every instruction a task can produce (each template, N = 1..8, words and digits, either arm) gives the
    policy's count reader the commanded count, also where the text states other numbers first ("add three
    drops ... then shake twice", "pick up the two knives and chop five times")."""
    from lerobot_policy_cyclemanip.language import instruction_count

    for name, task in TASKS.items():
        counts = [task.fixed_cycles] if task.fixed_cycles else range(1, 9)
        for template in task.templates:
            for n, use_words, arm in itertools.product(counts, (True, False), ("left", "right")):
                text = template.format(count=count_phrase(n, use_words), arm=arm)
                assert instruction_count(text) == n, (name, text)


@pytest.mark.parametrize("task", TASK_NAMES)
def test_commanded_count_and_instruction(task):
    env = make(task)
    seen = set()
    fixed = TASKS[task].fixed_cycles  # MorseTapping: always 9 (SOS)
    for n in range(1, 9):
        _, info = env.reset(seed=n, options={"target_cycles": n})
        text = env.unwrapped.task_description
        expected = fixed or n
        assert info["target_cycles"] == expected and info["cycles_done"] == 0 and not info["is_success"]
        words = {str(expected), NUMBER_WORDS[expected], {1: "once", 2: "twice"}.get(expected, "-")}
        assert words & set(re.findall(r"\w+", text)), text
        seen.add(text.split()[0])
    assert len(seen) > 1  # several templates are in use
    _, info = env.reset(seed=5)  # without options, N comes from the seed
    assert info["target_cycles"] == fixed if fixed else 1 <= info["target_cycles"] <= 8
    assert make(task).reset(seed=5)[1]["target_cycles"] == info["target_cycles"]


@pytest.mark.parametrize("task", TASK_NAMES)
@pytest.mark.parametrize("bad", [0, -2, 2.5, "three"])
def test_bad_target_cycles_is_a_clear_error(task, bad):
    with pytest.raises(ValueError, match="target_cycles must be an integer >= 1"):
        make(task).reset(seed=0, options={"target_cycles": bad})


@pytest.mark.parametrize("task", TASK_NAMES)
def test_bad_actions_are_clear_errors(task):
    env = make(task)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="14 values"):
        env.step(np.zeros(7))
    bad = home_joint_vector()
    bad[3] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        env.step(bad)
    with pytest.raises(ValueError, match="unknown obs_type"):
        make(task, obs_type="depth")


@pytest.mark.parametrize("task", TASK_NAMES)
def test_standing_still_is_truncated_and_not_a_success(task):
    env = make(task)
    env.reset(seed=1, options={"target_cycles": 3})
    act = home_joint_vector()
    steps, terminated, truncated = 0, False, False
    while not (terminated or truncated):
        _, _, terminated, truncated, info = env.step(act)
        steps += 1
    assert truncated and not terminated and steps == TASKS[task].max_episode_steps
    report = env.unwrapped.cycle_report()
    assert report.counted_cycles == 0 and not report.success
    assert "never lifted" in report.failure or "counted 0" in report.failure
    assert not info["is_success"]


@pytest.mark.parametrize("task", TASK_NAMES)
def test_expert_episode_terminates_with_success_and_live_count(task):
    env = make(task)
    env.reset(seed=4, options={"target_cycles": 3})
    expert = env.unwrapped.expert()
    counts = []
    for _ in range(env.spec.max_episode_steps):
        _, _, terminated, truncated, info = env.step(expert.act())
        counts.append(info["cycles_done"])
        if terminated or truncated:
            break
    assert terminated and info["is_success"]
    expected = TASKS[task].fixed_cycles or 3
    assert info["cycle_report"]["counted_cycles"] == expected
    assert counts == sorted(counts) and counts[-1] == expected  # the live count only grows
    assert len(info["cycle_report"]["cycle_steps"]) == expected


def test_renders_headless_even_if_mujoco_was_imported_first():
    """MUJOCO_GL unset and `mujoco` imported before the package: still EGL, no display needed."""
    import os
    import subprocess
    import sys

    code = ("import mujoco, gymnasium as gym, gym_cyclemanip\n"
            "env = gym.make('gym_cyclemanip/BottleShaking-v0', obs_type='point_cloud', image_size=64)\n"
            "obs, _ = env.reset(seed=0)\n"
            "print(env.render().shape, bool(obs['point_cloud'][:, 2].min() > 0.76))\n")  # a rendered cloud, above the table
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM", "DISPLAY")}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "(64, 64, 3) True" in out.stdout
