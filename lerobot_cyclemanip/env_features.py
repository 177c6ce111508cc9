"""The observations a `--env.type=cyclemanip` env gives a policy, under LeRobot's batch keys, without importing
LeRobot (or torch): `lerobot_env.CycleManipEnvConfig` builds its features from here, and `policy_fit` checks
a checkpoint against them before anything heavy starts."""

from __future__ import annotations

from gym_cyclemanip.environment_state import environment_state_dim

DEFAULT_TASK = "BottleShaking-v0"  # --env.task when none is given
DEFAULT_OBS_TYPE = "all"  # --env.obs_type when none is given

# The env's observation keys -> LeRobot's batch keys (LeRobot's fixed mapping: agent_pos -> observation.state,
# pixels/head -> observation.images.head, any other key k -> observation.k).
FEATURES_MAP = {
    "action": "action",
    "agent_pos": "observation.state",
    "ee_pose": "observation.ee_pose",
    "environment_state": "observation.environment_state",
    "pixels/head": "observation.images.head",
    "point_cloud": "observation.point_cloud",
}


def observation_shapes(task: str, obs_type: str, image_size: int, n_points: int) -> dict[str, tuple[int, ...]]:
    """{env observation key: shape} for this task and obs type; raises ValueError for an unknown task."""
    shapes = {"agent_pos": (14,), "ee_pose": (16,), "environment_state": (environment_state_dim(task),)}
    if obs_type in ("pixels", "all"):
        shapes["pixels/head"] = (image_size, image_size, 3)
    if obs_type in ("point_cloud", "all"):
        shapes["point_cloud"] = (n_points, 6)
    return shapes


def policy_shapes(task: str, obs_type: str = "state", image_size: int = 0, n_points: int = 0) -> dict[str, tuple]:
    """The same under LeRobot's batch keys, images channel first (as LeRobot's preprocessing hands them on)."""
    out = {}
    for key, shape in observation_shapes(task, obs_type, image_size, n_points).items():
        out[FEATURES_MAP[key]] = (shape[2], shape[0], shape[1]) if len(shape) == 3 else shape
    return out
