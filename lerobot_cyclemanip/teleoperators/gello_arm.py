"""One Gello leader arm on LeRobot's DynamixelMotorsBus, read as Piper joint targets.

Mapping (per joint i): piper_i [rad] = radians(reading_i [deg]), the reading being LeRobot's DEGREES
normalisation of Present_Position. Calibration (`lerobot-calibrate`) makes it right: the Drive_Mode
reverse bit from `joint_signs` turns each servo with its Piper joint, and the homing offset makes it
read the Piper angle of the calibration pose there (the per-joint offset). The trigger uses LeRobot's
RANGE_0_100 over its recorded range of motion (reversed by calibration if squeezing lowered it) and is
scaled to jaw travel: released = `gripper_open_travel`, squeezed = 0. All of it lives in the servos'
registers and in the standard LeRobot calibration file (`<calibration_dir>/<id>.json`, one
MotorCalibration per servo), so teleoperating needs no calibration flags.
"""

from __future__ import annotations

import logging

import numpy as np

from lerobot_cyclemanip.robots.piper_common import JOINTS, motor_names, require_sdk
from lerobot_cyclemanip.teleoperators.config_gello import GelloArmSettings

logger = logging.getLogger(__name__)
BUS_RETRIES = 2  # extra tries of a register read or write before it is an error (each waits ~34 ms)


