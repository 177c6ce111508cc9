"""MorseTapping's evaluator on wrong or tricky tapping, in the real simulator, with known answers.

Each case builds its own tap sequence from the expert's waypoints (same reach, same physics), so the
number of taps and their short/long pattern are known by construction.
"""

import numpy as np
import pytest
from conftest import episode_setup, make, play

from gym_cyclemanip.expert import Segment
from gym_cyclemanip.tasks.morse_tapping import SOS, classify_taps
from gym_cyclemanip.workcell import home_joint_vector

SEEDS = (0, 1, 2)


def setup(seed):
    return episode_setup("morse_tapping", seed, 9)


def taps(t, wp, pattern, down=4, up=4, short_hold=0, long_hold=10, depth=1.0):
    """Segments tapping `pattern` ('.' short, '-' long) from the hover pose; `depth` < 1 stops the
    descent that fraction of the way from hover to the press pose."""
    q = t.joint_target
    low = wp["hover"] + depth * (wp["press"] - wp["hover"])
    segs = [Segment(q(wp["hover"], 0.0), 26, "reach")]
    for k, symbol in enumerate(pattern):
        segs.append(Segment(q(low, 0.0), down, f"tap {k + 1}"))
        hold = long_hold if symbol == "-" else short_hold
        if hold:
            segs.append(Segment(q(low, 0.0), hold, f"tap {k + 1}"))
        segs.append(Segment(q(wp["hover"], 0.0), up, f"tap {k + 1}", ends_cycle=True))
    return segs


def go_home():
    return [Segment(home_joint_vector(), 22, "return"), Segment(home_joint_vector(), 12, "rest")]


@pytest.mark.parametrize("seed", SEEDS)
def test_expert_sos_is_read_as_sos(seed):
    env, t, wp = setup(seed)
    report = play(env, t.expert_segments(wp, 9))
    assert report.success and report.counted_cycles == 9 and report.details["pattern"] == SOS
    short, long_ = report.details["tap_durations_s"][:3], report.details["tap_durations_s"][3:6]
    assert max(short) < 0.35 and min(long_) > 0.55  # the expert's dits ~0.23 s, dahs ~0.73 s


@pytest.mark.parametrize("seed", SEEDS)
def test_one_extra_tap_is_counted_and_fails(seed):
    env, t, wp = setup(seed)
    report = play(env, taps(t, wp, SOS + ".") + go_home())
    assert report.counted_cycles == 10 and report.end_condition_met and not report.success
    assert report.failure == "counted 10 cycles, commanded 9"


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("pattern", [".........", "---...---", "..-.--..."])
def test_wrong_pattern_with_nine_taps_fails(seed, pattern):
    """Nine taps, but all short, or O S O, or two taps swapped: counted 9, pattern read as played."""
    env, t, wp = setup(seed)
    report = play(env, taps(t, wp, pattern) + go_home())
    assert report.counted_cycles == 9 and report.end_condition_met and not report.success
    assert report.details["pattern"] == pattern
    assert report.failure == f"tap pattern {pattern!r} is not SOS {SOS!r}"


@pytest.mark.parametrize("seed", SEEDS)
def test_slower_sos_still_reads_as_sos(seed):
    """Dits held 0.15 s and dahs 1 s: Morse is read relatively, so a slower hand still spells SOS."""
    env, t, wp = setup(seed)
    report = play(env, taps(t, wp, SOS, down=6, up=6, short_hold=3, long_hold=20) + go_home())
    assert report.counted_cycles == 9 and report.details["pattern"] == SOS and report.success


@pytest.mark.parametrize("seed", SEEDS)
def test_stopping_after_eight_taps_fails(seed):
    env, t, wp = setup(seed)
    report = play(env, taps(t, wp, SOS[:8]) + go_home())
    assert report.counted_cycles == 8 and report.end_condition_met and not report.success
    assert report.failure == "counted 8 cycles, commanded 9"


@pytest.mark.parametrize("seed", SEEDS)
def test_taps_that_stop_short_of_the_button_do_not_count(seed):
    """The last three taps descend only 60% of the way (the tips stop ~1 cm above the cap)."""
    env, t, wp = setup(seed)
    segs = taps(t, wp, SOS[:6]) + taps(t, wp, "...", depth=0.6)[1:] + go_home()
    report = play(env, segs)
    assert report.counted_cycles == 6 and not report.success


@pytest.mark.parametrize("seed", SEEDS)
def test_tremor_on_the_button_counts_one_tap(seed):
    """Press, then tremble on the cap for 3 s (a few mm at the tips, sometimes breaking contact):
    the tips never rise 1 cm, so it is one (long) tap, not a burst of taps."""
    env, t, wp = setup(seed)
    rng = np.random.default_rng(seed)
    q = t.joint_target
    pressed = wp["press"] + 0.1 * (wp["hover"] - wp["press"])  # tips ~0.6 mm into the cap's rest top
    segs = [Segment(q(wp["hover"], 0.0), 26, "reach"), Segment(q(pressed, 0.0), 6, "down")]
    segs += [Segment(q(pressed + rng.normal(0, 0.004, 6), 0.0), 1, "tremor") for _ in range(60)]
    segs += [Segment(q(wp["hover"], 0.0), 6, "up")] + go_home()
    report = play(env, segs)
    # (The raw contact broke and resumed ~170 times in this tremor; measured for seeds 0-2.)
    assert report.counted_cycles == 1 and report.details["tap_durations_s"][0] > 2.5
    assert report.details["pattern"] == "-" and not report.success


@pytest.mark.parametrize("seed", SEEDS)
def test_tremor_above_the_button_counts_nothing(seed):
    env, t, wp = setup(seed)
    rng = np.random.default_rng(seed)
    q = t.joint_target
    segs = [Segment(q(wp["hover"], 0.0), 26, "reach")]
    segs += [Segment(q(wp["hover"] + rng.normal(0, 0.004, 6), 0.0), 1, "tremor") for _ in range(60)]
    report = play(env, segs + go_home())
    assert report.counted_cycles == 0 and not report.end_condition_met and not report.success
    assert report.failure == "counted 0 cycles, commanded 9"


def test_requested_count_is_ignored_and_standing_still_counts_nothing():
    env = make("morse_tapping")
    _, info = env.unwrapped.reset(seed=0, options={"target_cycles": 3})
    assert info["target_cycles"] == 9 and "SOS" in env.unwrapped.task_description
    report = play(env, [Segment(home_joint_vector(), 200, "still")])
    assert report.counted_cycles == 0 and not report.end_condition_met and not report.success
    assert "never tapped" in env.unwrapped.cyclic_task._end_why


def test_classify_taps_known_durations():
    assert classify_taps([0.1, 0.1, 0.12, 0.6, 0.55, 0.7, 0.1, 0.09, 0.1]) == SOS
    assert classify_taps([0.1] * 9) == "." * 9  # no second group: all short
    assert classify_taps([0.6] * 9) == "-" * 9
    # Groups too close (0.2 vs 0.25 s) are not read as two symbols.
    assert classify_taps([0.2, 0.2, 0.2, 0.25, 0.25, 0.25, 0.2, 0.2, 0.2]) == "." * 9
    assert classify_taps([]) == ""
