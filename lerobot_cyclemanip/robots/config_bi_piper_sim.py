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
    # The head camera is an RGB-D camera, as LeRobot's RealSense with use_depth: `head_depth` (H, W, 1) uint16
    # millimetres beside `head`, with the env camera's intrinsics and pose.
    depth: bool = False
    # Write the twin's exact camera calibration (intrinsics, pose in the workcell frame) to this file on connect,
    # the file a real rig's hand-eye calibration makes (for `cyclemanip annotate --calibration`).
    depth_calibration: str | None = None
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
        if self.depth and not self.image_size:
            raise ValueError("depth=true needs the head camera: set image_size > 0 (the depth frame's side)")
