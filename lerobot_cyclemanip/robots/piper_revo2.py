"""`piper_revo2`: one Piper arm with a BrainCo Revo2 hand. Features: `joint_1.pos` .. `joint_6.pos`
(rad) and `hand_thumb_flex.pos` .. `hand_pinky.pos` (normalised to [0, 1]), cameras as (H, W, 3)."""

from __future__ import annotations

from lerobot_cyclemanip.robots.config_piper_revo2 import PiperRevo2Config
from lerobot_cyclemanip.robots.follower import FollowerRobot
from lerobot_cyclemanip.robots.units import ArmWithHand


class PiperRevo2(FollowerRobot):
    config_class = PiperRevo2Config
    name = "piper_revo2"

    def __init__(self, config: PiperRevo2Config):
        self.units = {"arm": ArmWithHand(config, config.hand_port, config.hand_slave_id, config.hand_baudrate)}
        super().__init__(config)
