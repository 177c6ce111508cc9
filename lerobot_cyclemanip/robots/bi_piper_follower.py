"""`bi_piper_follower`: two AgileX Piper arms, `left_*` and `right_*` features (the layout of
gym_cyclemanip and of the authors' bimanual setup: state/action 14 = [L7, R7]), shared LeRobot cameras."""

from __future__ import annotations

import logging
from dataclasses import replace

import numpy as np
from lerobot.cameras.utils import make_cameras_from_configs
from lerobot.robots.robot import Robot
from lerobot.utils.errors import DeviceAlreadyConnectedError, DeviceNotConnectedError

from lerobot_cyclemanip.robots.config_bi_piper_follower import BiPiperFollowerConfig
from lerobot_cyclemanip.robots.piper_arm import PiperArm
from lerobot_cyclemanip.robots.piper_common import CYCLE_MARKS, joint_features
from lerobot_cyclemanip.robots.piper_follower import camera_features

logger = logging.getLogger(__name__)


class BiPiperFollower(Robot):
    config_class = BiPiperFollowerConfig
    name = "bi_piper_follower"

    def __init__(self, config: BiPiperFollowerConfig):
        super().__init__(config)
        self.config = config
        self.arms = {
            side: PiperArm(replace(config.arm, can_port=port, can_interface=config.can_interface), f"{side}_")
            for side, port in (("left", config.left_arm_can), ("right", config.right_arm_can))
        }
        self.cameras = make_cameras_from_configs(config.cameras)

    @property
    def observation_features(self) -> dict:
        return {**joint_features("left_"), **joint_features("right_"), **camera_features(self.config.cameras)}

    @property
    def action_features(self) -> dict:
        marks = {CYCLE_MARKS: float} if self.config.cycle_marks else {}
        return {**joint_features("left_"), **joint_features("right_"), **marks}

    @property
    def is_connected(self) -> bool:
        return all(a.is_connected for a in self.arms.values()) and all(
            c.is_connected for c in self.cameras.values())

    def connect(self, calibrate: bool = True) -> None:
        if any(a.is_connected for a in self.arms.values()):
            raise DeviceAlreadyConnectedError(f"{self} is already connected")
        try:
            for arm in self.arms.values():
                arm.connect()
            for cam in self.cameras.values():
                cam.connect()
        except Exception:
            for arm in self.arms.values():  # never leave one arm enabled when the other failed
                arm.park_and_disable()
            raise
        logger.info(f"{self} connected")

    @property
    def is_calibrated(self) -> bool:
        return True

    def calibrate(self) -> None:
        """Nothing to do: the Piper's joint zeros live in its firmware."""

    def configure(self) -> None:
        """Nothing to configure beyond connect()."""

    def get_observation(self) -> dict:
        if not self.is_connected:
            raise DeviceNotConnectedError(f"{self} is not connected")
        obs = {}
        for arm in self.arms.values():
            obs.update(zip(arm.names, map(float, arm.read())))
        for name, cam in self.cameras.items():
            obs[name] = cam.async_read()
        return obs

    def send_action(self, action: dict) -> dict:
        if not self.is_connected:
            raise DeviceNotConnectedError(f"{self} is not connected")
        sent = {}
        for arm in self.arms.values():
            goal = np.array([float(action[n]) for n in arm.names])
            if not np.all(np.isfinite(goal)):
                raise ValueError(f"{self}: action contains NaN or inf: {dict(zip(arm.names, goal))}")
            sent.update(zip(arm.names, map(float, arm.command(goal))))
        if CYCLE_MARKS in action:
            sent[CYCLE_MARKS] = float(action[CYCLE_MARKS])
        return sent

    def disconnect(self) -> None:
        if not any(a.is_connected for a in self.arms.values()):
            raise DeviceNotConnectedError(f"{self} is not connected")
        try:
            for arm in self.arms.values():
                arm.park_and_disable()
        finally:
            for cam in self.cameras.values():
                if cam.is_connected:
                    cam.disconnect()
        logger.info(f"{self} disconnected")
