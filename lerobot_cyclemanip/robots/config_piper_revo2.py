"""Configuration of `piper_revo2`: a Piper arm carrying a BrainCo Revo2 hand instead of its gripper."""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.cameras import CameraConfig
from lerobot.robots.config import RobotConfig

from lerobot_cyclemanip.robots.config_piper_follower import PiperArmSettings

REVO2_JOINT6_OFFSET = 0.41015  # rad, the authors' hand mount (notes/reference-implementation.md §5.1)


@RobotConfig.register_subclass("piper_revo2")
@dataclass(kw_only=True)
class PiperRevo2Config(RobotConfig, PiperArmSettings):
    joint6_offset: float = REVO2_JOINT6_OFFSET
    # The hand's USB-RS485 adapter, Modbus slave id and baud rate (the authors: 460800).
    hand_port: str = "/dev/ttyUSB0"
    hand_slave_id: int = 0x7E
    hand_baudrate: int = 460800
    cameras: dict[str, CameraConfig] = field(default_factory=dict)
    # The depth camera's calibration file (intrinsics and pose in the robot base frame, docs/robots.md): what
    # turns `<camera>_depth` into the cloud policy's input in `cyclemanip deploy`.
    depth_calibration: str | None = None
    cycle_marks: bool = True

    def __post_init__(self):
        super().__post_init__()
        self.validate("piper_revo2")
