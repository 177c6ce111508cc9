"""A simulated serial device on a pseudo-terminal: the base of the simulated Revo2 hand (Modbus RTU) and
the simulated Dynamixel chain, so the real SDKs can open `device.port` as if it were a USB serial port.

A subclass parses requests out of the receive buffer in `answer` (consuming what it parsed) and returns
its replies; `tick` advances its own state (a finger moving) at least every `poll_s`.
"""

from __future__ import annotations

import os
import select
import sys
import threading
import time
import tty


# dynamixel-sdk waits for a reply in a busy Python loop that holds the GIL, and this device answers from a
# thread of the same interpreter when a test runs both in one process: with Python's default 5 ms switch interval, the few hand-offs a reply
# needs can outlast the Dynamixel SDK's 34 ms packet timeout on a loaded machine ("There is no status
# packet!"). While any simulated device runs, the interpreter switches threads every 0.2 ms instead.
SWITCH_INTERVAL_S = 0.0002
_running = 0
_saved_interval = sys.getswitchinterval()
_lock = threading.Lock()


class PtyDevice:
    poll_s = 0.05

    def __init__(self, name: str):
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        self.port = os.ttyname(self._slave)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True, name=name)

    def answer(self, buf: bytearray) -> list[bytes]:
        raise NotImplementedError

    def tick(self, dt: float) -> None:
        """Advance the device's state by dt seconds (default: nothing moves by itself)."""

    def start(self):
        global _running, _saved_interval
        with _lock:
            if _running == 0:
                _saved_interval = sys.getswitchinterval()
                sys.setswitchinterval(min(_saved_interval, SWITCH_INTERVAL_S))
            _running += 1
        self._thread.start()
        return self

    def stop(self) -> None:
        global _running
        self._stop.set()
        self._thread.join(timeout=2)
        with _lock:
            _running -= 1
            if _running == 0:
                sys.setswitchinterval(_saved_interval)
        os.close(self._master)
        os.close(self._slave)

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()

    def _run(self) -> None:
        buf, last = bytearray(), time.perf_counter()
        while not self._stop.is_set():
            ready, _, _ = select.select([self._master], [], [], self.poll_s)
            now = time.perf_counter()
            self.tick(now - last)
            last = now
            if not ready:
                continue
            try:
                buf += os.read(self._master, 4096)
            except OSError:
                continue
            for reply in self.answer(buf):
                os.write(self._master, reply)
