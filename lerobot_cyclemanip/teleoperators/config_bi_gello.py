"""Configuration of `bi_gello`: two Gello leader arms for the two Piper followers."""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.teleoperators.config import TeleoperatorConfig

from lerobot_cyclemanip.teleoperators.config_gello import GelloArmSettings
from lerobot_cyclemanip.teleoperators.cycle_key import DEFAULT_PORT


@TeleoperatorConfig.register_subclass("bi_gello")
@dataclass(kw_only=True)
class BiGelloConfig(TeleoperatorConfig):
    left_arm: GelloArmSettings = field(default_factory=lambda: GelloArmSettings(port="/dev/ttyUSB0"))
    right_arm: GelloArmSettings = field(default_factory=lambda: GelloArmSettings(port="/dev/ttyUSB1"))
    cycle_key: str | None = "c"
    cycle_udp_port: int | None = DEFAULT_PORT

    def __post_init__(self):
        self.left_arm.validate()
        self.right_arm.validate()
        if self.left_arm.port == self.right_arm.port:
            raise ValueError(f"bi_gello: both arms are on {self.left_arm.port}; give each its own "
                             "--teleop.left_arm.port / --teleop.right_arm.port")
