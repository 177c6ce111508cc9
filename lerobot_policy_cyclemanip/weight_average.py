"""An exponential moving average of a policy's weights that acts in eval mode, for policies whose forward
cannot run on a copy of their model.

The `cyclemanip` policy keeps its average as a deep copy of its model (`ema_model`). `act_cyclemanip` cannot:
its history token enters LeRobot's ACT through hooks bound to the policy, which a copy of ACT would not
carry. So the average lives here as buffers (saved in the checkpoint, restored by --resume) and is swapped
into the live parameters when the policy goes to eval mode (lerobot-eval, rollouts) and back for training.
A buffer records which values the live parameters hold, so a checkpoint saved in either mode loads right.
"""

from __future__ import annotations

import torch
from torch import nn


def warmed_decay(decay: float, updates: int) -> float:
    """The decay of update number `updates`: (1 + n) / (10 + n) until it reaches `decay`, so that the average is
    not dominated by the random initial weights."""
    return min(decay, (1 + updates) / (10 + updates))


class WeightAverage(nn.Module):
    """The moving average of `owner`'s trainable parameters (taken when this is built: build it last)."""

    def __init__(self, owner: nn.Module, decay: float):
        super().__init__()
        if not 0.0 < decay < 1.0:
            raise ValueError(f"ema_decay must be in (0, 1) or None, got {decay}")
        self.decay = decay
        # a plain list, not a submodule: the owner holds this module, not the other way round
        self._live = [(name, p) for name, p in owner.named_parameters() if p.requires_grad]
        for name, p in self._live:
            self.register_buffer(self._key(name), p.detach().clone())
        self.register_buffer("updates", torch.zeros((), dtype=torch.long))
        self.register_buffer("swapped_in", torch.zeros((), dtype=torch.bool))  # live parameters hold the average

    @staticmethod
    def _key(name: str) -> str:
        return "avg__" + name.replace(".", "__")

    def _pairs(self):
        return [(p, getattr(self, self._key(name))) for name, p in self._live]

    @torch.no_grad()
    def update(self) -> None:
        """Move the average towards the live (trained) parameters; call once per optimizer step."""
        if bool(self.swapped_in):
            raise RuntimeError("the weight average was updated while the policy acts with it (eval mode)")
        rate = 1.0 - warmed_decay(self.decay, int(self.updates))
        for p, avg in self._pairs():
            avg.lerp_(p.detach(), rate)
        self.updates += 1

    @torch.no_grad()
    def use_average(self, on: bool) -> None:
        """Make the live parameters hold the average (on) or the trained weights (off)."""
        if bool(self.swapped_in) == on:
            return
        for p, avg in self._pairs():
            held = p.detach().clone()
            p.copy_(avg)
            avg.copy_(held)
        self.swapped_in.fill_(on)
