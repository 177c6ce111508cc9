"""`piper_follower`: one AgileX Piper arm (6 joints + gripper) over CAN through piper-sdk, with LeRobot
cameras. Features: `joint_1.pos` .. `joint_6.pos` (rad), `gripper.pos` (jaw travel, m), one (H, W, 3)
entry per camera; the action adds `cycle.marks` when recording cycle-key presses."""

from __future__ import annotations

from lerobot_cyclemanip.robots.config_piper_follower import PiperFollowerConfig
from lerobot_cyclemanip.robots.follower import FollowerRobot
from lerobot_cyclemanip.robots.units import ArmUnit


class PiperFollower(FollowerRobot):
    config_class = PiperFollowerConfig
    name = "piper_follower"

    def __init__(self, config: PiperFollowerConfig):
        self.units = {"arm": ArmUnit(config)}
        super().__init__(config)
