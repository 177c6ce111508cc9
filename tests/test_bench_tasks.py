"""Every one of the eight tasks through the bench (`cyclemanip bench --tasks all --preset smoke_tasks`): its
state-only dataset, a 2-step `lerobot-train` of the cyclemanip policy on its object state and a 1-episode
`cyclemanip eval` in its own env, then the results table in the paper's layout. Sizes are toys: it checks that
each task's object state, policy and evaluator fit together, not what is learned (tests/test_bench.py covers
validation, resume and the other methods on two tasks)."""

import hashlib
import json
import os
import shlex
import subprocess
import sys
from pathlib import Path

from gym_cyclemanip.environment_state import environment_state_names
from lerobot_cyclemanip.bench.presets import ALL_TASKS

BIN = Path(sys.executable).parent


def test_every_task_trains_and_evaluates_from_its_object_state(tmp_path):
    out = tmp_path / "bench"
    run = subprocess.run([str(BIN / "cyclemanip"), "bench", "--tasks", "all", "--methods", "cyclemanip",
                          "--preset", "smoke_tasks", "--out", str(out)], capture_output=True, text=True,
                         env=dict(os.environ, MUJOCO_GL="egl", HF_HUB_OFFLINE="1"), timeout=1800)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    rows = json.loads((out / "results.json").read_text())
    assert [r["task"] for r in rows] == list(ALL_TASKS) and {r["method"] for r in rows} == {"cyclemanip"}
    log = (out / "datasets" / "generate.log").read_text()
    for task in ALL_TASKS:  # one dataset per task, named after it, each summarised in the generate's log
        record = json.loads((out / "datasets" / task / "meta" / "cyclemanip.json").read_text())
        assert record["plan"]["task"] == task and record["plan"]["repo_id"] == f"local/bench_{task}"
        assert f"{task}: 2 episodes" in log
    morse = json.loads((out / "datasets" / "morse_tapping" / "meta" / "cyclemanip.json").read_text())
    assert [e["target_cycles"] for e in morse["episodes"]] == [9, 9]  # SOS is 9 taps whatever --cycles says
    for r in rows:
        assert r["episodes"] == 1 and r["training_steps"] == 2 and sum(r["outcomes"].values()) == 1
        assert r["obs"].startswith("object state") and 0 <= r["success_rate"] <= 100
        # the task's own object state, from its dataset into the policy's inputs
        info = json.loads((out / "datasets" / r["task"] / "meta" / "info.json").read_text())
        width = len(environment_state_names(r["task"]))
        assert info["features"]["observation.environment_state"]["shape"] == [width]
        config = json.loads((out / "train" / r["task"] / "cyclemanip" / "checkpoints" / "000002" /
                             "pretrained_model" / "config.json").read_text())
        assert config["input_features"]["observation.environment_state"]["shape"] == [width]
        report = json.loads((out / "eval" / r["task"] / "cyclemanip" / "cycle_reports.jsonl").read_text())
        assert report["task"] == r["task"] and report["seed"] == 1000
    # the eight datasets came from one `cyclemanip generate` sharing its workers; each records the command that
    # makes it alone, and that command (into another root) writes it again, file for file
    alone = tmp_path / "alone"
    command = json.loads((out / "datasets" / "morse_tapping" / "meta" / "cyclemanip.json").read_text())["command"]
    argv = shlex.split(command)
    assert argv[argv.index("--task") + 1] == "morse_tapping" and argv[argv.index("--root") + 1] == str(
        out / "datasets" / "morse_tapping")
    argv[argv.index("--root") + 1] = str(alone)
    one = subprocess.run([str(BIN / argv[0]), *argv[1:]], capture_output=True, text=True,
                         env=dict(os.environ, MUJOCO_GL="egl"))
    assert one.returncode == 0, one.stderr[-3000:]

    def digests(root):
        return {p.relative_to(root): hashlib.md5(p.read_bytes()).hexdigest() for p in (root / "data").rglob("*")
                if p.is_file()}

    assert digests(alone) == digests(out / "datasets" / "morse_tapping") != {}
    # the paper's Table 1 layout: the eight tasks as columns in its order, then the average over all eight
    text = (out / "results.md").read_text()
    assert "| method | " + " | ".join(ALL_TASKS) + " | average |" in text
    line = next(x for x in text.splitlines() if x.startswith("| cyclemanip |"))
    cells = [c.strip() for c in line.strip().strip("|").split("|")]
    assert cells[1:-1] == [f"{r['success_rate']:.1f} / {r['cycle_deviation']:.2f}" for r in rows]
    mean = lambda key: sum(r[key] for r in rows) / len(rows)  # noqa: E731
    assert cells[-1] == f"{mean('success_rate'):.1f} / {mean('cycle_deviation'):.2f}"  # all eight: no "(k of 8)"
