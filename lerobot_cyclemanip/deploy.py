"""`cyclemanip deploy`: run a trained policy in closed loop on a LeRobot Robot.

`lerobot-rollout` works with these robots for policies that read only what a robot reports
(`observation.state`, cameras). The cyclemanip policy also reads `observation.ee_pose`, its dense
history, which a LeRobot robot cannot report as a separate vector (all its float features become
`observation.state`); this loop adds it the way `cyclemanip annotate` adds it to recorded datasets:
forward kinematics of the bimanual Piper joints. Everything else is LeRobot's: the policy class and its
saved pre/post-processors, `predict_action`, the robot factory.

    cyclemanip deploy --policy.path=outputs/train/.../pretrained_model --robot.type=bi_piper_sim \\
        --robot.task=bottle_shaking --robot.target_cycles=3 --task="shake the bottle three times" \\
        --duration_s=30 --fps=20 [--steps=N] [--policy.num_inference_steps=10]
"""


import logging
import time
from dataclasses import dataclass

import numpy as np
from lerobot.configs import parser
from lerobot.configs.policies import PreTrainedConfig
from lerobot.robots.config import RobotConfig

from lerobot_cyclemanip.annotate import ee_poses
from lerobot_cyclemanip.robots.piper_common import CYCLE_MARKS

logger = logging.getLogger(__name__)
EE_KEY = "observation.ee_pose"


@dataclass
class DeployConfig:
    robot: RobotConfig
    policy: PreTrainedConfig | None = None  # from --policy.path
    task: str = ""  # the instruction, e.g. "shake the bottle three times"
    duration_s: float = 30.0
    steps: int | None = None  # stop after this many control steps (also at duration_s)
    fps: int = 20
    device: str = "cpu"

    def __post_init__(self):
        path = parser.get_path_arg("policy")
        if path:
            overrides = parser.get_cli_overrides("policy")
            self.policy = PreTrainedConfig.from_pretrained(path, cli_overrides=overrides)
            self.policy.pretrained_path = path
        if self.policy is None:
            raise ValueError("cyclemanip deploy needs --policy.path=<folder with config.json and model.safetensors>")
        if self.fps <= 0 or self.duration_s <= 0:
            raise ValueError("--fps and --duration_s must be positive")

    @classmethod
    def __get_path_fields__(cls) -> list[str]:
        return ["policy"]


def observation_frame(obs: dict, robot, needs_ee: bool) -> dict[str, np.ndarray]:
    """The robot's observation as dataset-style arrays (what `predict_action` takes)."""
    state_names = [k for k, v in robot.observation_features.items() if v is float]
    frame = {"observation.state": np.array([obs[n] for n in state_names], dtype=np.float32)}
    for key, shape in robot.observation_features.items():
        if isinstance(shape, tuple):
            frame[f"observation.images.{key}"] = obs[key]
    if needs_ee:
        if len(state_names) != 14:
            raise ValueError(f"the policy reads {EE_KEY}, computed by forward kinematics of the bimanual Piper's "
                             f"14 joints; {robot.name} reports {len(state_names)} state values")
        frame[EE_KEY] = ee_poses(frame["observation.state"])[0].astype(np.float32)
    return frame


def deploy(cfg: DeployConfig) -> dict:
    import torch
    from lerobot.common.control_utils import predict_action
    from lerobot.policies import get_policy_class, make_pre_post_processors
    from lerobot.robots.utils import make_robot_from_config
    from lerobot.utils.robot_utils import precise_sleep

    policy = get_policy_class(cfg.policy.type).from_pretrained(cfg.policy.pretrained_path)
    policy.to(cfg.device).eval()
    pre, post = make_pre_post_processors(policy_cfg=cfg.policy, pretrained_path=cfg.policy.pretrained_path,
                                         preprocessor_overrides={"device_processor": {"device": cfg.device}})
    needs_ee = EE_KEY in cfg.policy.input_features
    robot = make_robot_from_config(cfg.robot)
    action_names = [k for k, v in robot.action_features.items() if v is float and k != CYCLE_MARKS]
    n_out = cfg.policy.output_features["action"].shape[0]
    if n_out != len(action_names):
        raise ValueError(f"the policy outputs {n_out} action values; {robot.name} takes {len(action_names)} "
                         f"({action_names})")
    policy.reset()
    robot.connect()
    steps, t0 = 0, time.perf_counter()
    try:
        while time.perf_counter() - t0 < cfg.duration_s and (cfg.steps is None or steps < cfg.steps):
            tick = time.perf_counter()
            frame = observation_frame(robot.get_observation(), robot, needs_ee)
            action = predict_action(frame, policy, torch.device(cfg.device), pre, post, use_amp=False,
                                    task=cfg.task, robot_type=robot.name)
            values = np.asarray(action, dtype=float).reshape(-1)  # (1, A) or (A,)
            robot.send_action(dict(zip(action_names, values.tolist())))
            steps += 1
            precise_sleep(max(0.0, 1.0 / cfg.fps - (time.perf_counter() - tick)))
    finally:
        robot.disconnect()
    result = {"steps": steps, "seconds": round(time.perf_counter() - t0, 2)}
    reports = getattr(robot, "cycle_reports", None)  # the simulated twin's evaluator verdicts
    if reports is not None:
        result["cycle_reports"] = reports
    return result


def main(argv: list[str]) -> int:
    """Entry point of `cyclemanip deploy`: LeRobot-style flags (--robot.*, --policy.path, ...)."""
    import json
    import sys

    import lerobot_policy_cyclemanip  # noqa: F401  (registers the robots and the policy)

    @parser.wrap()
    def run(cfg: DeployConfig) -> dict:
        return deploy(cfg)

    sys.argv = ["cyclemanip deploy", *argv]  # parser.wrap and --policy.path are read from sys.argv
    print(json.dumps(run(), indent=1, default=str))
    return 0
