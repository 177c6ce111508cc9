"""`cyclemanip bench --preset smoke` end to end (the real generate, lerobot-train, cyclemanip eval), its
outputs, and resuming: what is finished is reused. It asserts nothing about success rates.

The smoke run trains the cyclemanip diffusion head on bottle shaking and LeRobot's ACT on block hammering (each
restricted to one task by the preset, so that the run trains twice): two rows, the cyclemanip family and a stock
policy, in the two-task layout with a gap in each row. The regression
head, the cpu preset's default, is trained and evaluated through the same lerobot-train / lerobot-eval by
tests/test_policy_state.py."""

import json
import os
import signal
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from lerobot_cyclemanip.bench.presets import METHODS, PRESETS, method_flags
from lerobot_policy_cyclemanip.lr_schedule import cosine_horizon_factor

BIN = Path(sys.executable).parent


BENCH = ["bench", "--tasks", "bottle_shaking,block_hammering", "--methods", "cyclemanip_diffusion,act", "--preset",
         "smoke"]
ENV = dict(os.environ, MUJOCO_GL="egl", HF_HUB_OFFLINE="1")


def bench(out, *extra):
    return subprocess.run([str(BIN / "cyclemanip"), *BENCH, "--out", str(out), *extra], capture_output=True, text=True,
                          env=ENV, timeout=1800)


