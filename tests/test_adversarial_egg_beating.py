"""EggBeating's evaluator on wrong or tricky stirring, in the real simulator, with known answers.

Each case edits the expert's own plan (same waypoints on the stirring circle, same physics), so the
number of full revolutions around the bowl's axis is known by construction.
"""

import numpy as np
import pytest
from conftest import episode_setup, play, segments_before, segments_from

from gym_cyclemanip.expert import Segment
from gym_cyclemanip.piper import GRIPPER_MAX
from gym_cyclemanip.tasks.egg_beating import STIR_POINTS, STIR_STEP
from gym_cyclemanip.workcell import home_joint_vector

SEEDS = (0, 1, 2)
N = 3


def setup(seed):
    return episode_setup("egg_beating", seed, N)


def before_circles(segs):
    return segments_before(segs, "circle")


def from_raise(segs):
    return segments_from(segs, "raise")


def q(t, wps, key, bowl_grip=0.0, bowl_key="grasp"):
    return t._target(wps, key, 0.0, bowl_key, bowl_grip)


def stir(t, wps, indices, bowl_grip=0.0, steps=STIR_STEP, offset=None):
    """Visit the circle waypoints c<i> for i in `indices` (mod STIR_POINTS), one hop each;
    `offset` (6 joint values) shifts every target (e.g. to stir above the bowl)."""
    out = []
    for i in indices:
        target = q(t, wps, f"c{i % STIR_POINTS}", bowl_grip)
        if offset is not None:
            side = 0 if t.side == "left" else 7
            target[side:side + 6] += offset
        out.append(Segment(target, steps, "stir"))
    return out


def circles(k):
    return list(range(1, k * STIR_POINTS + 1))


@pytest.mark.parametrize("seed", SEEDS)
def test_one_extra_circle_is_counted_and_fails(seed):
    env, t, wps = setup(seed)
    report = play(env, t.expert_segments(wps, N + 1))
    assert report.counted_cycles == N + 1 and report.end_condition_met and not report.success
    assert report.failure == f"counted {N + 1} cycles, commanded {N}"


@pytest.mark.parametrize("seed", SEEDS)
def test_circles_the_other_way_count_the_same(seed):
    env, t, wps = setup(seed)
    segs = t.expert_segments(wps, N)
    report = play(env, before_circles(segs) + stir(t, wps, [-i for i in circles(N)]) + from_raise(segs))
    assert report.counted_cycles == N and report.success


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("fraction, counted", [(0.5, 2), (0.75, 2)])
def test_stopping_mid_circle(seed, fraction, counted):
    """Two full circles, then half or three quarters of one: only the two full ones count."""
    env, t, wps = setup(seed)
    segs = t.expert_segments(wps, N)
    partial = circles(2) + list(range(2 * STIR_POINTS + 1, 2 * STIR_POINTS + 1 + int(fraction * STIR_POINTS)))
    # Lift the head straight out where it stopped (the expert's own "raise" would finish the circle).
    lift = wps[t.side]["above"] - wps[t.side]["c0"]
    out = stir(t, wps, partial[-1:], steps=10, offset=lift)
    report = play(env, before_circles(segs) + stir(t, wps, partial) + out + from_raise(segs))
    assert report.counted_cycles == counted and report.end_condition_met and not report.success


@pytest.mark.parametrize("seed", SEEDS)
def test_stirring_back_and_forth_counts_nothing(seed):
    """Half a circle forward and back, four times: 720 degrees of travel, no net revolution."""
    env, t, wps = setup(seed)
    segs = t.expert_segments(wps, N)
    half = STIR_POINTS // 2
    sway = (list(range(1, half + 1)) + list(range(half - 1, -1, -1))) * 4
    report = play(env, before_circles(segs) + stir(t, wps, sway) + from_raise(segs))
    assert report.counted_cycles == 0 and report.end_condition_met and not report.success


@pytest.mark.parametrize("seed", SEEDS)
def test_tremor_in_the_bowl_counts_nothing(seed):
    env, t, wps = setup(seed)
    segs = t.expert_segments(wps, N)
    rng = np.random.default_rng(seed)
    side = 0 if t.side == "left" else 7
    tremor = []
    for _ in range(80):
        target = q(t, wps, "c0")
        target[side:side + 6] += rng.normal(0, 0.003, 6)
        tremor.append(Segment(target, 1, "tremor"))
    report = play(env, before_circles(segs) + tremor + from_raise(segs))
    assert report.counted_cycles == 0 and report.end_condition_met and not report.success
    assert report.failure == f"counted 0 cycles, commanded {N}"


@pytest.mark.parametrize("seed", SEEDS)
def test_circling_above_the_bowl_counts_nothing(seed):
    """The same circles with the head lifted over the rim are not beating."""
    env, t, wps = setup(seed)
    segs = t.expert_segments(wps, N)
    lift = wps[t.side]["above"] - wps[t.side]["c0"]  # joint offset that raises the head over the rim
    up = [Segment(q(t, wps, "above"), 10, "up")]
    report = play(env, before_circles(segs) + up + stir(t, wps, circles(N), offset=lift) + from_raise(segs))
    assert report.counted_cycles == 0 and not report.success


@pytest.mark.parametrize("seed", SEEDS)
def test_circling_without_holding_the_bowl_counts_nothing(seed):
    """The bowl arm lets go before the circles and grips again after them: unheld circles do not count."""
    env, t, wps = setup(seed)
    segs = t.expert_segments(wps, N)
    let_go = [Segment(q(t, wps, "c0", bowl_grip=GRIPPER_MAX), 8, "let go")]
    regrip = [Segment(q(t, wps, "c0"), 8, "regrip")]
    body = let_go + stir(t, wps, circles(N), bowl_grip=GRIPPER_MAX) + regrip
    report = play(env, before_circles(segs) + body + from_raise(segs))
    assert report.counted_cycles == 0 and not report.success


@pytest.mark.parametrize("seed", SEEDS)
def test_dropping_the_whisk_fails_as_dropped(seed):
    env, t, wps = setup(seed)
    segs = t.expert_segments(wps, N)
    lifted = next(k for k, s in enumerate(segs) if s.label == "lift") + 1
    # Raise the whisk ~8 cm higher (twice the dip's joint offset), then open its gripper.
    side = 0 if t.side == "left" else 7
    high = t._target(wps, "lift", 0.0, "grasp", 0.0)
    high[side:side + 6] += 2 * (wps[t.side]["above"] - wps[t.side]["c0"])
    whisk_open = high.copy()
    whisk_open[side + 6] = GRIPPER_MAX
    drop = [Segment(high, 12, "raise high"), Segment(whisk_open, 6, "drop"),
            Segment(home_joint_vector(), 25, "return"),
            Segment(home_joint_vector(), 20, "rest")]
    report = play(env, segs[:lifted] + drop)
    assert report.details["dropped"] and not report.success
    assert report.failure == "object dropped while held" and report.counted_cycles == 0

