"""`gello_sim`: a simulated person on a Gello leader arm, teleoperating a `bi_piper_sim` scene.

It watches the scene and moves as the task's scripted expert would (the expert's joint targets are what a
Gello held in the follower's pose would read), presses the cycle key when the expert completes a cycle,
and resets the scene between episodes. It knows when by listening to lerobot-record's announcements
(`log_say`: "Recording episode k", "Reset the environment"), the same cues a person hears; without them
(lerobot-teleoperate) it simply performs one episode after connecting.
"""

from __future__ import annotations

import logging

import numpy as np
from lerobot.teleoperators.teleoperator import Teleoperator
from lerobot.utils.errors import DeviceNotConnectedError

from lerobot_cyclemanip.robots.bi_piper_sim import find_scene
from lerobot_cyclemanip.robots.piper_common import (
    CYCLE_MARKS,
    joint_features,
    motor_names,
)
from lerobot_cyclemanip.teleoperators.config_gello_sim import GelloSimConfig

logger = logging.getLogger(__name__)


class _Announcements(logging.Handler):
    """Hears lerobot-record's spoken cues (log_say logs them at INFO on the root logger)."""

    def __init__(self, owner: GelloSim):
        super().__init__()
        self.owner = owner

    def emit(self, record: logging.LogRecord) -> None:
        msg = record.getMessage()
        if msg.startswith("Recording episode"):
            self.owner.start_episode()
        elif msg.startswith("Reset the environment"):
            self.owner.performing = False


class GelloSim(Teleoperator):
    config_class = GelloSimConfig
    name = "gello_sim"

    def __init__(self, config: GelloSimConfig):
        super().__init__(config)
        self.config = config
        self.names = motor_names("left_") + motor_names("right_")
        self._connected = False
        self._handler: _Announcements | None = None
        self.expert = None
        self.performing = True
        self.marks = 0  # cycle-key presses so far (cumulative over the session)
        self.cycles_seen = 0  # cycles the operator completed, marked or not
        self._expert_cycles = 0

    @property
    def action_features(self) -> dict:
        return {**joint_features("left_"), **joint_features("right_"), CYCLE_MARKS: float}

    @property
    def feedback_features(self) -> dict:
        return {}

    @property
    def is_connected(self) -> bool:
        return self._connected

    def connect(self, calibrate: bool = True) -> None:
        self._connected = True
        self._handler = _Announcements(self)
        root = logging.getLogger()
        root.addHandler(self._handler)
        if not root.isEnabledFor(logging.INFO):
            logger.warning("gello_sim: INFO logging is off, so lerobot-record's episode announcements "
                           "cannot be heard; the scene will not be reset between episodes")

    @property
    def is_calibrated(self) -> bool:
        return True

    def calibrate(self) -> None:
        """Nothing to calibrate."""

    def configure(self) -> None:
        """Nothing to configure."""

    def start_episode(self) -> None:
        """A new episode begins: reset the scene if it was used, then plan the demonstration."""
        scene = find_scene(self.config.scene)
        if scene.steps_in_episode or self.expert is not None:
            self.expert = scene.reset_scene(plan_expert=True)
        else:
            self.expert = scene.env.expert()
        self._expert_cycles = 0
        self.performing = True

    def get_action(self) -> dict:
        if not self._connected:
            raise DeviceNotConnectedError(f"{self} is not connected")
        scene = find_scene(self.config.scene)
        if self.expert is None and self.performing:
            self.start_episode()
        if self.performing:
            done = self.expert.cycles_done  # cycles completed before this frame's action
            while self._expert_cycles < done:
                self._expert_cycles += 1
                self.cycles_seen += 1
                k = self.config.forget_every
                if not (k and self.cycles_seen % k == 0):
                    self.marks += 1
            q = self.expert.act()
        else:
            q = scene.joint_vector()  # hands off the leader: it stays where the follower is
        action = {n: float(v) for n, v in zip(self.names, np.asarray(q, dtype=float))}
        action[CYCLE_MARKS] = float(self.marks)
        return action

    def send_feedback(self, feedback: dict) -> None:
        """A Gello has no actuated feedback."""

    def disconnect(self) -> None:
        if not self._connected:
            raise DeviceNotConnectedError(f"{self} is not connected")
        if self._handler is not None:
            logging.getLogger().removeHandler(self._handler)
            self._handler = None
        self._connected = False
