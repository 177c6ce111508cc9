"""The end condition's rest test (`RestWindow`): jitter in place is rest, motion is not.

The unit cases feed known signals; the simulator cases run the real envs: the expert with white noise
on its arm joint targets still ends with success (the instantaneous joint speed it replaced never would),
while an arm that keeps moving slowly, oscillating, or turning its gripper in place never ends.
"""

import mujoco
import numpy as np
import pytest
from conftest import make

from gym_cyclemanip.tasks.base import (
    JOINT_REST_RADIUS,
    REST_STEPS,
    REST_WINDOW,
    TCP_REST_RADIUS,
    TCP_REST_SPEED,
    RestWindow,
)
from gym_cyclemanip.workcell import HOME_ARM_Q, home_joint_vector

DT = 0.05
ARM_JOINTS = np.r_[0:6, 7:13]  # the 14-D action without the grippers


def tcp_window():
    return RestWindow(TCP_REST_RADIUS, TCP_REST_SPEED)


def feed(window, samples):
    """Feed samples one by one; return at_rest() after each."""
    out = []
    for x in samples:
        window.update(x)
        out.append(window.at_rest())
    return out


def longest_rest(at_rest):
    """The longest run of consecutive windows at rest (the end condition needs REST_STEPS of them)."""
    best = run = 0
    for r in at_rest:
        run = run + 1 if r else 0
        best = max(best, run)
    return best


# ---- RestWindow on known signals ---------------------------------------------------------------------
def test_needs_a_full_window():
    w = tcp_window()
    assert feed(w, [np.zeros(3)] * REST_WINDOW) == [False] * (REST_WINDOW - 1) + [True]


def test_jitter_in_place_is_rest():
    """2 mm of white jitter per axis: every window rests (the slope's noise is ~4.4 mm/s per axis)."""
    rng = np.random.default_rng(0)
    w = tcp_window()
    at_rest = feed(w, [np.array([0.1, -0.2, 0.3]) + rng.normal(0, 0.002, 3) for _ in range(400)])
    assert all(at_rest[REST_WINDOW - 1:])


def test_velocity_is_the_slope_of_a_ramp():
    w = tcp_window()
    v = np.array([0.01, -0.02, 0.005])
    feed(w, [k * DT * v for k in range(REST_WINDOW)])
    np.testing.assert_allclose(w.velocity(), v, atol=1e-12)


@pytest.mark.parametrize("speed, rests", [(0.01, True), (0.03, False), (0.05, False)])
def test_steady_drift_is_rest_only_below_the_speed(speed, rests):
    """A 3 cm/s drift stays inside the 1.5 cm ball over 0.5 s (it covers 1.35 cm), so the slope decides."""
    rng = np.random.default_rng(1)
    w = tcp_window()
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    at_rest = feed(w, [k * DT * speed * direction for k in range(200)])
    assert all(r == rests for r in at_rest[REST_WINDOW - 1:])
    if not rests:
        assert w.spread() < TCP_REST_RADIUS  # the ball alone would have called it rest


def test_drift_with_jitter_is_still_motion():
    rng = np.random.default_rng(2)
    w = tcp_window()
    at_rest = feed(w, [np.array([k * DT * 0.03, 0, 0]) + rng.normal(0, 0.003, 3) for k in range(400)])
    # The jitter hides the drift in a few windows, never in REST_STEPS consecutive ones (what the end
    # condition needs).
    longest = longest_rest(at_rest)
    assert longest < REST_STEPS


@pytest.mark.parametrize("period", [0.3, 0.5, 1.0, 2.0])
def test_oscillation_of_2_cm_is_never_rest_for_long(period):
    """Amplitude 2 cm: the slow ones rest near a turning point, never for REST_STEPS windows in a row."""
    w = tcp_window()
    t = np.arange(400) * DT
    at_rest = feed(w, [[0.02 * np.sin(2 * np.pi * s / period + 0.3), 0, 0] for s in t])
    longest = longest_rest(at_rest)
    assert longest < REST_STEPS


