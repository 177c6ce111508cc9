"""The parts a follower robot is made of, each under one feature prefix and with one interface
(`names`, `connect`, `read`, `command`, `disconnect`), so `follower.FollowerRobot` can drive any mix:

- `ArmUnit`: a Piper arm with its own gripper: 6 joints (rad) + `gripper.pos` (jaw travel, m);
- `ArmWithHand`: a Piper arm with a Revo2 hand: 6 arm joints (rad) then 6 hand DoF ([0, 1]). The Piper's
  own gripper is not used (commanded closed, as in the authors' setup).

`disconnect` is the safe stop (park, then disable) and is safe to call on a part that never connected.
"""

from __future__ import annotations

import numpy as np

from lerobot_cyclemanip.robots.config_piper_follower import PiperArmSettings
from lerobot_cyclemanip.robots.piper_arm import PiperArm
from lerobot_cyclemanip.robots.revo2_hand import Revo2Hand


def _goal(names: list[str], action: dict) -> np.ndarray:
    goal = np.array([float(action[n]) for n in names])
    if not np.all(np.isfinite(goal)):
        raise ValueError(f"action contains NaN or inf: {dict(zip(names, goal))}")
    return goal


class ArmUnit:
    def __init__(self, arm: PiperArmSettings, prefix: str = ""):
        self.arm = PiperArm(arm, prefix)
        self.names = self.arm.names

    @property
    def is_connected(self) -> bool:
        return self.arm.is_connected

    def connect(self) -> None:
        self.arm.connect()

    def read(self) -> dict:
        return dict(zip(self.names, map(float, self.arm.read())))

    def command(self, action: dict) -> dict:
        return dict(zip(self.names, map(float, self.arm.command(_goal(self.names, action)))))

    def disconnect(self) -> None:
        self.arm.park_and_disable()


class ArmWithHand:
    def __init__(self, arm: PiperArmSettings, hand_port: str, hand_slave_id: int, hand_baudrate: int,
                 prefix: str = ""):
        self.arm = PiperArm(arm, prefix)
        self.hand = Revo2Hand(hand_port, hand_slave_id, hand_baudrate, prefix)
        self.names = self.arm.names[:6] + self.hand.names

    @property
    def is_connected(self) -> bool:
        return self.arm.is_connected and self.hand.is_connected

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
        goal = _goal(self.names, action)
        arm = self.arm.command(np.r_[goal[:6], 0.0])
        hand = self.hand.command(goal[6:])
        return dict(zip(self.names, map(float, np.r_[arm[:6], hand])))

    def disconnect(self) -> None:
        try:
            self.arm.park_and_disable()
        finally:
            self.hand.disconnect()
