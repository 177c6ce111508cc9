"""Roller rolling's evaluator on deliberately wrong or tricky behaviour, in the real simulator.

Each case edits the expert's own joint-space plan (same waypoints, same physics), so the right count is
known by construction.
"""

import numpy as np
import pytest
from conftest import episode_setup, play

from gym_cyclemanip.expert import Segment
from gym_cyclemanip.piper import GRIPPER_MAX
from gym_cyclemanip.workcell import home_joint_vector

TASK = "roller_rolling"
SEEDS = (0, 1, 2)
N = 3
CLOSED = 0.0


def setup(seed):
    return episode_setup(TASK, seed, N)


def grasped(t, wps):
    """The expert's segments up to and including closing both grippers on the handles."""
    return t.pick_segments_both(wps)


def put_back(t, wps):
    return t.put_back_segments_both(wps, "grasp", 4)


def between(wps, fraction):
    """Both arms' joint targets `fraction` of the way from the near end of the roll to the far end."""
    return {side: {"q": w["grasp"] + fraction * (w["far"] - w["grasp"])} for side, w in wps.items()}


def rolls(t, wps, n, fraction=1.0, steps=10):
    far = between(wps, fraction)
    segs = []
    for k in range(n):
        segs += [Segment(t.both_target(far, "q", CLOSED), steps, f"roll {k + 1}"),
                 Segment(t.both_target(wps, "grasp", CLOSED), steps, f"roll {k + 1}")]
    return segs


def lifted_wps(t, wps, dz):
    """Waypoints `dz` above the near and far ends of the roll (both arms), solved with the same IK."""
    out = {}
    for side, w in wps.items():
        out[side] = {}
        for key in ("grasp", "far"):
            tcp, rot = t.wc.tcp_pose_at(side, w[key])
            res = t.wc.ik(side, tcp + [0, 0, dz], rot, w[key])
            assert res.ok
            out[side][key] = res.q
    return out


@pytest.mark.parametrize("seed", SEEDS)
def test_one_extra_roll_is_counted_and_fails(seed):
    env, t, wps = setup(seed)
    report = play(env, t.expert_segments(wps, N + 1))
    assert report.counted_cycles == N + 1
    assert report.end_condition_met and not report.success
    assert report.failure == f"counted {N + 1} cycles, commanded {N}"


@pytest.mark.parametrize("seed", SEEDS)
def test_the_expert_succeeds_on_the_same_seeds(seed):
    env, t, wps = setup(seed)
    report = play(env, t.expert_segments(wps, N))
    assert report.counted_cycles == N and report.success


@pytest.mark.parametrize("seed", SEEDS)
def test_stopping_mid_roll(seed):
    """Two full rolls, then the third stops halfway out and the arms freeze there, still holding."""
    env, t, wps = setup(seed)
    segs = grasped(t, wps) + rolls(t, wps, 2)
    segs.append(Segment(t.both_target(between(wps, 0.5), "q", CLOSED), 6, "halfway"))
    report = play(env, segs, extra_hold=60)
    assert report.counted_cycles == 2
    assert not report.end_condition_met and not report.success


@pytest.mark.parametrize("seed", SEEDS)
def test_too_small_rolls_count_zero(seed):
    """N rolls of 1 cm (the counter needs 2 cm; the expert rolls 8 cm) count nothing."""
    env, t, wps = setup(seed)
    report = play(env, grasped(t, wps) + rolls(t, wps, N, fraction=0.12, steps=6) + put_back(t, wps))
    assert report.counted_cycles == 0
    assert report.end_condition_met and not report.success
    assert report.failure == f"counted 0 cycles, commanded {N}"


@pytest.mark.parametrize("seed", SEEDS)
def test_half_length_rolls_still_count(seed):
    env, t, wps = setup(seed)
    report = play(env, grasped(t, wps) + rolls(t, wps, N, fraction=0.5) + put_back(t, wps))
    assert report.counted_cycles == N and report.success


