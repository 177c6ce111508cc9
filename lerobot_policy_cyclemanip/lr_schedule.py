"""`--scheduler.type=cosine_horizon`: a warm-up and cosine learning-rate schedule whose horizon may lie beyond
the run's last step.

LeRobot's cosine schedules end where training ends: `diffuser` (diffusion's preset) and
`cosine_annealing_with_warmup` reach zero at the last step, and `cosine_decay_with_warmup` shrinks its
`num_decay_steps` to the run's length when the run is shorter. The `cpu` bench preset trains 14,000 steps of a
28,000-step cosine, so that it stops at half the peak rate: on the same data and evaluation seeds, the
checkpoint at step 14,000 of a 28,000-step schedule did 89.6% / 87.5% (bottle shaking / block hammering),
a 14,000-step cosine annealed to zero 72.9% / 81.2% (docs/results_cpu_14k.md).

With `horizon_steps` equal to the run's length the schedule is exactly LeRobot's `diffuser` "cosine" (diffusers'
`get_cosine_schedule_with_warmup`), so a run cut at step S of a horizon-H schedule follows, step for step,
the rates of an H-step `diffuser` run.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from lerobot.optim.schedulers import LRSchedulerConfig
from torch.optim import Optimizer
from torch.optim.lr_scheduler import LambdaLR


def cosine_horizon_factor(step: int, warmup_steps: int, horizon_steps: int) -> float:
    """The multiplier of the peak rate at `step`: linear from 0 over the warm-up, then a half cosine that
    reaches 0 at `horizon_steps` (and stays there).

    Not diffusers' `get_cosine_schedule_with_warmup(optimizer, warmup, horizon)`: the same up to the horizon,
    but past it its cosine climbs back towards the peak, and a horizon shorter than the run must hold at 0."""
    if step < warmup_steps:
        return step / max(1, warmup_steps)
    progress = min(1.0, (step - warmup_steps) / max(1, horizon_steps - warmup_steps))
    return 0.5 * (1.0 + math.cos(math.pi * progress))


@LRSchedulerConfig.register_subclass("cosine_horizon")
@dataclass
class CosineHorizonSchedulerConfig(LRSchedulerConfig):
    num_warmup_steps: int = 500
    # Step at which the cosine reaches zero; 0 means the run's last step (LeRobot's `diffuser` cosine).
    horizon_steps: int = 0

    def build(self, optimizer: Optimizer, num_training_steps: int) -> LambdaLR:
        warmup = self.num_warmup_steps or 0
        horizon = self.horizon_steps or num_training_steps
        if warmup < 0 or horizon <= warmup:
            raise ValueError(f"cosine_horizon needs 0 <= num_warmup_steps < horizon_steps; got num_warmup_steps="
                             f"{warmup}, horizon_steps={horizon} (0 means the run's {num_training_steps} steps)")
        return LambdaLR(optimizer, lambda step: cosine_horizon_factor(step, warmup, horizon))
