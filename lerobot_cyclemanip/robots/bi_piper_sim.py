"""`bi_piper_sim`: the bimanual Piper follower with a gym_cyclemanip MuJoCo scene as its hardware.

Same features as `bi_piper_follower` (`left_joint_1.pos` .. `right_gripper.pos`, radians and jaw travel in
metres, plus the `head` camera as (H, W, 3), and with `depth=true` its depth `head_depth` as (H, W, 1) uint16
millimetres, as LeRobot's robots report a RealSense with use_depth), so everything LeRobot does with the real arms
(lerobot-record, -teleoperate, -replay, -rollout) runs headless on it. The scene is the world: it
keeps its objects, physics and cycle evaluator between commands; who resets it between episodes is the
operator's business (`gello_sim` does it when lerobot-record announces a new episode, as a person would).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from lerobot.cameras import CameraConfig
from lerobot.cameras.camera import Camera
from lerobot.robots.robot import Robot
from lerobot.utils.errors import DeviceNotConnectedError

from lerobot_cyclemanip.robots.config_bi_piper_sim import BiPiperSimConfig
from lerobot_cyclemanip.robots.piper_common import (
    CYCLE_MARKS,
    clamp_relative,
    joint_features,
    motor_names,
)

logger = logging.getLogger(__name__)

# Connected simulated scenes by robot id, so that a simulated operator in the same process can watch and
# reset the world it teleoperates in (lerobot-record builds the robot and the teleoperator separately).
SCENES: dict[str, BiPiperSim] = {}
MAX_ATTEMPTS = 10


@dataclass
class SimHeadCameraConfig(CameraConfig):
    """The twin's head camera (not a `--robot.cameras` type: the scene renders it)."""

    use_depth: bool = False


class SimHeadCamera(Camera):
    """The scene's head camera behind LeRobot's camera interface, where LeRobot expects `robot.cameras[name]`:
    colour from `read()`, and with `use_depth` depth from `read_depth()` (uint16 mm, as a RealSense gives it),
    drawn by the env's renderer with the env camera's intrinsics and pose (`calibration()`)."""

    def __init__(self, robot: BiPiperSim, size: int, use_depth: bool = False):
        super().__init__(SimHeadCameraConfig(fps=20, width=size, height=size, use_depth=use_depth))
        self.robot, self.use_depth = robot, use_depth

    @property
    def is_connected(self) -> bool:
        return self.robot.is_connected

    @staticmethod
    def find_cameras() -> list[dict]:
        return [{"name": "head", "type": "bi_piper_sim"}]

    def connect(self, warmup: bool = True) -> None:
        """Nothing to open: the robot's scene renders the frames."""

    def disconnect(self) -> None:
        """Nothing to close (the robot closes its scene)."""

    def read(self) -> np.ndarray:
        return self.robot.last_obs["pixels"]["head"]

    def async_read(self, timeout_ms: float = 200) -> np.ndarray:
        return self.read()

    def read_depth(self) -> np.ndarray:
        if not self.use_depth:
            raise RuntimeError("the twin's head camera was made without depth; pass --robot.depth=true")
        return self.robot.last_depth

    def async_read_depth(self, timeout_ms: float = 200) -> np.ndarray:
        return self.read_depth()

    def read_latest_depth(self, max_age_ms: int = 500) -> np.ndarray:
        return self.read_depth()

    def calibration(self):
        """The exact calibration of the scene's camera (what a hand-eye calibration estimates on a real rig)."""
        from lerobot_cyclemanip.depth_cloud import CameraCalibration

        cam = self.robot.env._cam()
        return CameraCalibration("head", cam.intrinsics, cam.cam_to_world(self.robot.env.wc.data))


