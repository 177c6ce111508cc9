"""Configuration of `g1_cyclemanip`: the Unitree G1 with the paper's whole-body action space."""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.cameras import CameraConfig
from lerobot.robots.config import RobotConfig


@RobotConfig.register_subclass("g1_cyclemanip")
@dataclass(kw_only=True)
class G1CycleManipConfig(RobotConfig):
    # The G1's address on its own network (LeRobot's default; the authors' humanoid used the same subnet).
    robot_ip: str = "192.168.123.164"
    # LeRobot's MuJoCo mode loads a Hub-hosted environment (needs network); False drives the robot.
    is_simulation: bool = False
    # The lower-body policy that turns the locomotion commands into leg torques (LeRobot's controllers).
    controller: str = "GrootLocomotionController"
    gravity_compensation: bool = False
    # Locomotion commands are clipped to these ranges: forward/lateral speed and yaw rate (stick units,
    # -1..1) and base height (m; the Groot controller's range).
    max_stick: float = 1.0
    height_range: tuple[float, float] = (0.5, 1.0)
    cameras: dict[str, CameraConfig] = field(default_factory=dict)
    # The depth camera's calibration file (intrinsics and pose in the robot base frame, docs/robots.md): what
    # turns `<camera>_depth` into the cloud policy's input in `cyclemanip deploy`.
    depth_calibration: str | None = None
    cycle_marks: bool = True

    def __post_init__(self):
        super().__post_init__()
        if not 0 < self.max_stick <= 1:
            raise ValueError(f"max_stick must be in (0, 1], got {self.max_stick}")
        if self.height_range[0] >= self.height_range[1]:
            raise ValueError(f"height_range must be (low, high), got {self.height_range}")