@pytest.mark.parametrize("seed", SEEDS)
def test_tremor_while_holding_counts_zero(seed):
    env, t, wps = setup(seed)
    rng = np.random.default_rng(seed)
    tremor = []
    for _ in range(80):
        shaky = {s: {"q": w["grasp"] + rng.normal(0, 0.003, 6)} for s, w in wps.items()}
        tremor.append(Segment(t.both_target(shaky, "q", CLOSED), 1, "tremor"))
    report = play(env, grasped(t, wps) + tremor + put_back(t, wps))
    assert report.counted_cycles == 0
    assert report.end_condition_met and not report.success


@pytest.mark.parametrize("seed", SEEDS)
def test_rolling_in_the_air_is_not_rolling(seed):
    """The same strokes with the pin lifted 5 cm off the table count nothing."""
    env, t, wps = setup(seed)
    air = lifted_wps(t, wps, 0.05)
    segs = grasped(t, wps) + [Segment(t.both_target(air, "grasp", CLOSED), 10, "lift")]
    for k in range(N):
        segs += [Segment(t.both_target(air, "far", CLOSED), 10, f"air {k}"),
                 Segment(t.both_target(air, "grasp", CLOSED), 10, f"air {k}")]
    segs += [Segment(t.both_target(wps, "grasp", CLOSED), 10, "lower")] + put_back(t, wps)
    report = play(env, segs)
    assert report.counted_cycles == 0
    assert report.end_condition_met and not report.success


@pytest.mark.parametrize("seed", SEEDS)
def test_dropping_the_pin_fails_as_dropped(seed):
    env, t, wps = setup(seed)
    air = lifted_wps(t, wps, 0.10)
    segs = grasped(t, wps) + rolls(t, wps, 1) + [Segment(t.both_target(air, "grasp", CLOSED), 12, "lift"),
                                                  Segment(t.both_target(air, "grasp", GRIPPER_MAX), 6, "drop"),
                                                  Segment(home_joint_vector(), 25, "return"),
                                                  Segment(home_joint_vector(), 20, "rest")]
    report = play(env, segs, extra_hold=40)
    assert report.details["dropped"]
    assert not report.success and report.failure == "object dropped while held"
    assert report.counted_cycles <= 1  # the fall invents no roll


@pytest.mark.parametrize("withdrawn", ["left", "right"])
def test_one_gripper_left_by_the_pin_is_not_the_end(withdrawn):
    """N good rolls and a release, but only one arm goes home: the other hovers open at the handle."""
    env, t, wps = setup(0)
    stays = "right" if withdrawn == "left" else "left"
    segs = t.expert_segments(wps, N)
    segs = segs[:next(i for i, s in enumerate(segs) if s.label == "withdraw")]
    open_at_handle = (wps[stays]["grasp"], GRIPPER_MAX)
    home = (home_joint_vector()[:6], GRIPPER_MAX)
    target = t.arms_target(*((home, open_at_handle) if withdrawn == "left" else (open_at_handle, home)))
    report = play(env, segs + [Segment(target, 30, "one arm home")], extra_hold=40)
    assert report.counted_cycles == N
    assert not report.end_condition_met and not report.success
    assert report.failure == f"end condition not met: the {stays} gripper has not withdrawn from the objects"


@pytest.mark.parametrize("seed", SEEDS)
def test_rolling_with_one_hand_is_not_the_task(seed):
    """The right gripper lets go and the left arm alone pushes the pin back and forth N times: 0."""
    env, t, wps = setup(seed)
    segs = grasped(t, wps) + [Segment(t.both_target(wps, "grasp", CLOSED, "grasp", GRIPPER_MAX), 8, "let go")]
    for k in range(N):
        segs += [Segment(t.both_target(wps, "far", CLOSED, "grasp", GRIPPER_MAX), 10, f"push {k}"),
                 Segment(t.both_target(wps, "grasp", CLOSED, "grasp", GRIPPER_MAX), 10, f"pull {k}")]
    report = play(env, segs + put_back(t, wps))
    assert report.counted_cycles == 0 and not report.success
