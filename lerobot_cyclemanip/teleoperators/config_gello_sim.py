"""Configuration of `gello_sim`: a simulated Gello operator driving a `bi_piper_sim` scene."""

from __future__ import annotations

from dataclasses import dataclass

from lerobot.teleoperators.config import TeleoperatorConfig


@TeleoperatorConfig.register_subclass("gello_sim")
@dataclass(kw_only=True)
class GelloSimConfig(TeleoperatorConfig):
    # The `--robot.id` of the bi_piper_sim to operate (None: the only one connected in this process).
    scene: str | None = None
    # A forgetful operator for tests of `cyclemanip annotate`: every k-th completed cycle is not marked
    # (0: every cycle is marked).
    forget_every: int = 0
