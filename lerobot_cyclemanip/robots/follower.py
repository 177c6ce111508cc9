"""`FollowerRobot`: LeRobot's `Robot` interface for a robot made of parts (robots/units.py) plus LeRobot
cameras, shared by piper_follower, bi_piper_follower, piper_revo2 and bi_piper_revo2.

Features are the parts' joint names (float) and one (H, W, 3) entry per camera, plus `<camera>_depth`
(H, W, 1) for a camera configured with `use_depth` (LeRobot's RealSense: uint16 millimetres), as LeRobot's
SO follower reports it; the action adds
`cycle.marks` when recording cycle-key presses. Nothing needs calibrating (the Piper's joint zeros live in
its firmware, the Revo2 reports normalised positions). A failure while connecting stops every part again,
so one arm is never left enabled when another failed.
"""

from __future__ import annotations

import logging

from lerobot.cameras.utils import make_cameras_from_configs
from lerobot.robots.robot import Robot
from lerobot.utils.errors import DeviceAlreadyConnectedError, DeviceNotConnectedError

from lerobot_cyclemanip.robots.piper_common import CYCLE_MARKS

logger = logging.getLogger(__name__)


def camera_features(cameras: dict) -> dict:
    # LeRobot's RobotConfig already refuses a camera config without width/height/fps.
    feats = {}
    for name, cfg in cameras.items():
        feats[name] = (cfg.height, cfg.width, 3)
        if getattr(cfg, "use_depth", False):
            feats[f"{name}_depth"] = (cfg.height, cfg.width, 1)
    return feats


def read_camera(name: str, cam) -> dict:
    """A camera's colour frame, and its depth frame as (H, W, 1) when it reports depth."""
    out = {name: cam.async_read()}
    if getattr(cam, "use_depth", False):
        depth = cam.read_latest_depth()
        out[f"{name}_depth"] = depth[..., None] if depth.ndim == 2 else depth
    return out


class FollowerRobot(Robot):
    """Subclasses set `config_class`, `name`, and build `self.units` ({label: part}) before calling
    `super().__init__`."""

    units: dict

    def __init__(self, config):
        super().__init__(config)
        self.config = config
        self.cameras = make_cameras_from_configs(config.cameras)

    def _joint_features(self) -> dict:
        return {n: float for unit in self.units.values() for n in unit.names}

    @property
    def observation_features(self) -> dict:
        return {**self._joint_features(), **camera_features(self.config.cameras)}

    @property
    def action_features(self) -> dict:
        return {**self._joint_features(), **({CYCLE_MARKS: float} if self.config.cycle_marks else {})}

    @property
    def is_connected(self) -> bool:
        return all(u.is_connected for u in self.units.values()) and all(
            c.is_connected for c in self.cameras.values())

    def connect(self, calibrate: bool = True) -> None:
        if any(u.is_connected for u in self.units.values()):
            raise DeviceAlreadyConnectedError(f"{self} is already connected")
        try:
            for unit in self.units.values():
                unit.connect()
            for cam in self.cameras.values():
                cam.connect()
        except Exception:
            try:
                self._stop_all()
            except Exception:  # the connect error is the one to report
                logger.exception(f"{self}: stopping the parts after a failed connect also failed")
            raise
        logger.info(f"{self} connected")

    @property
    def is_calibrated(self) -> bool:
        return True

    def calibrate(self) -> None:
        """Nothing to do: the Piper's joint zeros live in its firmware; the Revo2 reports normalised positions."""

    def configure(self) -> None:
        """Nothing to configure beyond what connect() sets (CAN control, joint mode, speed)."""

    def get_observation(self) -> dict:
        if not self.is_connected:
            raise DeviceNotConnectedError(f"{self} is not connected")
        obs = {}
        for unit in self.units.values():
            obs.update(unit.read())
        for name, cam in self.cameras.items():
            obs.update(read_camera(name, cam))
        return obs

    def send_action(self, action: dict) -> dict:
        if not self.is_connected:
            raise DeviceNotConnectedError(f"{self} is not connected")
        sent = {}
        for unit in self.units.values():
            try:
                sent.update(unit.command(action))
            except ValueError as err:
                raise ValueError(f"{self}: {err}") from err
        if CYCLE_MARKS in action:
            sent[CYCLE_MARKS] = float(action[CYCLE_MARKS])
        return sent

    def disconnect(self) -> None:
        if not any(u.is_connected for u in self.units.values()):
            raise DeviceNotConnectedError(f"{self} is not connected")
        self._stop_all()
        logger.info(f"{self} disconnected")

    def _stop_all(self) -> None:
        """Park and disable every part (each safe when not connected; one failing does not keep the others
        enabled), then release the cameras; the first error is raised at the end."""
        errors = []
        for unit in self.units.values():
            try:
                unit.disconnect()
            except Exception as err:
                errors.append(err)
        for cam in self.cameras.values():
            if cam.is_connected:
                cam.disconnect()
        if errors:
            raise errors[0]
