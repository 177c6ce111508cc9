"""Configuration of `gello`: one Gello leader arm (7 Dynamixel XL330 servos) mapped onto Piper joints."""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.teleoperators.config import TeleoperatorConfig

from lerobot_cyclemanip.robots.piper_common import GRIPPER_MAX_TRAVEL
from lerobot_cyclemanip.teleoperators.cycle_key import DEFAULT_PORT


@dataclass(kw_only=True)
class GelloArmSettings:
    """One Gello arm; shared by `gello` and `bi_gello`."""

    # Serial port of the arm's U2D2 / USB-serial adapter (`lerobot-find-port` finds it).
    port: str = "/dev/ttyUSB0"
    motor_model: str = "xl330-m288"  # the Gello build for Piper uses XL330-M288 (M077 also works)
    # Dynamixel ids of joints 1..6 and of the gripper trigger.
    joint_ids: list[int] = field(default_factory=lambda: [1, 2, 3, 4, 5, 6])
    gripper_id: int = 7
    # +1 / -1 per joint: whether the Gello joint turns the same way as the Piper joint. Written into the
    # servos' Drive_Mode (reverse bit) by calibration, so the servo itself reports the Piper's direction.
    joint_signs: list[int] = field(default_factory=lambda: [1, 1, 1, 1, 1, 1])
    # Used by calibration only: the Piper joint angles (degrees) of the pose the Gello is held in; the
    # default is the Piper's zero pose (arm folded). Each joint reads this value there (its offset).
    calibration_pose_deg: list[float] = field(default_factory=lambda: [0.0] * 6)
    # Jaw travel (m) commanded with the trigger released; squeezing it fully closes the gripper (0).
    gripper_open_travel: float = GRIPPER_MAX_TRAVEL

    def validate(self) -> None:
        if len(self.joint_ids) != 6 or len(self.joint_signs) != 6 or len(self.calibration_pose_deg) != 6:
            raise ValueError("gello: joint_ids, joint_signs and calibration_pose_deg need 6 values each")
        if any(s not in (1, -1) for s in self.joint_signs):
            raise ValueError(f"gello: joint_signs must be +1 or -1, got {self.joint_signs}")
        if len({*self.joint_ids, self.gripper_id}) != 7:
            raise ValueError(f"gello: the 7 servo ids must differ, got {self.joint_ids} + {self.gripper_id}")


@TeleoperatorConfig.register_subclass("gello")
@dataclass(kw_only=True)
class GelloConfig(TeleoperatorConfig, GelloArmSettings):
    # The cycle key: a keyboard key (desktop sessions) and a localhost UDP port (`cyclemanip mark-cycle`);
    # null turns either off.
    cycle_key: str | None = "c"
    cycle_udp_port: int | None = DEFAULT_PORT

    def __post_init__(self):
        self.validate()
