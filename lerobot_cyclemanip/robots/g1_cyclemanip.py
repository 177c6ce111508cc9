"""`g1_cyclemanip`: the Unitree G1 for whole-body cyclic tasks, on top of LeRobot's `unitree_g1` robot.

The action space is the paper's 18-D humanoid action (notes/reference-implementation.md §5.1):
`cmd_x`, `cmd_y`, `cmd_yaw` (forward and lateral speed, yaw rate, as stick deflections in [-1, 1]),
`cmd_height` (base height, m), then the 14 arm joints (`kLeftShoulderPitch.q` .. `kRightWristYaw.q`, rad,
LeRobot's G1 names). The commands go to LeRobot's lower-body controller (Groot by default) as its remote
axes; the arm joints are published as LeRobot's G1 publishes them. Observations are the 29 joint
positions (`<joint>.q`) and cameras (the authors' 27-D humanoid observation is not public in detail).

`unitree_sdk2py` is not on PyPI: connect() says how to install it; nothing else needs it.
"""

from __future__ import annotations

import importlib.util

import numpy as np
from lerobot.robots.robot import Robot
from lerobot.utils.errors import DeviceNotConnectedError

from lerobot_cyclemanip.robots.config_g1_cyclemanip import G1CycleManipConfig
from lerobot_cyclemanip.robots.follower import camera_features
from lerobot_cyclemanip.robots.piper_common import CYCLE_MARKS

COMMANDS = ("cmd_x", "cmd_y", "cmd_yaw", "cmd_height")
INSTALL_HINT = ("g1_cyclemanip needs Unitree's `unitree_sdk2py`, which is not on PyPI. Install it from "
                "Unitree's repository (LeRobot's docs/source/unitree_g1.mdx; tested there with 1.0.1 and "
                "cyclonedds 0.10.2):\n  pip install 'lerobot[unitree_g1]==0.6.1'\n"
                "  pip install git+https://github.com/unitreerobotics/unitree_sdk2_python.git")


def arm_joint_names() -> list[str]:
    from lerobot.robots.unitree_g1.g1_utils import G1_29_JointArmIndex

    return [f"{j.name}.q" for j in G1_29_JointArmIndex]


def body_joint_names() -> list[str]:
    from lerobot.robots.unitree_g1.g1_utils import G1_29_JointIndex

    return [f"{j.name}.q" for j in G1_29_JointIndex]


def to_unitree_action(action: dict, max_stick: float = 1.0) -> tuple[dict, float | None]:
    """Our 18-D action -> (LeRobot G1 action: remote axes + arm joint targets, requested height).

    LeRobot's Groot controller reads forward = remote.ly, lateral = -remote.lx, yaw rate = -remote.rx, so
    the signs are inverted here to keep `cmd_*` in the robot's frame (x forward, y left, yaw CCW)."""
    def stick(key):
        v = float(action.get(key, 0.0))
        if not np.isfinite(v):
            raise ValueError(f"g1_cyclemanip: {key} is {v}")
        return float(np.clip(v, -max_stick, max_stick))

    out = {"remote.ly": stick("cmd_x"), "remote.lx": -stick("cmd_y"), "remote.rx": -stick("cmd_yaw"),
           "remote.ry": 0.0}
    for name in arm_joint_names():
        if name not in action:
            raise KeyError(f"g1_cyclemanip: action is missing {name}")
        out[name] = float(action[name])
    height = action.get("cmd_height")
    return out, None if height is None else float(height)


class G1CycleManip(Robot):
    config_class = G1CycleManipConfig
    name = "g1_cyclemanip"

    def __init__(self, config: G1CycleManipConfig):
        super().__init__(config)
        self.config = config
        self.g1 = None  # LeRobot's UnitreeG1 while connected

    @property
    def cameras(self) -> dict:
        return self.g1.cameras if self.g1 is not None else dict.fromkeys(self.config.cameras)

    @property
    def observation_features(self) -> dict:
        return {**dict.fromkeys(body_joint_names(), float), **camera_features(self.config.cameras)}

    @property
    def action_features(self) -> dict:
        feats = {**dict.fromkeys(COMMANDS, float), **dict.fromkeys(arm_joint_names(), float)}
        if self.config.cycle_marks:
            feats[CYCLE_MARKS] = float
        return feats

    @property
    def is_connected(self) -> bool:
        return self.g1 is not None and self.g1.is_connected

    def connect(self, calibrate: bool = True) -> None:
        if importlib.util.find_spec("unitree_sdk2py") is None:
            raise ImportError(INSTALL_HINT)
        from lerobot.robots.unitree_g1.config_unitree_g1 import UnitreeG1Config
        from lerobot.robots.unitree_g1.unitree_g1 import UnitreeG1

        c = self.config
        self.g1 = UnitreeG1(UnitreeG1Config(id=c.id, robot_ip=c.robot_ip, is_simulation=c.is_simulation,
                                            controller=c.controller, cameras=c.cameras,
                                            gravity_compensation=c.gravity_compensation))
        self.g1.connect(calibrate)

    @property
    def is_calibrated(self) -> bool:
        return True

    def calibrate(self) -> None:
        """Nothing to do: the G1's joint zeros are factory-set."""

    def configure(self) -> None:
        """Nothing beyond connect()."""

    def get_observation(self) -> dict:
        if not self.is_connected:
            raise DeviceNotConnectedError(f"{self} is not connected")
        raw = self.g1.get_observation()
        obs = {k: raw[k] for k in self.observation_features if not k.endswith("_depth") or k in raw}
        for name, cam in (self.g1.cameras or {}).items():  # depth of a use_depth camera, if LeRobot's G1 omits it
            if f"{name}_depth" in self.observation_features and f"{name}_depth" not in obs:
                depth = cam.read_latest_depth()
                obs[f"{name}_depth"] = depth[..., None] if depth.ndim == 2 else depth
        return obs

    def send_action(self, action: dict) -> dict:
        if not self.is_connected:
            raise DeviceNotConnectedError(f"{self} is not connected")
        g1_action, height = to_unitree_action(action, self.config.max_stick)
        if height is not None and hasattr(self.g1.controller, "groot_height_cmd"):
            # LeRobot's Groot controller moves its height target only by button presses (1 mm per step);
            # the paper commands the height directly, so the target is set (clipped to the safe range).
            self.g1.controller.groot_height_cmd = float(np.clip(height, *self.config.height_range))
        self.g1.send_action(g1_action)
        sent = {k: float(action[k]) for k in self.action_features if k in action}
        return sent

    def disconnect(self) -> None:
        if self.g1 is None:
            raise DeviceNotConnectedError(f"{self} is not connected")
        try:
            self.g1.disconnect()
        finally:
            self.g1 = None
