"""Running a multi-process `accelerate launch ... lerobot-train` and recognising one PyTorch hang at its end.

On the CPU (gloo), a process of a finished multi-process run sometimes never exits: rank 0 has logged "End of
training" (after `accelerator.end_training()`, the last line of LeRobot's `train`) and exited, and another
rank is stuck in the teardown of `train`'s objects: its Python stack is past `train`, in C++ destructors
(the gloo teardown hangs reported upstream as pytorch/pytorch#75097). Seen in about one launch in three on a
loaded 2-core machine, with stock `diffusion` as with `cyclemanip`; never during training, and everything is
written by then.

`run_launch` waits for such a command. If it is still running `exit_grace_s` after "End of training"
appeared in its log, it has every remaining training process print its Python stack (faulthandler, on
SIGABRT) and, when none of them is still inside `train`, ends the launch and reports `teardown_hang`; a
launch that runs past `timeout_s` otherwise raises with those stacks.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import time
from pathlib import Path

import psutil

END_OF_TRAINING = "End of training"
_IN_TRAIN = re.compile(r'lerobot_train\.py", line \d+ in (train|update_policy)\b')


class LaunchHung(RuntimeError):
    """A launch that did not finish in time while training (not the teardown hang)."""


def _abort_training_processes(proc: subprocess.Popen) -> None:
    try:
        children = psutil.Process(proc.pid).children(recursive=True)
    except psutil.NoSuchProcess:
        return
    for child in children:
        try:
            if any("lerobot" in part for part in child.cmdline()):
                child.send_signal(signal.SIGABRT)  # faulthandler prints its threads' stacks, then it dies
        except psutil.NoSuchProcess:
            pass


def run_launch(cmd: list, log: Path, env: dict, timeout_s: float = 900, exit_grace_s: float = 60) -> dict:
    """Run `cmd` with its output in `log`; {"returncode", "teardown_hang", "stacks"}. Raises LaunchHung."""
    env = dict(env, PYTHONFAULTHANDLER="1")
    log.parent.mkdir(parents=True, exist_ok=True)
    start, ended = time.monotonic(), None
    seen, tail = 0, b""  # what of the log was already searched; the last bytes, for a line split in two reads
    with log.open("w") as out:
        proc = subprocess.Popen([str(c) for c in cmd], stdout=out, stderr=subprocess.STDOUT, env=env,
                                start_new_session=True)  # its own group: every process can be ended at once
        while proc.poll() is None:
            time.sleep(1)
            if ended is None:  # only what the log gained since the last look: a long run's log is large
                with log.open("rb") as f:
                    f.seek(seen)
                    new = f.read()
                seen += len(new)
                if END_OF_TRAINING.encode() in tail + new:
                    ended = time.monotonic()
                tail = (tail + new)[-len(END_OF_TRAINING):]
            late = ended is not None and time.monotonic() - ended > exit_grace_s
            if not late and time.monotonic() - start <= timeout_s:
                continue
            size = log.stat().st_size
            _abort_training_processes(proc)
            time.sleep(5)
            try:
                os.killpg(proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            proc.wait()
            out.flush()
            stacks = log.read_text(errors="replace")[size:]
            if late and not _IN_TRAIN.search(stacks):
                return {"returncode": 0, "teardown_hang": True, "stacks": stacks}
            raise LaunchHung(f"{' '.join(map(str, cmd))} did not finish in {timeout_s:.0f} s; the training "
                             f"processes' stacks (log: {log}):\n{stacks[-12000:]}")
    return {"returncode": proc.returncode, "teardown_hang": False, "stacks": ""}
