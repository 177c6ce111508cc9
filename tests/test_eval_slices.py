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
