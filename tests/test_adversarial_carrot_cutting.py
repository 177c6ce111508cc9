"""Carrot cutting's evaluator on deliberately wrong or tricky behaviour, in the real simulator.

Each case edits the expert's own joint-space plan (same waypoints, same physics), so the right count is
known by construction.
"""

import numpy as np
import pytest
from conftest import episode_setup, play, segments_before, segments_from

from gym_cyclemanip.expert import Segment
from gym_cyclemanip.piper import GRIPPER_MAX

TASK = "carrot_cutting"
SEEDS = (0, 1, 2)  # seeds 0, 1 cut with the right arm, seed 2 with the left
N = 3
CLOSED = 0.0


def setup(seed):
    return episode_setup(TASK, seed, N)


def pose(t, wps, knife, holder_grip=CLOSED, knife_grip=CLOSED):
    """14-D target: the knife arm at waypoint name or joint vector `knife`, the holder on the carrot."""
    q = wps[t.side][knife] if isinstance(knife, str) else knife
    poses = {t.side: (q, knife_grip), t.holder: (wps[t.holder]["grasp"], holder_grip)}
    return t.arms_target(poses["left"], poses["right"])


def before_cuts(t, wps):
    segs = t.expert_segments(wps, N)
    return segments_before(segs, "cut")


def after_cuts(t, wps, holder_grip=CLOSED):
    segs = t.expert_segments(wps, N)
    tail = segments_from(segs, "carry back")
    if holder_grip != CLOSED:  # the holder already let go: keep it open
        tail = [Segment(pose(t, wps, "lift", holder_grip), tail[0].steps, tail[0].label)] + tail[1:]
    return tail


def toward_carrot(wps, t, k, fraction):
    w = wps[t.side]
    return w[f"up{k}"] + fraction * (w[f"down{k}"] - w[f"up{k}"])


def cuts(t, wps, n, fraction=1.0, holder_grip=CLOSED):
    segs = []
    for k in range(n):
        segs += [Segment(pose(t, wps, f"up{k}", holder_grip), 4, f"move {k}"),
                 Segment(pose(t, wps, toward_carrot(wps, t, k, fraction), holder_grip), 7, f"cut {k}"),
                 Segment(pose(t, wps, f"up{k}", holder_grip), 7, f"cut {k}")]
    return segs


@pytest.mark.parametrize("seed", SEEDS)
def test_one_extra_cut_is_counted_and_fails(seed):
    env, t, wps = setup(seed)
    report = play(env, t.expert_segments(wps, N + 1))
    assert report.counted_cycles == N + 1 == report.details["height_dips"]
    assert report.end_condition_met and not report.success
    assert report.failure == f"counted {N + 1} cycles, commanded {N}"


@pytest.mark.parametrize("seed", SEEDS)
def test_stopping_mid_cut(seed):
    """Two cuts, then the third stops halfway down and both arms freeze there."""
    env, t, wps = setup(seed)
    segs = before_cuts(t, wps) + cuts(t, wps, 2)
    segs.append(Segment(pose(t, wps, toward_carrot(wps, t, 2, 0.5)), 6, "halfway"))
    report = play(env, segs, extra_hold=60)
    assert report.counted_cycles == 2
    assert not report.end_condition_met and not report.success


@pytest.mark.parametrize("seed", SEEDS)
def test_cuts_that_stop_short_of_the_carrot_count_zero(seed):
    """N strokes ending ~2 cm above the carrot (60% of the way down) touch nothing."""
    env, t, wps = setup(seed)
    report = play(env, before_cuts(t, wps) + cuts(t, wps, N, fraction=0.6) + after_cuts(t, wps))
    assert report.counted_cycles == 0
    assert report.details["height_dips"] == N  # the knife moved as if cutting, but touched nothing
    assert report.end_condition_met and not report.success
    assert report.failure == f"counted 0 cycles, commanded {N}"


@pytest.mark.parametrize("seed", SEEDS)
def test_sawing_and_trembling_on_the_carrot_count_once(seed):
    """One cut, then the blade stays on the carrot, saws along itself (+-1 cm) and trembles for 4 s."""
    env, t, wps = setup(seed)
    rng = np.random.default_rng(seed)
    down = wps[t.side]["down0"]
    saw_a, saw_b = (t.wc.ik(t.side, *_tcp_pose_shifted(t, down, d), down) for d in (0.01, -0.01))
    assert saw_a.ok and saw_b.ok
    saw_a, saw_b = saw_a.q, saw_b.q
    segs = before_cuts(t, wps) + [Segment(pose(t, wps, "down0"), 7, "cut")]
    for _ in range(3):
        segs += [Segment(pose(t, wps, saw_a), 6, "saw"), Segment(pose(t, wps, saw_b), 6, "saw")]
    segs += [Segment(pose(t, wps, down + rng.normal(0, 0.003, 6)), 1, "tremor") for _ in range(40)]
    segs += [Segment(pose(t, wps, "up0"), 7, "up")] + after_cuts(t, wps)
    report = play(env, segs)
    assert report.counted_cycles == 1 == report.details["height_dips"]
    assert report.end_condition_met and not report.success