def test_smoke_bench_writes_results_plots_and_resumes(tmp_path):
    out = tmp_path / "bench"
    # A run cut off as a session's end cuts it (the bench and its children killed, here once its datasets are
    # written) still counts in the folder's cost: its invocation file keeps its wall time up to its last beat.
    cut = subprocess.Popen([str(BIN / "cyclemanip"), *BENCH, "--out", str(out)], stdout=subprocess.DEVNULL,
                           stderr=subprocess.DEVNULL, env=ENV, start_new_session=True)
    deadline = time.time() + 900
    while "datasets/generate" not in ((out / "timeline.jsonl").read_text() if (out / "timeline.jsonl").exists() else ""):
        assert cut.poll() is None and time.time() < deadline, "the bench ended before its datasets were written"
        time.sleep(0.2)
    os.killpg(cut.pid, signal.SIGKILL)
    cut.wait()
    beat = json.loads(next((out / "invocations").glob("*.json")).read_text())
    assert beat["seconds"] > 0 and not beat["finished"]
    first = bench(out)  # reuses the datasets: a resume
    assert first.returncode == 0, first.stdout[-3000:] + first.stderr[-3000:]
    rows = json.loads((out / "results.json").read_text())
    # each method runs on its one task; rows keep the task-then-method order
    assert [(r["task"], r["method"]) for r in rows] == [
        ("bottle_shaking", "cyclemanip_diffusion"), ("block_hammering", "act")]
    for r in rows:
        # the preset's per_task gives block hammering its own steps (every method of that task)
        assert r["training_steps"] == {"bottle_shaking": 4, "block_hammering": 6}[r["task"]]
        assert r["episodes"] == 2 and 0 <= r["success_rate"] <= 100
        assert r["cycle_deviation"] >= 0 and sorted(r["per_n"]) == ["1", "2"]
        assert sum(r["outcomes"].values()) == r["episodes"]
        assert r["preset"] == "smoke" and r["obs"].startswith("object state")
    assert [r["head"] for r in rows] == ["diffusion", "act"]
    assert "| block_hammering | act | act |" in (out / "results.md").read_text()
    assert "| never handled the object |" in (out / "results.md").read_text()
    assert "cyclemanip_diffusion runs only on bottle_shaking: not on block_hammering" in first.stdout
    assert "act runs only on block_hammering: not on bottle_shaking" in first.stdout
    # the datasets: state only (no video, no cloud), half of the episodes noise-injected
    gen = json.loads((out / "datasets" / "block_hammering" / "meta" / "cyclemanip.json").read_text())
    assert gen["state_only"] and sum(e["noisy"] for e in gen["episodes"]) == 4
    # made by one generate for both tasks, each card's command makes that dataset alone
    assert "--task block_hammering " in gen["command"] and "bottle_shaking" not in gen["command"]
    assert f"--root {out / 'datasets' / 'block_hammering'}" in gen["command"]
    assert "--repo-id local/bench_block_hammering" in gen["command"]
    info = json.loads((out / "datasets" / "block_hammering" / "meta" / "info.json").read_text())
    assert "observation.environment_state" in info["features"] and "observation.point_cloud" not in info["features"]
    cfg = json.loads((out / "train" / "bottle_shaking" / "cyclemanip_diffusion" / "checkpoints" / "000004" /
                      "pretrained_model" / "config.json").read_text())
    assert cfg["high_overhead_key"] == "observation.environment_state" and cfg["head"] == "diffusion"
    # every method stops at half the horizon of its cosine (1 warm-up step, horizon 8): the optimizer's rate
    # after 4 steps, as lerobot-train saved it, is the cosine's value there, not the annealed end of the run
    for task, method, peak in (("bottle_shaking", "cyclemanip_diffusion", 3e-4), ("block_hammering", "act", 3e-4)):
        state = out / "train" / task / method / "checkpoints" / "000004" / "training_state"
        lr = json.loads((state / "optimizer_param_groups.json").read_text())[0]["lr"]
        assert lr == pytest.approx(peak * cosine_horizon_factor(4, 1, 8)) and lr > 0.5 * peak, method
    eff = json.loads((out / "efficiency.json").read_text())
    assert set(eff) == {"cyclemanip_diffusion", "act"}
    assert all(e["select_action_ms"] > 0 for e in eff.values())
    assert all(e["params"] and e["peak_rss_mb"] > 0 for e in eff.values())
    for name in ("success_by_n", "confusion", "loss_curves", "progress_accuracy"):
        assert (out / "plots" / f"{name}.png").stat().st_size > 5000
    assert list((out / "eval" / "bottle_shaking" / "cyclemanip_diffusion" / "videos").rglob("*.mp4"))
    settings = json.loads((out / "settings.json").read_text())
    assert settings["preset"] == "smoke" and "--policy.type=act" in settings["flags"]["act"]
    # Every method here smooths chunks, so each training chose its ensemble coefficient on the validation
    # seeds (disjoint from the evaluation seeds) and was evaluated with the chosen one.
    for r in rows:
        v = r["validation"]
        assert [c["temporal_ensemble_coeff"] for c in v["candidates"]] == [0.01, -1.0] and v["trained"] == 0.01
        assert v["seeds"] == [3000, 3001] and r["temporal_ensemble_coeff"] == v["chosen"]
        best = max(c["success_rate"] for c in v["candidates"])
        assert next(c for c in v["candidates"] if c["temporal_ensemble_coeff"] == v["chosen"])["success_rate"] == best
        folder = out / "validation" / r["task"] / r["method"]
        for c in v["candidates"]:
            reps = [json.loads(line) for line in
                    (folder / f"coeff_{c['temporal_ensemble_coeff']:g}" / "cycle_reports.jsonl").read_text().splitlines()]
            assert sorted(x["seed"] for x in reps)[:2] == [3000, 3001]
        execution = json.loads((out / "eval" / r["task"] / r["method"] / "execution.json").read_text())
        assert execution == {"temporal_ensemble_coeff": v["chosen"], "episodes": 2, "seed": 1000}
        # ... and, where that choice is not the trained execution, evaluated again as trained on the same seeds
        t, again = r["as_trained"], out / "eval_as_trained" / r["task"] / r["method"]
        assert t["temporal_ensemble_coeff"] == 0.01 and sum(t["outcomes"].values()) == 2
        assert t["separate_evaluation"] == (v["chosen"] != 0.01) == again.exists()
        if again.exists():
            assert json.loads((again / "execution.json").read_text()) == {
                "temporal_ensemble_coeff": 0.01, "episodes": 2, "seed": 1000}
            assert sorted(json.loads(line)["seed"] for line in
                          (again / "cycle_reports.jsonl").read_text().splitlines()) == [1000, 1001]
        else:
            assert t["success_rate"] == r["success_rate"] and t["outcomes"] == r["outcomes"]
    text = (out / "results.md").read_text()
    assert "ensemble coeff" in text and "| execution | Suc (%) | Cyc |" in text
    assert text.count("(as trained") == len(rows)  # one row as trained per policy, whatever was chosen
    # the paper's layout: tasks as columns, one row per method, the average over the tasks it ran on
    assert "| method | bottle_shaking | block_hammering | average |" in text
    diff = rows[0]
    assert (f"| cyclemanip_diffusion | {diff['success_rate']:.1f} / {diff['cycle_deviation']:.2f} | - | "
            f"{diff['success_rate']:.1f} / {diff['cycle_deviation']:.2f} (1 of 2 tasks) |") in text
    stock = rows[1]
    assert (f"| act | - | {stock['success_rate']:.1f} / {stock['cycle_deviation']:.2f} | "
            f"{stock['success_rate']:.1f} / {stock['cycle_deviation']:.2f} (1 of 2 tasks) |") in text
    # the run's cost: one timeline entry per child process (with its wall time), summed per kind of step
    timeline = [json.loads(line) for line in (out / "timeline.jsonl").read_text().splitlines()]
    steps = [e["step"] for e in timeline]
    # both datasets in one generate (its start-up paid once), each training and evaluation its own process
    assert steps.count("datasets/generate") == 1 and steps.count("train/block_hammering/act") == 1
    assert steps.count("eval/bottle_shaking/cyclemanip_diffusion") == 1 and steps[-1] == "run"
    assert all(e["seconds"] > 0 and e["exit"] == 0 for e in timeline)
    cost = json.loads((out / "cost.json").read_text())
    assert cost["invocations"] == 2 and cost["cut_off"] == 1  # the cut-off one and this one
    assert cost["wall_s"] >= max(e["seconds"] for e in timeline[:-1]) + beat["seconds"]
    assert {"datasets", "train", "validation", "eval"} <= set(cost["step_s"])
    trainings = [e["seconds"] for e in timeline if e["step"].startswith("train/")]
    assert len(trainings) == 2 and cost["step_s"]["train"] == pytest.approx(sum(trainings))
    assert "What this folder's run cost:" in text and "1 of them cut off" in text

    # Rerun: everything finished is reused; a deleted evaluation is redone, and only it. A folder whose
    # evaluation-only settings differ is accepted (its evaluations record what they ran with).
    settings["settings"]["ensemble_candidates"] = []
    (out / "settings.json").write_text(json.dumps(settings))
    ckpt = out / "train" / "bottle_shaking" / "cyclemanip_diffusion" / "checkpoints" / "000004" / "pretrained_model"
    stamp = (ckpt / "model.safetensors").stat().st_mtime
    (out / "eval" / "block_hammering" / "act" / "cycle_metrics.json").unlink()
    second = bench(out, "--extrapolate", "9-10")
    assert second.returncode == 0, second.stderr[-3000:]
    assert "[bench] training" not in second.stdout and "[bench] generating" not in second.stdout
    assert "validating" not in second.stdout
    assert first.stdout.count("select_action latency") == 2 and "latency" not in second.stdout  # checkpoints unchanged
    assert json.loads((out / "efficiency.json").read_text()) == eff
    assert "[bench] evaluating act on block_hammering" in second.stdout and "evaluating cyclemanip_diffusion " not in second.stdout
    assert (ckpt / "model.safetensors").stat().st_mtime == stamp
    # the resume's own steps are only what it redid; the cost now spans both invocations
    redone = [json.loads(line)["step"] for line in (out / "timeline.jsonl").read_text().splitlines()][len(timeline):]
    assert redone[0] == "eval/block_hammering/act" and "run" in redone
    assert not [s for s in redone if s.split("/")[0] in ("datasets", "train", "validation")]
    assert json.loads((out / "cost.json").read_text())["invocations"] == 3
    # ... and every trained policy evaluated at N = 9, 10, which no dataset commanded
    extra = json.loads((out / "extrapolate" / "9-10" / "results.json").read_text())
    assert [(r["task"], r["method"]) for r in extra] == [(r["task"], r["method"]) for r in rows]
    for r in extra:
        assert r["episodes"] == 2 and sorted(r["per_n"]) == ["10", "9"] and r["cycles"] == [9, 10]
        reports = [json.loads(line) for line in (out / "extrapolate" / "9-10" / r["task"] / r["method"] /
                                                 "cycle_reports.jsonl").read_text().splitlines()]
        assert sorted(x["target_cycles"] for x in reports)[:2] == [9, 10]
    text = (out / "extrapolate" / "9-10" / "results.md").read_text()
    assert "| N = 9 | N = 10 |" in text and "nearest trained count" in text
    # a task that cannot make 12 cycles is refused before anything runs, with the reason
    refused = subprocess.run([str(BIN / "cyclemanip"), "bench", "--tasks", "bottle_shaking,carrot_cutting",
                              "--preset", "smoke", "--out", str(tmp_path / "refused"), "--extrapolate", "9-12"],
                             capture_output=True, text=True)
    assert refused.returncode != 0 and "carrot_cutting allows at most 8 cycles" in refused.stderr
    assert not (tmp_path / "refused").exists()

    # Rerunning one task and method reuses everything, and the report keeps the folder's other rows.
    one = subprocess.run([str(BIN / "cyclemanip"), "bench", "--tasks", "block_hammering", "--methods", "act",
                          "--preset", "smoke", "--out", str(out)], capture_output=True, text=True, env=ENV, timeout=1800)
    assert one.returncode == 0, one.stderr[-3000:]
    assert "[bench] training" not in one.stdout and "[bench] evaluating" not in one.stdout
    assert "latency" not in one.stdout  # both checkpoints unchanged: their efficiency entries are kept
    kept = json.loads((out / "results.json").read_text())
    assert [(r["task"], r["method"]) for r in kept] == [("block_hammering", "act"),
                                                        ("bottle_shaking", "cyclemanip_diffusion")]
    assert kept[1]["success_rate"] == rows[0]["success_rate"] and kept[1]["outcomes"] == rows[0]["outcomes"]
    assert set(json.loads((out / "efficiency.json").read_text())) == {"cyclemanip_diffusion", "act"}
    assert "| method | block_hammering | bottle_shaking | average |" in (out / "results.md").read_text()

    # Other settings in the same folder: refused, nothing touched.
    third = subprocess.run([str(BIN / "cyclemanip"), "bench", "--tasks", "bottle_shaking", "--preset", "cpu",
                            "--out", str(out)], capture_output=True, text=True)
    assert third.returncode != 0 and "other settings" in third.stderr
    # A per_task change (one task's own data or steps) is accepted where that task has nothing in the folder
    # yet, and refused, naming the task and its folders, where it has: as if this folder's bottle shaking had
    # been made with 3 demonstrations and a roller-rolling change were made since (roller has no folders).
    made_with = json.loads((out / "settings.json").read_text())
    made_with["settings"]["per_task"] = {**made_with["settings"]["per_task"], "roller_rolling": {"demos": 5}}
    (out / "settings.json").write_text(json.dumps(made_with))
    accepted = bench(out)
    assert accepted.returncode == 0, accepted.stderr[-3000:]
    assert "[bench] training" not in accepted.stdout and "[bench] generating" not in accepted.stdout
    as_run = (out / "settings.json").read_text()
    made_with["settings"]["per_task"]["bottle_shaking"] = {"demos": 3}
    (out / "settings.json").write_text(json.dumps(made_with))
    fourth = bench(out)
    assert fourth.returncode != 0 and "holds bottle_shaking made with other per-task settings" in fourth.stderr
    assert "datasets/bottle_shaking" in fourth.stderr and "train/bottle_shaking" in fourth.stderr
    assert json.loads((out / "settings.json").read_text()) == made_with  # nothing was changed
    (out / "settings.json").write_text(as_run)

    # `cyclemanip export`: the final checkpoint, executed as validated, its weights in float16, loadable
    shipped = tmp_path / "shipped" / "bottle_shaking"

    def export(*extra):
        return subprocess.run([str(BIN / "cyclemanip"), "export", "--bench", str(out), "--task", "bottle_shaking",
                               "--method", "cyclemanip_diffusion", "--out", str(shipped), "--half", *extra],
                              capture_output=True, text=True)

    done = export()
    assert done.returncode == 0, done.stderr[-3000:]
    choice = json.loads((out / "validation" / "bottle_shaking" / "cyclemanip_diffusion" / "choice.json").read_text())
    assert json.loads((shipped / "config.json").read_text())["temporal_ensemble_coeff"] == choice["chosen"]
    from safetensors.torch import load_file

    from lerobot_policy_cyclemanip.modeling_cyclemanip import CycleManipPolicy

    full = load_file(str(ckpt / "model.safetensors"))
    half = load_file(str(shipped / "model.safetensors"))
    assert half.keys() == full.keys() and {str(t.dtype) for t in half.values()} <= {"torch.float16", "torch.int64"}
    assert (shipped / "model.safetensors").stat().st_size < 0.6 * (ckpt / "model.safetensors").stat().st_size
    loaded = CycleManipPolicy.from_pretrained(shipped).state_dict()  # lerobot-eval's loading path
    for key, weight in full.items():
        assert loaded[key].dtype == weight.dtype and (loaded[key] == weight.half().to(weight.dtype)).all(), key
    assert all((f.stat().st_mode & 0o777) == 0o644 for f in shipped.glob("*.safetensors"))  # readable by all
    kept = export()
    assert kept.returncode != 0 and "--overwrite" in kept.stderr
    # a task with its own steps (the preset's per_task) exports its own final checkpoint
    own = subprocess.run([str(BIN / "cyclemanip"), "export", "--bench", str(out), "--task", "block_hammering",
                          "--method", "act", "--out", str(tmp_path / "shipped" / "block_hammering")],
                         capture_output=True, text=True)
    assert own.returncode == 0, own.stderr[-2000:]
    assert json.loads((tmp_path / "shipped" / "block_hammering" / "config.json").read_text())["pretrained_path"].endswith(
        "act/checkpoints/000006/pretrained_model")
    assert export("--overwrite").returncode == 0
    missing = subprocess.run([str(BIN / "cyclemanip"), "export", "--bench", str(out), "--task", "roller_rolling",
                              "--out", str(tmp_path / "none")], capture_output=True, text=True)
    assert missing.returncode != 0 and "has not finished" in missing.stderr and not (tmp_path / "none").exists()

    # Where a validation chooses another coefficient than the trained one (every candidate ties in this tiny
    # run, so the trained one was kept above), the same seeds are also evaluated as trained, and both show.
    from lerobot_cyclemanip.bench.report import write_results
    from lerobot_cyclemanip.bench.steps import evaluate, evaluate_as_trained

    act = out / "train" / "block_hammering" / "act" / "checkpoints" / "000004" / "pretrained_model"
    evaluate("block_hammering", "act", act, out, PRESETS["smoke"], coeff=-1.0)
    again = evaluate_as_trained("block_hammering", "act", act, out, PRESETS["smoke"], chosen=-1.0)
    assert json.loads((again / "execution.json").read_text())["temporal_ensemble_coeff"] == 0.01
    methods = ["cyclemanip_diffusion", "act"]
    rows = write_results(out, ["bottle_shaking", "block_hammering"], methods, "smoke", PRESETS["smoke"], eff)
    hammer = rows[-1]
    assert hammer["temporal_ensemble_coeff"] == -1.0 and hammer["as_trained"]["separate_evaluation"]
    assert hammer["as_trained"]["temporal_ensemble_coeff"] == 0.01 and sum(hammer["as_trained"]["outcomes"].values()) == 2
    text = (out / "results.md").read_text()
    assert "| block_hammering | act | coeff -1 (validation's choice) |" in text
    assert "| block_hammering | act | coeff 0.01 (as trained) |" in text
    # a later choice of the trained coefficient leaves no stale as-trained evaluation behind
    assert evaluate_as_trained("block_hammering", "act", act, out, PRESETS["smoke"], chosen=0.01) is None
    assert not again.exists()

    # A training carried on in a copy of its folder (a longer preset's run from this one's checkpoint, or a
    # folder moved since): it resumes from the copy's last checkpoint and writes there, not where it started.
    from dataclasses import replace

    from lerobot_cyclemanip.bench.steps import train

    moved = tmp_path / "moved"
    (moved / "train" / "block_hammering").mkdir(parents=True)
    shutil.copytree(out / "train" / "block_hammering" / "act", moved / "train" / "block_hammering" / "act",
                    symlinks=True)
    shutil.copytree(out / "datasets" / "block_hammering", moved / "datasets" / "block_hammering")
    longer = train("block_hammering", "act", moved / "datasets" / "block_hammering", moved,
                   replace(PRESETS["smoke"], per_task={}, steps=8))  # hammering's 6 steps carried on to 8
    assert longer == moved / "train" / "block_hammering" / "act" / "checkpoints" / "000008" / "pretrained_model"
    assert (longer / "model.safetensors").exists()
    assert not (out / "train" / "block_hammering" / "act" / "checkpoints" / "000008").exists()
    state = longer.parent / "training_state"
    assert json.loads((state / "training_step.json").read_text())["step"] == 8
    assert "resum" in (moved / "train" / "block_hammering" / "act.log").read_text().lower()


