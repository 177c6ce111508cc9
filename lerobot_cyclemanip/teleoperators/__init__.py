"""LeRobot Teleoperator plugins: Gello leader arms (one or two) on LeRobot's Dynamixel bus, mapped onto
Piper joints, and `gello_sim`, a simulated operator that drives a `bi_piper_sim` scene.

Importing this package registers every `--teleop.type`; no hardware SDK is imported until `connect()`.
"""

from lerobot_cyclemanip.teleoperators.bi_gello import BiGello
from lerobot_cyclemanip.teleoperators.config_bi_gello import BiGelloConfig
from lerobot_cyclemanip.teleoperators.config_gello import GelloArmSettings, GelloConfig
from lerobot_cyclemanip.teleoperators.config_gello_sim import GelloSimConfig
from lerobot_cyclemanip.teleoperators.gello import Gello
from lerobot_cyclemanip.teleoperators.gello_sim import GelloSim

__all__ = ["BiGello", "BiGelloConfig", "Gello", "GelloArmSettings", "GelloConfig", "GelloSim", "GelloSimConfig"]
