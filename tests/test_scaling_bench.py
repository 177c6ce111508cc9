"""benchmarks/scaling_bench.py --quick end to end: every part runs through the real CLIs and writes its rows;
the numbers are checked for being measured (positive, from the right runs), never for which is faster."""

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "scaling_bench.py"
GPU_RATE = 250.0  # an assumed rate passed on the command line, to check the projection's arithmetic


@pytest.fixture(scope="module")
def bench(tmp_path_factory):
    out = tmp_path_factory.mktemp("scaling")
    env = dict(os.environ, MUJOCO_GL="egl", HF_HUB_OFFLINE="1")
    # its own process group, so that a timeout ends the CLIs it started as well, not only the script
    proc = subprocess.Popen([sys.executable, str(SCRIPT), "--quick", "--out", str(out), "--gpu-samples-per-s",
                             str(GPU_RATE)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                            start_new_session=True)
    try:
        stdout, stderr = proc.communicate(timeout=3600)  # a few minutes on 2 idle cores
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        stdout, stderr = proc.communicate()
        raise AssertionError(f"scaling_bench.py --quick did not finish in an hour:\n{stdout[-3000:]}") from None
    assert proc.returncode == 0, f"{stdout[-3000:]}\n{stderr[-6000:]}"
    return out, json.loads((out / "scaling.json").read_text()), stdout


def test_files_and_progress(bench):
    out, results, stdout = bench
    assert (out / "scaling.md").exists() and not (out / "work").exists()  # scratch removed without --keep-work
    md = (out / "scaling.md").read_text()
    for heading in ("### 1. Generation", "### 2. Training", "### 3. Evaluation", "### 4. The paper preset"):
        assert heading in md
    assert "python benchmarks/scaling_bench.py --quick --out DIR" in md
    m = results["machine"]
    assert m["cpus"] >= 1 and m["torch_threads"] >= 1 and m["platform"]
    assert stdout.count("[scaling] generation:") == 4 and stdout.count("[scaling] training:") == 3
    assert stdout.count("[scaling] evaluation:") == len(results["measured"]["evaluation"]["rows"])


def test_generation_rows_and_merge(bench):
    _, results, _ = bench
    g = results["measured"]["generation"]
    rows = g["rows"]
    assert set(rows) == {"workers_1", "workers_2", "shards_2", "merge", "shards_2_and_merge"}
    for r in rows.values():
        assert r["wall_s"] > 0 and r["episodes_per_s"] > 0 and r["frames_per_s"] > 0
    one = rows["workers_1"]
    assert one["episodes"] == g["episodes"]
    assert rows["merge"]["episodes"] == one["episodes"] and rows["merge"]["frames"] == one["frames"]
    assert rows["workers_2"]["episodes"] == one["episodes"] and rows["shards_2"]["episodes"] == one["episodes"]
    assert [s["episodes"] for s in rows["shards_2"]["per_shard"]] == [(g["episodes"] + 1) // 2, g["episodes"] // 2]
    assert "--shard 0/2" in rows["shards_2"]["command"] and "--shard 1/2" in rows["shards_2"]["command"]


def test_training_rows(bench):
    _, results, _ = bench
    t = results["measured"]["training"]
    assert "--policy.preset=cpu_state" in t["policy_flags"]
    rows = t["rows"]
    assert [(r["processes"], r["threads_per_process"]) for r in rows.values()] == [(1, 1), (2, 1), (1, 2)]
    for r in rows.values():
        assert r["samples_per_s"] > 0 and r["step_s"] > 0 and r["timed_steps"] > 0
        assert r["warmup_steps_excluded"] > 0  # start-up and the first window are not in the rate
        b = r["batch_per_process"]
        assert r["effective_batch_log"] == f"{b} x {r['processes']} = {b * r['processes']}"
    assert "accelerate launch --multi_gpu --num_processes 2" in rows["p2_t1"]["command"]
    assert rows["p2_t1"]["command"].startswith("ACCELERATE_USE_CPU=true OMP_NUM_THREADS=1 ")
    assert rows["p1_t2"]["command"].startswith("OMP_NUM_THREADS=2 ")


def test_evaluation_rows(bench):
    _, results, _ = bench
    e = results["measured"]["evaluation"]
    # --quick: one batch size, with and without async envs (the default sizes take the same code path)
    assert {(r["batch_size"], r["async_envs"]) for r in e["rows"].values()} == {(2, False), (2, True)}
    for r in e["rows"].values():
        assert r["episodes"] == e["episodes"] and r["episodes_per_s"] > 0 and r["env_steps"] > 0
        assert "--env.obs_type=state" in r["command"]


def test_projection_is_marked_and_follows_its_formula(bench):
    out, results, _ = bench
    rend = results["measured"]["rendered_generation"]
    assert rend["s_per_frame"] > 0 and rend["frames"] > 0 and rend["image_size"] == 224
    pc = results["measured"]["paper_policy_cpu"]
    assert pc["samples_per_s"] > 0 and pc["stand_in"]  # --quick trains a small stand-in, not the 263 M model
    p = results["projected"]
    assert p["kind"] == "projected"
    assert p["paper_preset"]["demos"] == 200 and len(p["paper_preset"]["tasks"]) == 8
    assert p["assumed"]["gpu_samples_per_s"] == GPU_RATE and p["assumed"]["gpu_efficiency"] == 1.0
    mi, gen, tr = p["measured_inputs"], p["generation"], p["training"]
    assert mi["render_s_per_frame"] == rend["s_per_frame"] and len(mi["frames_per_task"]) == 8
    assert mi["frames_all_tasks"] > 0 and mi["paper_policy_samples_per_s_1_cpu_thread"] is None  # not a stand-in's
    assert gen["hours_1_process"] > gen["hours_P_processes"] > 0
    expected = 8 * tr["steps"] * tr["batch"] / (8 * GPU_RATE) / 3600
    assert tr["hours"] == pytest.approx(expected) and tr["hours_with_batch_per_gpu"] == pytest.approx(8 * expected)
    assert tr["gpu_samples_per_s_for_24_h"] > 0 and tr["cpu_1_thread_days"] is None
    md = (out / "scaling.md").read_text().split("### 4.")[1]
    assert "**assumed** (`--gpu-samples-per-s`)" in md and "(projected)" in md
