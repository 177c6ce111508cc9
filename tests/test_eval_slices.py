"""`cyclemanip eval` in slices (issue 12): one checkpoint evaluated on disjoint seed ranges, then
`cyclemanip eval --merge`, gives the cycle_metrics.json of a single run over the same seeds; slices that
evaluated something else, or overlap, are refused and nothing is written."""

import json
import sys
from pathlib import Path

import pytest
from conftest import run

BIN = Path(sys.executable).parent
CKPT = Path(__file__).resolve().parents[1] / "checkpoints" / "cpu" / "bottle_shaking"
COMMON = [f"--policy.path={CKPT}", "--env.task=BottleShaking-v0", "--env.obs_type=state", "--eval.batch_size=2",
          "--eval.use_async_envs=false", "--policy.device=cpu"]


def evaluate(out, seed, episodes, *extra):
    return run(BIN / "cyclemanip", "eval", *COMMON, f"--seed={seed}", f"--eval.n_episodes={episodes}",
               f"--output_dir={out}", *extra)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("slices")
    length = ["--env.episode_length=40"]
    evaluate(root / "whole", 1000, 4, *length)
    evaluate(root / "a", 1000, 2, *length)
    evaluate(root / "b", 1002, 2, *length)
    evaluate(root / "other", 1004, 2, "--env.episode_length=30")
    return root


def test_merged_slices_equal_one_run(runs):
    merged = runs / "merged"
    proc = run(BIN / "cyclemanip", "eval", "--merge", runs / "b", runs / "a", f"--output_dir={merged}")
    assert "cycle metrics over 4 episodes" in proc.stdout
    one = json.loads((runs / "whole" / "cycle_metrics.json").read_text())
    joined = json.loads((merged / "cycle_metrics.json").read_text())
    assert joined.pop("slices") == [str(runs / "b"), str(runs / "a")]
    assert joined == one  # overall, per N, seeds, failures and LeRobot's own success rate, field by field
    assert (merged / "cycle_reports.jsonl").read_text() == "".join(
        line + "\n" for line in sorted((runs / "whole" / "cycle_reports.jsonl").read_text().splitlines(),
                                       key=lambda line: json.loads(line)["seed"]))


def test_mismatched_or_overlapping_slices_are_refused(runs, tmp_path):
    import subprocess

    def merge(*slices):
        out = tmp_path / f"m{len(list(tmp_path.iterdir()))}"
        proc = subprocess.run([str(BIN / "cyclemanip"), "eval", "--merge", *map(str, slices), f"--output_dir={out}"],
                              capture_output=True, text=True)
        assert proc.returncode != 0 and not out.exists()
        return proc.stderr

    assert "--env.episode_length = '30' vs '40'" in merge(runs / "a", runs / "other")
    assert "seed 1000 was evaluated by both" in merge(runs / "a", runs / "whole")
    assert "not a finished `cyclemanip eval` folder" in merge(runs / "a", tmp_path)


def test_a_checkpoint_of_another_task_is_refused_before_anything_runs(tmp_path):
    """Issue 26: the bottle-shaking checkpoint on block hammering used to die inside the model with a tensor-size
    RuntimeError; now it is refused before lerobot-eval starts, naming both sides and what to run instead."""
    import subprocess

    def refused(*flags):
        out = tmp_path / f"e{len(list(tmp_path.iterdir()))}"
        proc = subprocess.run([str(BIN / "cyclemanip"), "eval", f"--policy.path={CKPT}", *flags, f"--output_dir={out}",
                               "--eval.n_episodes=1"], capture_output=True, text=True, timeout=300)
        assert proc.returncode != 0 and not out.exists(), proc.stdout[-2000:] + proc.stderr[-2000:]
        assert "Traceback" not in proc.stderr and "Nothing was run." in proc.stderr
        return proc.stderr

    err = refused("--env.task=BlockHammering-v0", "--env.obs_type=state")
    assert f"--policy.path={CKPT} (trained on bottle_shaking) does not fit --env.task=BlockHammering-v0" in err
    assert "observation.environment_state: the policy reads (16,), the env gives (32,)" in err
    assert "evaluate it on --env.task=BottleShaking-v0" in err
    assert f"evaluate --policy.path={CKPT.parent / 'block_hammering'} on BlockHammering-v0" in err
    # a task of the same object-state size is refused all the same: the task comes from the training data
    err = refused("--env.task=RollerRolling-v0")
    assert "(trained on bottle_shaking) does not fit --env.task=RollerRolling-v0" in err
    assert "the policy reads bottle_shaking's object state, the env gives roller_rolling's" in err
    # the shipped checkpoint it points to reads what the env gives: the cloud one for --env.obs_type=point_cloud
    cloud = CKPT.parents[1] / "cloud" / "bottle_shaking"
    out = tmp_path / "cloud_eval"
    proc = subprocess.run([str(BIN / "cyclemanip"), "eval", f"--policy.path={cloud}", "--env.task=BlockHammering-v0",
                           "--env.obs_type=point_cloud", f"--output_dir={out}", "--eval.n_episodes=1"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode != 0 and not out.exists() and "Nothing was run." in proc.stderr
    assert "the policy learned bottle_shaking's demonstrations; the env runs block_hammering" in proc.stderr
    assert f"evaluate --policy.path={cloud.parent / 'block_hammering'} on BlockHammering-v0" in proc.stderr
    # and `cyclemanip --help` lists eval beside the other commands
    helped = subprocess.run([str(BIN / "cyclemanip"), "--help"], capture_output=True, text=True, timeout=60).stdout
    assert "eval" in helped.split("positional arguments")[1] and "Suc, Cyc" in helped
