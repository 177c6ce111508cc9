"""`cyclemanip deploy`: run a trained policy in closed loop on a LeRobot Robot.

`lerobot-rollout` works with these robots for policies that read only what a robot reports
(`observation.state`, cameras). The cyclemanip policy also reads `observation.ee_pose`, its dense
history, which a LeRobot robot cannot report as a separate vector (all its float features become
`observation.state`); this loop adds it the way `cyclemanip annotate` adds it to recorded datasets:
forward kinematics of the bimanual Piper joints. A policy that reads `observation.point_cloud` gets it from the
robot's depth camera (`<camera>_depth`) through the `cyclemanip_depth_to_cloud` step (depth_cloud.py: the same
crop, robot removal and sampling as the env's cloud), with the camera's calibration: the twin's own, or the file
`--robot.depth_calibration` names. Everything else is LeRobot's: the policy class and its saved
pre/post-processors, `predict_action`, the robot factory.

Before the robot connects, the policy's inputs are checked against what the robot can give: a policy that
reads the simulator's object state (`observation.environment_state`: the state checkpoints) or clouds on a
robot without a depth camera is refused with what would provide the input. On the twin the loop ends when the
task's end condition holds (`--stop_when_done`, as lerobot-eval ends an episode); a real robot cannot know that.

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
    task: str = ""  # the instruction, e.g. "shake the bottle three times"; empty: the twin's own for its episode
    duration_s: float = 30.0
    steps: int | None = None  # stop after this many control steps (also at duration_s)
    fps: int = 20
    device: str = "cpu"
    stop_when_done: bool = True  # end when the robot reports the task's end condition (only the twin can)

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


class DeployRefusal(ValueError):
    """The policy cannot run on this robot; raised before the robot connects."""


CLOUD_KEY = "observation.point_cloud"
STATE_KEY = "observation.environment_state"


def depth_camera(robot) -> str | None:
    """The name of the robot's first camera that reports depth (`<name>_depth` among its features)."""
    feats = robot.observation_features
    return next((k[: -len("_depth")] for k, v in feats.items() if isinstance(v, tuple) and k.endswith("_depth")
                 and k[: -len("_depth")] in feats), None)


def policy_reads(policy_cfg) -> set[str]:
    """The observation keys a policy reads: a cyclemanip policy names them (its config lists every feature of
    its dataset, read or not); others read all their input features."""
    if policy_cfg.type == "cyclemanip":
        return {policy_cfg.high_overhead_key, policy_cfg.recent_key} | (
            {policy_cfg.history_key} if policy_cfg.use_history else set())
    return set(policy_cfg.input_features)


def refusal(policy_cfg, robot) -> str | None:
    """Why the policy cannot run on this robot (None: it can), checked before anything moves."""
    reads = policy_reads(policy_cfg)
    if STATE_KEY in reads:
        return (f"the policy reads {STATE_KEY!r}, the simulator's object state, which no robot reports (it was "
                f"trained on a state-only dataset). Run it in simulation (`cyclemanip eval`), or deploy a policy "
                f"trained on point clouds (--policy.preset=cpu_cloud; the shipped ones are in checkpoints/cloud/), "
                f"which reads {CLOUD_KEY!r} from a depth camera")
    if CLOUD_KEY in reads and depth_camera(robot) is None:
        how = ("--robot.depth=true" if robot.name == "bi_piper_sim" else
               "a depth camera: --robot.cameras=\"{head: {type: intelrealsense, ..., use_depth: true}}\" and its "
               "calibration file --robot.depth_calibration=PATH (docs/robots.md)")
        return f"the policy reads {CLOUD_KEY!r}, made from a depth camera, and {robot.name} has none; give it {how}"
    cameras = {f"observation.images.{k}" for k, v in robot.observation_features.items() if isinstance(v, tuple)}
    made = {"observation.state", EE_KEY, CLOUD_KEY} | cameras
    missing = sorted(k for k in reads if k not in made)
    if missing:
        return f"the policy reads {missing}, which {robot.name} does not report (it reports {sorted(made)})"
    return None


def file_calibration(robot):
    """The depth camera's calibration from --robot.depth_calibration (read before the robot connects, so that a
    missing or bad file stops nothing that moved); None for the twin, whose camera knows its own."""
    from lerobot_cyclemanip.depth_cloud import CalibrationError, CameraCalibration

    cam = depth_camera(robot)
    if hasattr(robot.cameras.get(cam), "calibration"):
        return None
    path = getattr(robot.config, "depth_calibration", None)
    if not path:
        raise CalibrationError(f"the {cam!r} depth camera has no calibration: pass --robot.depth_calibration=PATH "
                               "(its intrinsics and pose in the robot base frame; docs/robots.md)")
    return CameraCalibration.load(path)


