"""`gello` / `bi_gello` on LeRobot's real DynamixelMotorsBus (and dynamixel-sdk underneath), against a
simulated chain of XL330 servos speaking protocol 2.0 on a pseudo-terminal
(lerobot_cyclemanip.teleoperators.dynamixel_sim): calibrated by the real `lerobot-calibrate`, then read as
Piper joint targets, with the cycle key pressed over UDP. What this does not cover: a physical Gello's
horn mounting, and USB latency."""

import base64
import json
import socket
import subprocess
import sys
import threading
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


def free_port(kind=socket.SOCK_DGRAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class CameraServer:
    """A remote camera as LeRobot's ZMQ camera expects one (JSON messages with a base64 JPEG per camera,
    published at `fps`), showing a fixed test pattern: the left half dark, the right half bright."""

    LEFT, RIGHT = 40, 200

    def __init__(self, name="front", width=64, height=48, fps=30):
        import cv2
        import zmq

        frame = np.full((height, width, 3), self.LEFT, np.uint8)
        frame[:, width // 2:] = self.RIGHT
        self.jpeg = base64.b64encode(cv2.imencode(".jpg", frame)[1].tobytes()).decode()
        self.name, self.fps, self.sent = name, fps, 0
        self.port = free_port(socket.SOCK_STREAM)
        self.context = zmq.Context()
        self.socket = self.context.socket(zmq.PUB)
        self.socket.bind(f"tcp://127.0.0.1:{self.port}")
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._publish, daemon=True)

    def _publish(self):
        while not self._stop.wait(1 / self.fps):
            self.socket.send_string(json.dumps({"timestamps": {self.name: time.time()},
                                                "images": {self.name: self.jpeg}}))
            self.sent += 1

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()
        self.socket.close()
        self.context.term()


def test_protocol_helpers_match_the_documented_examples():
    # ROBOTIS e-manual, protocol 2.0: PING to id 1 is FF FF FD 00 01 03 00 01 19 4E
    assert crc16(bytes.fromhex("FFFFFD0001030001")) == 0x4E19
    assert stuff(b"\x01\xff\xff\xfd\x02") == b"\x01\xff\xff\xfd\xfd\x02"
    assert unstuff(stuff(b"\xff\xff\xfd\xff\xff\xfd")) == b"\xff\xff\xfd\xff\xff\xfd"


def calibrate_with_lerobot(chains, calib_dir: Path, *extra, teleop="gello", port_flags=None):
    """Run `lerobot-calibrate` the way a person does, arm after arm: ENTER at the pose, squeeze the
    trigger fully and release it, ENTER."""
    port_flags = port_flags or [f"--teleop.port={chains[0].port}"]
    proc = subprocess.Popen(
        [str(BIN / "lerobot-calibrate"), f"--teleop.type={teleop}", *port_flags, "--teleop.id=leader",
         f"--teleop.calibration_dir={calib_dir}", "--teleop.cycle_key=null", "--teleop.cycle_udp_port=null",
         *extra],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    for chain in chains:
        trigger = chain.servos[7]
        rest = trigger.encoder
        proc.stdin.write("\n")  # "Hold the Gello in the calibration pose ... press ENTER"
        proc.stdin.flush()
        deadline = time.monotonic() + 60
        reads = trigger.present_position_reads
        while trigger.present_position_reads < reads + 5 and time.monotonic() < deadline:
            time.sleep(0.02)  # wait until the range recording polls the trigger
        for enc in (rest, rest - 400, rest - 800, rest - 400, rest, rest + 10):  # squeeze fully, release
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
        out = calibrate_with_lerobot([chain], tmp_path, "--teleop.joint_signs=[1,-1,1,1,1,1]",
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
            subprocess.run([str(BIN / "cyclemanip"), "mark-cycle", "--port", str(port)], check=True, timeout=60)
            deadline = time.monotonic() + 2
            while gello.get_action()["cycle.marks"] < 2 and time.monotonic() < deadline:
                time.sleep(0.01)
            assert gello.get_action()["cycle.marks"] == 2
        finally:
            gello.disconnect()
        assert all(s.memory[64] == 0 for s in chain.servos.values())  # torque left off


def test_a_status_packet_answered_late_is_asked_again_not_a_crash(tmp_path):
    """On a busy host a write's status packet can arrive after its timeout, and the next read takes it for its
    own answer; dynamixel_sdk then indexes past the packet's (empty) data. The leader asks again."""
    with SimulatedDynamixelChain({i: "xl330-m288" for i in range(1, 8)}) as chain:
        chain.move(7, 1500)
        arm = Gello(GelloConfig(port=chain.port, id="late", calibration_dir=tmp_path, cycle_key=None,
                                cycle_udp_port=None)).arm
        arm.connect()
        try:
            for _ in range(3):
                chain.answer_late(7)
                assert arm.bus.read("Present_Position", "gripper", normalize=False) == 1500
        finally:
            arm.bus.disconnect(disable_torque=False)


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


def test_bi_gello_teleoperates_the_twin_through_lerobot_record(tmp_path):
    """A person on two (simulated) Gellos drives `bi_piper_sim` through lerobot-record, pressing the
    cycle key once: the dataset's actions follow the Gellos, the twin follows the actions."""
    servos = {i: "xl330-m288" for i in range(1, 8)}
    with SimulatedDynamixelChain(servos) as left, SimulatedDynamixelChain(servos) as right:
        from gym_cyclemanip.workcell import HOME_ARM_Q

        home_deg = np.rad2deg(HOME_ARM_Q).round(1).tolist()
        pose = "[" + ",".join(f"{v:g}" for v in home_deg) + "]"
        for chain in (left, right):
            for i in range(1, 8):
                chain.move(i, 2048)
        flags = [f"--teleop.left_arm.port={left.port}", f"--teleop.right_arm.port={right.port}"]
        calibrate_with_lerobot([left, right], tmp_path / "cal", f"--teleop.left_arm.calibration_pose_deg={pose}",
                               f"--teleop.right_arm.calibration_pose_deg={pose}", teleop="bi_gello",
                               port_flags=flags)
        port = free_port()
        root = tmp_path / "rec"
        proc = subprocess.Popen(
            [str(BIN / "lerobot-record"), "--robot.type=bi_piper_sim", "--robot.id=twin_gello",
             "--robot.image_size=0", "--robot.max_relative_target=0.2", "--teleop.type=bi_gello", *flags,
             "--teleop.id=leader", f"--teleop.calibration_dir={tmp_path / 'cal'}", "--teleop.cycle_key=null",
             f"--teleop.cycle_udp_port={port}", "--dataset.repo_id=local/gello_twin", f"--dataset.root={root}",
             "--dataset.num_episodes=1", "--dataset.episode_time_s=4", "--dataset.fps=20",
             "--dataset.single_task=shake the bottle once", "--dataset.push_to_hub=false",
             "--dataset.video=false", "--play_sounds=false", "--display_data=false"],
            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        polled = left.servos[1]
        deadline = time.monotonic() + 120
        while polled.present_position_reads < 40 and time.monotonic() < deadline:
            time.sleep(0.05)  # recording has started: the leader is being read
        left.move(1, 2048 + 512)  # the person turns the left shoulder by 45 degrees...
        time.sleep(0.5)
        send_mark(port)  # ...and marks a cycle
        out, _ = proc.communicate(timeout=120)
        assert proc.returncode == 0, out[-3000:]

    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset("local/gello_twin", root=root)
    action = np.stack(ds.hf_dataset.with_format("numpy")["action"])
    state = np.stack(ds.hf_dataset.with_format("numpy")["observation.state"])
    names = ds.features["action"]["names"]
    j1 = names.index("left_joint_1.pos")
    assert np.allclose(action[0, :14:7], [HOME_ARM_Q[0], HOME_ARM_Q[0]], atol=np.deg2rad(0.5))
    assert action[-1, j1] == pytest.approx(HOME_ARM_Q[0] + np.pi / 4, abs=np.deg2rad(0.5))
    assert state[-1, j1] == pytest.approx(action[-1, j1], abs=0.05)  # the twin followed
    assert action[0, -1] == 0 and action[-1, -1] == 1  # cycle.marks


def test_setup_motors_gives_each_servo_its_id(monkeypatch, tmp_path):
    """`lerobot-setup-motors` flow: the person connects one factory-new servo (id 1) at a time."""
    from lerobot_cyclemanip.teleoperators.dynamixel_sim import Servo

    with SimulatedDynamixelChain({}) as chain:
        installed = []

        def connect_next_servo(prompt):
            servo = Servo(1, "xl330-m288")
            chain.servos = {0: servo}
            installed.append((prompt, servo))
            return ""

        monkeypatch.setattr("builtins.input", connect_next_servo)
        Gello(GelloConfig(port=chain.port, id="new", calibration_dir=tmp_path, cycle_key=None,
                          cycle_udp_port=None)).setup_motors()
    assert ["'gripper'" in installed[0][0], "'joint_1'" in installed[-1][0]] == [True, True]
    assert [s.id for _, s in installed] == [7, 6, 5, 4, 3, 2, 1]


def test_lerobot_record_with_gello_and_piper_follower_on_simulated_hardware(tmp_path):
    """The real-robot recording stack end to end, with only the hardware simulated: lerobot-record with
    `piper_follower` (real piper-sdk, its CAN frames on python-can's cross-process udp_multicast bus,
    answered by a simulated Piper in this process) and `gello` (LeRobot's Dynamixel bus on a simulated
    servo chain) and a camera through LeRobot's camera configs (`--robot.cameras`, LeRobot's ZMQ camera
    reading a test-pattern server: an OpenCV camera needs a /dev/video device, which this machine lacks;
    OpenCV and RealSense configs go through the same field). Afterwards the arm was parked and disabled.

    One arm only: python-can's udp_multicast buses share one UDP port, and Linux delivers every group's
    datagrams to every socket on that port, so two simulated arms would hear each other. The simulated
    Piper reports at 50 Hz instead of 200 Hz: every simulated device shares this interpreter, and at 200 Hz
    its frames starve the servo chain's replies on a loaded 2-core machine."""
    pytest.importorskip("piper_sdk")
    pytest.importorskip("msgpack")  # python-can's udp_multicast interface needs it
    pytest.importorskip("zmq")  # LeRobot's ZMQ camera
    from gym_cyclemanip.workcell import HOME_ARM_Q
    from lerobot_cyclemanip.robots.piper_can_sim import SimulatedPiper

    group = f"239.74.{np.random.randint(1, 250)}.{np.random.randint(1, 250)}"
    pose = "[" + ",".join(f"{v:g}" for v in np.rad2deg(HOME_ARM_Q).round(1)) + "]"
    with SimulatedDynamixelChain({i: "xl330-m288" for i in range(1, 8)}) as leader, \
            SimulatedPiper(group, interface="udp_multicast", rate_hz=50, start_q=HOME_ARM_Q) as arm, \
            CameraServer() as camera:
        for i in range(1, 8):
            leader.move(i, 2048)
        calibrate_with_lerobot([leader], tmp_path / "cal", f"--teleop.calibration_pose_deg={pose}")
        port = free_port()
        root = tmp_path / "rec"
        proc = subprocess.Popen(
            [str(BIN / "lerobot-record"), "--robot.type=piper_follower", "--robot.id=piper",
             "--robot.can_interface=udp_multicast", f"--robot.can_port={group}", "--robot.max_relative_target=0.3",
             "--robot.cameras={front: {type: zmq, server_address: 127.0.0.1, port: %d, camera_name: front, "
             "width: 64, height: 48, fps: 30}}" % camera.port,
             "--teleop.type=gello", f"--teleop.port={leader.port}", "--teleop.id=leader",
             f"--teleop.calibration_dir={tmp_path / 'cal'}", "--teleop.cycle_key=null",
             f"--teleop.cycle_udp_port={port}", "--dataset.repo_id=local/piper", f"--dataset.root={root}",
             "--dataset.num_episodes=1", "--dataset.episode_time_s=4", "--dataset.fps=20",
             "--dataset.single_task=shake the bottle once", "--dataset.push_to_hub=false", "--dataset.video=false",
             "--play_sounds=false", "--display_data=false"],
            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        deadline = time.monotonic() + 120
        while leader.servos[1].present_position_reads < 40 and time.monotonic() < deadline:
            time.sleep(0.05)  # recording has started: the leader is being read
        leader.move(1, 2048 + 512)  # the person turns the shoulder by 45 degrees...
        time.sleep(0.5)
        send_mark(port)  # ...and marks a cycle
        out, _ = proc.communicate(timeout=120)
        assert proc.returncode == 0, out[-3000:]
        assert not arm.enabled and arm.disabled_at  # parked at the folded zero pose, then disabled
        assert np.rad2deg(np.abs(arm.disabled_at[-1]).max()) < 1.0

    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset("local/piper", root=root)
    assert ds.meta.robot_type == "piper_follower" and ds.meta.total_episodes == 1
    action = np.stack(ds.hf_dataset.with_format("numpy")["action"])
    state = np.stack(ds.hf_dataset.with_format("numpy")["observation.state"])
    assert ds.features["action"]["names"][0] == "joint_1.pos"
    assert action[-1, 0] == pytest.approx(HOME_ARM_Q[0] + np.pi / 4, abs=np.deg2rad(0.5))
    assert state[-1, 0] == pytest.approx(action[-1, 0], abs=0.02)  # the arm got there over CAN
    assert state[0, 0] == pytest.approx(HOME_ARM_Q[0], abs=0.01)
    assert action[0, -1] == 0 and action[-1, -1] == 1  # cycle.marks
    # every frame holds the camera's picture, in the camera's own resolution
    assert tuple(ds.features["observation.images.front"]["shape"]) == (48, 64, 3)
    for i in (0, len(ds) - 1):
        image = ds[i]["observation.images.front"] * 255  # (3, H, W)
        assert image.shape == (3, 48, 64)
        assert abs(float(image[:, :, :28].mean()) - CameraServer.LEFT) < 8
        assert abs(float(image[:, :, 36:].mean()) - CameraServer.RIGHT) < 8
