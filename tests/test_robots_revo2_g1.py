"""Piper + Revo2 with the real piper-sdk (virtual CAN bus, simulated Piper) and the real bc-stark-sdk
(Modbus RTU on a pseudo-terminal, simulated Revo2 hand whose register addresses were read off the SDK's
own requests), and the G1 robot's action mapping and its missing-SDK error through the real CLI."""

import importlib.util
import itertools
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from lerobot_cyclemanip.robots import G1CycleManip, G1CycleManipConfig
from lerobot_cyclemanip.robots.g1_cyclemanip import to_unitree_action

BIN = Path(sys.executable).parent
_ids = itertools.count()


def wait_until(pred, timeout=5.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.02)
    return False


@pytest.fixture
def revo2_parts():
    pytest.importorskip("bc_stark_sdk.main_mod")
    pytest.importorskip("piper_sdk")
    from lerobot_cyclemanip.robots.piper_can_sim import SimulatedPiper
    from lerobot_cyclemanip.robots.revo2_modbus_sim import SimulatedRevo2

    return SimulatedPiper, SimulatedRevo2


def test_bimanual_piper_revo2_moves_arms_and_normalised_hands(revo2_parts):
    from lerobot_cyclemanip.robots import (
        BiPiperRevo2,
        BiPiperRevo2Config,
        PiperArmSettings,
    )

    SimulatedPiper, SimulatedRevo2 = revo2_parts
    left, right = (f"revo2_{os.getpid()}_{next(_ids)}" for _ in range(2))
    with SimulatedPiper(left) as la, SimulatedPiper(right) as ra, SimulatedRevo2(0x7E) as lh, \
            SimulatedRevo2(0x7F) as rh:
        robot = BiPiperRevo2(BiPiperRevo2Config(
            left_arm_can=left, right_arm_can=right, can_interface="virtual",
            arm=PiperArmSettings(joint6_offset=0.41015, rest_position=None),
            left_hand_port=lh.port, right_hand_port=rh.port))
        assert len(robot.observation_features) == 24  # [L arm 6, L hand 6, R arm 6, R hand 6]
        robot.connect()
        try:
            obs = robot.get_observation()
            assert list(obs) == list(robot.observation_features)
            goal = dict.fromkeys(obs, 0.0)
            goal["left_hand_index.pos"], goal["right_hand_pinky.pos"] = 0.5, 1.7  # 1.7 is clipped to 1
            goal["right_joint_6.pos"] = 0.2
            sent = robot.send_action(goal)
            assert sent["right_hand_pinky.pos"] == 1.0
            assert wait_until(lambda: abs(robot.get_observation()["left_hand_index.pos"] - 0.5) < 1e-3)
            assert wait_until(lambda: abs(robot.get_observation()["right_hand_pinky.pos"] - 1.0) < 1e-3)
            # joint 6 carries the hand mount's offset on the wire and not in the features
            assert wait_until(lambda: abs(ra.q[5] - (0.2 + 0.41015)) < 1e-3)
            assert robot.get_observation()["right_joint_6.pos"] == pytest.approx(0.2, abs=1e-3)
            assert lh.target[2] == 500 and rh.target[5] == 1000 and rh.speed[5] == 1000
        finally:
            robot.disconnect()
        assert not la.enabled and not ra.enabled


def test_revo2_hand_that_does_not_answer_is_a_clear_error(revo2_parts):
    from lerobot_cyclemanip.robots import PiperRevo2, PiperRevo2Config

    SimulatedPiper, SimulatedRevo2 = revo2_parts
    ch = f"revo2_{os.getpid()}_{next(_ids)}"
    with SimulatedPiper(ch) as arm, SimulatedRevo2(0x7E) as hand:
        robot = PiperRevo2(PiperRevo2Config(can_port=ch, can_interface="virtual", hand_port=hand.port,
                                            hand_slave_id=0x10))  # wrong slave id
        with pytest.raises(ConnectionError, match="slave id 0x10.*does not answer"):
            robot.connect()
        assert not arm.enabled  # the arm was never enabled for a robot without its hand


def test_missing_hand_sdk_names_the_extra(tmp_path):
    code = ("import sys; sys.modules['bc_stark_sdk'] = None; sys.modules['bc_stark_sdk.main_mod'] = None\n"
            "import lerobot_policy_cyclemanip\n"  # the plugin itself imports without any hardware SDK
            "from lerobot_cyclemanip.robots import PiperRevo2, PiperRevo2Config\n"
            "from pathlib import Path\n"
            "PiperRevo2(PiperRevo2Config(calibration_dir=Path('" + str(tmp_path) + "'))).connect()\n")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert p.returncode != 0
    assert "pip install 'lerobot_policy_cyclemanip[revo2]'" in p.stderr


def test_g1_action_space_is_the_papers_18_commands_and_arm_joints():
    robot = G1CycleManip(G1CycleManipConfig(cycle_marks=False))
    names = list(robot.action_features)
    assert len(names) == 18 and names[:4] == ["cmd_x", "cmd_y", "cmd_yaw", "cmd_height"]
    assert names[4] == "kLeftShoulderPitch.q" and names[-1] == "kRightWristYaw.q"
    assert len(robot.observation_features) == 29
    action = {n: 0.1 * i for i, n in enumerate(names)}
    action.update(cmd_x=0.5, cmd_y=2.0, cmd_yaw=-0.3, cmd_height=0.7)
    g1, height = to_unitree_action(action, max_stick=1.0)
    # LeRobot's Groot controller: forward = ly, lateral = -lx, yaw rate = -rx
    assert (g1["remote.ly"], g1["remote.lx"], g1["remote.rx"]) == (0.5, -1.0, 0.3)
    assert height == 0.7 and g1["kRightWristYaw.q"] == pytest.approx(0.1 * 17)
    with pytest.raises(KeyError, match="missing kLeftElbow.q"):
        to_unitree_action({k: v for k, v in action.items() if k != "kLeftElbow.q"})
    with pytest.raises(ValueError, match="cmd_x is nan"):
        to_unitree_action({**action, "cmd_x": float("nan")})


def test_g1_without_unitree_sdk_fails_with_install_steps_through_the_cli(tmp_path):
    if importlib.util.find_spec("unitree_sdk2py") is not None:
        pytest.skip("unitree_sdk2py is installed here")
    p = subprocess.run([str(BIN / "lerobot-calibrate"), "--robot.type=g1_cyclemanip", "--robot.id=g1",
                        f"--robot.calibration_dir={tmp_path}"], capture_output=True, text=True, timeout=300)
    assert p.returncode != 0
    assert "not on PyPI" in p.stderr and "unitree_sdk2_python" in p.stderr