def _tcp_pose_shifted(t, q, along_blade):
    """The tcp pose of knife-arm joints `q`, moved `along_blade` metres along the knife (horizontal)."""
    pos, rot = t.wc.tcp_pose_at(t.side, q)
    knife_dir = np.array([-np.sin(t.carrot_yaw), np.cos(t.carrot_yaw), 0.0])
    return pos + along_blade * knife_dir, rot


@pytest.mark.parametrize("seed", SEEDS)
def test_tremor_above_the_carrot_counts_zero(seed):
    env, t, wps = setup(seed)
    rng = np.random.default_rng(seed)
    hover = toward_carrot(wps, t, 0, 0.6)
    segs = before_cuts(t, wps) + [Segment(pose(t, wps, hover), 10, "settle")]
    segs += [Segment(pose(t, wps, hover + rng.normal(0, 0.003, 6)), 1, "tremor") for _ in range(80)]
    report = play(env, segs + after_cuts(t, wps))
    assert report.counted_cycles == 0
    assert report.end_condition_met and not report.success


@pytest.mark.parametrize("seed", SEEDS)
def test_cuts_on_a_carrot_nobody_holds_do_not_count(seed):
    """The holder lets go before the knife comes down: N full strokes onto a loose carrot count 0."""
    env, t, wps = setup(seed)
    segs = before_cuts(t, wps) + [Segment(pose(t, wps, "up0", GRIPPER_MAX), 8, "let go")]
    segs += cuts(t, wps, N, holder_grip=GRIPPER_MAX) + after_cuts(t, wps, holder_grip=GRIPPER_MAX)
    report = play(env, segs)
    assert t.counter.contact_substeps > 0  # the blade did come down on the carrot
    assert report.counted_cycles == 0 and not report.success


@pytest.mark.parametrize("seed", SEEDS)
def test_dropping_the_knife_on_the_carrot_fails_as_dropped(seed):
    """One cut, then the knife is let go above the carrot and falls on it: dropped, and no cut."""
    env, t, wps = setup(seed)
    segs = before_cuts(t, wps) + cuts(t, wps, 1)
    segs += [Segment(pose(t, wps, "up0", CLOSED, GRIPPER_MAX), 6, "drop"),
             Segment(pose(t, wps, "lift", CLOSED, GRIPPER_MAX), 20, "watch")]
    report = play(env, segs, extra_hold=40)
    assert report.details["dropped"]
    assert not report.success and report.failure == "object dropped while held"
    assert report.counted_cycles == 1


@pytest.mark.parametrize("seed", SEEDS)
def test_the_holder_never_letting_go_is_not_the_end(seed):
    """N good cuts and the knife put back, but the holder keeps gripping the carrot."""
    env, t, wps = setup(seed)
    segs = t.expert_segments(wps, N)
    segs = segs[:next(i for i, s in enumerate(segs) if s.label == "release")]
    knife_released = t.arms_target(*[(wps[s]["place"], GRIPPER_MAX if s == t.side else CLOSED)
                                     for s in ("left", "right")])
    report = play(env, segs + [Segment(knife_released, 8, "release knife only")], extra_hold=40)
    assert report.counted_cycles == N
    assert not report.end_condition_met and not report.success
    assert report.failure == "end condition not met: the carrot is still held"


@pytest.mark.parametrize("reaim", [True, False])
def test_the_expert_aims_each_cut_at_the_carrot_whatever_the_knife_pitch(monkeypatch, reaim):
    """Under 0.01 rad of joint noise the knife pitches in the grasp and the blade's middle, the part over the
    carrot, rides higher than its lowest point: cuts whose depth is measured at the middle when each starts
    count all eight; aimed once at reset (re-aiming off), five of them stop short of the carrot."""
    import gymnasium as gym

    from gym_cyclemanip import gym_id
    from gym_cyclemanip.tasks import knife
    from lerobot_cyclemanip.recording import HOLD_STEPS, NoiseSpec, _attempt, episode_seed

    if not reaim:
        monkeypatch.setattr(knife, "MAX_REAIM", 0.0)
    env = gym.make(gym_id("carrot_cutting"), obs_type="state")
    _, _, _, reason = _attempt(env.unwrapped, episode_seed(0, 1003, 0), 8, NoiseSpec(0.01, 0.9),
                               env.spec.max_episode_steps, HOLD_STEPS, record=False)
    assert reason == (None if reaim else "counted 3 cycles, commanded 8")
