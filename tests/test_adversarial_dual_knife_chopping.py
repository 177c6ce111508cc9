"""Dual-knife chopping's evaluator on deliberately wrong or tricky behaviour, in the real simulator.

Each case edits the expert's own joint-space plan (same waypoints, same physics), so the right count is
known by construction.
"""

import numpy as np
import pytest
from conftest import episode_setup, play, segments_before, segments_from

from gym_cyclemanip.expert import Segment
from gym_cyclemanip.piper import GRIPPER_MAX

TASK = "dual_knife_chopping"
SEEDS = (0, 1, 2)
N = 4
CLOSED = 0.0


def setup(seed):
    return episode_setup(TASK, seed, N)


def before_chops(t, wps):
    segs = t.expert_segments(wps, N)
    return segments_before(segs, "chop")


def after_chops(t, wps):
    segs = t.expert_segments(wps, N)
    return segments_from(segs, "raise")


def pose(t, wps, left, right, grip_left=CLOSED, grip_right=CLOSED):
    """14-D target; `left`/`right` are a waypoint name or a joint vector of that arm."""
    ql = wps["left"][left] if isinstance(left, str) else left
    qr = wps["right"][right] if isinstance(right, str) else right
    return t.arms_target((ql, grip_left), (qr, grip_right))


def toward_board(wps, side, fraction):
    """The arm's joints `fraction` of the way from its "up" pose to its "down" (touching) pose."""
    w = wps[side]
    return w["up"] + fraction * (w["down"] - w["up"])


def strokes(t, wps, sides, fraction=1.0, steps=7):
    """One down-and-up stroke per entry of `sides` ("left", "right" or "both")."""
    segs = []
    for k, side in enumerate(sides):
        left = toward_board(wps, "left", fraction) if side in ("left", "both") else "up"
        right = toward_board(wps, "right", fraction) if side in ("right", "both") else "up"
        segs += [Segment(pose(t, wps, left, right), steps, f"stroke {k}"),
                 Segment(pose(t, wps, "up", "up"), steps, f"stroke {k}")]
    return segs


@pytest.mark.parametrize("seed", SEEDS)
def test_one_extra_stroke_is_counted_and_fails(seed):
    env, t, wps = setup(seed)
    report = play(env, t.expert_segments(wps, N + 1))
    assert report.counted_cycles == N + 1 == report.details["height_dips_left"] + report.details["height_dips_right"]
    assert report.end_condition_met and not report.success
    assert report.failure == f"counted {N + 1} cycles, commanded {N}"


@pytest.mark.parametrize("seed", SEEDS)
def test_per_knife_counts_add_up(seed):
    """Strokes left, left, right, left: 3 + 1 = N, a success (alternation is the expert's style, the
    count is the total)."""
    env, t, wps = setup(seed)
    report = play(env, before_chops(t, wps) + strokes(t, wps, ["left", "left", "right", "left"])
                  + after_chops(t, wps))
    assert (report.details["strokes_left"], report.details["strokes_right"]) == (3, 1)
    assert report.counted_cycles == N and report.success


@pytest.mark.parametrize("seed", SEEDS)
def test_both_knives_together_count_twice(seed):
    env, t, wps = setup(seed)
    report = play(env, before_chops(t, wps) + strokes(t, wps, ["both", "both"]) + after_chops(t, wps))
    assert (report.details["strokes_left"], report.details["strokes_right"]) == (2, 2)
    assert report.counted_cycles == 4 and report.success


@pytest.mark.parametrize("seed", SEEDS)
def test_stopping_mid_stroke(seed):
    """Two strokes, then the third knife stops halfway down and everything freezes there."""
    env, t, wps = setup(seed)
    segs = before_chops(t, wps) + strokes(t, wps, ["left", "right"])
    segs.append(Segment(pose(t, wps, toward_board(wps, "left", 0.5), "up"), 6, "halfway"))
    report = play(env, segs, extra_hold=60)
    assert report.counted_cycles == 2
    assert not report.end_condition_met and not report.success


@pytest.mark.parametrize("seed", SEEDS)
def test_strokes_that_stop_short_of_the_board_count_zero(seed):
    """N strokes that end ~2.5 cm above the board (60% of the way down) touch nothing."""
    env, t, wps = setup(seed)
    report = play(env, before_chops(t, wps) + strokes(t, wps, ["left", "right"] * 2, fraction=0.6)
                  + after_chops(t, wps))
    assert report.counted_cycles == 0
    assert (report.details["height_dips_left"], report.details["height_dips_right"]) == (2, 2)  # moved, no touch
    assert report.end_condition_met and not report.success
    assert report.failure == f"counted 0 cycles, commanded {N}"


