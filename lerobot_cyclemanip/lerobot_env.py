"""`--env.type=cyclemanip`: LeRobot's view of the gym_cyclemanip tasks, for lerobot-eval and lerobot-train.

    lerobot-eval --env.type=cyclemanip --env.task=BottleShaking-v0 --policy.path=...

`package_name` is LeRobot's default `gym_<type>` = `gym_cyclemanip`, so `gym_id` is
`gym_cyclemanip/<task>`. The env's observation keys become batch keys through LeRobot's fixed mapping
(agent_pos -> observation.state, pixels/head -> observation.images.head, any other key k ->
observation.k), which `features_map` repeats for LeRobot's feature bookkeeping. `environment_state`
(the key objects' poses, every obs_type; its size depends on the task) becomes
`observation.environment_state`, LeRobot's ENV feature, so `--env.obs_type=state` gives a policy the
joints, end-effector poses and object state without rendering anything.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig

# Registers the gym ids on import. AsyncVectorEnv workers (forkserver) unpickle this config and so import
# this module, which is what makes `gym_cyclemanip/<task>` known inside them.
import gym_cyclemanip  # noqa: F401
from gym_cyclemanip.episode_limits import TRAINED_MAX_CYCLES, episode_limit, extrapolation_refusal, task_class
from lerobot_cyclemanip.env_features import DEFAULT_OBS_TYPE, DEFAULT_TASK, FEATURES_MAP, observation_shapes


@EnvConfig.register_subclass("cyclemanip")
@dataclass
class CycleManipEnvConfig(EnvConfig):
    task: str | None = DEFAULT_TASK  # a gym id without the package prefix
    fps: int = 20  # the envs' control rate
    obs_type: str = DEFAULT_OBS_TYPE  # state | pixels | point_cloud | all (see gym_cyclemanip.env)
    image_size: int = 224  # head-camera width = height
    n_points: int = 1024  # points in the cloud
    depth_noise: bool = False  # a real camera's depth errors and a calibration error (gym_cyclemanip/depth_noise.py)
    cloud_robot_margin: float = 0.01  # m: cloud points this near the arms' kinematic model are removed as theirs
    episode_length: int | None = None  # None: the task's registered max_episode_steps
    render_mode: str = "rgb_array"
    cycles: str | None = None  # e.g. "1-8": evaluation seed s commands N = 1 + s mod 8 (even coverage);
    # "9-12": counts beyond the trained range (refused where the task cannot make them; longer episodes)
    report_path: str | None = None  # append one JSON cycle report per evaluated episode here
    features: dict[str, PolicyFeature] = field(default_factory=dict)
    features_map: dict[str, str] = field(default_factory=lambda: dict(FEATURES_MAP))

    def __post_init__(self):
        try:
            shapes = observation_shapes(self.task, self.obs_type, self.image_size, self.n_points)
        except ValueError as err:
            raise ValueError(f"--env.task: {err}") from None
        if self.cycles:
            from lerobot_cyclemanip.generate import parse_cycles

            refusal = extrapolation_refusal(task_class(self.task), parse_cycles(self.cycles)[1])
            if refusal:
                raise ValueError(f"--env.cycles={self.cycles}: {refusal}")
        types = {"agent_pos": FeatureType.STATE, "ee_pose": FeatureType.STATE, "environment_state": FeatureType.ENV,
                 "pixels/head": FeatureType.VISUAL, "point_cloud": FeatureType.STATE}
        self.features = {"action": PolicyFeature(type=FeatureType.ACTION, shape=(14,)),
                         **{k: PolicyFeature(type=types[k], shape=shape) for k, shape in shapes.items()}}

    def create_envs(self, n_envs: int, use_async_envs: bool = False):
        """LeRobot's default vector env, each env wrapped in `CycleEvalRecorder` (counts spread over seeds,
        per-episode cycle reports), since LeRobot's rollout keeps neither."""
        import gymnasium as gym
        from gymnasium.vector import AutoresetMode

        from gym_cyclemanip.wrappers import CycleEvalRecorder
        from lerobot_cyclemanip.generate import parse_cycles

        cycles = parse_cycles(self.cycles) if self.cycles else None
        gym_id, kwargs, report_path = self.gym_id, self.gym_kwargs, self.report_path

        def make_one():
            import gym_cyclemanip  # noqa: F401  (registers the ids inside async workers)

            return CycleEvalRecorder(gym.make(gym_id, disable_env_checker=True, **kwargs), report_path, cycles)

        if use_async_envs and n_envs > 1:
            vec = gym.vector.AsyncVectorEnv([make_one] * n_envs, autoreset_mode=AutoresetMode.SAME_STEP,
                                            context="forkserver")
        else:
            vec = gym.vector.SyncVectorEnv([make_one] * n_envs, autoreset_mode=AutoresetMode.SAME_STEP)
        return {self.type: {0: vec}}

    @property
    def gym_kwargs(self) -> dict:
        kwargs = {"obs_type": self.obs_type, "render_mode": self.render_mode, "image_size": self.image_size,
                  "n_points": self.n_points}
        if self.depth_noise:  # only when asked: older gym_cyclemanip envs have no such option
            kwargs["depth_noise"] = True
        if self.cloud_robot_margin != 0.01:  # the same
            kwargs["cloud_robot_margin"] = self.cloud_robot_margin
        if self.episode_length is not None:
            kwargs["max_episode_steps"] = self.episode_length
        elif self.cycles:
            # Counts beyond the trained range need longer episodes: the limit grows with the largest N.
            from lerobot_cyclemanip.generate import parse_cycles

            hi = parse_cycles(self.cycles)[1]
            if hi > TRAINED_MAX_CYCLES:
                kwargs["max_episode_steps"] = episode_limit(self.task, hi)
        return kwargs
