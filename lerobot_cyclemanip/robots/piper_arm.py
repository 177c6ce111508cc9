"""One Piper arm's session with piper-sdk: enable, command, read, park and disable.

Used by `piper_follower`, `bi_piper_follower` and the Revo2 robots. The SDK is imported here, at connect
time, so that a machine without it can still import the plugin (and gets an install hint on connect).
"""

from __future__ import annotations

import atexit
import logging
import time

import numpy as np

from lerobot_cyclemanip.robots.config_piper_follower import PiperArmSettings
from lerobot_cyclemanip.robots.piper_common import (
    motor_names,
    rad_to_sdk,
    sdk_to_rad,
    sdk_to_travel,
    travel_to_sdk,
)

logger = logging.getLogger(__name__)
CTRL_MODE_CAN, MOVE_J = 0x01, 0x01
GRIPPER_ENABLE = 0x01


class PiperArm:
    def __init__(self, settings: PiperArmSettings, prefix: str = ""):
        self.s = settings
        self.prefix = prefix
        self.names = motor_names(prefix)
        self.sdk = None  # C_PiperInterface_V2 while connected
        self.low = np.r_[settings.joint_low, 0.0]
        self.high = np.r_[settings.joint_high, settings.gripper_max]

    @property
    def is_connected(self) -> bool:
        return self.sdk is not None

    def connect(self) -> None:
        from lerobot_cyclemanip.robots.piper_common import require_sdk

        piper_sdk = require_sdk("piper_sdk", "piper", "The Piper arm")
        require_sdk("can", "piper", "The Piper arm")
        port, iface = self.s.can_port, self.s.can_interface
        sdk = piper_sdk.C_PiperInterface_V2(can_name=port, judge_flag=False, can_auto_init=False)
        try:
            # judge_flag: the SDK checks that a SocketCAN port exists, is up and runs at 1 Mbit/s.
            sdk.CreateCanBus(port, bustype=iface, judge_flag=iface == "socketcan")
        except ConnectionError as err:
            raise ConnectionError(
                f"Piper on {iface} '{port}': cannot open the CAN bus ({err}). Bring it up first: "
                f"sudo ip link set {port} up type can bitrate 1000000 (piper_sdk ships can_activate.sh)") from err
        sdk.ConnectPort()
        self.sdk = sdk
        atexit.register(self._atexit)
        deadline = time.monotonic() + self.s.enable_timeout_s
        while not all(sdk.GetArmEnableStatus()):
            if time.monotonic() > deadline:
                self.sdk = None
                atexit.unregister(self._atexit)
                sdk.DisconnectPort()
                raise TimeoutError(f"Piper on '{port}' did not report its motors enabled within "
                                   f"{self.s.enable_timeout_s} s: is the arm powered, and is '{port}' its CAN "
                                   "interface? (no feedback frames came back)")
            sdk.EnableArm(7)
            time.sleep(0.02)
        sdk.MotionCtrl_2(CTRL_MODE_CAN, MOVE_J, self.s.speed_percent, 0x00)
        logger.info("Piper on '%s' enabled", port)

    def read(self) -> np.ndarray:
        """[6 joints (rad), gripper jaw travel (m)]."""
        js = self.sdk.GetArmJointMsgs().joint_state
        q = [sdk_to_rad(getattr(js, f"joint_{i}")) for i in range(1, 7)]
        q[5] -= self.s.joint6_offset
        g = sdk_to_travel(self.sdk.GetArmGripperMsgs().gripper_state.grippers_angle)
        return np.array([*q, g])

    def command(self, goal7: np.ndarray, present7: np.ndarray | None = None) -> np.ndarray:
        """Clip to the limits, clamp the step, send; returns what was sent."""
        from lerobot_cyclemanip.robots.piper_common import clamp_relative

        goal = np.clip(np.asarray(goal7, dtype=float), self.low, self.high)
        if self.s.max_relative_target is not None:
            present = self.read() if present7 is None else present7
            cap = self.s.max_relative_target
            if isinstance(cap, dict):
                cap = {k.removeprefix(self.prefix): v for k, v in cap.items()}
            goal = clamp_relative(goal, present, cap, [n.removeprefix(self.prefix) for n in self.names])
        j = goal[:6].copy()
        j[5] += self.s.joint6_offset
        self.sdk.MotionCtrl_2(CTRL_MODE_CAN, MOVE_J, self.s.speed_percent, 0x00)
        self.sdk.JointCtrl(*[rad_to_sdk(v) for v in j])
        self.sdk.GripperCtrl(travel_to_sdk(goal[6]), self.s.gripper_effort, GRIPPER_ENABLE, 0)
        return goal

    def park_and_disable(self) -> None:
        """Move to the rest pose (if set), then disable the motors; safe to call twice."""
        sdk = self.sdk
        if sdk is None:
            return
        try:
            if self.s.disable_on_disconnect:
                if self.s.rest_position is not None:
                    rest = np.r_[self.s.rest_position, self.read()[6]]
                    deadline = time.monotonic() + self.s.rest_timeout_s
                    while time.monotonic() < deadline:
                        self.command(rest)
                        if np.abs(self.read()[:6] - rest[:6]).max() < np.deg2rad(1.0):
                            break
                        time.sleep(0.02)
                    else:
                        logger.warning("Piper on '%s' did not reach its rest pose in %.0f s; disabling anyway",
                                       self.s.can_port, self.s.rest_timeout_s)
                sdk.DisableArm(7)
                deadline = time.monotonic() + self.s.enable_timeout_s
                while any(sdk.GetArmEnableStatus()) and time.monotonic() < deadline:
                    sdk.DisableArm(7)
                    time.sleep(0.02)
        finally:
            self.sdk = None
            sdk.DisconnectPort()
            atexit.unregister(self._atexit)
            logger.info("Piper on '%s' disabled and disconnected", self.s.can_port)

    def _atexit(self) -> None:
        """Ctrl-C or an exception outside lerobot's own `finally`: still park and disable."""
        if self.sdk is not None:
            logger.warning("Piper on '%s' still enabled at exit: parking and disabling it", self.s.can_port)
            self.park_and_disable()
