"""`bi_piper_revo2`: two Piper arms with Revo2 hands; state/action 24 = [left arm 6, left hand 6, right arm
6, right hand 6], the authors' layout (`piper_revo2_real_env_bi`), hands normalised to [0, 1]."""

from __future__ import annotations

from dataclasses import replace

from lerobot_cyclemanip.robots.config_bi_piper_revo2 import BiPiperRevo2Config
from lerobot_cyclemanip.robots.follower import FollowerRobot
from lerobot_cyclemanip.robots.units import ArmWithHand


class BiPiperRevo2(FollowerRobot):
    config_class = BiPiperRevo2Config
    name = "bi_piper_revo2"

    def __init__(self, config: BiPiperRevo2Config):
        c = config
        self.units = {
            side: ArmWithHand(replace(c.arm, can_port=can, can_interface=c.can_interface), port, slave, c.hand_baudrate,
                              f"{side}_")
            for side, can, port, slave in (("left", c.left_arm_can, c.left_hand_port, c.left_hand_slave_id),
                                           ("right", c.right_arm_can, c.right_hand_port, c.right_hand_slave_id))
        }
        super().__init__(config)
