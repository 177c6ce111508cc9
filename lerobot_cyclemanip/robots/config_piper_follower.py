"""Configuration of `piper_follower`: one AgileX Piper arm over CAN, and the per-arm settings it shares
with the two-arm and Revo2 robots."""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.cameras import CameraConfig
from lerobot.robots.config import RobotConfig

from lerobot_cyclemanip.robots.piper_common import (
    GRIPPER_MAX_TRAVEL,
    JOINT_HIGH,
    JOINT_LOW,
)


@dataclass(kw_only=True)
class PiperArmSettings:
    """What one Piper arm needs, shared by the single- and two-arm configs."""

    # CAN interface of the arm (`ip link` name such as can0, can_left; a serial adapter's port for slcan).
    can_port: str = "can0"
    # python-can interface: socketcan on Linux; slcan for serial CAN adapters; virtual for the simulated
    # arm of lerobot_cyclemanip.robots.piper_can_sim.
    can_interface: str = "socketcan"
    # Speed of the arm's own joint interpolation, percent of its maximum (SDK MotionCtrl_2).
    speed_percent: int = 50
    # Gripper force (0.001 N m; the SDK's unit), 1000 = 1 N m.
    gripper_effort: int = 1000
    # Joint limits (rad) applied to every command, defaults: the Piper's datasheet limits.
    joint_low: list[float] = field(default_factory=lambda: JOINT_LOW.tolist())
    joint_high: list[float] = field(default_factory=lambda: JOINT_HIGH.tolist())
    gripper_max: float = GRIPPER_MAX_TRAVEL  # m per jaw
    # Largest joint change per command (rad, gripper m): a float for all motors, a dict per `<motor>.pos`,
    # or None (no clamp), as in LeRobot's followers.
    max_relative_target: float | dict[str, float] | None = None
    # Added to joint 6 on command and removed from its reading: the authors' Revo2 mount uses 0.41015 rad
    # (notes/reference-implementation.md §5.1).
    joint6_offset: float = 0.0
    # Before the motors are disabled (disconnect, Ctrl-C), park the arm here (rad); None: disable in place.
    # A disabled Piper has no brakes: parking it in its folded zero pose first keeps it from dropping.
    rest_position: list[float] | None = field(default_factory=lambda: [0.0] * 6)
    disable_on_disconnect: bool = True
    enable_timeout_s: float = 3.0
    rest_timeout_s: float = 8.0

    def validate(self, where: str) -> None:
        if len(self.joint_low) != 6 or len(self.joint_high) != 6:
            raise ValueError(f"{where}: joint_low and joint_high need 6 values each (rad)")
        if any(lo >= hi for lo, hi in zip(self.joint_low, self.joint_high)):
            raise ValueError(f"{where}: every joint_low must be below its joint_high")
        if self.rest_position is not None and len(self.rest_position) != 6:
            raise ValueError(f"{where}: rest_position needs 6 joint angles (rad) or null")
        if not 1 <= self.speed_percent <= 100:
            raise ValueError(f"{where}: speed_percent must be in 1..100, got {self.speed_percent}")


@RobotConfig.register_subclass("piper_follower")
@dataclass(kw_only=True)
class PiperFollowerConfig(RobotConfig, PiperArmSettings):
    cameras: dict[str, CameraConfig] = field(default_factory=dict)
    # The depth camera's calibration file (intrinsics and pose in the robot base frame, docs/robots.md): what
    # turns `<camera>_depth` into the cloud policy's input in `cyclemanip deploy`.
    depth_calibration: str | None = None
    # Record the teleoperator's `cycle.marks` (cycle-key presses) in the action vector.
    cycle_marks: bool = True

    def __post_init__(self):
        super().__post_init__()
        self.validate("piper_follower")
