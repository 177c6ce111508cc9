"""`bi_gello`: two Gello leader arms (`left_*`, `right_*`) for `bi_piper_follower`, one cycle key.

Both arms' servos are calibrated in one `lerobot-calibrate` run and stored in one calibration file, with
the servo names prefixed by their side.
"""

from __future__ import annotations

import logging

from lerobot.teleoperators.teleoperator import Teleoperator
from lerobot.utils.errors import DeviceAlreadyConnectedError, DeviceNotConnectedError

from lerobot_cyclemanip.robots.piper_common import CYCLE_MARKS, joint_features
from lerobot_cyclemanip.teleoperators.config_bi_gello import BiGelloConfig
from lerobot_cyclemanip.teleoperators.cycle_key import CycleKey
from lerobot_cyclemanip.teleoperators.gello_arm import GelloArm

logger = logging.getLogger(__name__)


class BiGello(Teleoperator):
    config_class = BiGelloConfig
    name = "bi_gello"

    def __init__(self, config: BiGelloConfig):
        super().__init__(config)
        self.config = config
        self.arms = {side: GelloArm(s, self._side_calibration(side), f"{side}_")
                     for side, s in (("left", config.left_arm), ("right", config.right_arm))}
        self.cycle_key = CycleKey(config.cycle_key, config.cycle_udp_port)

    def _side_calibration(self, side: str) -> dict:
        p = f"{side}_"
        return {k.removeprefix(p): v for k, v in (self.calibration or {}).items() if k.startswith(p)}

    @property
    def action_features(self) -> dict:
        return {**joint_features("left_"), **joint_features("right_"), CYCLE_MARKS: float}

    @property
    def feedback_features(self) -> dict:
        return {}

    @property
    def is_connected(self) -> bool:
        return all(a.is_connected for a in self.arms.values())

    def connect(self, calibrate: bool = True) -> None:
        if any(a.is_connected for a in self.arms.values()):
            raise DeviceAlreadyConnectedError(f"{self} is already connected")
        for arm in self.arms.values():
            arm.connect()
        if not self.is_calibrated and calibrate:
            if all(a.calibration for a in self.arms.values()):
                for arm in self.arms.values():
                    arm.bus.write_calibration(arm.calibration)
            else:
                self.calibrate()
        self.configure()
        self.cycle_key.start()
        logger.info(f"{self} connected")

    @property
    def is_calibrated(self) -> bool:
        return all(a.is_calibrated for a in self.arms.values())

    def calibrate(self) -> None:
        self.calibration = {}
        for side, arm in self.arms.items():
            self.calibration.update({f"{side}_{k}": v for k, v in arm.calibrate().items()})
        self._save_calibration()
        print(f"Calibration saved to {self.calibration_fpath}")

    def configure(self) -> None:
        for arm in self.arms.values():
            arm.configure()

    def get_action(self) -> dict:
        if not self.is_connected:
            raise DeviceNotConnectedError(f"{self} is not connected")
        action = {}
        for arm in self.arms.values():
            action.update(zip(arm.names, map(float, arm.read())))
        action[CYCLE_MARKS] = float(self.cycle_key.count)
        return action

    def send_feedback(self, feedback: dict) -> None:
        """A Gello has no force feedback."""

    def disconnect(self) -> None:
        if not any(a.is_connected for a in self.arms.values()):
            raise DeviceNotConnectedError(f"{self} is not connected")
        self.cycle_key.stop()
        for arm in self.arms.values():
            arm.disconnect()
        logger.info(f"{self} disconnected")
