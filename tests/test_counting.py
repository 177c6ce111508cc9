"""The counters on their own, fed signals whose answers are known by construction."""

import numpy as np
import pytest

from gym_cyclemanip.counting import (
    ContactOnsetCounter,
    PeakCounter,
    principal_projection,
    summarize,
)
from gym_cyclemanip.tasks.bottle_shaking import HeldTiltShakes, shake_peaks


def feed(counter, pattern, heights=None, allowed=True):
    for i, touching in enumerate(pattern):
        counter.update(bool(touching), i, height=0.0 if heights is None else heights[i], allowed=allowed)
    return counter.count


def strikes(n, on=20, off=40):
    return ([0] * off + [1] * on) * n + [0] * off


def test_contact_counter_counts_each_strike_once():
    assert feed(ContactOnsetCounter(), strikes(5)) == 5


def test_contact_counter_ignores_single_substep_flicker():
    flicker = [0, 1, 0, 0, 1, 0, 0, 0] * 10  # never 2 substeps in a row
    assert feed(ContactOnsetCounter(on_steps=2), flicker) == 0


def test_contact_counter_hysteresis_merges_chatter_within_one_strike():
    chatter = [0] * 30 + ([1] * 5 + [0] * 5) * 6 + [0] * 30  # gaps of 5 substeps < off_steps=15
    assert feed(ContactOnsetCounter(off_steps=15), chatter) == 1


def test_contact_counter_rearm_height_needs_a_real_lift():
    pattern = ([0] * 20 + [1] * 10) * 4
    low = [0.0] * len(pattern)  # the tool never rises: resting and trembling on the target
    assert feed(ContactOnsetCounter(rearm_height=0.01), pattern, heights=low) == 1
    lifted = [0.05 if p == 0 else 0.0 for p in pattern]
    assert feed(ContactOnsetCounter(rearm_height=0.01), pattern, heights=lifted) == 4


def test_contact_counter_not_allowed_contacts_do_not_count():
    assert feed(ContactOnsetCounter(), strikes(3), allowed=False) == 0


def test_peak_counter_prominence_rejects_tremor():
    t = np.arange(400)
    big = np.sin(2 * np.pi * t / 40)  # 10 periods
    tremor = 0.02 * np.sin(2 * np.pi * t / 7)
    c = PeakCounter(prominence=0.5)
    assert c.peaks(big + tremor).size == 10
    assert c.peaks(tremor).size == 0
    assert c.peaks(np.zeros(50)).size == 0


def test_principal_projection_finds_the_oscillation_direction():
    t = np.linspace(0, 6 * np.pi, 300)
    direction = np.array([np.cos(0.7), np.sin(0.7)])
    xy = np.outer(np.sin(t), direction) + 0.3
    s = principal_projection(xy)
    assert np.corrcoef(np.abs(s), np.abs(np.sin(t)))[0, 1] > 0.99


@pytest.mark.parametrize("one_sided", [True, False])
def test_shake_peaks_either_polarity(one_sided):
    t = np.arange(8 * 16 + 20)
    swing = np.clip(np.sin(2 * np.pi * (t - 10) / 16), 0 if one_sided else -1, 1)
    swing[:10] = 0
    swing[-10:] = 0
    axis_xy = np.stack([0.0 * swing, 0.47 * swing], axis=1)
    assert len(shake_peaks(axis_xy)) == 8
    assert len(shake_peaks(-axis_xy)) == 8


@pytest.mark.parametrize("seed", range(4))
def test_online_shake_counter_matches_the_batch_count_after_every_sample(seed):
    """The env's online counter (running-sum principal direction) gives the same count as shake_peaks over
    the whole series at every step, on shakes along a random direction with tremor, a one- or two-sided
    swing, and a drift; it also grows past its initial buffer."""
    rng = np.random.default_rng(seed)
    t = np.arange(400)
    swing = np.clip(np.sin(2 * np.pi * t / rng.uniform(12, 20)), -rng.uniform(0, 1), 1) * rng.uniform(0.2, 0.4)
    direction = np.array([np.cos(a := rng.uniform(0, np.pi)), np.sin(a)])
    axis_xy = np.outer(swing, direction) + np.outer(t / 4000, direction[::-1]) + rng.normal(0, 0.005, (400, 2))
    online = HeldTiltShakes()
    for k, xy in enumerate(axis_xy):
        online.add(np.array([*xy, 0.9]), step=10 + k)
        assert len(online.peaks) == len(shake_peaks(axis_xy[: k + 1])), k
    assert len(online.cycle_steps) > 15 and all(s >= 10 for s in online.cycle_steps)


def test_summarize_matches_the_paper_metrics():
    rows = [{"success": True, "counted_cycles": 3, "target_cycles": 3},
            {"success": False, "counted_cycles": 5, "target_cycles": 3},
            {"success": False, "counted_cycles": 2, "target_cycles": 3},
            {"success": True, "counted_cycles": 1, "target_cycles": 1}]
    s = summarize(rows)
    assert s["success_rate"] == 50.0
    assert s["cycle_deviation"] == pytest.approx(0.75)
    assert s["episodes"] == 4
    with pytest.raises(ValueError):
        summarize([])


def test_contact_counter_idle_equals_feeding_no_contact():
    pattern = strikes(3, on=20, off=30)
    heights = [0.05 if p == 0 else 0.0 for p in pattern]
    fed, skipped = ContactOnsetCounter(rearm_height=0.01), ContactOnsetCounter(rearm_height=0.01)
    feed(fed, pattern, heights)
    for i, (p, h) in enumerate(zip(pattern, heights)):
        if p:
            skipped.update(True, i, height=h)
        else:
            skipped.idle(1, height=h)
    assert fed.count == skipped.count == 3
    assert (fed.in_contact, fed.armed) == (skipped.in_contact, skipped.armed)


def test_segment_expert_holds_its_last_target_and_count():
    from gym_cyclemanip.expert import Segment, SegmentExpert

    ex = SegmentExpert(np.zeros(14), [Segment(np.ones(14), 3, "a", ends_cycle=True), Segment(np.ones(14) * 2, 2)])
    out = [ex.act() for _ in range(8)]
    assert len(ex) == 5 and ex.finished and ex.cycles_done == 1
    np.testing.assert_allclose(out[2], 1.0)  # smoothstep reaches each target exactly
    np.testing.assert_allclose(out[-1], 2.0)  # after the plan: hold the last target


def test_segment_expert_resolves_a_function_target_when_its_segment_starts():
    from gym_cyclemanip.expert import Segment, SegmentExpert

    world = {"goal": 1.0, "calls": 0}

    def aim():  # a closed-loop target: reads the world when its segment starts
        world["calls"] += 1
        return np.full(14, world["goal"])

    ex = SegmentExpert(np.zeros(14), [Segment(np.ones(14), 2, "a"), Segment(aim, 2, "b")])
    ex.act()
    world["goal"] = 3.0  # changes after planning, before segment "b" starts
    out = [ex.act() for _ in range(4)]
    assert world["calls"] == 1 and ex.phase == "b"
    np.testing.assert_allclose(out[0], 1.0)
    np.testing.assert_allclose(out[-1], 3.0)  # the goal as it was when "b" started, held after the end
