"""One BrainCo Revo2 dexterous hand (6 active DoF) through bc-stark-sdk over Modbus RTU (USB-RS485).

Positions are normalised to [0, 1] in the features (the SDK's unified range is 0..1000: 0 open,
1000 closed; the authors drive them at speed 1000 in the Normalized finger unit mode,
notes/reference-implementation.md §5.1). The SDK is asynchronous; this class runs its calls on a private
event loop thread so that LeRobot's synchronous robot loop can use it.
"""

from __future__ import annotations

import asyncio
import threading

import numpy as np

from lerobot_cyclemanip.robots.piper_common import require_sdk

FINGERS = ("thumb_flex", "thumb_rot", "index", "middle", "ring", "pinky")
SPEED = 1000  # the SDK's full speed, as the authors used
TIMEOUT_S = 2.0


def hand_names(prefix: str = "") -> list[str]:
    return [f"{prefix}hand_{f}.pos" for f in FINGERS]


class Revo2Hand:
    def __init__(self, port: str, slave_id: int, baudrate: int = 460800, prefix: str = ""):
        self.port, self.slave_id, self.baudrate = port, slave_id, baudrate
        self.names = hand_names(prefix)
        self._sdk = None
        self._ctx = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None

    @property
    def is_connected(self) -> bool:
        return self._ctx is not None

    def _call(self, coro_fn, *args):
        """Run one SDK coroutine on the hand's loop and wait for it."""
        async def run():
            result = coro_fn(*args)
            return await result if hasattr(result, "__await__") else result
        return asyncio.run_coroutine_threadsafe(run(), self._loop).result(TIMEOUT_S)

    def connect(self) -> None:
        self._sdk = require_sdk("bc_stark_sdk.main_mod", "revo2", "The Revo2 hand")
        rates = {115200: "Baud115200", 460800: "Baud460800", 1000000: "Baud1Mbps"}
        if self.baudrate not in rates:
            raise ValueError(f"Revo2 baudrate {self.baudrate} is not one of {sorted(rates)}")
        self._loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self._loop.run_forever, daemon=True, name=f"revo2-{self.port}")
        self._thread.start()
        try:
            self._ctx = self._call(self._sdk.modbus_open, self.port, getattr(self._sdk.Baudrate, rates[self.baudrate]))
            self._call(self._ctx.set_finger_unit_mode, self.slave_id, self._sdk.FingerUnitMode.Normalized)
            self.read()  # the hand answers, or this raises
        except Exception as err:
            self._stop_loop()
            self._ctx = None
            raise ConnectionError(f"Revo2 hand on {self.port} (slave id {self.slave_id:#x}) does not answer: {err}. "
                                  "Check the USB-RS485 adapter's port and the hand's slave id "
                                  "(the authors: left /dev/ttyUSB1 0x7e, right /dev/ttyUSB0 0x7f).") from err

    def read(self) -> np.ndarray:
        status = self._call(self._ctx.get_motor_status, self.slave_id)
        return np.asarray(status.positions, dtype=float)[:6] / 1000.0

    def command(self, positions01: np.ndarray) -> np.ndarray:
        """Clip to [0, 1], send at full speed; returns what was sent."""
        p = np.clip(np.asarray(positions01, dtype=float), 0.0, 1.0)
        ticks = [int(round(v * 1000)) for v in p]
        self._call(self._ctx.set_finger_positions_and_speeds, self.slave_id, ticks, [SPEED] * 6)
        return p

    def disconnect(self) -> None:
        if self._ctx is not None:
            try:
                self._call(self._ctx.close)
            finally:
                self._ctx = None
                self._stop_loop()

    def _stop_loop(self) -> None:
        if self._loop is not None:
            self._loop.call_soon_threadsafe(self._loop.stop)
            self._thread.join(timeout=2)
            self._loop.close()
            self._loop = None
