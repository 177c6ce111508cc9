"""lerobot_cyclemanip.launch_watch tells PyTorch's gloo teardown hang (a worker alive after "End of training",
no longer inside LeRobot's `train`) from a hang during training, with real processes shaped like a launch:
a launcher process whose worker is a `lerobot_train.py` script."""

import os
import sys
import textwrap

import psutil
import pytest

from lerobot_cyclemanip.launch_watch import LaunchHung, run_launch

WORKER = """
import sys, time

def update_policy():
    time.sleep(600)

def train():
    print("step:1", flush=True)
    if sys.argv[1] == "hang_in_training":
        update_policy()
    print("INFO End of training", flush=True)

def main():
    train()
    time.sleep(600)  # past train(), as in the gloo teardown hang

main()
"""

LAUNCHER = """
import subprocess, sys
sys.exit(subprocess.call([sys.executable, sys.argv[1], sys.argv[2]]))
"""


@pytest.fixture
def scripts(tmp_path):
    (tmp_path / "lerobot_train.py").write_text(textwrap.dedent(WORKER))
    (tmp_path / "launcher.py").write_text(textwrap.dedent(LAUNCHER))
    return tmp_path


def _cmd(scripts, mode):
    return [sys.executable, scripts / "launcher.py", scripts / "lerobot_train.py", mode]


def _alive(pattern: str) -> list:
    return [p for p in psutil.process_iter(["cmdline"]) if pattern in " ".join(p.info["cmdline"] or [])]


def test_a_worker_hung_after_training_is_ended_and_reported(scripts):
    result = run_launch(_cmd(scripts, "teardown"), scripts / "launch.log", dict(os.environ), timeout_s=120, exit_grace_s=3)
    assert result["teardown_hang"] is True and result["returncode"] == 0
    assert " in main" in result["stacks"] and " in train" not in result["stacks"]  # where it was stuck
    assert not _alive(str(scripts / "lerobot_train.py"))  # nothing left running
    assert "End of training" in (scripts / "launch.log").read_text()


def test_a_hang_during_training_raises_with_the_stack(scripts):
    with pytest.raises(LaunchHung, match="did not finish in 5 s") as err:
        run_launch(_cmd(scripts, "hang_in_training"), scripts / "launch.log", dict(os.environ), timeout_s=5, exit_grace_s=3)
    assert "in update_policy" in str(err.value) and "in train" in str(err.value)
    assert not _alive(str(scripts / "lerobot_train.py"))


def test_a_launch_that_exits_is_returned_as_it_ended(scripts, tmp_path):
    (tmp_path / "quick.py").write_text("import sys\nprint('End of training')\nsys.exit(3)\n")
    result = run_launch([sys.executable, tmp_path / "quick.py"], tmp_path / "q.log", dict(os.environ), timeout_s=60)
    assert result == {"returncode": 3, "teardown_hang": False, "stacks": ""}
