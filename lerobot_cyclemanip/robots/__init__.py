"""LeRobot Robot plugins: AgileX Piper (one or two arms), Piper + BrainCo Revo2 hands, Unitree G1, and
`bi_piper_sim`, a simulated twin of the bimanual Piper on gym_cyclemanip.

Importing this package registers every `--robot.type`; no hardware SDK is imported until `connect()`.
"""

from lerobot_cyclemanip.robots.bi_piper_follower import BiPiperFollower
from lerobot_cyclemanip.robots.bi_piper_revo2 import BiPiperRevo2
from lerobot_cyclemanip.robots.bi_piper_sim import BiPiperSim
from lerobot_cyclemanip.robots.config_bi_piper_follower import BiPiperFollowerConfig
from lerobot_cyclemanip.robots.config_bi_piper_revo2 import BiPiperRevo2Config
from lerobot_cyclemanip.robots.config_bi_piper_sim import BiPiperSimConfig
from lerobot_cyclemanip.robots.config_g1_cyclemanip import G1CycleManipConfig
from lerobot_cyclemanip.robots.config_piper_follower import (
           PiperArmSettings,
           PiperFollowerConfig,
)
from lerobot_cyclemanip.robots.config_piper_revo2 import PiperRevo2Config
from lerobot_cyclemanip.robots.g1_cyclemanip import G1CycleManip
from lerobot_cyclemanip.robots.piper_follower import PiperFollower
from lerobot_cyclemanip.robots.piper_revo2 import PiperRevo2

__all__ = ["BiPiperFollower", "BiPiperFollowerConfig", "BiPiperRevo2", "BiPiperRevo2Config", "BiPiperSim",
           "BiPiperSimConfig", "G1CycleManip", "G1CycleManipConfig", "PiperArmSettings", "PiperFollower",
           "PiperFollowerConfig", "PiperRevo2", "PiperRevo2Config"]
