"""A simulated AgileX Piper that answers on a python-can bus, for tests and dry runs without an arm.

It speaks the frames the Piper firmware speaks (CAN protocol V2, as documented by piper-sdk's protocol
tables; big-endian integers): it listens for enable/disable (0x471), control mode (0x151), joint targets
(0x155-0x157, 0.001 deg), gripper targets (0x159, 0.001 mm) and emergency stop (0x150), and broadcasts
status (0x2A1), joint angles (0x2A5-0x2A7), the gripper (0x2A8) and per-motor low-speed driver info with the
enable bit (0x261-0x266) at `rate_hz`. Enabled joints move toward their targets at `max_speed`; disabled
ones hold still (a real Piper without power sags under gravity: the follower therefore parks it before
disabling, and this twin records where it was when disabled so tests can check that).

With python-can's in-process `virtual` interface, the real piper-sdk and this arm talk on the same
channel without any kernel CAN support.
"""

from __future__ import annotations

import struct
import threading
import time

import numpy as np

CTRL_MODE_CAN = 0x01


def _i32(data: bytes, at: int) -> int:
    return struct.unpack_from(">i", bytes(data), at)[0]


class SimulatedPiper:
    def __init__(self, channel: str, interface: str = "virtual", rate_hz: float = 200.0,
                 max_speed: float = 3.0, gripper_speed: float = 0.1, start_q: np.ndarray | None = None):
        self.channel, self.interface, self.rate_hz = channel, interface, rate_hz
        self.max_speed, self.gripper_speed = max_speed, gripper_speed  # rad/s, m/s of stroke
        self.q = np.zeros(6) if start_q is None else np.asarray(start_q, dtype=float).copy()  # rad
        self.target = self.q.copy()
        self.stroke = 0.0  # m, jaw to jaw
        self.stroke_target = 0.0
        self.enabled = False
        self.ctrl_mode = 0x00  # standby until the host selects CAN control
        self.emergency_stopped = False
        self.received: list[int] = []  # arbitration ids of every command frame, in order
        self.disabled_at: list[np.ndarray] = []  # joint angles at each disable command
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()

    # ---- life cycle --------------------------------------------------------------------------
    def start(self) -> SimulatedPiper:
        import can

        self._bus = can.Bus(interface=self.interface, channel=self.channel)
        self._thread = threading.Thread(target=self._run, daemon=True, name=f"sim-piper-{self.channel}")
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2)
        self._bus.shutdown()

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()

    # ---- the arm -----------------------------------------------------------------------------
    def _run(self) -> None:
        period = 1.0 / self.rate_hz
        next_t = time.perf_counter()
        while not self._stop.is_set():
            msg = self._bus.recv(timeout=max(0.0, next_t - time.perf_counter()))
            if msg is not None:
                self._handle(msg.arbitration_id, bytes(msg.data))
                continue
            self._move(period)
            self._broadcast()
            next_t += period

    def _handle(self, can_id: int, data: bytes) -> None:
        with self._lock:
            self.received.append(can_id)
            if can_id == 0x471:  # motor enable/disable: [motor 1..7 (7 = all), 0x01 disable / 0x02 enable]
                if data[1] == 0x02:
                    self.enabled = True
                    self.target = self.q.copy()  # an enabled motor holds where it is
                elif data[1] == 0x01:
                    self.enabled = False
                    self.disabled_at.append(self.q.copy())
            elif can_id == 0x151:
                self.ctrl_mode = data[0]
            elif can_id in (0x155, 0x156, 0x157):
                k = 2 * (can_id - 0x155)
                self.target[k] = np.deg2rad(_i32(data, 0) / 1000.0)
                self.target[k + 1] = np.deg2rad(_i32(data, 4) / 1000.0)
            elif can_id == 0x159:
                self.stroke_target = max(0.0, _i32(data, 0) / 1e6)
            elif can_id == 0x150 and data[0] == 0x01:
                self.emergency_stopped, self.enabled = True, False

    def _move(self, dt: float) -> None:
        with self._lock:
            if not (self.enabled and self.ctrl_mode == CTRL_MODE_CAN):
                return
            step = self.max_speed * dt
            self.q += np.clip(self.target - self.q, -step, step)
            gs = self.gripper_speed * dt
            self.stroke += float(np.clip(self.stroke_target - self.stroke, -gs, gs))

    def _broadcast(self) -> None:
        import can

        with self._lock:
            mdeg = [int(round(np.rad2deg(v) * 1000)) for v in self.q]
            moving = int(np.abs(self.target - self.q).max() > 1e-4)
            enable_bit = 0x40 if self.enabled else 0x00
            frames = [
                (0x2A1, bytes([self.ctrl_mode, 0x00, 0x01, 0x00, moving, 0x00, 0x00, 0x00])),
                (0x2A5, struct.pack(">ii", mdeg[0], mdeg[1])),
                (0x2A6, struct.pack(">ii", mdeg[2], mdeg[3])),
                (0x2A7, struct.pack(">ii", mdeg[4], mdeg[5])),
                (0x2A8, struct.pack(">ihBx", int(round(self.stroke * 1e6)), 0, enable_bit)),
            ]
            for m in range(6):  # voltage 24.0 V, driver/motor 30 C, status (bit 6 = enabled), bus current
                frames.append((0x261 + m, struct.pack(">hhbBH", 240, 30, 30, enable_bit, 0)))
        for can_id, data in frames:
            self._bus.send(can.Message(arbitration_id=can_id, data=data, is_extended_id=False))
