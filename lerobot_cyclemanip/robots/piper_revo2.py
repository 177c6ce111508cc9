"""`piper_revo2`: one Piper arm with a BrainCo Revo2 hand. Features: `joint_1.pos` .. `joint_6.pos`
(rad) and `hand_thumb_flex.pos` .. `hand_pinky.pos` (normalised to [0, 1]), cameras as (H, W, 3)."""

from __future__ import annotations

from lerobot.cameras.utils import make_cameras_from_configs
from lerobot.robots.robot import Robot
from lerobot.utils.errors import DeviceAlreadyConnectedError, DeviceNotConnectedError

from lerobot_cyclemanip.robots.arm_with_hand import ArmWithHand
from lerobot_cyclemanip.robots.config_piper_revo2 import PiperRevo2Config
from lerobot_cyclemanip.robots.piper_common import CYCLE_MARKS
from lerobot_cyclemanip.robots.piper_follower import camera_features


class PiperRevo2(Robot):
    config_class = PiperRevo2Config
    name = "piper_revo2"

    def __init__(self, config: PiperRevo2Config):
        super().__init__(config)
        self.config = config
        self.unit = ArmWithHand(config, config.hand_port, config.hand_slave_id, config.hand_baudrate)
        self.cameras = make_cameras_from_configs(config.cameras)

    @property
    def observation_features(self) -> dict:
        return {**self.unit.features(), **camera_features(self.config.cameras)}

    @property
    def action_features(self) -> dict:
        return {**self.unit.features(), **({CYCLE_MARKS: float} if self.config.cycle_marks else {})}

    @property
    def is_connected(self) -> bool:
        return self.unit.is_connected

    def connect(self, calibrate: bool = True) -> None:
        if self.unit.is_connected:
            raise DeviceAlreadyConnectedError(f"{self} is already connected")
        self.unit.connect()
        for cam in self.cameras.values():
            cam.connect()

    @property
    def is_calibrated(self) -> bool:
        return True

    def calibrate(self) -> None:
        """Nothing to do: arm zeros live in the Piper's firmware, the hand reports normalised positions."""

    def configure(self) -> None:
        """Nothing beyond connect()."""

    def get_observation(self) -> dict:
        if not self.unit.is_connected:
            raise DeviceNotConnectedError(f"{self} is not connected")
        obs = self.unit.read()
        for name, cam in self.cameras.items():
            obs[name] = cam.async_read()
        return obs

    def send_action(self, action: dict) -> dict:
        if not self.unit.is_connected:
            raise DeviceNotConnectedError(f"{self} is not connected")
        sent = self.unit.command(action)
        if CYCLE_MARKS in action:
            sent[CYCLE_MARKS] = float(action[CYCLE_MARKS])
        return sent

    def disconnect(self) -> None:
        if not self.unit.is_connected:
            raise DeviceNotConnectedError(f"{self} is not connected")
        try:
            self.unit.disconnect()
        finally:
            for cam in self.cameras.values():
                if cam.is_connected:
                    cam.disconnect()
