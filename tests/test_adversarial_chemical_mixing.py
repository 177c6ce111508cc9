"""ChemicalMixing's evaluator on wrong or tricky behaviour, in the real simulator, with known answers.

Each case edits the expert's own plan (same waypoints, same physics), so the numbers of shakes and of
drops are known by construction.
"""

import numpy as np
import pytest
from conftest import episode_setup, play

from gym_cyclemanip.expert import Segment
from gym_cyclemanip.piper import GRIPPER_MAX
from gym_cyclemanip.tasks.chemical_mixing import DROPS, HALF_SHAKE_STEPS
from gym_cyclemanip.workcell import home_joint_vector

SEEDS = (0, 1, 2)
N = 3


def setup(seed):
    return episode_setup("chemical_mixing", seed, N)


def index(segs, label_start):
    return next(k for k, s in enumerate(segs) if s.label.startswith(label_start))


def shakes(t, wps, n, top_fraction=1.0):
    """n shakes of the flask arm (the dropper arm at home), optionally only part of the way to "swing"."""
    w = wps[t.side]
    far = w["lift"] + top_fraction * (w["swing"] - w["lift"])
    segs = []
    for k in range(n):
        segs += [Segment(t.arms_target(*_poses(t, far)), HALF_SHAKE_STEPS, f"c{k}"),
                 Segment(t.arms_target(*_poses(t, w["lift"])), HALF_SHAKE_STEPS, f"c{k}", ends_cycle=True)]
    return segs


def _poses(t, flask_q, grip=0.0):
    """(left, right) poses for arms_target: the flask arm at `flask_q`, the dropper arm at home."""
    return ((flask_q, grip), None) if t.side == "left" else (None, (flask_q, grip))


def drops(t, wps, n, offset_xy=None):
    """The dropper's dips, n of them, into the flask standing on the table; `offset_xy` (m) moves the
    hover and dip points sideways by re-solving them."""
    w = dict(wps[t.dropper_side])
    if offset_xy is not None:
        for key in ("hover", "dip"):  # re-solve the shifted points, starting from the expert's own
            pos, rot = t.wc.tcp_pose_at(t.dropper_side, w[key])
            res = t.wc.ik(t.dropper_side, pos + [*offset_xy, 0.0], rot, w[key])
            assert res.ok
            w[key] = res.q
    segs = []
    for k in range(n):
        for key in ("dip", "hover"):
            segs.append(Segment(_both(t, wps, w[key]), 5, f"drop {k + 1}"))
    return segs


def _both(t, wps, dropper_q):
    """The dropper arm at `dropper_q`, holding the dropper; the flask arm waits at home (as the expert's)."""
    dropper = (dropper_q, 0.0)
    return t.arms_target(None, dropper) if t.side == "left" else t.arms_target(dropper, None)


def with_drops(segs, new_drops):
    """The expert's plan with its drops replaced."""
    return segs[:index(segs, "drop")] + new_drops + segs[index(segs, "return dropper"):]


@pytest.mark.parametrize("seed", SEEDS)
def test_one_extra_shake_is_counted_and_fails(seed):
    env, t, wps = setup(seed)
    report = play(env, t.expert_segments(wps, N + 1))
    assert report.counted_cycles == N + 1 and report.end_condition_met and not report.success
    assert report.failure == f"counted {N + 1} cycles, commanded {N}"
    assert report.details["drops"] == DROPS


@pytest.mark.parametrize("seed", SEEDS)
def test_stopping_mid_shake(seed):
    """Two full shakes, then the third stops halfway to its tilt and the arm freezes there: a swing
    that never came back is not a completed shake (and the flask was never set down)."""
    env, t, wps = setup(seed)
    segs = t.expert_segments(wps, N)
    body = shakes(t, wps, 2) + [Segment(t.arms_target(*_poses(t, wps[t.side]["lift"] + 0.5 * (
        wps[t.side]["swing"] - wps[t.side]["lift"]))), HALF_SHAKE_STEPS, "halfway")]
    report = play(env, segs[:index(segs, "shake")] + body, extra_hold=60)
    assert report.counted_cycles == 2 and not report.end_condition_met and not report.success


