"""The observation's environment_state: layout, presence in every obs_type, and that it follows the simulated
objects while the real expert handles them; and LeRobot's view of it through `--env.type=cyclemanip`."""

import mujoco
import numpy as np
import pytest
from conftest import make

from gym_cyclemanip.environment_state import (
    PER_BODY,
    environment_state_dim,
    environment_state_names,
    task_class,
)
from gym_cyclemanip.tasks import TASKS

TASK_NAMES = sorted(TASKS)


@pytest.mark.parametrize("task", TASK_NAMES)
def test_layout_and_it_follows_the_objects_under_the_expert(task):
    cls = TASKS[task]
    dim = environment_state_dim(cls)
    assert dim == PER_BODY * len(cls.state_bodies) and cls.state_bodies[0] == cls.object_body
    names = environment_state_names(task)
    assert len(names) == dim == len(set(names))
    key = cls.state_bodies[0]
    assert names[:4] == [f"{key}_x", f"{key}_y", f"{key}_z", f"{key}_qw"]
    assert names[7] == f"{key}_zaxis_x" and names[10] == f"{key}_minus_left_tcp_x"
    assert names[13] == f"{key}_minus_right_tcp_x"

    env = make(task, obs_type="state")
    obs, _ = env.reset(seed=4, options={"target_cycles": 2})
    base = env.unwrapped
    ids = [base.wc.model.body(b).id for b in cls.state_bodies]
    start_state, start_xpos = obs["environment_state"].copy(), base.wc.data.xpos[ids[0]].copy()
    expert = base.expert()
    moved = 0.0
    for t in range(len(expert)):
        obs, _, terminated, truncated, _ = env.step(expert.act())
        s = obs["environment_state"]
        assert s.shape == (dim,) and s.dtype == np.float64 and np.all(np.isfinite(s))
        if t % 10 == 0 or terminated:
            assert env.observation_space.contains(obs)
            left_tcp, right_tcp = obs["ee_pose"][0:3], obs["ee_pose"][8:11]  # another observation's tcps
            for k, b in enumerate(ids):
                v = s[PER_BODY * k: PER_BODY * (k + 1)]
                np.testing.assert_allclose(v[0:3], base.wc.data.xpos[b], atol=1e-12)
                quat = v[3:7]
                assert quat[0] >= 0 and abs(np.linalg.norm(quat) - 1) < 1e-9
                np.testing.assert_allclose(np.abs(quat @ base.wc.data.xquat[b]), 1, atol=1e-9)  # same rotation
                zaxis = np.empty(3)
                mujoco.mju_rotVecQuat(zaxis, np.array([0.0, 0.0, 1.0]), quat)
                np.testing.assert_allclose(v[7:10], zaxis, atol=1e-9)
                np.testing.assert_allclose(v[10:13], v[0:3] - left_tcp, atol=1e-12)
                np.testing.assert_allclose(v[13:16], v[0:3] - right_tcp, atol=1e-12)
        # The key object's xyz entries change exactly as the simulator body moves.
        np.testing.assert_allclose(s[0:3] - start_state[0:3], base.wc.data.xpos[ids[0]] - start_xpos, atol=1e-12)
        moved = max(moved, float(np.linalg.norm(s[0:3] - start_state[0:3])))
        if terminated or truncated:
            break
    # The expert really moved the key object (the button's cap travels at most 6 mm).
    assert moved > (0.003 if task == "morse_tapping" else 0.02), moved


def test_present_in_rendering_obs_types_and_equal_to_state_only():
    seed, n = 7, 3
    state = make("egg_beating", obs_type="state")
    clouds = make("egg_beating", obs_type="point_cloud", image_size=64, n_points=128)
    every = make("egg_beating", obs_type="all", image_size=64, n_points=128)
    obs = [e.reset(seed=seed, options={"target_cycles": n})[0] for e in (state, clouds, every)]
    expert = state.unwrapped.expert()
    for _ in range(60):
        a = expert.act()
        obs = [e.step(a)[0] for e in (state, clouds, every)]
    for env, o in zip((state, clouds, every), obs):
        assert o["environment_state"].shape == (environment_state_dim("egg_beating"),) == (32,)
        assert env.observation_space.contains(o)
        np.testing.assert_array_equal(o["environment_state"], obs[0]["environment_state"])
    assert "point_cloud" in obs[1] and "pixels" in obs[2] and "pixels" not in obs[1]
    clouds.close()
    every.close()


def test_task_lookup_by_name_gym_id_and_class():
    assert task_class("BottleShaking-v0") is task_class("gym_cyclemanip/BottleShaking-v0") is TASKS["bottle_shaking"]
    assert task_class(TASKS["block_hammering"]) is TASKS["block_hammering"]
    assert environment_state_dim("BlockHammering-v0") == 32  # hammer and block
    with pytest.raises(ValueError, match="unknown task 'Juggling-v0'.*BottleShaking-v0"):
        environment_state_dim("Juggling-v0")


@pytest.mark.parametrize("gym_task, dim", [("BottleShaking-v0", 16), ("DualKnifeChopping-v0", 32)])
def test_lerobot_env_config_has_the_env_state_feature(gym_task, dim):
    from lerobot.configs.types import FeatureType
    from lerobot.envs.utils import env_to_policy_features, preprocess_observation

    from lerobot_cyclemanip.lerobot_env import CycleManipEnvConfig

    for obs_type in ("state", "all"):
        cfg = CycleManipEnvConfig(task=gym_task, obs_type=obs_type)
        feat = cfg.features["environment_state"]
        assert feat.type is FeatureType.ENV and feat.shape == (dim,)
        policy = env_to_policy_features(cfg)
        assert policy["observation.environment_state"].shape == (dim,)
        assert ("observation.images.head" in policy) == (obs_type == "all")
    # What lerobot-eval does with a real observation of --env.obs_type=state.
    cfg = CycleManipEnvConfig(task=gym_task, obs_type="state")
    env = cfg.create_envs(n_envs=1)["cyclemanip"][0]
    obs, _ = env.reset(seed=[0])
    batch = preprocess_observation(obs)
    assert tuple(batch["observation.environment_state"].shape) == (1, dim)
    assert set(batch) >= {"observation.state", "observation.ee_pose", "observation.environment_state"}
    env.close()
    with pytest.raises(ValueError, match="--env.task: unknown task 'Nope-v0'"):
        CycleManipEnvConfig(task="Nope-v0")
