"""What every Piper-based robot here shares: joint names, units, limits, the safety clamp, SDK imports.

Feature names follow LeRobot's convention (`<motor>.pos`, flat, one float each; a bimanual robot prefixes
`left_`/`right_`): `joint_1.pos .. joint_6.pos` in radians and `gripper.pos` as the travel of each jaw in
metres (0 closed), the units of gym_cyclemanip's actions, so a policy trained in simulation and one trained
on real recordings read and write the same numbers.

The Piper SDK works in 0.001 degrees for joints and 0.001 mm of gripper stroke (jaw-to-jaw opening,
0..70 mm on the Piper's stock gripper; notes/reference-implementation.md §5.1).
"""

from __future__ import annotations

import importlib
import math

import numpy as np

JOINTS = tuple(f"joint_{i}" for i in range(1, 7))
MOTORS = (*JOINTS, "gripper")

# Piper joint limits in radians (AgileX datasheet: J1 +-154 deg, J2 0..195, J3 -175..0, J4 +-106, J5 +-75,
# J6 +-100); gym_cyclemanip's action space uses the same numbers.
JOINT_LOW = np.array([-2.687, 0.0, -3.05, -1.85, -1.3, -1.75])
JOINT_HIGH = np.array([2.687, 3.4, 0.0, 1.85, 1.3, 1.75])
GRIPPER_MAX_TRAVEL = 0.035  # m per jaw: the stock gripper opens 70 mm jaw to jaw
SDK_DEG = 1000.0  # SDK joint unit: 0.001 degree
SDK_MM = 1000.0  # SDK gripper unit: 0.001 mm

# The action key of cycle marks: the teleoperator's `cycle.marks` action (cumulative key presses)
# is recorded in the dataset's action vector and removed again by `cyclemanip annotate`.
CYCLE_MARKS = "cycle.marks"


def motor_names(prefix: str = "") -> list[str]:
    return [f"{prefix}{m}.pos" for m in MOTORS]


def joint_features(prefix: str = "") -> dict[str, type]:
    return dict.fromkeys(motor_names(prefix), float)


def clamp_relative(goal: np.ndarray, present: np.ndarray, max_step: float | dict | None,
                   names: list[str]) -> np.ndarray:
    """LeRobot's `max_relative_target` rule: no motor moves more than `max_step` from where it is now
    in one command (a float for all motors, or a dict name -> step)."""
    if max_step is None:
        return goal
    if isinstance(max_step, dict):
        missing = set(names) - set(max_step)
        if missing:
            raise ValueError(f"max_relative_target is missing motors {sorted(missing)}; give a float for all "
                             f"motors or a value for each of {names}")
        cap = np.array([float(max_step[n]) for n in names])
    else:
        cap = np.full(len(names), float(max_step))
    return present + np.clip(goal - present, -cap, cap)


def rad_to_sdk(q: float) -> int:
    return int(round(math.degrees(q) * SDK_DEG))


def sdk_to_rad(v: int) -> float:
    return math.radians(v / SDK_DEG)


def travel_to_sdk(travel_m: float) -> int:
    """Jaw travel (m) -> SDK gripper stroke (0.001 mm, jaw to jaw)."""
    return int(round(2.0 * travel_m * 1000.0 * SDK_MM))


def sdk_to_travel(v: int) -> float:
    return v / SDK_MM / 1000.0 / 2.0


def require_sdk(module: str, extra: str, what: str):
    """Import a hardware SDK at connect time, or fail with the command that installs it."""
    try:
        return importlib.import_module(module)
    except ImportError as err:
        raise ImportError(f"{what} needs the Python module '{module}', which is not installed: "
                          f"pip install 'lerobot_policy_cyclemanip[{extra}]' ({err})") from err