class GelloArm:
    def __init__(self, settings: GelloArmSettings, calibration: dict, prefix: str = ""):
        from lerobot.motors import Motor, MotorNormMode

        self.s, self.prefix = settings, prefix
        self.names = motor_names(prefix)
        self.calibration = calibration
        motors = {j: Motor(i, settings.motor_model, MotorNormMode.DEGREES) for j, i in zip(JOINTS, settings.joint_ids)}
        motors["gripper"] = Motor(settings.gripper_id, settings.motor_model, MotorNormMode.RANGE_0_100)
        self.motors = motors
        self.bus = None

    def _make_bus(self):
        require_sdk("dynamixel_sdk", "gello", "The Gello leader arm")
        from lerobot.motors.dynamixel import DynamixelMotorsBus

        class RetryingDynamixelBus(DynamixelMotorsBus):
            """Every register read and write is retried (LeRobot retries only some of its own): a status packet
            lost on the half-duplex bus, or answered a little late, must not end a calibration or a recording."""

            def _read(self, *args, num_retry: int = 0, **kwargs):
                for attempt in range(BUS_RETRIES + 1):
                    try:
                        return super()._read(*args, num_retry=max(num_retry, BUS_RETRIES), **kwargs)
                    except IndexError:
                        # A status packet of the same servo answered late (an earlier write's, no data) was
                        # taken as this read's answer, and dynamixel_sdk indexes past its data instead of
                        # reporting an error: drop what is in the port and ask again.
                        if attempt == BUS_RETRIES:
                            raise
                        self.port_handler.clearPort()

            def _write(self, *args, num_retry: int = 0, **kwargs):
                return super()._write(*args, num_retry=max(num_retry, BUS_RETRIES), **kwargs)

            def _sync_read(self, *args, num_retry: int = 0, **kwargs):
                return super()._sync_read(*args, num_retry=max(num_retry, BUS_RETRIES), **kwargs)

        return RetryingDynamixelBus(port=self.s.port, motors=self.motors, calibration=self.calibration or None)

    @property
    def is_connected(self) -> bool:
        return self.bus is not None and self.bus.is_connected

    def connect(self) -> None:
        bus = self._make_bus()
        try:
            bus.connect()
        except RuntimeError as err:  # the handshake found missing or unexpected servos
            raise ConnectionError(f"Gello on {self.s.port}: {err}\nCheck the daisy-chain cable and the servo "
                                  "ids (joint_ids, gripper_id; `lerobot-setup-motors` assigns them).") from err
        self.bus = bus

    @property
    def is_calibrated(self) -> bool:
        return bool(self.calibration) and self.bus.is_calibrated

    def configure(self) -> None:
        from lerobot.motors.dynamixel import OperatingMode

        self.bus.disable_torque()  # a passive leader: the person moves it
        self.bus.configure_motors()
        for j in JOINTS:  # multi-turn readings: no wrap-around if a horn was mounted near 0/4095
            self.bus.write("Operating_Mode", j, OperatingMode.EXTENDED_POSITION.value)

    def calibrate(self, ask=input) -> dict:
        """Interactive calibration; returns the MotorCalibration per servo (also written to the servos)."""
        from lerobot.motors import MotorCalibration
        from lerobot.motors.dynamixel import OperatingMode

        bus = self.bus
        bus.disable_torque()
        for j, sign in zip(JOINTS, self.s.joint_signs):
            bus.write("Operating_Mode", j, OperatingMode.EXTENDED_POSITION.value)
            bus.write("Drive_Mode", j, 1 if sign < 0 else 0)
        bus.write("Drive_Mode", "gripper", 0)
        pose = ", ".join(f"{v:g}" for v in self.s.calibration_pose_deg)
        ask(f"Hold the Gello{' ' + self.prefix.rstrip('_') if self.prefix else ''} in the calibration pose "
            f"(Piper joints [{pose}] deg) with the trigger released, and press ENTER...")
        # Homing offsets put each joint's reading at the Piper angle of the calibration pose (half a turn,
        # 2047, reads 0 deg in LeRobot's DEGREES normalisation) and the released trigger at 2047.
        bus.reset_calibration()
        present = bus.sync_read("Present_Position", normalize=False)
        ticks = {j: round(d / 360.0 * 4095) for j, d in zip(JOINTS, self.s.calibration_pose_deg)}
        homings = {m: 2047 + ticks.get(m, 0) - present[m] for m in self.motors}
        for m, h in homings.items():
            bus.write("Homing_Offset", m, h)
        print("Squeeze the gripper trigger fully and release it; press ENTER when done.")
        mins, maxes = bus.record_ranges_of_motion(["gripper"])
        lo, hi = mins["gripper"], maxes["gripper"]
        if hi - lo < 20:
            raise ValueError(f"the gripper trigger moved only {hi - lo} ticks during calibration: squeeze it "
                             "through its whole range before pressing ENTER")
        gripper_drive = 0
        if 2047 - lo > hi - 2047:
            # Squeezing lowers this trigger's reading: reverse the servo (Drive_Mode bit 0) so that squeezing
            # always raises it. Reversal flips the slope, so the range mirrors around the released 2047.
            before = bus.read("Present_Position", "gripper", normalize=False)
            bus.write("Homing_Offset", "gripper", 0)
            bus.write("Drive_Mode", "gripper", 1)
            after = bus.read("Present_Position", "gripper", normalize=False)
            homings["gripper"] = 2047 - (after - (2047 - before))
            bus.write("Homing_Offset", "gripper", homings["gripper"])
            lo, hi, gripper_drive = 2047 - (hi - 2047), 2047 + (2047 - lo), 1
        drive = {j: (1 if s < 0 else 0) for j, s in zip(JOINTS, self.s.joint_signs)}
        drive["gripper"] = gripper_drive
        cal = {}
        for name, m in self.motors.items():
            rmin, rmax = (lo, hi) if name == "gripper" else (0, 4095)
            cal[name] = MotorCalibration(id=m.id, drive_mode=drive[name], homing_offset=homings[name],
                                         range_min=rmin, range_max=rmax)
        bus.write_calibration(cal)
        self.calibration = cal
        return cal

    def read(self) -> np.ndarray:
        """[6 Piper joint targets (rad), gripper jaw travel (m)]."""
        pos = self.bus.sync_read("Present_Position")
        q = np.deg2rad([pos[j] for j in JOINTS])
        squeeze = pos["gripper"] / 100.0  # 0 released .. 100 squeezed (calibration made it rise)
        return np.r_[q, self.s.gripper_open_travel * (1.0 - squeeze)]

    def disconnect(self) -> None:
        if self.bus is not None and self.bus.is_connected:
            self.bus.disconnect(disable_torque=True)
        self.bus = None
