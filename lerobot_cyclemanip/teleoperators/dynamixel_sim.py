"""A simulated chain of Dynamixel servos (protocol 2.0) on a pseudo-terminal, for tests and dry runs of
Dynamixel leader arms (Gello) without hardware.

It answers the byte protocol documented by ROBOTIS (header FF FF FD 00, id, length, instruction,
parameters with byte stuffing, CRC-16 polynomial 0x8005): PING, READ, WRITE, SYNC READ and SYNC WRITE,
including broadcast ping, on a 256-byte control table per servo with the X-series addresses that
LeRobot's DynamixelMotorsBus uses. Present_Position is the servo's encoder (which the test moves "by
hand") plus Homing_Offset, with its sign flipped in reverse drive mode (Drive_Mode bit 0), as the
firmware reports it; so the calibration that `lerobot-calibrate` writes into the servos takes effect
here exactly as it does on real XL330s.
"""

from __future__ import annotations

import struct

from lerobot_cyclemanip.pty_device import PtyDevice

HEADER = b"\xff\xff\xfd\x00"
BROADCAST = 0xFE
PING, READ, WRITE, STATUS, SYNC_READ, SYNC_WRITE = 0x01, 0x02, 0x03, 0x55, 0x82, 0x83
ADDR = {"model": 0, "firmware": 6, "id": 7, "drive_mode": 10, "homing": 20, "torque": 64, "goal": 116,
        "present": 132}
MODEL_NUMBERS = {"xl330-m077": 1190, "xl330-m288": 1200}


def crc16(data: bytes) -> int:
    """CRC-16 with polynomial 0x8005, initial value 0, not reflected (Dynamixel protocol 2.0)."""
    crc = 0
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x8005) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


def stuff(payload: bytes) -> bytes:
    """Insert 0xFD after every FF FF FD inside the instruction and parameters."""
    out = bytearray()
    for b in payload:
        out.append(b)
        if len(out) >= 3 and out[-3:] == b"\xff\xff\xfd":
            out.append(0xFD)
    return bytes(out)


def unstuff(payload: bytes) -> bytes:
    out = bytearray()
    i = 0
    while i < len(payload):
        out.append(payload[i])
        if len(out) >= 3 and out[-3:] == b"\xff\xff\xfd" and i + 1 < len(payload) and payload[i + 1] == 0xFD:
            i += 1
        i += 1
    return bytes(out)


def packet(servo_id: int, instruction: int, params: bytes) -> bytes:
    body = stuff(bytes([instruction]) + params)
    head = HEADER + bytes([servo_id]) + struct.pack("<H", len(body) + 2)
    frame = head + body
    return frame + struct.pack("<H", crc16(frame))


class Servo:
    def __init__(self, servo_id: int, model: str, position: int = 2048):
        self.memory = bytearray(256)
        struct.pack_into("<H", self.memory, ADDR["model"], MODEL_NUMBERS[model])
        self.memory[ADDR["firmware"]] = 52
        self.memory[ADDR["id"]] = servo_id
        self.encoder = position  # where the horn physically is (ticks); moved by hand in tests
        self.present_position_reads = 0

    @property
    def id(self) -> int:
        return self.memory[ADDR["id"]]

    def read(self, addr: int, length: int) -> bytes:
        if addr <= ADDR["present"] < addr + length:
            self.present_position_reads += 1
            homing = struct.unpack_from("<i", self.memory, ADDR["homing"])[0]
            reverse = self.memory[ADDR["drive_mode"]] & 0x01
            value = (-self.encoder if reverse else self.encoder) + homing
            struct.pack_into("<i", self.memory, ADDR["present"], value)
        return bytes(self.memory[addr:addr + length])

    def write(self, addr: int, data: bytes) -> None:
        self.memory[addr:addr + len(data)] = data


class SimulatedDynamixelChain(PtyDevice):
    """Servos on one pseudo-terminal: open `chain.port` as the serial port of the leader arm."""

    def __init__(self, servos: dict[int, str]):
        super().__init__("sim-dynamixel")
        self.servos = {i: Servo(i, model) for i, model in servos.items()}
        self._late: list[bytes] = []

    def answer_late(self, servo_id: int) -> None:
        """The next reply is preceded by an empty status packet of `servo_id`, as a write's status answered
        too late arrives (a busy USB adapter or host): the reader takes it for its own answer."""
        self._late.append(self._status(self.servos[servo_id]))

    def move(self, servo_id: int, encoder: int) -> None:
        """Turn a servo's horn by hand to an absolute encoder position."""
        self.servos[servo_id].encoder = int(encoder)

    # ---- protocol ----------------------------------------------------------------------------
    def answer(self, buf: bytearray) -> list[bytes]:
        replies = [reply for frame in self._frames(buf) for reply in self._handle(*frame)]
        if replies and self._late:
            replies, self._late = [*self._late, *replies], []
        return replies

    @staticmethod
    def _frames(buf: bytearray):
        """Complete, CRC-valid packets from the receive buffer (garbage before a header is dropped)."""
        while True:
            start = buf.find(HEADER)
            if start < 0:
                del buf[:-3]
                return
            del buf[:start]
            if len(buf) < 7:
                return
            length = struct.unpack_from("<H", buf, 5)[0]
            total = 7 + length
            if len(buf) < total:
                return
            frame = bytes(buf[:total])
            del buf[:total]
            if struct.unpack_from("<H", frame, total - 2)[0] != crc16(frame[:-2]):
                continue
            body = unstuff(frame[7:-2])
            yield frame[4], body[0], body[1:]

    def _status(self, servo: Servo, params: bytes = b"") -> bytes:
        return packet(servo.id, STATUS, b"\x00" + params)

    def _handle(self, target: int, instruction: int, params: bytes) -> list[bytes]:
        by_id = {s.id: s for s in self.servos.values()}
        if instruction == PING:
            servos = list(by_id.values()) if target == BROADCAST else [by_id[target]] if target in by_id else []
            return [self._status(s, s.read(ADDR["model"], 2) + s.read(ADDR["firmware"], 1)) for s in servos]
        if instruction == READ and target in by_id:
            addr, length = struct.unpack_from("<HH", params)
            return [self._status(by_id[target], by_id[target].read(addr, length))]
        if instruction == WRITE and target in by_id:
            addr = struct.unpack_from("<H", params)[0]
            reply = self._status(by_id[target])  # a new ID takes effect after this reply, as LeRobot expects
            by_id[target].write(addr, params[2:])
            return [reply]
        if instruction == SYNC_READ:
            addr, length = struct.unpack_from("<HH", params)
            return [self._status(by_id[i], by_id[i].read(addr, length)) for i in params[4:] if i in by_id]
        if instruction == SYNC_WRITE:
            addr, length = struct.unpack_from("<HH", params)
            rest = params[4:]
            for k in range(0, len(rest), length + 1):
                if rest[k] in by_id:
                    by_id[rest[k]].write(addr, rest[k + 1:k + 1 + length])
            return []
        return []
