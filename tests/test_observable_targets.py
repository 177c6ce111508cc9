"""Where an expert's hands go must be readable from what a policy observes (environment_state), or a
state policy trained on its demonstrations can only aim at the average over what the seed drew.

For chemical mixing and egg beating, each grasp is checked in the observed frame of the object it grasps
(position and quaternion of that body's environment_state block): the same point in that frame, whatever
the seed drew for sizes and directions. Both tasks failed this before their frames were chosen for it (the
clamp tab's and the handle's directions were drawn apart from the bodies' yaw; the mouth's height and the
whisk's grasp height varied with unobserved sizes).
"""

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import gym_cyclemanip
from gym_cyclemanip.environment_state import environment_state_names

SEEDS = range(8)


def observed_frame(task: str, obs: dict, body: str) -> tuple[np.ndarray, np.ndarray]:
    """Position and rotation matrix of `body` as environment_state shows it."""
    names = environment_state_names(task)
    k = names.index(f"{body}_x")
    state = obs["environment_state"]
    rot = np.empty(9)
    mujoco.mju_quat2Mat(rot, np.asarray(state[k + 3:k + 7], dtype=float))
    return np.asarray(state[k:k + 3], dtype=float), rot.reshape(3, 3)


def grasp_in_frame(task: str, role: str, body: str, key: str = "grasp") -> np.ndarray:
    """Per seed: the tcp of waypoint `key` of the arm named by the task attribute `role`, in `body`'s
    observed frame."""
    points = []
    for seed in SEEDS:
        env = gym.make(gym_cyclemanip.gym_id(task), obs_type="state")
        obs, _ = env.reset(seed=seed, options={"target_cycles": 1})
        t = env.unwrapped.cyclic_task
        side = getattr(t, role)
        tcp, _ = t.wc.tcp_pose_at(side, t.solve_waypoints()[side][key])
        pos, rot = observed_frame(task, obs, body)
        points.append(rot.T @ (tcp - pos))
        env.close()
    return np.array(points)


@pytest.mark.parametrize("task,role,body", [
    ("chemical_mixing", "side", "flask"),  # the flask arm's grasp on the clamp tab
    ("egg_beating", "bowl_side", "bowl"),  # the bowl arm's grasp on the handle
    ("egg_beating", "side", "whisk"),  # the whisk arm's grasp on the handle
])
def test_each_grasp_is_one_point_in_the_grasped_bodys_observed_frame(task, role, body):
    points = grasp_in_frame(task, role, body)
    spread = np.abs(points - points.mean(axis=0)).max()
    # the IK's own tolerance is well under a millimetre; the old frames spread 2-5 cm
    assert spread < 0.002, f"{task}: the {body} grasp moves {spread * 1000:.1f} mm in the observed frame"


def test_the_whisk_goes_in_on_its_own_side_of_the_bowl():
    """Where on its circle the stir begins is not drawn: it is the bowl's side facing the whisk."""
    for seed in SEEDS:
        env = gym.make(gym_cyclemanip.gym_id("egg_beating"), obs_type="state")
        obs, _ = env.reset(seed=seed, options={"target_cycles": 1})
        t = env.unwrapped.cyclic_task
        tcp, _ = t.wc.tcp_pose_at(t.side, t.solve_waypoints()[t.side]["c0"])
        bowl, _ = observed_frame("egg_beating", obs, "bowl")
        whisk, _ = observed_frame("egg_beating", obs, "whisk")
        entry, toward = (tcp - bowl)[:2], (whisk - bowl)[:2]
        cos = entry @ toward / (np.linalg.norm(entry) * np.linalg.norm(toward))
        assert cos > np.cos(np.deg2rad(3)), f"seed {seed}: the stir begins {np.degrees(np.arccos(cos)):.0f} deg away"
        env.close()
