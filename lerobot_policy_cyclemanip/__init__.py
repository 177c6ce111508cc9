"""Discovery shim: LeRobot imports the module named like this distribution (`lerobot_policy_cyclemanip`)
and nothing else, so this module imports the parts that register themselves with LeRobot."""

from lerobot_cyclemanip import lerobot_env  # noqa: F401  registers --env.type=cyclemanip