def cloud_step(robot, policy_cfg, calibration=None):
    """The depth -> cloud step for this robot's depth camera, sized as the policy's clouds."""
    from lerobot_cyclemanip.depth_cloud import DepthToCloudStep

    cam = depth_camera(robot)
    if calibration is None:  # the twin: its exact calibration, once its scene exists
        calibration = robot.cameras[cam].calibration()
    n_points = policy_cfg.input_features[CLOUD_KEY].shape[0]
    return DepthToCloudStep(calibration=calibration.to_dict(), depth_key=f"observation.images.{cam}_depth",
                            color_key=f"observation.images.{cam}", n_points=n_points, depth_unit="mm",
                            robot_margin=getattr(policy_cfg, "cloud_robot_margin", 0.01))


def observation_frame(obs: dict, robot, needs_ee: bool, clouds=None) -> dict[str, np.ndarray]:
    """The robot's observation as dataset-style arrays (what `predict_action` takes); with `clouds` (a
    DepthToCloudStep) also the point cloud of its depth camera."""
    state_names = [k for k, v in robot.observation_features.items() if v is float]
    frame = {"observation.state": np.array([obs[n] for n in state_names], dtype=np.float32)}
    for key, shape in robot.observation_features.items():
        if isinstance(shape, tuple):
            # depth as float millimetres, as a LeRobot dataset returns it (a camera's uint16 would make the
            # normaliser cast its statistics to uint16)
            frame[f"observation.images.{key}"] = obs[key].astype(np.float32) if key.endswith("_depth") else obs[key]
    if needs_ee:
        if len(state_names) != 14:
            raise ValueError(f"the policy reads {EE_KEY}, computed by forward kinematics of the bimanual Piper's "
                             f"14 joints; {robot.name} reports {len(state_names)} state values")
        frame[EE_KEY] = ee_poses(frame["observation.state"])[0].astype(np.float32)
    if clouds is not None:
        depth = frame[clouds.depth_key]
        rgb = frame.get(clouds.color_key)
        frame[CLOUD_KEY] = clouds.cloud(depth, rgb, frame["observation.state"])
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
    problem = refusal(cfg.policy, robot)
    if problem:
        raise DeployRefusal(f"--policy.path={cfg.policy.pretrained_path} cannot run on {robot.name}: {problem}. "
                            "Nothing was moved.")
    action_names = [k for k, v in robot.action_features.items() if v is float and k != CYCLE_MARKS]
    n_out = cfg.policy.output_features["action"].shape[0]
    if n_out != len(action_names):
        raise ValueError(f"the policy outputs {n_out} action values; {robot.name} takes {len(action_names)} "
                         f"({action_names})")
    wants_clouds = CLOUD_KEY in policy_reads(cfg.policy)
    calibration = file_calibration(robot) if wants_clouds else None
    policy.reset()
    robot.connect()
    steps, t0 = 0, time.perf_counter()
    try:
        clouds = cloud_step(robot, cfg.policy, calibration) if wants_clouds else None
        task = cfg.task or getattr(robot, "instruction", "")  # the twin knows what its scene commands
        while time.perf_counter() - t0 < cfg.duration_s and (cfg.steps is None or steps < cfg.steps):
            if cfg.stop_when_done and getattr(robot, "episode_done", False):
                break
            tick = time.perf_counter()
            frame = observation_frame(robot.get_observation(), robot, needs_ee, clouds)
            action = predict_action(frame, policy, torch.device(cfg.device), pre, post, use_amp=False,
                                    task=task, robot_type=robot.name)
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

    # The camera types `--robot.cameras` may name, registered as lerobot-record registers them
    from lerobot.cameras.opencv import OpenCVCameraConfig  # noqa: F401
    from lerobot.cameras.realsense import RealSenseCameraConfig  # noqa: F401
    from lerobot.cameras.zmq import ZMQCameraConfig  # noqa: F401

    import lerobot_policy_cyclemanip  # noqa: F401  (registers the robots and the policy)

    @parser.wrap()
    def run(cfg: DeployConfig) -> dict:
        return deploy(cfg)

    from lerobot_cyclemanip.depth_cloud import CalibrationError

    sys.argv = ["cyclemanip deploy", *argv]  # parser.wrap and --policy.path are read from sys.argv
    try:
        result = run()
    except (DeployRefusal, CalibrationError) as err:  # said before anything moved: no traceback needed
        raise SystemExit(f"error: {err}") from None
    print(json.dumps(result, indent=1, default=str))
    return 0
