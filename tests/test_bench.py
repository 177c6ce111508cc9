"""`cyclemanip bench --preset smoke` end to end (the real generate, lerobot-train, cyclemanip eval), its
outputs, and resuming: what is finished is reused. It asserts nothing about success rates."""

import json
import os
import subprocess
import sys
from pathlib import Path

BIN = Path(sys.executable).parent


def bench(out, *extra):
    return subprocess.run([str(BIN / "cyclemanip"), "bench", "--tasks", "bottle_shaking,block_hammering", "--methods",
                           "cyclemanip,cyclemanip_diffusion,act", "--preset", "smoke", "--out", str(out), *extra],
                          capture_output=True, text=True, env=dict(os.environ, MUJOCO_GL="egl", HF_HUB_OFFLINE="1"),
                          timeout=1800)


def test_smoke_bench_writes_results_plots_and_resumes(tmp_path):
    out = tmp_path / "bench"
    first = bench(out)
    assert first.returncode == 0, first.stdout[-3000:] + first.stderr[-3000:]
    rows = json.loads((out / "results.json").read_text())
    # the diffusion-head row runs on bottle shaking only; rows keep the task-then-method order
    assert [(r["task"], r["method"]) for r in rows] == [
        ("bottle_shaking", "cyclemanip"), ("bottle_shaking", "cyclemanip_diffusion"), ("bottle_shaking", "act"),
        ("block_hammering", "cyclemanip"), ("block_hammering", "act")]
    for r in rows:
        assert r["episodes"] == 2 and r["training_steps"] == 4 and 0 <= r["success_rate"] <= 100
        assert r["cycle_deviation"] >= 0 and sorted(r["per_n"]) == ["1", "2"]
        assert sum(r["outcomes"].values()) == r["episodes"]
        assert r["preset"] == "smoke" and r["obs"].startswith("object state")
    assert [r["head"] for r in rows[:3]] == ["regression", "diffusion", "act"]
    assert "| bottle_shaking | act | act |" in (out / "results.md").read_text()
    assert "| never handled the object |" in (out / "results.md").read_text()
    assert "runs only on bottle_shaking: not on block_hammering" in first.stdout
    # the datasets: state only (no video, no cloud), half of the episodes noise-injected
    gen = json.loads((out / "datasets" / "block_hammering" / "meta" / "cyclemanip.json").read_text())
    assert gen["state_only"] and sum(e["noisy"] for e in gen["episodes"]) == 4
    info = json.loads((out / "datasets" / "block_hammering" / "meta" / "info.json").read_text())
    assert "observation.environment_state" in info["features"] and "observation.point_cloud" not in info["features"]
    cfg = json.loads((out / "train" / "block_hammering" / "cyclemanip" / "checkpoints" / "000004" /
                      "pretrained_model" / "config.json").read_text())
    assert cfg["high_overhead_key"] == "observation.environment_state" and cfg["head"] == "regression"
    eff = json.loads((out / "efficiency.json").read_text())
    assert set(eff) == {"cyclemanip", "cyclemanip_diffusion", "act"}
    assert all(e["select_action_ms"] > 0 for e in eff.values())
    assert all(e["params"] and e["peak_rss_mb"] > 0 for e in eff.values())
    for name in ("success_by_n", "confusion", "loss_curves", "progress_accuracy"):
        assert (out / "plots" / f"{name}.png").stat().st_size > 5000
    assert list((out / "eval" / "bottle_shaking" / "cyclemanip" / "videos").rglob("*.mp4"))
    settings = json.loads((out / "settings.json").read_text())
    assert settings["preset"] == "smoke" and "--policy.type=act" in settings["flags"]["act"]

    # Rerun: everything finished is reused; a deleted evaluation is redone, and only it.
    ckpt = out / "train" / "bottle_shaking" / "cyclemanip" / "checkpoints" / "000004" / "pretrained_model"
    stamp = (ckpt / "model.safetensors").stat().st_mtime
    (out / "eval" / "bottle_shaking" / "act" / "cycle_metrics.json").unlink()
    second = bench(out)
    assert second.returncode == 0, second.stderr[-3000:]
    assert "[bench] training" not in second.stdout and "[bench] generating" not in second.stdout
    assert "[bench] evaluating act on bottle_shaking" in second.stdout and "evaluating cyclemanip " not in second.stdout
    assert (ckpt / "model.safetensors").stat().st_mtime == stamp

    # Other settings in the same folder: refused, nothing touched.
    third = subprocess.run([str(BIN / "cyclemanip"), "bench", "--tasks", "bottle_shaking", "--preset", "cpu",
                            "--out", str(out)], capture_output=True, text=True)
    assert third.returncode != 0 and "other settings" in third.stderr


def test_outcomes_separate_grasping_from_counting():
    from lerobot_cyclemanip.bench import outcome

    def report(counted, success=False, lifted=True):
        return {"target_cycles": 3, "counted_cycles": counted, "success": success, "details": {"lifted": lifted}}

    assert outcome(report(3, success=True)) == "success"
    assert outcome(report(0, lifted=False)) == "never handled the object"
    assert outcome(report(2)) == "too few cycles"
    assert outcome(report(5)) == "too many cycles"
    assert outcome(report(3)) == "right count, end condition not met"
