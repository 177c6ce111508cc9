"""`gello` / `bi_gello` on LeRobot's real DynamixelMotorsBus (and dynamixel-sdk underneath), against a
simulated chain of XL330 servos speaking protocol 2.0 on a pseudo-terminal
(lerobot_cyclemanip.teleoperators.dynamixel_sim): calibrated by the real `lerobot-calibrate`, then read as
Piper joint targets, with the cycle key pressed over UDP. What this does not cover: a physical Gello's
horn mounting, and USB latency."""

import json
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("dynamixel_sdk")

from lerobot_cyclemanip.teleoperators import Gello, GelloConfig  # noqa: E402
from lerobot_cyclemanip.teleoperators.cycle_key import send_mark  # noqa: E402
from lerobot_cyclemanip.teleoperators.dynamixel_sim import (  # noqa: E402
    SimulatedDynamixelChain,
    crc16,
    stuff,
    unstuff,
)

BIN = Path(sys.executable).parent
POSE = {1: 1000, 2: 2100, 3: 3000, 4: 2048, 5: 1500, 6: 2600, 7: 1800}  # encoders at the calibration pose


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_protocol_helpers_match_the_documented_examples():
    # ROBOTIS e-manual, protocol 2.0: PING to id 1 is FF FF FD 00 01 03 00 01 19 4E
    assert crc16(bytes.fromhex("FFFFFD0001030001")) == 0x4E19
    assert stuff(b"\x01\xff\xff\xfd\x02") == b"\x01\xff\xff\xfd\xfd\x02"
    assert unstuff(stuff(b"\xff\xff\xfd\xff\xff\xfd")) == b"\xff\xff\xfd\xff\xff\xfd"


def calibrate_with_lerobot(chain, calib_dir: Path, *extra):
    """Run `lerobot-calibrate` the way a person does: ENTER at the pose, squeeze the trigger, ENTER."""
    proc = subprocess.Popen(
        [str(BIN / "lerobot-calibrate"), "--teleop.type=gello", f"--teleop.port={chain.port}",
         "--teleop.id=leader", f"--teleop.calibration_dir={calib_dir}", "--teleop.cycle_key=null",
         "--teleop.cycle_udp_port=null", *extra],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    trigger = chain.servos[7]
    proc.stdin.write("\n")  # "Hold the Gello in the calibration pose ... press ENTER"
    proc.stdin.flush()
    deadline = time.monotonic() + 60
    reads = trigger.present_position_reads
    while trigger.present_position_reads < reads + 5 and time.monotonic() < deadline:
        time.sleep(0.02)  # wait until the range recording polls the trigger
    for enc in (1800, 1400, 1000, 1400, 1800, 1810):  # squeeze fully and release
        chain.move(7, enc)
        time.sleep(0.1)
    proc.stdin.write("\n")
    proc.stdin.flush()
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 0, out[-3000:]
    return out


def test_lerobot_calibrate_then_gello_reads_piper_joints_and_the_cycle_key(tmp_path):
    with SimulatedDynamixelChain({i: "xl330-m288" for i in range(1, 8)}) as chain:
        for i, enc in POSE.items():
            chain.move(i, enc)
        out = calibrate_with_lerobot(chain, tmp_path, "--teleop.joint_signs=[1,-1,1,1,1,1]",
                                     "--teleop.calibration_pose_deg=[0,90,-90,0,0,0]")
        assert "Calibration saved to" in out
        cal = json.loads((tmp_path / "leader.json").read_text())
        assert sorted(cal) == sorted([f"joint_{i}" for i in range(1, 7)] + ["gripper"])
        assert cal["joint_2"]["drive_mode"] == 1 and cal["joint_1"]["drive_mode"] == 0
        # squeezing lowered this trigger, so calibration reversed it: released 2047, squeezed 2047 + 800
        assert cal["gripper"]["drive_mode"] == 1
        assert (cal["gripper"]["range_min"], cal["gripper"]["range_max"]) == (2047 - 10, 2047 + 800)

        port = free_port()
        gello = Gello(GelloConfig(port=chain.port, id="leader", calibration_dir=tmp_path, cycle_key=None,
                                  cycle_udp_port=port))  # nothing about the calibration: it is in the file
        gello.connect()  # calibration file == servo registers: no prompt
        try:
            assert gello.is_calibrated
            a = gello.get_action()
            expected = np.deg2rad([0, 90, -90, 0, 0, 0])
            assert np.allclose([a[f"joint_{i}.pos"] for i in range(1, 7)], expected, atol=np.deg2rad(0.2))
            assert a["gripper.pos"] == pytest.approx(0.035, abs=1e-6)  # released (1810, the range end): open
            chain.move(1, POSE[1] + 1024)  # a quarter turn on joint 1
            chain.move(2, POSE[2] + 512)  # an eighth of a turn on joint 2, which turns against the Piper's
            chain.move(7, 1000)  # trigger squeezed
            a = gello.get_action()
            assert a["joint_1.pos"] == pytest.approx(np.pi / 2, abs=np.deg2rad(0.2))
            assert a["joint_2.pos"] == pytest.approx(np.pi / 2 - np.pi / 4, abs=np.deg2rad(0.2))
            assert a["gripper.pos"] == pytest.approx(0.0, abs=1e-6)  # squeezed: closed
            assert a["cycle.marks"] == 0
            send_mark(port)
            send_mark(port)
            deadline = time.monotonic() + 2
            while gello.get_action()["cycle.marks"] < 2 and time.monotonic() < deadline:
                time.sleep(0.01)
            assert gello.get_action()["cycle.marks"] == 2
        finally:
            gello.disconnect()
        assert all(s.memory[64] == 0 for s in chain.servos.values())  # torque left off


def test_missing_servo_is_a_clear_error(tmp_path):
    with SimulatedDynamixelChain({i: "xl330-m288" for i in range(1, 7)}) as chain:  # no trigger servo
        gello = Gello(GelloConfig(port=chain.port, id="x", calibration_dir=tmp_path, cycle_key=None,
                                  cycle_udp_port=None))
        with pytest.raises(ConnectionError, match="Missing motor IDs"):
            gello.connect()


def test_bad_gello_configs_are_refused():
    with pytest.raises(ValueError, match="joint_signs must be"):
        GelloConfig(port="x", joint_signs=[1, 2, 1, 1, 1, 1])
    with pytest.raises(ValueError, match="ids must differ"):
        GelloConfig(port="x", gripper_id=1)
