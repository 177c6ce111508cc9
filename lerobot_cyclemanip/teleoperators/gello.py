"""`gello`: a Gello leader arm for one Piper follower, with the cycle key (see cycle_key.py).

Action: `joint_1.pos` .. `joint_6.pos` (rad), `gripper.pos` (jaw travel, m), `cycle.marks` (cycle-key
presses so far). `lerobot-calibrate --teleop.type=gello --teleop.port=... --teleop.id=NAME` writes the
calibration file; see gello_arm.py for the mapping it encodes.
"""

from __future__ import annotations

import logging

from lerobot.teleoperators.teleoperator import Teleoperator
from lerobot.utils.errors import DeviceAlreadyConnectedError, DeviceNotConnectedError

from lerobot_cyclemanip.robots.piper_common import CYCLE_MARKS, joint_features
from lerobot_cyclemanip.teleoperators.config_gello import GelloConfig
from lerobot_cyclemanip.teleoperators.cycle_key import CycleKey
from lerobot_cyclemanip.teleoperators.gello_arm import GelloArm

logger = logging.getLogger(__name__)
FACTORY_BAUDRATE, FACTORY_ID = 57600, 1


class Gello(Teleoperator):
    config_class = GelloConfig
    name = "gello"

    def __init__(self, config: GelloConfig):
        super().__init__(config)
        self.config = config
        self.arm = GelloArm(config, self.calibration)
        self.cycle_key = CycleKey(config.cycle_key, config.cycle_udp_port)

    @property
    def action_features(self) -> dict:
        return {**joint_features(), CYCLE_MARKS: float}

    @property
    def feedback_features(self) -> dict:
        return {}

    @property
    def is_connected(self) -> bool:
        return self.arm.is_connected

    def connect(self, calibrate: bool = True) -> None:
        if self.arm.is_connected:
            raise DeviceAlreadyConnectedError(f"{self} is already connected")
        self.arm.connect()
        if not self.arm.is_calibrated:
            if not calibrate:
                logger.info(f"{self} is not calibrated")
            elif self.calibration:
                logger.info(f"{self}: writing the calibration file {self.calibration_fpath} into the servos")
                self.arm.bus.write_calibration(self.calibration)
            else:
                self.calibrate()
        self.configure()
        self.cycle_key.start()
        logger.info(f"{self} connected")

    @property
    def is_calibrated(self) -> bool:
        return self.arm.is_calibrated

    def calibrate(self) -> None:
        self.calibration = self.arm.calibrate()
        self._save_calibration()
        print(f"Calibration saved to {self.calibration_fpath}")

    def configure(self) -> None:
        self.arm.configure()

    def setup_motors(self) -> None:
        """`lerobot-setup-motors`: give each servo its id, one at a time (the trigger first)."""
        bus = self.arm._make_bus()
        for motor in reversed(bus.motors):
            input(f"Connect the controller board to the '{motor}' servo only and press ENTER.")
            try:  # a factory-new XL330 is id 1 at 57600 baud: try that before scanning (seconds per rate)
                bus.setup_motor(motor, initial_baudrate=FACTORY_BAUDRATE, initial_id=FACTORY_ID)
            except (RuntimeError, ConnectionError):
                bus.setup_motor(motor)
            print(f"'{motor}' servo id set to {bus.motors[motor].id}")

    def get_action(self) -> dict:
        if not self.arm.is_connected:
            raise DeviceNotConnectedError(f"{self} is not connected")
        action = dict(zip(self.arm.names, map(float, self.arm.read())))
        action[CYCLE_MARKS] = float(self.cycle_key.count)
        return action

    def send_feedback(self, feedback: dict) -> None:
        """A Gello has no force feedback."""

    def disconnect(self) -> None:
        if not self.arm.is_connected:
            raise DeviceNotConnectedError(f"{self} is not connected")
        self.cycle_key.stop()
        self.arm.disconnect()
        logger.info(f"{self} disconnected")
