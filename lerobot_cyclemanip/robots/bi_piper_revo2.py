"""`bi_piper_revo2`: two Piper arms with Revo2 hands; state/action 24 = [left arm 6, left hand 6, right arm
6, right hand 6], the authors' layout (`piper_revo2_real_env_bi`), hands normalised to [0, 1]."""

from __future__ import annotations

from dataclasses import replace

from lerobot.cameras.utils import make_cameras_from_configs
from lerobot.robots.robot import Robot
from lerobot.utils.errors import DeviceAlreadyConnectedError, DeviceNotConnectedError

from lerobot_cyclemanip.robots.arm_with_hand import ArmWithHand
from lerobot_cyclemanip.robots.config_bi_piper_revo2 import BiPiperRevo2Config
from lerobot_cyclemanip.robots.piper_common import CYCLE_MARKS
from lerobot_cyclemanip.robots.piper_follower import camera_features


class BiPiperRevo2(Robot):
    config_class = BiPiperRevo2Config
    name = "bi_piper_revo2"

    def __init__(self, config: BiPiperRevo2Config):
        super().__init__(config)
        self.config = config
        c = config
        self.units = {
            "left": ArmWithHand(replace(c.arm, can_port=c.left_arm_can, can_interface=c.can_interface),
                                c.left_hand_port, c.left_hand_slave_id, c.hand_baudrate, "left_"),
            "right": ArmWithHand(replace(c.arm, can_port=c.right_arm_can, can_interface=c.can_interface),
                                 c.right_hand_port, c.right_hand_slave_id, c.hand_baudrate, "right_"),
        }
        self.cameras = make_cameras_from_configs(config.cameras)

    @property
    def observation_features(self) -> dict:
        feats = {}
        for u in self.units.values():
            feats.update(u.features())
        return {**feats, **camera_features(self.config.cameras)}

    @property
    def action_features(self) -> dict:
        feats = {}
        for u in self.units.values():
            feats.update(u.features())
        return {**feats, **({CYCLE_MARKS: float} if self.config.cycle_marks else {})}

    @property
    def is_connected(self) -> bool:
        return all(u.is_connected for u in self.units.values())

    def connect(self, calibrate: bool = True) -> None:
        if any(u.is_connected for u in self.units.values()):
            raise DeviceAlreadyConnectedError(f"{self} is already connected")
        done = []
        try:
            for u in self.units.values():
                u.connect()
                done.append(u)
            for cam in self.cameras.values():
                cam.connect()
        except Exception:
            for u in done:  # never leave one side enabled when the other failed
                u.disconnect()
            raise

    @property
    def is_calibrated(self) -> bool:
        return True

    def calibrate(self) -> None:
        """Nothing to do (see piper_revo2)."""

    def configure(self) -> None:
        """Nothing beyond connect()."""

    def get_observation(self) -> dict:
        if not self.is_connected:
            raise DeviceNotConnectedError(f"{self} is not connected")
        obs = {}
        for u in self.units.values():
            obs.update(u.read())
        for name, cam in self.cameras.items():
            obs[name] = cam.async_read()
        return obs

    def send_action(self, action: dict) -> dict:
        if not self.is_connected:
            raise DeviceNotConnectedError(f"{self} is not connected")
        sent = {}
        for u in self.units.values():
            sent.update(u.command(action))
        if CYCLE_MARKS in action:
            sent[CYCLE_MARKS] = float(action[CYCLE_MARKS])
        return sent

    def disconnect(self) -> None:
        if not any(u.is_connected for u in self.units.values()):
            raise DeviceNotConnectedError(f"{self} is not connected")
        try:
            for u in self.units.values():
                u.disconnect()
        finally:
            for cam in self.cameras.values():
                if cam.is_connected:
                    cam.disconnect()