def test_a_short_window_is_rejected():
    with pytest.raises(ValueError):
        RestWindow(0.01, 0.01, steps=1)


# ---- the real envs ---------------------------------------------------------------------------------
def noisy_expert(task, seed, n, sigma):
    """The expert with N(0, sigma) added to every arm joint target at every step (as
    benchmarks/rest_bench.py). Returns the report and the largest instantaneous arm joint speed seen
    over the last REST_WINDOW steps."""
    env = make(task, obs_type="state")
    base = env.unwrapped
    base.reset(seed=seed, options={"target_cycles": n})
    expert = base.expert()
    rng = np.random.default_rng([seed, round(sigma * 1e6)])
    speeds = []
    for _ in range(env.spec.max_episode_steps):
        action = expert.act()
        action[ARM_JOINTS] += rng.normal(0.0, sigma, ARM_JOINTS.size)
        *_, terminated, _, _ = base.step(action)
        speeds.append(max(base.wc.arm_speed(side) for side in base.wc.arms))
        if terminated:
            break
    return base.cycle_report(), max(speeds[-REST_WINDOW:])


@pytest.mark.parametrize("task, seed", [("bottle_shaking", 5000), ("bottle_shaking", 5001),
                                        ("bottle_shaking", 5002), ("block_hammering", 5000),
                                        ("block_hammering", 5001), ("block_hammering", 5002),
                                        ("roller_rolling", 5000), ("roller_rolling", 5001)])
def test_expert_with_5_mrad_of_jitter_ends_with_success(task, seed):
    report, last_speed = noisy_expert(task, seed, 1 + seed % 8, 0.005)  # N as in the benchmark
    assert report.end_condition_met and report.success, report.failure
    # The arms were never still by the old test's measure (every joint <= 0.05 rad/s for 10 steps).
    assert last_speed > 0.05


def fk_tcp(model, side_arm, q):
    d = mujoco.MjData(model)
    d.qpos[side_arm.qpos] = q
    mujoco.mj_kinematics(model, d)
    return d.site_xpos[side_arm.tcp_site].copy(), d.site_xmat[side_arm.tcp_site].reshape(3, 3).copy()


def arm_path(wc, side, offsets):
    """Joint targets putting `side`'s tcp at home + each offset (home orientation), IK warm-started."""
    pos, rot = fk_tcp(wc.model, wc.arms[side], HOME_ARM_Q)
    q, out = HOME_ARM_Q, []
    for off in offsets:
        res = wc.ik(side, pos + off, rot, q)
        assert res.ok
        q = res.q
        out.append(q)
    return out


def play_then(task, seed, n, after):
    """The expert's plan up to the end of its "return" home, then `after(env)`'s actions; returns the
    env and whether it terminated before `after` was used up."""
    env = make(task, obs_type="state")
    base = env.unwrapped
    base.reset(seed=seed, options={"target_cycles": n})
    expert = base.expert()
    while expert.phase != "rest":
        *_, terminated, _, _ = base.step(expert.act())
        assert not terminated  # the arm is still on its way home
    for action in after(base):
        *_, terminated, _, _ = base.step(action)
        if terminated:
            return base, True
    return base, False


def hold_still(steps=40):
    return [home_joint_vector()] * steps


def with_arm(side, qs):
    """14-D actions: both arms at home, open, except `side`'s joints following qs."""
    out = []
    for q in qs:
        a = home_joint_vector()
        i = 0 if side == "left" else 7
        a[i:i + 6] = q
        out.append(a)
    return out