def test_outcomes_separate_grasping_from_counting():
    from lerobot_cyclemanip.bench.report import outcome

    def report(counted, success=False, lifted=True):
        return {"target_cycles": 3, "counted_cycles": counted, "success": success, "details": {"lifted": lifted}}

    assert outcome(report(3, success=True)) == "success"
    assert outcome(report(0, lifted=False)) == "never handled the object"
    assert outcome(report(2)) == "too few cycles"
    assert outcome(report(5)) == "too many cycles"
    assert outcome(report(3)) == "right count, end condition not met"


def test_only_policies_that_smooth_chunks_get_an_ensemble_coefficient(tmp_path):
    from lerobot_cyclemanip.bench.presets import PRESETS
    from lerobot_cyclemanip.bench.steps import choose_ensemble_coeff, trained_ensemble_coeff

    (tmp_path / "config.json").write_text(json.dumps({"type": "diffusion", "n_action_steps": 6}))
    assert trained_ensemble_coeff(tmp_path) is None
    # nothing to choose for stock diffusion: no evaluation is run, nothing is written
    assert choose_ensemble_coeff("bottle_shaking", "diffusion", tmp_path, tmp_path / "bench", PRESETS["cpu"]) is None
    assert not (tmp_path / "bench").exists()
    (tmp_path / "config.json").write_text(json.dumps({"type": "act", "temporal_ensemble_coeff": 0.01}))
    assert trained_ensemble_coeff(tmp_path) == 0.01


