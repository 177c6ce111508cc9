"""`piper_follower` / `bi_piper_follower` with the real piper-sdk classes, on python-can's in-process
`virtual` bus, against a simulated Piper that answers the SDK's frames (lerobot_cyclemanip.robots.
piper_can_sim). What this does not cover: SocketCAN itself and a physical arm's dynamics."""

import itertools
import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

pytest.importorskip("piper_sdk")
pytest.importorskip("can")

from lerobot_cyclemanip.robots import (  # noqa: E402
    BiPiperFollower,
    BiPiperFollowerConfig,
    PiperArmSettings,
    PiperFollower,
    PiperFollowerConfig,
)
from lerobot_cyclemanip.robots.piper_can_sim import SimulatedPiper  # noqa: E402

_ids = itertools.count()


def channel():
    return f"piper_test_{os.getpid()}_{next(_ids)}"  # piper-sdk keeps one interface object per name


def wait_until(pred, timeout=5.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.02)
    return False


def test_follower_enables_moves_clamps_and_parks_before_disabling():
    ch = channel()
    start = np.array([0.3, 1.0, -0.8, 0.1, 0.4, -0.2])
    with SimulatedPiper(ch, start_q=start) as arm:
        robot = PiperFollower(PiperFollowerConfig(can_port=ch, can_interface="virtual",
                                                  max_relative_target=0.1, rest_timeout_s=5))
        robot.connect()
        try:
            assert arm.enabled and wait_until(lambda: arm.ctrl_mode == 0x01)  # CAN control mode
            assert wait_until(lambda: abs(robot.get_observation()["joint_1.pos"] - 0.3) < 1e-3)
            obs = robot.get_observation()
            assert np.allclose([obs[f"joint_{i}.pos"] for i in range(1, 7)], start, atol=1e-3)
            # a far goal is clamped to 0.1 rad per command, and out-of-limit joints to the limits
            goal = {**obs, "joint_1.pos": 2.0, "joint_3.pos": 1.0, "gripper.pos": 0.02}
            sent = robot.send_action({**goal, "cycle.marks": 3.0})
            assert sent["joint_1.pos"] == pytest.approx(0.4, abs=1e-3)
            assert sent["joint_3.pos"] == pytest.approx(-0.7, abs=1e-3)  # towards the limit 0, by 0.1
            assert sent["cycle.marks"] == 3.0
            assert wait_until(lambda: abs(arm.q[0] - 0.4) < 1e-3)  # the arm got the SDK's frames
            assert wait_until(lambda: abs(arm.stroke_target - 0.04) < 1e-6)  # 20 mm per jaw = 40 mm stroke
            with pytest.raises(ValueError, match="NaN"):
                robot.send_action({**goal, "joint_2.pos": float("nan")})
        finally:
            robot.disconnect()
        # parked at the rest pose (zeros), then disabled
        assert not arm.enabled and len(arm.disabled_at) >= 1
        assert np.abs(arm.disabled_at[0]).max() < np.deg2rad(1.0)
        assert not robot.is_connected


def test_follower_without_an_answering_arm_times_out_with_a_clear_error():
    robot = PiperFollower(PiperFollowerConfig(can_port=channel(), can_interface="virtual", enable_timeout_s=0.5))
    with pytest.raises(TimeoutError, match="did not report its motors enabled.*is the arm powered"):
        robot.connect()
    assert not robot.is_connected


def test_bimanual_follower_uses_each_arms_can_port():
    left, right = channel(), channel()
    with SimulatedPiper(left) as la, SimulatedPiper(right) as ra:
        robot = BiPiperFollower(BiPiperFollowerConfig(left_arm_can=left, right_arm_can=right,
                                                      can_interface="virtual",
                                                      arm=PiperArmSettings(rest_position=None)))
        robot.connect()
        try:
            obs = robot.get_observation()
            assert list(obs) == list(robot.observation_features) and len(obs) == 14
            goal = {k: 0.0 for k in obs}
            goal["left_joint_2.pos"], goal["right_joint_2.pos"] = 0.5, 1.0
            robot.send_action(goal)
            assert wait_until(lambda: abs(la.q[1] - 0.5) < 1e-3 and abs(ra.q[1] - 1.0) < 1e-3)
        finally:
            robot.disconnect()
        assert not la.enabled and not ra.enabled


def test_same_can_port_for_both_arms_is_refused():
    with pytest.raises(ValueError, match="both arms are on 'can0'"):
        BiPiperFollowerConfig(left_arm_can="can0", right_arm_can="can0")


def test_ctrl_c_parks_and_disables_the_arm(tmp_path):
    """A script killed by Ctrl-C (SIGINT) between commands still parks and disables the arm."""
    script = tmp_path / "teleop.py"
    script.write_text(textwrap.dedent("""
        import faulthandler, signal, sys, time
        # A shell that starts a job in the background (`cmd &` without job control) makes it ignore SIGINT,
        # and Python then keeps ignoring it; a user's terminal delivers it. Restore Python's handler.
        signal.signal(signal.SIGINT, signal.default_int_handler)
        faulthandler.register(signal.SIGUSR1, all_threads=True)  # the test asks for stacks if this hangs
        import numpy as np
        from lerobot_cyclemanip.robots import PiperFollower, PiperFollowerConfig
        from lerobot_cyclemanip.robots.piper_can_sim import SimulatedPiper
        arm = SimulatedPiper("ctrlc", start_q=np.array([0.5, 1.2, -1.0, 0, 0, 0])).start()

        def report():
            far = np.rad2deg(np.abs(arm.disabled_at[0]).max()) if arm.disabled_at else None
            print("enabled", arm.enabled, "parked_within_1deg", far is not None and far < 1.0, flush=True)

        import atexit
        atexit.register(report)  # registered first, so it runs after the follower's hook (LIFO)
        robot = PiperFollower(PiperFollowerConfig(can_port="ctrlc", can_interface="virtual"))
        robot.connect()
        print("connected", flush=True)
        while True:  # robot.disconnect() is never called: the follower's atexit hook must park and disable
            robot.send_action(robot.get_observation())
            time.sleep(0.02)
    """))
    proc = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    assert proc.stdout.readline().strip() == "connected"
    time.sleep(0.3)
    proc.send_signal(signal.SIGINT)
    try:  # parking takes ~1 s; at most rest_timeout_s + enable_timeout_s (11 s) even if the arm never arrives
        out, err = proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGUSR1)
        time.sleep(1)
        proc.kill()
        out, err = proc.communicate()
        pytest.fail(f"no exit 60 s after Ctrl-C; every thread's stack:\n{err[-8000:]}")
    assert "KeyboardInterrupt" in err
    assert "enabled False parked_within_1deg True" in out, out + err
