"""The trajectory counter of `cyclemanip annotate` on every task that has one: the scripted expert's
demonstration (the real simulator, state only), put through forward kinematics, must count exactly N."""

import gymnasium as gym
import numpy as np
import pytest

import gym_cyclemanip
from gym_cyclemanip.tasks import TASKS
from lerobot_cyclemanip.annotate import (
    TRACE_RULES,
    decide,
    target_from_instruction,
    trajectory_cycles,
)


def demonstration(task: str, n: int, seed: int):
    env = gym.make(gym_cyclemanip.gym_id(task), obs_type="state").unwrapped
    obs, _ = env.reset(seed=seed, options={"target_cycles": n})
    expert = env.expert()
    states, actions = [], []
    for _ in range(TASKS[task].max_episode_steps):
        a = expert.act()
        states.append(obs["agent_pos"])
        actions.append(a)
        obs, _, terminated, _, info = env.step(a)
        if terminated:
            break
    assert info["is_success"], env.cycle_report()
    return np.array(states), np.array(actions), env.task_description


@pytest.mark.parametrize("n", [1, 4])
@pytest.mark.parametrize("task", sorted(t for t in TRACE_RULES if t in TASKS))
def test_trajectory_counter_counts_the_experts_cycles(task, n):
    states, actions, instruction = demonstration(task, n, seed=7)
    assert len(trajectory_cycles(task, states, actions)) == n
    assert target_from_instruction(instruction) == n


def test_every_rule_names_a_known_axis_and_sign():
    assert all(axis in "xyz" and sign in (1, -1) for axis, sign in TRACE_RULES.values())


def test_decide_repairs_only_towards_the_instructed_count():
    marks = np.array([0, 0, 1, 1, 1, 1], float)  # one press; the trajectory shows two cycles
    counts, used, note = decide(marks, [1, 3], target=2, source="auto", n_frames=6)
    assert used == "detector" and counts.tolist() == [0, 0, 1, 1, 2, 2] and "repaired" in note
    counts, used, note = decide(marks, [1, 3], target=3, source="auto", n_frames=6)  # neither says 3
    assert used == "marks" and counts[-1] == 1 and "disagree" in note
    counts, used, _ = decide(marks, [2], target=None, source="auto", n_frames=6)
    assert used == "marks" and counts.tolist() == [0, 0, 1, 1, 1, 1]


def test_annotate_repairs_a_generated_dataset_with_a_point_cloud(tmp_path):
    """Generated datasets already have labels and 2-D features (the point cloud): re-annotating from the
    trajectory replaces the labels (same counts as the generator's) and recomputes their statistics."""
    import subprocess
    import sys
    from pathlib import Path

    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    bin_ = Path(sys.executable).parent
    root = tmp_path / "gen"
    subprocess.run([str(bin_ / "cyclemanip"), "generate", "--task", "block_hammering", "--episodes", "1",
                    "--cycles", "3", "--root", str(root), "--repo-id", "local/gen", "--workers", "1",
                    "--image-size", "48", "--n-points", "64"], check=True, capture_output=True, timeout=600)
    before = np.stack(LeRobotDataset("local/gen", root=root).hf_dataset.with_format("numpy")["cycle.count"])
    p = subprocess.run([str(bin_ / "cyclemanip"), "annotate", "--dataset", str(root), "--task", "block_hammering"],
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    ds = LeRobotDataset("local/gen", root=root)
    after = np.stack(ds.hf_dataset.with_format("numpy")["cycle.count"]).reshape(-1)
    assert after[-1] == before.reshape(-1)[-1] == 3
    # strikes are counted at the bottom of the swing, the generator's label when the hammer is back up:
    # the two per-frame counts differ by at most one cycle, briefly
    assert np.abs(after - before.reshape(-1)).max() <= 1 and np.mean(after != before.reshape(-1)) < 0.1
    assert float(ds.meta.stats["cycle.count"]["max"][0]) == 3.0
    assert tuple(ds[0]["observation.point_cloud"].shape) == (64, 6)
