"""`--scheduler.type=cosine_horizon` (lerobot_policy_cyclemanip/lr_schedule.py): the rates it gives a real torch
optimizer, its equality with LeRobot's `diffuser` cosine when the horizon is the run's length, and its errors.
lerobot-train runs it in tests/test_bench.py (every smoke-preset method trains with it)."""

import math

import pytest
import torch
from lerobot.optim.schedulers import DiffuserSchedulerConfig

from lerobot_policy_cyclemanip import CycleManipConfig
from lerobot_policy_cyclemanip.lr_schedule import CosineHorizonSchedulerConfig


def rates(scheduler_cfg, steps, lr=1e-3):
    optimizer = torch.optim.SGD([torch.nn.Parameter(torch.zeros(1))], lr=lr)
    scheduler = scheduler_cfg.build(optimizer, steps)
    out = []
    for _ in range(steps):
        out.append(optimizer.param_groups[0]["lr"])
        optimizer.step()
        scheduler.step()
    return out, optimizer.param_groups[0]["lr"]


def test_a_run_cut_at_half_its_horizon_ends_at_half_the_peak_rate():
    during, last = rates(CosineHorizonSchedulerConfig(num_warmup_steps=100, horizon_steps=2100), 1100)
    assert during[0] == 0.0 and during[50] == pytest.approx(0.5e-3) and during[100] == pytest.approx(1e-3)
    assert last == pytest.approx(0.5e-3)  # (1100 - 100) / (2100 - 100) of a half cosine
    assert all(a >= b for a, b in zip(during[100:], during[101:]))


def test_with_the_run_as_horizon_it_is_lerobots_diffuser_cosine():
    ours, _ = rates(CosineHorizonSchedulerConfig(num_warmup_steps=50, horizon_steps=0), 400)
    lerobots, _ = rates(DiffuserSchedulerConfig(name="cosine", num_warmup_steps=50), 400)
    assert ours == pytest.approx(lerobots, abs=1e-12)
    # and the first S steps of a horizon-H run are the first S steps of an H-step run
    cut, _ = rates(CosineHorizonSchedulerConfig(num_warmup_steps=50, horizon_steps=400), 200)
    assert cut == pytest.approx(lerobots[:200], abs=1e-12)


def test_past_its_horizon_the_rate_stays_zero():
    during, last = rates(CosineHorizonSchedulerConfig(num_warmup_steps=0, horizon_steps=10), 20)
    assert during[10:] == [0.0] * 10 and last == 0.0
    assert during[5] == pytest.approx(1e-3 * 0.5 * (1 + math.cos(math.pi / 2)))


def test_the_cyclemanip_policy_trains_with_it_when_given_a_horizon():
    cfg = CycleManipConfig(scheduler_warmup_steps=500, scheduler_horizon_steps=28_000)
    assert cfg.get_scheduler_preset() == CosineHorizonSchedulerConfig(num_warmup_steps=500, horizon_steps=28_000)
    assert isinstance(CycleManipConfig().get_scheduler_preset(), DiffuserSchedulerConfig)


def test_a_horizon_inside_the_warm_up_is_refused_with_what_to_change():
    with pytest.raises(ValueError, match="scheduler_horizon_steps .* must exceed scheduler_warmup_steps"):
        CycleManipConfig(scheduler_warmup_steps=500, scheduler_horizon_steps=400)
    with pytest.raises(ValueError, match="num_warmup_steps < horizon_steps"):
        rates(CosineHorizonSchedulerConfig(num_warmup_steps=500, horizon_steps=400), 10)
