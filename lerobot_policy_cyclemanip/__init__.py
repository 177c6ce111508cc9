"""Discovery shim: LeRobot imports the module named like this distribution (`lerobot_policy_cyclemanip`)
and nothing else, so this module imports the parts that register themselves with LeRobot."""

from lerobot_cyclemanip import lerobot_env, robots, teleoperators  # noqa: F401  register env/robot/teleop
from lerobot_policy_cyclemanip.configuration_act_cyclemanip import ACTCycleManipConfig  # --policy.type=act_cyclemanip
from lerobot_policy_cyclemanip.configuration_cyclemanip import CycleManipConfig  # registers --policy.type
from lerobot_policy_cyclemanip.lr_schedule import CosineHorizonSchedulerConfig  # --scheduler.type=cosine_horizon
from lerobot_policy_cyclemanip.modeling_act_cyclemanip import ACTCycleManipPolicy
from lerobot_policy_cyclemanip.modeling_cyclemanip import CycleManipPolicy
from lerobot_policy_cyclemanip.processor_cyclemanip import (  # registers the history step for checkpoints
    CycleManipHistoryStep,
    make_cyclemanip_pre_post_processors,
)
from lerobot_policy_cyclemanip.processor_act_cyclemanip import make_act_cyclemanip_pre_post_processors

__all__ = ["ACTCycleManipConfig", "ACTCycleManipPolicy", "CosineHorizonSchedulerConfig", "CycleManipConfig",
           "CycleManipPolicy", "CycleManipHistoryStep",
           "make_act_cyclemanip_pre_post_processors", "make_cyclemanip_pre_post_processors"]
