"""A simulated BrainCo Revo2 hand answering Modbus RTU on a pseudo-terminal, for tests and dry runs.

Modbus RTU framing is standard (slave id, function code, payload, CRC-16/MODBUS). BrainCo does not
document the Revo2's register map; the addresses below are the ones bc-stark-sdk 2.0.8 was seen using
against this device model (its requests were logged): `set_finger_positions_and_speeds` writes 12
holding registers from 1022 as (position, speed) pairs in 0..1000; `get_motor_status` reads 24 input
registers from 2000: positions, speeds, currents, states (6 each); the finger unit mode is written at 937.
The simulated fingers move toward their targets at a rate set by the commanded speed.
"""

from __future__ import annotations

import struct
import threading

import numpy as np

from lerobot_cyclemanip.pty_device import PtyDevice

TARGETS, STATUS, UNIT_MODE = 1022, 2000, 937
FULL_SPEED_PER_S = 2000.0  # units of 0..1000 per second at speed 1000 (a full close in 0.5 s)


def crc_modbus(data: bytes) -> int:
    crc = 0xFFFF
    for b in data:
        crc ^= b
        for _ in range(8):
            crc = (crc >> 1) ^ 0xA001 if crc & 1 else crc >> 1
    return crc


class SimulatedRevo2(PtyDevice):
    """Open `hand.port` as the hand's RS-485 port."""

    def __init__(self, slave_id: int = 0x7E, rate_hz: float = 100.0):
        super().__init__("sim-revo2")
        self.slave_id, self.poll_s = slave_id, 1.0 / rate_hz
        self.holding: dict[int, int] = {}
        self.position = np.zeros(6)  # 0..1000
        self.target = np.zeros(6)
        self.speed = np.full(6, 1000.0)
        self.requests: list[tuple] = []
        self._lock = threading.Lock()

    def tick(self, dt: float) -> None:
        with self._lock:
            step = FULL_SPEED_PER_S * (self.speed / 1000.0) * dt
            self.position += np.clip(self.target - self.position, -step, step)

    def answer(self, buf: bytearray) -> list[bytes]:
        replies = []
        while (frame := self._take_frame(buf)) is not None:
            reply = self._handle(frame)
            if reply is not None:
                replies.append(reply + struct.pack("<H", crc_modbus(reply)))
        return replies

    @staticmethod
    def _take_frame(buf: bytearray) -> bytes | None:
        if len(buf) < 8:
            return None
        fc = buf[1]
        n = 9 + buf[6] if fc == 16 else 8
        if fc == 16 and len(buf) < 7:
            return None
        if len(buf) < n:
            return None
        frame = bytes(buf[:n])
        del buf[:n]
        if struct.unpack("<H", frame[-2:])[0] != crc_modbus(frame[:-2]):
            buf.clear()  # resynchronise on the next request
            return b""
        return frame

    def _handle(self, frame: bytes) -> bytes | None:
        if not frame or frame[0] != self.slave_id:
            return None
        fc = frame[1]
        addr, count = struct.unpack(">HH", frame[2:6])
        with self._lock:
            self.requests.append((fc, addr, count))
            if fc in (3, 4):
                values = [self._register(fc, addr + i) for i in range(count)]
                data = struct.pack(f">{count}H", *values)
                return bytes([self.slave_id, fc, len(data)]) + data
            if fc == 6:
                self._write(addr, [count])
                return frame[:6]
            if fc == 16:
                self._write(addr, list(struct.unpack(f">{count}H", frame[7:7 + 2 * count])))
                return frame[:6]
        return bytes([self.slave_id, fc | 0x80, 0x01])  # illegal function

    def _write(self, addr: int, values: list[int]) -> None:
        for i, v in enumerate(values):
            self.holding[addr + i] = v
            k = addr + i - TARGETS
            if 0 <= k < 12:
                (self.target if k % 2 == 0 else self.speed)[k // 2] = float(v)

    def _register(self, fc: int, addr: int) -> int:
        if fc == 4 and STATUS <= addr < STATUS + 6:
            return int(round(self.position[addr - STATUS]))
        if fc == 4 and STATUS + 6 <= addr < STATUS + 12:
            moving = abs(self.target[addr - STATUS - 6] - self.position[addr - STATUS - 6]) > 0.5
            return int(self.speed[addr - STATUS - 6]) if moving else 0
        return self.holding.get(addr, 0) if fc == 3 else 0