def test_tasks_all_names_every_task_once_in_the_papers_order():
    from gym_cyclemanip.tasks import TASKS
    from lerobot_cyclemanip.bench.presets import ALL_TASKS

    assert sorted(ALL_TASKS) == sorted(TASKS) and ALL_TASKS[:2] == ("block_hammering", "bottle_shaking")


def test_both_acts_train_with_the_same_flags_and_act_cyclemanip_adds_only_its_own():
    # The act / act_cyclemanip rows of docs/results.json compare the two on equal terms: ACT's flags (the
    # cosine schedule, no CVAE) are shared, and act_cyclemanip's options (the weight average) come after them.
    for name in ("smoke", "cpu"):
        act, act_cm = method_flags("act", PRESETS[name]), method_flags("act_cyclemanip", PRESETS[name])
        assert act[0] == "--policy.type=act" and act_cm[0] == "--policy.type=act_cyclemanip"
        assert act_cm[1:len(act)] == act[1:], name
        assert "--policy.use_vae=false" in act and "--scheduler.type=cosine_horizon" in act
        assert act_cm[len(act):] == ["--policy.ema_decay=0.999"], name


def test_every_cpu_preset_method_trains_half_of_one_cosine_horizon():
    # the preset's budget: the same steps for every method, each stopping at half its peak rate
    preset = PRESETS["cpu"]
    horizon = 2 * preset.steps
    for method in METHODS:
        flags = method_flags(method, preset)
        own = f"--policy.scheduler_horizon_steps={horizon}" in flags  # cyclemanip: its policy preset's schedule
        trainer = "--scheduler.type=cosine_horizon" in flags and f"--scheduler.horizon_steps={horizon}" in flags
        assert own != trainer, (method, flags)