class BiPiperSim(Robot):
    config_class = BiPiperSimConfig
    name = "bi_piper_sim"

    def __init__(self, config: BiPiperSimConfig):
        super().__init__(config)
        self.config = config
        self.names = motor_names("left_") + motor_names("right_")
        self.env = None  # the unwrapped CycleManipEnv while connected
        self.last_obs: dict | None = None
        self.episode = -1  # index of the scene's current episode in this session
        self.steps_in_episode = 0
        self.cycle_reports: list[dict] = []  # the evaluator's report of every finished scene episode
        self._commands = 0
        self.last_depth: np.ndarray | None = None  # (H, W, 1) uint16 mm, with config.depth
        self.cameras = ({"head": SimHeadCamera(self, config.image_size, config.depth)} if config.image_size
                        else {})

    # ---- features ----------------------------------------------------------------------------
    @property
    def observation_features(self) -> dict:
        feats = {**joint_features("left_"), **joint_features("right_")}
        if self.config.image_size:
            feats["head"] = (self.config.image_size, self.config.image_size, 3)
        if self.config.depth:
            feats["head_depth"] = (self.config.image_size, self.config.image_size, 1)
        return feats

    @property
    def action_features(self) -> dict:
        feats = {**joint_features("left_"), **joint_features("right_")}
        if self.config.cycle_marks:
            feats[CYCLE_MARKS] = float
        return feats

    # ---- life cycle --------------------------------------------------------------------------
    @property
    def is_connected(self) -> bool:
        return self.env is not None

    def connect(self, calibrate: bool = True) -> None:
        if self.is_connected:
            raise RuntimeError(f"{self} is already connected")
        import gymnasium as gym

        from gym_cyclemanip import gym_id

        try:
            env_id = gym_id(self.config.task)
        except ValueError as err:
            raise ValueError(f"--robot.task: {err}") from None
        # With depth the robot renders RGB-D itself (one pass), so the env renders nothing of its own.
        obs_type = "state" if self.config.depth or not self.config.image_size else "pixels"
        size = self.config.image_size or 64
        self.env = gym.make(env_id, obs_type=obs_type, image_size=size).unwrapped
        self._commands = 0
        self.episode = -1
        self.reset_scene(plan_expert=False)
        SCENES[self.id or self.name] = self
        if self.config.depth_calibration:
            path = self.cameras["head"].calibration().save(self.config.depth_calibration)
            logger.info(f"{self}: the head camera's calibration written to {path}")
        logger.info(f"{self} connected: {self.config.task}, N={self.config.target_cycles}")

    @property
    def is_calibrated(self) -> bool:
        return True

    def calibrate(self) -> None:
        """Nothing to calibrate: simulated encoders are exact."""

    def configure(self) -> None:
        """Nothing to configure."""

    def disconnect(self) -> None:
        if not self.is_connected:
            raise DeviceNotConnectedError(f"{self} is not connected")
        self._finish_episode()
        self.env.close()
        self.env = None
        SCENES.pop(self.id or self.name, None)
        logger.info(f"{self} disconnected after {self._commands} commands")

    # ---- the world ---------------------------------------------------------------------------
    def reset_scene(self, plan_expert: bool = True):
        """Start the next episode of the world: a new layout from (seed, episode), arms at home. With
        `plan_expert`, return the task's scripted demonstration for it (trying the next layout when a
        layout is out of the expert's reach, as generation does)."""
        from gym_cyclemanip.expert import ExpertPlanningError
        from lerobot_cyclemanip.recording import episode_seed

        self._finish_episode()
        self.episode += 1
        why = ""
        for attempt in range(MAX_ATTEMPTS):
            seed = episode_seed(self.config.seed, self.episode, attempt)
            self.last_obs, _ = self.env.reset(seed=seed, options={"target_cycles": self.config.target_cycles})
            self._render_rgbd()
            self.steps_in_episode = 0
            self.episode_done = False  # the task's end condition has held (the env terminated)
            if not plan_expert:
                return None
            try:
                return self.env.expert()
            except ExpertPlanningError as err:
                why = str(err)
        raise RuntimeError(f"{self}: the expert could not plan {MAX_ATTEMPTS} layouts in a row ({why})")

    def _finish_episode(self) -> None:
        """Keep (and log) the evaluator's verdict on the scene episode that ends now."""
        if self.env is not None and self.steps_in_episode:
            r = self.env.cycle_report().to_dict()
            self.cycle_reports.append(r)
            self.steps_in_episode = 0
            logger.info(f"{self}: scene episode {self.episode}: counted {r['counted_cycles']}/{r['target_cycles']} "
                        f"cycles, success={r['success']}" + (f" ({r['failure']})" if r["failure"] else ""))

    @property
    def instruction(self) -> str:
        return self.env.task_description

    # ---- I/O ---------------------------------------------------------------------------------
    def _check(self) -> None:
        if not self.is_connected:
            raise DeviceNotConnectedError(f"{self} is not connected; call connect() first")
        if self.config.fail_after_steps is not None and self._commands >= self.config.fail_after_steps:
            raise DeviceNotConnectedError(f"{self}: simulated hardware lost after {self._commands} commands "
                                          f"(fail_after_steps={self.config.fail_after_steps})")

    def _render_rgbd(self) -> None:
        """With depth: the head camera's colour and depth of the scene as it is now (one render pass)."""
        if not self.config.depth:
            return
        rgb, depth = self.env._cam().render(self.env.wc.data)
        self.last_obs["pixels"] = {"head": rgb}
        # uint16 millimetres like a RealSense: 0 = no reading (beyond its range), as the real camera reports
        mm = np.round(depth * 1000.0)
        self.last_depth = np.where((mm > 0) & (mm < 65535), mm, 0).astype(np.uint16)[..., None]

    def joint_vector(self) -> np.ndarray:
        return np.asarray(self.last_obs["agent_pos"], dtype=float)

    def get_observation(self) -> dict:
        self._check()
        q = self.joint_vector()
        obs = {name: float(v) for name, v in zip(self.names, q)}
        if self.config.image_size:
            obs["head"] = self.last_obs["pixels"]["head"]
        if self.config.depth:
            obs["head_depth"] = self.last_depth
        return obs

    def send_action(self, action: dict) -> dict:
        self._check()
        missing = [n for n in self.names if n not in action]
        if missing:
            raise KeyError(f"{self}: action is missing {missing}")
        goal = np.array([float(action[n]) for n in self.names])
        if not np.all(np.isfinite(goal)):
            raise ValueError(f"{self}: action contains NaN or inf: {dict(zip(self.names, goal))}")
        goal = np.clip(goal, self.env.action_space.low, self.env.action_space.high)
        goal = clamp_relative(goal, self.joint_vector(), self.config.max_relative_target, self.names)
        self.last_obs, _, terminated, _, _ = self.env.step(goal)
        self._render_rgbd()
        self.episode_done = self.episode_done or bool(terminated)
        self.steps_in_episode += 1
        self._commands += 1
        sent = {n: float(v) for n, v in zip(self.names, goal)}
        if CYCLE_MARKS in action:
            sent[CYCLE_MARKS] = float(action[CYCLE_MARKS])
        return sent


def find_scene(robot_id: str | None) -> BiPiperSim:
    """The connected `bi_piper_sim` with this id (or the only one connected)."""
    if robot_id is not None:
        if robot_id not in SCENES:
            raise LookupError(f"no connected bi_piper_sim with id {robot_id!r} (connected: {sorted(SCENES)})")
        return SCENES[robot_id]
    if len(SCENES) != 1:
        raise LookupError(f"{len(SCENES)} bi_piper_sim robots are connected ({sorted(SCENES)}); "
                          "name one with --teleop.scene=<robot id>")
    return next(iter(SCENES.values()))