@pytest.mark.parametrize("task", ["bottle_shaking", "block_hammering"])
def test_an_arm_sweeping_at_3_cm_per_s_never_ends(task):
    """After the release and the return home, the working arm keeps moving sideways at 3 cm/s for 4 s:
    no end; once it stops, the episode ends with success (the rest of the end condition held)."""
    seed, n = 3, 2

    def sweep(base):
        side = base.cyclic_task.side
        sign = base.cyclic_task.sign  # toward the centre: away from the object's side
        steps = np.arange(1, 81)
        qs = arm_path(base.wc, side, [np.array([sign * 0.03 * DT * k, 0, 0]) for k in steps])
        return with_arm(side, qs)

    base, ended = play_then(task, seed, n, sweep)
    assert not ended
    report = base.cycle_report()
    assert report.failure.startswith(f"end condition not met: the {base.cyclic_task.side} arm is still moving")
    # It did move at 3 cm/s: the tcp window's slope says so.
    tcp_rest = base.cyclic_task.arm_rest[base.cyclic_task.side][0]
    assert 0.025 < np.linalg.norm(tcp_rest.velocity()) < 0.035
    # Stopping where it is ends the episode.
    last = with_arm(base.cyclic_task.side, [base.wc.data.qpos[base.wc.arms[base.cyclic_task.side].qpos].copy()])
    for _ in range(40):
        *_, terminated, _, _ = base.step(last[0])
        if terminated:
            break
    assert base.cycle_report().success


def test_the_idle_arm_oscillating_2_cm_never_ends():
    """One-arm task: the working arm is home and still, the idle arm oscillates +-2 cm at 1 Hz for 6 s."""
    seed, n = 4, 3

    def oscillate(base):
        idle = "right" if base.cyclic_task.side == "left" else "left"
        t = np.arange(1, 121) * DT
        return with_arm(idle, arm_path(base.wc, idle, [np.array([0.02 * np.sin(2 * np.pi * s), 0, 0]) for s in t]))

    base, ended = play_then("block_hammering", seed, n, oscillate)
    assert not ended
    idle = "right" if base.cyclic_task.side == "left" else "left"
    assert base.cycle_report().failure.startswith(f"end condition not met: the {idle} arm is still moving")
    for action in hold_still():
        *_, terminated, _, _ = base.step(action)
        if terminated:
            break
    assert base.cycle_report().success


def test_a_gripper_turning_in_place_never_ends():
    """The tcp stays put while joint 6 turns the gripper +-0.15 rad at 1 Hz: only the joint window sees it."""
    seed, n = 5, 2

    seen = []  # (tcp window at rest, joint window at rest) after each twisting step

    def twist(base):
        side = base.cyclic_task.side
        windows = base.cyclic_task.arm_rest[side]
        t = np.arange(1, 121) * DT
        for a in with_arm(side, [HOME_ARM_Q + np.r_[0, 0, 0, 0, 0, 0.15 * np.sin(2 * np.pi * s)] for s in t]):
            yield a
            seen.append(tuple(w.at_rest() for w in windows))

    base, ended = play_then("bottle_shaking", seed, n, twist)
    assert not ended
    settled = seen[2 * REST_WINDOW:]  # from a window that holds only the twist
    assert all(tcp for tcp, _ in settled)
    # Near a turning point a window can hold half a swing (+-0.095 rad about its mean), never ten in a row.
    longest = longest_rest([j for _, j in settled])
    assert longest < REST_STEPS
    assert base.cyclic_task.arm_rest[base.cyclic_task.side][1].spread() > 0.5 * JOINT_REST_RADIUS
    for action in hold_still():
        *_, terminated, _, _ = base.step(action)
        if terminated:
            break
    assert base.cycle_report().success


def test_two_arm_task_one_arm_still_sweeping_never_ends():
    """Roller rolling: both grippers let go and go home, then the left arm keeps drifting at 3 cm/s."""
    def sweep(base):
        qs = arm_path(base.wc, "left", [np.array([0, 0.03 * DT * k, 0]) for k in range(1, 61)])
        return with_arm("left", qs)

    base, ended = play_then("roller_rolling", 6, 3, sweep)
    assert not ended
    assert base.cycle_report().failure.startswith("end condition not met: the left arm is still moving")