def test_a_presets_per_task_changes_only_that_tasks_data_and_steps():
    from lerobot_cyclemanip.bench.presets import Preset

    p = PRESETS["cpu_cloud_per_task"]
    assert p.for_task("bottle_shaking") == p  # no changes of its own: the run's settings
    hammer = p.for_task("block_hammering")
    assert (hammer.demos, hammer.steps) == (960, 28_000) and (p.demos, p.steps) == (480, 14_000)
    assert method_flags("cyclemanip", hammer) == method_flags("cyclemanip", p)  # the same schedule and flags
    assert p.describe("steps", ["bottle_shaking", "block_hammering"]) == "14000 (block_hammering: 28000)"
    # the cpu preset's four tasks whose noisy experts could not make eight cycles at 0.02 rad
    assert {t: PRESETS["cpu"].for_task(t).noise for t in ("block_hammering", "carrot_cutting", "egg_beating")} == {
        "block_hammering": 0.02, "carrot_cutting": 0.005, "egg_beating": 0.01}
    # ...and the three whose policies' handling or counting needed more demonstrations
    assert {t: PRESETS["cpu"].for_task(t).demos
            for t in ("block_hammering", "egg_beating", "chemical_mixing", "carrot_cutting")} == {
        "block_hammering": 480, "egg_beating": 960, "chemical_mixing": 960, "carrot_cutting": 960}
    # ...and the three that train the whole cosine, which their validation seeds favoured
    assert {t: PRESETS["cpu"].for_task(t).steps for t in ("block_hammering", "carrot_cutting", "dual_knife_chopping",
                                                          "egg_beating", "chemical_mixing")} == {
        "block_hammering": 14000, "carrot_cutting": 14000, "dual_knife_chopping": 28000, "egg_beating": 28000,
        "chemical_mixing": 28000}
    with pytest.raises(ValueError, match=r"may only change demos, steps, noise, noise_fraction"):
        Preset(demos=1, steps=1, batch_size=1, eval_episodes=1, per_task={"bottle_shaking": {"batch_size": 8}})
