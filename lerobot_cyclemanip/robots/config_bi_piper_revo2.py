"""Configuration of `bi_piper_revo2`: two Piper arms with Revo2 hands (the authors' dexterous setup)."""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.cameras import CameraConfig
from lerobot.robots.config import RobotConfig

from lerobot_cyclemanip.robots.config_piper_follower import PiperArmSettings
from lerobot_cyclemanip.robots.config_piper_revo2 import REVO2_JOINT6_OFFSET


@RobotConfig.register_subclass("bi_piper_revo2")
@dataclass(kw_only=True)
class BiPiperRevo2Config(RobotConfig):
    left_arm_can: str = "can_left"
    right_arm_can: str = "can_right"
    can_interface: str = "socketcan"
    arm: PiperArmSettings = field(default_factory=lambda: PiperArmSettings(joint6_offset=REVO2_JOINT6_OFFSET))
    # The authors' wiring: left hand /dev/ttyUSB1 slave 0x7e, right hand /dev/ttyUSB0 slave 0x7f.
    left_hand_port: str = "/dev/ttyUSB1"
    left_hand_slave_id: int = 0x7E
    right_hand_port: str = "/dev/ttyUSB0"
    right_hand_slave_id: int = 0x7F
    hand_baudrate: int = 460800
    cameras: dict[str, CameraConfig] = field(default_factory=dict)
    # The depth camera's calibration file (intrinsics and pose in the robot base frame, docs/robots.md): what
    # turns `<camera>_depth` into the cloud policy's input in `cyclemanip deploy`.
    depth_calibration: str | None = None
    cycle_marks: bool = True

    def __post_init__(self):
        super().__post_init__()
        if self.left_arm_can == self.right_arm_can:
            raise ValueError(f"bi_piper_revo2: both arms are on {self.left_arm_can!r}")
        if (self.left_hand_port, self.left_hand_slave_id) == (self.right_hand_port, self.right_hand_slave_id):
            raise ValueError("bi_piper_revo2: both hands have the same port and slave id")
        self.arm.validate("bi_piper_revo2")
