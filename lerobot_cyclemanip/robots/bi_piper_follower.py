"""`bi_piper_follower`: two AgileX Piper arms, `left_*` and `right_*` features (the layout of
gym_cyclemanip and of the authors' bimanual setup: state/action 14 = [L7, R7]), shared LeRobot cameras."""

from __future__ import annotations

from dataclasses import replace

from lerobot_cyclemanip.robots.config_bi_piper_follower import BiPiperFollowerConfig
from lerobot_cyclemanip.robots.follower import FollowerRobot
from lerobot_cyclemanip.robots.units import ArmUnit


class BiPiperFollower(FollowerRobot):
    config_class = BiPiperFollowerConfig
    name = "bi_piper_follower"

    def __init__(self, config: BiPiperFollowerConfig):
        self.units = {
            side: ArmUnit(replace(config.arm, can_port=port, can_interface=config.can_interface), f"{side}_")
            for side, port in (("left", config.left_arm_can), ("right", config.right_arm_can))
        }
        super().__init__(config)