@pytest.mark.parametrize("seed", SEEDS)
def test_half_tilt_shakes_still_count(seed):
    env, t, wps = setup(seed)
    segs = t.expert_segments(wps, N)
    report = play(env, segs[:index(segs, "shake")] + shakes(t, wps, N, 0.5) + segs[index(segs, "place"):])
    assert report.counted_cycles == N and report.success


@pytest.mark.parametrize("seed", SEEDS)
def test_tremor_while_held_up_counts_nothing(seed):
    env, t, wps = setup(seed)
    segs = t.expert_segments(wps, N)
    rng = np.random.default_rng(seed)
    lift = wps[t.side]["lift"]
    tremor = [Segment(t.arms_target(*_poses(t, lift + rng.normal(0, 0.003, 6))), 1, "tremor") for _ in range(80)]
    report = play(env, segs[:index(segs, "shake")] + tremor + segs[index(segs, "place"):])
    assert report.counted_cycles == 0 and report.end_condition_met and not report.success
    assert report.failure == f"counted 0 cycles, commanded {N}"


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("n_drops", [2, 4])
def test_wrong_number_of_drops_fails_the_end_condition(seed, n_drops):
    env, t, wps = setup(seed)
    segs = with_drops(t.expert_segments(wps, N), drops(t, wps, n_drops))
    report = play(env, segs)
    assert report.details["drops"] == n_drops and report.counted_cycles == N
    assert not report.end_condition_met and not report.success
    assert report.failure == f"end condition not met: {n_drops} drops were added, the recipe needs {DROPS}"


@pytest.mark.parametrize("seed", SEEDS)
def test_drops_beside_the_mouth_do_not_count(seed):
    """The same three dips 3 cm to the side of the mouth add nothing to the flask."""
    env, t, wps = setup(seed)
    segs = with_drops(t.expert_segments(wps, N), drops(t, wps, DROPS, offset_xy=(0.0, 0.03)))
    report = play(env, segs)
    assert report.details["drops"] == 0 and not report.success


@pytest.mark.parametrize("seed", SEEDS)
def test_dropping_the_flask_fails_as_dropped(seed):
    env, t, wps = setup(seed)
    segs = t.expert_segments(wps, N)
    # Let go at the top of a swing, ~12 cm above the table.
    let_go = [Segment(t.arms_target(*_poses(t, wps[t.side]["swing"])), HALF_SHAKE_STEPS, "up"),
              Segment(t.arms_target(*_poses(t, wps[t.side]["swing"], GRIPPER_MAX)), 6, "drop"),
              Segment(home_joint_vector(), 25, "return"), Segment(home_joint_vector(), 20, "rest")]
    report = play(env, segs[:index(segs, "shake")] + shakes(t, wps, 1) + let_go)
    assert report.details["dropped"] and not report.success
    assert report.failure == "object dropped while held" and report.counted_cycles <= 1


def test_standing_still_counts_nothing():
    env, t, wps = setup(0)
    report = play(env, [Segment(home_joint_vector(), 200, "still")])
    assert report.counted_cycles == 0 and report.details["drops"] == 0
    assert not report.end_condition_met and not report.success


@pytest.mark.parametrize("reaim", [True, False])
def test_the_expert_aims_its_dips_at_where_the_mouth_is(monkeypatch, reaim):
    """The flask slid 1.5 cm along its clamp after the expert planned (its arm grasps the tab further in,
    after the drops): the re-aimed dips follow the mouth and add the three drops; the plan's own points (re-aiming off)
    dip 1.5 cm away from it, beyond the mouth's 1.2 cm radius, and add none."""
    from gym_cyclemanip.tasks import chemical_mixing

    if not reaim:
        monkeypatch.setattr(chemical_mixing, "MAX_REAIM", 0.0)
    env, t, wps = setup(0)
    adr = t.wc.model.jnt_qposadr[t.wc.model.joint("flask_free").id]
    t.wc.data.qpos[adr:adr + 2] += 0.015 * np.array([np.cos(t.tab_angle), np.sin(t.tab_angle)])
    report = play(env, t.expert_segments(wps, N))
    assert report.details["drops"] == (DROPS if reaim else 0)
    assert report.success == reaim
