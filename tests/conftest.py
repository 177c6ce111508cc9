"""Shared helpers and fixtures.

- Scripted (or deliberately wrong) joint-space plans run through the real envs: `make`, `play`, `episode_setup`.
- The CLIs as a user runs them: `run` (fails loudly with the command's output).
- Datasets that several modules only read, made once per test run by the real `cyclemanip generate`, whichever
  pytest-xdist worker asks first (the other waits on a file lock): `state_dataset`, `cloud_dataset`,
  `hammer_dataset`. A test that changes a dataset copies it first.
- Policies built as lerobot-train builds them: `build_policy`, `collate`.

docs/testing.md says how the suite is laid out and run.
"""

import os
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
if os.environ.get("PYTEST_XDIST_WORKER"):
    # One worker per core: torch's default of a thread per core in every worker (and in every CLI it starts)
    # oversubscribes the machine; an in-process training ran 5x slower beside the other worker with it.
    os.environ.setdefault("OMP_NUM_THREADS", "1")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from filelock import FileLock  # noqa: E402

import gym_cyclemanip  # noqa: E402
from gym_cyclemanip.expert import SegmentExpert  # noqa: E402
from gym_cyclemanip.workcell import home_joint_vector  # noqa: E402

BIN = Path(sys.executable).parent

# Modules in the order the two workers take them (pytest-xdist --dist loadfile, --no-loadscope-reorder):
# the longest first, so that neither worker is left with a long module at the end. Durations measured in
# docs/testing.md; a module not listed runs after these, in file order.
RUN_FIRST = ["test_bench.py", "test_bench_tasks.py", "test_shard_merge.py", "test_scaling_bench.py",
             "test_experts.py", "test_robots_sim.py", "test_generate.py", "test_policy.py", "test_multiprocess_train.py",
             "test_robots_depth.py", "test_policy_cloud.py", "test_policy_act_cyclemanip.py", "test_demo.py",
             "test_robots_gello.py", "test_eval_slices.py", "test_policy_state.py", "test_generate_noise.py",
             "test_depth_cloud.py"]


def pytest_collection_modifyitems(config, items):
    rank = {name: i for i, name in enumerate(RUN_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(RUN_FIRST)))  # stable: file order within a rank


# --- envs and plans ---------------------------------------------------------------------------------------

def make(task: str, **kwargs):
    return gym.make(gym_cyclemanip.gym_id(task), **kwargs)


def episode_setup(task: str, seed: int, target_cycles: int):
    """A reset env of `task`, its cyclic task and the expert's solved waypoints: what every adversarial case
    edits."""
    env = make(task)
    env.unwrapped.reset(seed=seed, options={"target_cycles": target_cycles})
    t = env.unwrapped.cyclic_task
    return env, t, t.solve_waypoints()


def segments_before(segments, label_prefix: str):
    """The expert's segments up to (without) the first one whose label starts with `label_prefix`."""
    return segments[:next(i for i, s in enumerate(segments) if s.label.startswith(label_prefix))]


def segments_from(segments, label: str):
    """The expert's segments from the first one labelled `label` on."""
    return segments[next(i for i, s in enumerate(segments) if s.label == label):]


def run_actions(env, actions, extra_hold: int = 0):
    """Step the unwrapped env through an iterable of 14-D actions until it terminates; return the
    final report and the number of steps taken."""
    base = env.unwrapped
    last = None
    for a in actions:
        last = a
        _, _, terminated, _, _ = base.step(a)
        if terminated:
            return base.cycle_report()
    for _ in range(extra_hold):
        _, _, terminated, _, _ = base.step(last)
        if terminated:
            break
    return base.cycle_report()


def play(env, segments, extra_hold: int = 40):
    """Run a list of Segments (starting from home) through the env."""
    expert = SegmentExpert(home_joint_vector(), segments)
    return run_actions(env, (expert.act() for _ in range(len(expert))), extra_hold)


@pytest.fixture
def rng():
    return np.random.default_rng(0)


# --- the CLIs ---------------------------------------------------------------------------------------------

def run(*cmd, timeout=900, **kw):
    """Run a command with the test environment (headless MuJoCo, no hub access); fail with its output."""
    env = dict(os.environ, MUJOCO_GL="egl", HF_HUB_OFFLINE="1")
    proc = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, env=env, timeout=timeout, **kw)
    if proc.returncode != 0:
        raise AssertionError(f"{' '.join(map(str, cmd))} failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-6000:]}")
    return proc


