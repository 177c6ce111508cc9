"""gym_cyclemanip: cyclic bimanual manipulation tasks in MuJoCo (no LeRobot import).

    import gymnasium as gym, gym_cyclemanip
    env = gym.make("gym_cyclemanip/BottleShaking-v0", obs_type="point_cloud")
    obs, info = env.reset(seed=0, options={"target_cycles": 3})
"""

import os

# Headless rendering by default; must be set before mujoco is first imported anywhere.
os.environ.setdefault("MUJOCO_GL", "egl")

from gymnasium.envs.registration import register, registry  # noqa: E402

from gym_cyclemanip.tasks import TASKS  # noqa: E402

for _cls in TASKS.values():
    _id = f"gym_cyclemanip/{_cls.gym_id}"
    if _id not in registry:
        register(id=_id, entry_point="gym_cyclemanip.env:CycleManipEnv",
                 max_episode_steps=_cls.max_episode_steps, kwargs={"task": _cls.name})


def gym_id(task: str) -> str:
    """Full gymnasium id of a task given its snake_case name ("bottle_shaking")."""
    if task not in TASKS:
        raise ValueError(f"unknown task {task!r}; choose one of {sorted(TASKS)}")
    return f"gym_cyclemanip/{TASKS[task].gym_id}"
