"""Configuration of `bi_piper_follower`: two AgileX Piper arms, each on its own CAN interface."""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.cameras import CameraConfig
from lerobot.robots.config import RobotConfig

from lerobot_cyclemanip.robots.config_piper_follower import PiperArmSettings


@RobotConfig.register_subclass("bi_piper_follower")
@dataclass(kw_only=True)
class BiPiperFollowerConfig(RobotConfig):
    left_arm_can: str = "can_left"  # the authors' names (notes/reference-implementation.md §5.1)
    right_arm_can: str = "can_right"
    can_interface: str = "socketcan"
    # Settings shared by both arms (their can_port is replaced by left_arm_can / right_arm_can).
    arm: PiperArmSettings = field(default_factory=PiperArmSettings)
    cameras: dict[str, CameraConfig] = field(default_factory=dict)
    # The depth camera's calibration file (intrinsics and pose in the robot base frame, docs/robots.md): what
    # turns `<camera>_depth` into the cloud policy's input in `cyclemanip deploy`.
    depth_calibration: str | None = None
    cycle_marks: bool = True

    def __post_init__(self):
        super().__post_init__()
        if self.left_arm_can == self.right_arm_can:
            raise ValueError(f"bi_piper_follower: both arms are on {self.left_arm_can!r}; give each its own "
                             "--robot.left_arm_can / --robot.right_arm_can")
        self.arm.validate("bi_piper_follower")
