"""`piper_follower`: one AgileX Piper arm (6 joints + gripper) over CAN through piper-sdk, with LeRobot
cameras. Features: `joint_1.pos` .. `joint_6.pos` (rad), `gripper.pos` (jaw travel, m), one (H, W, 3)
entry per camera; the action adds `cycle.marks` when recording cycle-key presses."""

from __future__ import annotations

import logging

import numpy as np
from lerobot.cameras.utils import make_cameras_from_configs
from lerobot.robots.robot import Robot
from lerobot.utils.errors import DeviceAlreadyConnectedError, DeviceNotConnectedError

from lerobot_cyclemanip.robots.config_piper_follower import PiperFollowerConfig
from lerobot_cyclemanip.robots.piper_arm import PiperArm
from lerobot_cyclemanip.robots.piper_common import CYCLE_MARKS, joint_features

logger = logging.getLogger(__name__)


def camera_features(cameras: dict) -> dict:
    return {name: (cfg.height, cfg.width, 3) for name, cfg in cameras.items()}


class PiperFollower(Robot):
    config_class = PiperFollowerConfig
    name = "piper_follower"

    def __init__(self, config: PiperFollowerConfig):
        super().__init__(config)
        self.config = config
        self.arm = PiperArm(config)
        self.cameras = make_cameras_from_configs(config.cameras)

    @property
    def observation_features(self) -> dict:
        return {**joint_features(), **camera_features(self.config.cameras)}

    @property
    def action_features(self) -> dict:
        return {**joint_features(), **({CYCLE_MARKS: float} if self.config.cycle_marks else {})}

    @property
    def is_connected(self) -> bool:
        return self.arm.is_connected and all(c.is_connected for c in self.cameras.values())

    def connect(self, calibrate: bool = True) -> None:
        if self.arm.is_connected:
            raise DeviceAlreadyConnectedError(f"{self} is already connected")
        self.arm.connect()
        for cam in self.cameras.values():
            cam.connect()
        logger.info(f"{self} connected")

    @property
    def is_calibrated(self) -> bool:
        return True  # the Piper's joint zeros are set in its firmware (piper_sdk: piper_set_joint_zero.py)

    def calibrate(self) -> None:
        """Nothing to do: the Piper's joint zeros live in its firmware."""

    def configure(self) -> None:
        """Nothing to configure beyond what connect() sets (CAN control, joint mode, speed)."""

    def get_observation(self) -> dict:
        if not self.arm.is_connected:
            raise DeviceNotConnectedError(f"{self} is not connected")
        obs = dict(zip(self.arm.names, map(float, self.arm.read())))
        for name, cam in self.cameras.items():
            obs[name] = cam.async_read()
        return obs

    def send_action(self, action: dict) -> dict:
        if not self.arm.is_connected:
            raise DeviceNotConnectedError(f"{self} is not connected")
        goal = np.array([float(action[n]) for n in self.arm.names])
        if not np.all(np.isfinite(goal)):
            raise ValueError(f"{self}: action contains NaN or inf: {dict(zip(self.arm.names, goal))}")
        sent = dict(zip(self.arm.names, map(float, self.arm.command(goal))))
        if CYCLE_MARKS in action:
            sent[CYCLE_MARKS] = float(action[CYCLE_MARKS])
        return sent

    def disconnect(self) -> None:
        if not self.arm.is_connected:
            raise DeviceNotConnectedError(f"{self} is not connected")
        try:
            self.arm.park_and_disable()
        finally:
            for cam in self.cameras.values():
                if cam.is_connected:
                    cam.disconnect()
        logger.info(f"{self} disconnected")