@pytest.mark.parametrize("seed", SEEDS)
def test_trembling_on_the_board_counts_once(seed):
    """One knife comes down and trembles on the board for 4 s (a few mm): one stroke, not many."""
    env, t, wps = setup(seed)
    rng = np.random.default_rng(seed)
    segs = before_chops(t, wps) + [Segment(pose(t, wps, "down", "up"), 7, "down")]
    segs += [Segment(pose(t, wps, wps["left"]["down"] + rng.normal(0, 0.003, 6), "up"), 1, "tremor")
             for _ in range(80)]
    segs += [Segment(pose(t, wps, "up", "up"), 7, "up")] + after_chops(t, wps)
    report = play(env, segs)
    assert report.counted_cycles == 1 == report.details["height_dips_left"]
    assert report.end_condition_met and not report.success


@pytest.mark.parametrize("seed", SEEDS)
def test_tremor_above_the_board_counts_zero(seed):
    env, t, wps = setup(seed)
    rng = np.random.default_rng(seed)
    hover = {s: toward_board(wps, s, 0.6) for s in ("left", "right")}
    segs = before_chops(t, wps) + [Segment(pose(t, wps, hover["left"], hover["right"]), 10, "settle")]
    segs += [Segment(pose(t, wps, hover["left"] + rng.normal(0, 0.003, 6),
                          hover["right"] + rng.normal(0, 0.003, 6)), 1, "tremor") for _ in range(80)]
    report = play(env, segs + after_chops(t, wps))
    assert report.counted_cycles == 0
    assert report.end_condition_met and not report.success


@pytest.mark.parametrize("seed", SEEDS)
def test_dropping_a_knife_on_the_board_fails_as_dropped(seed):
    """One stroke each, then the right knife is let go above the board: it falls on the board, which is
    not a stroke (it is not held)."""
    env, t, wps = setup(seed)
    segs = before_chops(t, wps) + strokes(t, wps, ["left", "right"])
    segs += [Segment(pose(t, wps, "up", "up", CLOSED, GRIPPER_MAX), 6, "drop"),
             Segment(pose(t, wps, "up", "up", CLOSED, GRIPPER_MAX), 20, "watch")]
    report = play(env, segs, extra_hold=40)
    assert report.details["dropped"]
    assert not report.success and report.failure == "object dropped while held"
    assert report.counted_cycles == 2



@pytest.mark.parametrize("reaim", [True, False])
def test_the_expert_deepens_strokes_of_a_knife_that_pitched_in_the_grasp(monkeypatch, reaim):
    """Under generate's joint noise (0.01 rad, this preset's) the left knife of this episode pitches 16-19
    degrees in the grasp, which lifts its blade's lowest point: the expert's strokes, aimed when each starts,
    still reach the board and count all eight; aimed once at reset (re-aiming off), three of the left
    knife's four miss it."""
    import gymnasium as gym

    from gym_cyclemanip import gym_id
    from gym_cyclemanip.tasks import knife
    from lerobot_cyclemanip.recording import HOLD_STEPS, NoiseSpec, _attempt, episode_seed

    if not reaim:
        monkeypatch.setattr(knife, "MAX_REAIM", 0.0)
    env = gym.make(gym_id(TASK), obs_type="state")
    _, _, _, reason = _attempt(env.unwrapped, episode_seed(0, 1003, 0), 8, NoiseSpec(0.01, 0.9),
                               env.spec.max_episode_steps, HOLD_STEPS, record=False)
    strokes = env.unwrapped.cyclic_task.extra_details()["strokes_left"]
    assert (reason, strokes) == ((None, 4) if reaim else ("counted 5 cycles, commanded 8", 1))


def test_the_left_knife_always_chops_first():
    """Which knife starts is not drawn from the seed (nothing observable would show it): on every seed the
    expert's first counted stroke is the left knife's."""
    for seed in range(4):
        env, t, wps = episode_setup(TASK, seed, 3)
        play(env, t.expert_segments(wps, 3))
        first = min(t.counters, key=lambda side: t.counters[side].onsets[0])
        strokes = {side: len(c.onsets) for side, c in t.counters.items()}
        assert (t.side, first, strokes["left"], strokes["right"]) == ("left", "left", 2, 1)
