"""Configuration of `bi_piper_sim`: two simulated Piper arms whose hardware is a gym_cyclemanip scene."""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.robots.config import RobotConfig


@RobotConfig.register_subclass("bi_piper_sim")
@dataclass(kw_only=True)
class BiPiperSimConfig(RobotConfig):
    # The gym_cyclemanip task whose scene plays the world (`cyclemanip tasks` lists them).
    task: str = "bottle_shaking"
    # Cycles the world's script (the simulated operator) performs per episode; lerobot-record's
    # --dataset.single_task should say the same number ("shake the bottle 3 times").
    target_cycles: int = 3
    # Episode k of a session uses a layout drawn from (seed, k), like `cyclemanip generate`.
    seed: int = 0
    # Side of the square head-camera image (the `head` camera); 0 records no camera.
    image_size: int = 96
    # Largest joint change per command (rad; gripper in m), like LeRobot's followers; None: no clamp.
    max_relative_target: float | dict[str, float] | None = None
    # Record the teleoperator's `cycle.marks` (cumulative cycle-key presses) in the action vector.
    cycle_marks: bool = True
    # Fault injection for tests: the simulated hardware "unplugs" after this many commands.
    fail_after_steps: int | None = None
    # LeRobot camera configs are accepted for symmetry with bi_piper_follower but not used: the head
    # camera is rendered by the simulator.
    cameras: dict = field(default_factory=dict)

    def __post_init__(self):
        super().__post_init__()
        if self.target_cycles < 1:
            raise ValueError(f"target_cycles must be >= 1, got {self.target_cycles}")
        if self.image_size < 0:
            raise ValueError(f"image_size must be >= 0 (0: no camera), got {self.image_size}")