# --- datasets made once per run ---------------------------------------------------------------------------

@dataclass(frozen=True)
class GeneratedDataset:
    root: Path
    repo_id: str
    stdout: str  # what `cyclemanip generate` printed (summary) ...
    stderr: str  # ... and its progress bars


def shared_folder(tmp_path_factory, name: str, make_it) -> Path:
    """`make_it(folder)` once per test run: under pytest-xdist every worker has its own base temp folder, and
    their common parent holds what they share; a lock makes the second worker wait for the first."""
    base = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        base = base.parent
    folder = base / "shared" / name
    folder.parent.mkdir(parents=True, exist_ok=True)
    done = folder.with_name(name + ".done")
    with FileLock(str(folder) + ".lock"):
        if not done.exists():
            shutil.rmtree(folder, ignore_errors=True)  # what a failed attempt left
            folder.mkdir()
            make_it(folder)
            done.touch()
    return folder


def generated(tmp_path_factory, name: str, repo_id: str, *args) -> GeneratedDataset:
    def make_it(folder):
        proc = run(BIN / "cyclemanip", "generate", *args, "--root", folder / "dataset", "--repo-id", repo_id)
        (folder / "stdout.txt").write_text(proc.stdout)
        (folder / "stderr.txt").write_text(proc.stderr)

    folder = shared_folder(tmp_path_factory, name, make_it)
    return GeneratedDataset(folder / "dataset", repo_id, (folder / "stdout.txt").read_text(),
                            (folder / "stderr.txt").read_text())


STATE_REPO = "local/state_bottle"
STATE_ARGS = ("--task", "bottle_shaking", "--episodes", 4, "--cycles", "1-2", "--workers", 2, "--state-only",
              "--noise", 0.02, "--noise-fraction", 0.5)


@pytest.fixture(scope="session")
def state_dataset(tmp_path_factory) -> GeneratedDataset:
    """Bottle shaking, 4 episodes (N = 1, 2, 1, 2), object state only, the middle two noise-injected: what the
    cpu_state policies, act_cyclemanip, multi-process training and the column cache train on."""
    return generated(tmp_path_factory, "state_bottle", STATE_REPO, *STATE_ARGS)


CLOUD_REPO = "local/cloud_bottle"
CLOUD_ARGS = ("--task", "bottle_shaking", "--episodes", 4, "--cycles", "1-4", "--workers", 2,
              "--image-size", 64, "--n-points", 256)


@pytest.fixture(scope="session")
def cloud_dataset(tmp_path_factory) -> GeneratedDataset:
    """Bottle shaking, 4 episodes (N = 1..4) with 64 px head video and 256-point clouds."""
    return generated(tmp_path_factory, "cloud_bottle", CLOUD_REPO, *CLOUD_ARGS)


HAMMER_REPO = "local/hammer"
HAMMER_ARGS = ("--task", "block_hammering", "--episodes", 2, "--cycles", "2-3", "--image-size", 64,
               "--n-points", 256)


@pytest.fixture(scope="session")
def hammer_dataset(tmp_path_factory) -> GeneratedDataset:
    """Block hammering, 2 episodes (N = 2, 3) with video and clouds, generated by 2 workers."""
    return generated(tmp_path_factory, "hammer", HAMMER_REPO, *HAMMER_ARGS, "--workers", 2)


# --- policies as lerobot-train makes them -----------------------------------------------------------------

def build_policy(config, root: Path, repo_id: str, delta_timestamps: bool = False):
    """Dataset, policy and pre/post processors exactly as lerobot-train makes them (make_policy, then the
    processor factory); `delta_timestamps` loads the dataset with the config's own queries."""
    from lerobot.datasets.dataset_metadata import LeRobotDatasetMetadata
    from lerobot.datasets.factory import resolve_delta_timestamps
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from lerobot.policies.factory import make_policy, make_pre_post_processors

    delta = resolve_delta_timestamps(config, LeRobotDatasetMetadata(repo_id, root=root)) if delta_timestamps else None
    ds = LeRobotDataset(repo_id, root=root, delta_timestamps=delta)
    policy = make_policy(config, ds_meta=ds.meta)
    pre, post = make_pre_post_processors(config, dataset_stats=ds.meta.stats)
    return ds, policy, pre, post


def collate(ds, indices):
    import torch

    return torch.utils.data.default_collate([ds[int(i)] for i in indices])
