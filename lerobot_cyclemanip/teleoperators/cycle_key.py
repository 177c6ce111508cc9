"""The cycle key: the operator presses it each time a cycle is completed during lerobot-record.

Presses are counted, and the running count is part of the teleoperator's action as `cycle.marks`, so it
lands in the recorded action vector frame by frame (lerobot-record builds dataset columns only from the
robot's features; a separate column cannot be added while recording). `cyclemanip annotate` turns it
into the per-frame `cycle.count` column and removes it from `action`.

Two sources, both optional:
- the keyboard, through pynput, when a desktop session is present (lerobot-record's own listener uses
  the arrows, Esc, n, r and q; the default cycle key `c` collides with none of them);
- a UDP datagram on localhost (`cyclemanip mark-cycle [--port P]`, or a foot pedal script), which works
  over SSH and on headless machines, where lerobot-record's terminal listener owns stdin.
"""

from __future__ import annotations

import logging
import socket
import threading

logger = logging.getLogger(__name__)

DEFAULT_PORT = 50555
MESSAGE = b"cycle"


class CycleKey:
    def __init__(self, key: str | None = "c", udp_port: int | None = DEFAULT_PORT):
        self.key, self.udp_port = key, udp_port
        self._count = 0
        self._lock = threading.Lock()
        self._sock: socket.socket | None = None
        self._thread: threading.Thread | None = None
        self._listener = None

    @property
    def count(self) -> int:
        with self._lock:
            return self._count

    def press(self) -> None:
        with self._lock:
            self._count += 1
        logger.info("cycle mark %d", self._count)

    def start(self) -> None:
        if self.udp_port is not None:
            self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            try:
                self._sock.bind(("127.0.0.1", self.udp_port))
            except OSError as err:
                self._sock.close()
                self._sock = None
                raise OSError(f"cycle key: cannot listen on UDP port {self.udp_port} ({err}); another "
                              "recording may hold it: pass --teleop.cycle_udp_port=<free port> or null") from err
            self._sock.settimeout(0.1)
            self._thread = threading.Thread(target=self._serve, daemon=True, name="cycle-key-udp")
            self._thread.start()
        if self.key:
            self._listener = _start_pynput(self.key, self.press)

    def _serve(self) -> None:
        while self._sock is not None:
            try:
                data, _ = self._sock.recvfrom(64)
            except TimeoutError:
                continue
            except OSError:
                return
            if data.strip() == MESSAGE:
                self.press()

    def stop(self) -> None:
        sock, self._sock = self._sock, None
        if sock is not None:
            sock.close()
        if self._thread is not None:
            self._thread.join(timeout=1)
            self._thread = None
        if self._listener is not None:
            self._listener.stop()
            self._listener = None


def _start_pynput(key: str, on_press):
    """A pynput listener for `key`, or None where pynput cannot capture keys (no desktop session)."""
    from lerobot.utils.keyboard_input import pynput_can_capture

    if not pynput_can_capture():
        logger.info("cycle key '%s': no desktop keyboard capture here; use `cyclemanip mark-cycle`", key)
        return None
    from pynput import keyboard

    def handler(k):
        if getattr(k, "char", None) == key:
            on_press()

    listener = keyboard.Listener(on_press=handler)
    listener.start()
    return listener


def send_mark(port: int = DEFAULT_PORT) -> None:
    """Press the cycle key of a recording running on this machine."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.sendto(MESSAGE, ("127.0.0.1", port))
