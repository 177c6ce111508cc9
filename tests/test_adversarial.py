"""The evaluator on deliberately wrong or tricky behaviour, in the real simulator, with known answers.

Each case edits the expert's own joint-space plan (same waypoints, same physics) so that the right
count is known by construction.
"""

import numpy as np
import pytest
from conftest import episode_setup, play, segments_before, segments_from

from gym_cyclemanip.expert import Segment
from gym_cyclemanip.piper import GRIPPER_MAX
from gym_cyclemanip.tasks.block_hammering import STRIKE_LIFT, STRIKE_PRESS
from gym_cyclemanip.workcell import home_joint_vector

SEEDS = (0, 1, 2)
N = 3


def setup(task, seed):
    return episode_setup(task, seed, N)


CYCLE = {"block_hammering": ("strike", "carry back", "up", "down"),
         "bottle_shaking": ("shake", "place", "lift", "swing")}


def cycles(task, t, wp, n, top_fraction=1.0):
    """n cycles, optionally reaching only `top_fraction` of the way to the cycle's far pose."""
    _, _, rest, far = CYCLE[task]
    far_q = wp[rest] + top_fraction * (wp[far] - wp[rest])
    half = 6 if task == "block_hammering" else 8
    segs = []
    for k in range(n):
        segs += [Segment(t.joint_target(far_q, 0.0), half, f"c{k}"),
                 Segment(t.joint_target(wp[rest], 0.0), half, f"c{k}", ends_cycle=True)]
    return segs


@pytest.mark.parametrize("task", sorted(CYCLE))
@pytest.mark.parametrize("seed", SEEDS)
def test_one_extra_cycle_is_counted_and_fails(task, seed):
    env, t, wp = setup(task, seed)
    report = play(env, t.expert_segments(wp, N + 1))
    assert report.counted_cycles == N + 1
    assert report.end_condition_met and not report.success
    assert report.failure == f"counted {N + 1} cycles, commanded {N}"


@pytest.mark.parametrize("task", sorted(CYCLE))
@pytest.mark.parametrize("seed", SEEDS)
def test_stopping_mid_cycle(task, seed):
    """Two full cycles, then the third stops halfway to its far pose and the arm freezes there."""
    env, t, wp = setup(task, seed)
    cyc, *_ = CYCLE[task]
    segs = segments_before(t.expert_segments(wp, N), cyc) + cycles(task, t, wp, 2)
    _, _, rest, far = CYCLE[task]
    segs.append(Segment(t.joint_target(wp[rest] + 0.5 * (wp[far] - wp[rest]), 0.0), 6, "halfway"))
    report = play(env, segs, extra_hold=60)
    # A half stroke does not reach the block; a swing frozen at its top never came back, so it is
    # not a completed peak either: only the two full cycles count.
    assert report.counted_cycles == 2
    assert not report.end_condition_met and not report.success


@pytest.mark.parametrize("task", sorted(CYCLE))
@pytest.mark.parametrize("seed", SEEDS)
def test_tremor_without_a_real_cycle_counts_zero(task, seed):
    env, t, wp = setup(task, seed)
    cyc, after, rest, far = CYCLE[task]
    segs = t.expert_segments(wp, N)
    rng = np.random.default_rng(seed)
    if task == "block_hammering":
        # Hover 2.5 cm above the block and tremble (a few mm at the head) for 4 s.
        centre = wp["down"] + ((STRIKE_PRESS + 0.025) / (STRIKE_PRESS + STRIKE_LIFT)) * (wp["up"] - wp["down"])
    else:
        centre = wp[rest]  # held up, upright, with +-1 degree wrist tremor
    tremor = [Segment(t.joint_target(centre, 0.0), 10, "settle")]  # glide there first
    tremor += [Segment(t.joint_target(centre + rng.normal(0, 0.003, 6), 0.0), 1, "tremor") for _ in range(80)]
    report = play(env, segments_before(segs, cyc) + tremor + segments_from(segs, after))
    assert report.counted_cycles == 0
    assert report.end_condition_met and not report.success
    assert report.failure == f"counted 0 cycles, commanded {N}"


@pytest.mark.parametrize("task", sorted(CYCLE))
@pytest.mark.parametrize("seed", SEEDS)
def test_half_amplitude_cycles_still_count(task, seed):
    """Strokes lifted only half as high still hit the block; shakes tipped half as far still swing."""
    env, t, wp = setup(task, seed)
    cyc, after, *_ = CYCLE[task]
    segs = t.expert_segments(wp, N)
    if task == "block_hammering":  # half the lift: the "far" pose is the strike, so lift = rest side
        half_up = wp["down"] + 0.5 * (wp["up"] - wp["down"])
        body = []
        for k in range(N):
            body += [Segment(t.joint_target(wp["down"], 0.0), 6, f"c{k}"),
                     Segment(t.joint_target(half_up, 0.0), 6, f"c{k}")]
        body.append(Segment(t.joint_target(wp["up"], 0.0), 6, "up"))
    else:
        body = cycles(task, t, wp, N, top_fraction=0.5)
    report = play(env, segments_before(segs, cyc) + body + segments_from(segs, after))
    assert report.counted_cycles == N
    assert report.success


@pytest.mark.parametrize("task", sorted(CYCLE))
@pytest.mark.parametrize("seed", SEEDS)
def test_dropping_the_object_fails_as_dropped(task, seed):
    env, t, wp = setup(task, seed)
    cyc, after, rest, far = CYCLE[task]
    segs = segments_before(t.expert_segments(wp, N), cyc) + cycles(task, t, wp, 1)
    segs += [Segment(t.joint_target(wp[rest], GRIPPER_MAX), 6, "drop"),
             Segment(home_joint_vector(), 25, "return"), Segment(home_joint_vector(), 20, "rest")]
    report = play(env, segs, extra_hold=40)
    assert report.details["dropped"]
    assert not report.success and report.failure == "object dropped while held"
    assert report.counted_cycles <= 1  # no cycle is invented by the fall


# Arms that never move neither count nor end (chemical mixing and morse tapping check more in their modules).
@pytest.mark.parametrize("task", sorted(CYCLE) + ["carrot_cutting", "dual_knife_chopping", "egg_beating",
                                                  "roller_rolling"])
def test_standing_still_counts_nothing(task):
    env, t, wp = setup(task, 0)
    report = play(env, [Segment(home_joint_vector(), 200, "still")])
    assert report.counted_cycles == 0 and not report.end_condition_met and not report.success
