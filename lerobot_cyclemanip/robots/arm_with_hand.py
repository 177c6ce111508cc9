"""A Piper arm with a Revo2 hand as one unit: 6 arm joints (rad) then 6 hand DoF ([0, 1]) under one
prefix. The Piper's own gripper is not used (commanded closed, as in the authors' setup)."""

from __future__ import annotations

import numpy as np

from lerobot_cyclemanip.robots.config_piper_follower import PiperArmSettings
from lerobot_cyclemanip.robots.piper_arm import PiperArm
from lerobot_cyclemanip.robots.revo2_hand import Revo2Hand


class ArmWithHand:
    def __init__(self, arm: PiperArmSettings, hand_port: str, hand_slave_id: int, hand_baudrate: int,
                 prefix: str = ""):
        self.arm = PiperArm(arm, prefix)
        self.hand = Revo2Hand(hand_port, hand_slave_id, hand_baudrate, prefix)
        self.names = self.arm.names[:6] + self.hand.names

    @property
    def is_connected(self) -> bool:
        return self.arm.is_connected and self.hand.is_connected

    def features(self) -> dict:
        return dict.fromkeys(self.names, float)

    def connect(self) -> None:
        self.hand.connect()  # the hand first: a missing SDK or port fails before the arm is enabled
        try:
            self.arm.connect()
        except Exception:
            self.hand.disconnect()
            raise

    def read(self) -> dict:
        values = np.r_[self.arm.read()[:6], self.hand.read()]
        return dict(zip(self.names, map(float, values)))

    def command(self, action: dict) -> dict:
        goal = np.array([float(action[n]) for n in self.names])
        if not np.all(np.isfinite(goal)):
            raise ValueError(f"action contains NaN or inf: {dict(zip(self.names, goal))}")
        arm = self.arm.command(np.r_[goal[:6], 0.0])
        hand = self.hand.command(goal[6:])
        return dict(zip(self.names, map(float, np.r_[arm[:6], hand])))

    def disconnect(self) -> None:
        try:
            self.arm.park_and_disable()
        finally:
            self.hand.disconnect()
