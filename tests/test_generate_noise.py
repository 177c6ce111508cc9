"""`cyclemanip generate --state-only --noise`: noise-injected (DART) demonstrations with clean labels, kept
only when the evaluator accepts them, a still ending, and no rendering. Real CLI, real files, and every
recorded episode replayed in the real env."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import STATE_ARGS, STATE_REPO, make

from gym_cyclemanip.environment_state import environment_state_dim, environment_state_names
from lerobot_cyclemanip.generate import GenerationPlan
from lerobot_cyclemanip.recording import ArmNoise, NoiseSpec, record_expert_episode

BIN = Path(sys.executable).parent
TASK, EPISODES, CYCLES, SIGMA = "bottle_shaking", 4, (1, 2), 0.02


def cli(*args, check=True):
    proc = subprocess.run([str(BIN / "cyclemanip"), *map(str, args)], capture_output=True, text=True, timeout=600)
    if check and proc.returncode != 0:
        raise AssertionError(f"cyclemanip {' '.join(map(str, args))} failed:\n{proc.stdout}\n{proc.stderr}")
    return proc


@pytest.fixture(scope="module")
def dataset(state_dataset):
    """The suite's shared state dataset (conftest.py), which is this module's generation command."""
    assert STATE_ARGS == ("--task", TASK, "--episodes", EPISODES, "--cycles", "-".join(map(str, CYCLES)),
                          "--workers", 2, "--state-only", "--noise", SIGMA, "--noise-fraction", 0.5)
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root = state_dataset.root
    ds = LeRobotDataset(STATE_REPO, root=root)
    record = json.loads((root / "meta" / "cyclemanip.json").read_text())
    return root, state_dataset, ds, record


def episode_frames(ds, ep: int) -> dict[str, np.ndarray]:
    start, end = int(ds.meta.episodes["dataset_from_index"][ep]), int(ds.meta.episodes["dataset_to_index"][ep])
    cols = ds.hf_dataset.select(range(start, end)).with_format("numpy")
    return {k: np.stack(cols[k]) for k in ("action", "observation.state", "observation.environment_state")}


def replay(seed: int, n: int, steps: int, noise: NoiseSpec | None):
    """Run the episode's expert in a fresh env, executing its actions plus `noise` (as the generator does),
    and return the expert's actions, the observed states, the step at which the env terminated, the report."""
    env = make(TASK, obs_type="state")
    base = env.unwrapped
    obs, _ = base.reset(seed=seed, options={"target_cycles": n})
    expert = base.expert()
    arm_noise = ArmNoise(noise, seed) if noise is not None else None
    actions, states, end = [], [], None
    for t in range(steps):
        planning = not expert.finished
        a = expert.act()
        actions.append(a)
        states.append(obs["agent_pos"])
        obs, _, terminated, _, _ = base.step(a if arm_noise is None else a + arm_noise.sample(active=planning))
        if terminated and end is None:
            end = t + 1
    return np.array(actions, np.float32), np.array(states, np.float32), end, base.cycle_report()


def test_state_only_layout_record_and_card(dataset):
    root, proc, ds, record = dataset
    info = json.loads((root / "meta" / "info.json").read_text())
    feats = info["features"]
    dim = environment_state_dim(TASK)
    assert feats["observation.environment_state"]["shape"] == [dim] and dim == 16
    assert feats["observation.environment_state"]["names"] == environment_state_names(TASK)
    assert feats["observation.environment_state"]["dtype"] == "float32"
    assert "observation.images.head" not in feats and "observation.point_cloud" not in feats
    assert not (root / "videos").exists() and info["video_path"] is None
    assert ds.meta.total_episodes == EPISODES
    item = ds[3]
    assert tuple(item["observation.environment_state"].shape) == (dim,)
    assert "observation.images.head" not in item and "observation.point_cloud" not in item

    plan = GenerationPlan(**{**record["plan"], "cycles": tuple(record["plan"]["cycles"])})
    assert plan.state_only and plan.noise_sigma == SIGMA and plan.noise_fraction == 0.5 and plan.hold_steps == 20
    assert record["noise"]["sigma"] == SIGMA and record["noise"]["rho"] == 0.9 and record["state_only"]
    eps = record["episodes"]
    assert [e["noisy"] for e in eps] == [plan.is_noisy(i) for i in range(EPISODES)] == [False, True, True, False]
    assert sorted(e["target_cycles"] for e in eps if e["noisy"]) == [1, 2]  # each N gets its noisy share
    for kind, noisy in (("noisy", True), ("clean", False)):
        chosen = [e for e in eps if e["noisy"] == noisy]
        assert all(e["attempts"] == len(e["skipped_attempts"]) + 1 for e in chosen)
        assert record["kept_fraction"][kind] == pytest.approx(len(chosen) / sum(e["attempts"] for e in chosen),
                                                             abs=1e-4)
    assert "kept fraction (kept episodes / seeds tried): noisy" in proc.stdout and "state only" in proc.stdout
    card = (root / "README.md").read_text()
    assert "Noise-injected (DART)" in card and "State only" in card and "`observation.environment_state`" in card
    assert "`observation.images.head`" not in card and "--state-only --noise 0.02" in card


def test_labels_are_the_clean_plan_observations_the_noisy_execution(dataset):
    _, _, ds, record = dataset
    for ep, meta in enumerate(record["episodes"]):
        frames = episode_frames(ds, ep)
        length = meta["length"]
        assert length == meta["end_step"] + 20 == len(frames["action"])  # the still ending is recorded
        noise = NoiseSpec(SIGMA) if meta["noisy"] else None
        actions, states, end, report = replay(meta["seed"], meta["target_cycles"], length, noise)
        # The recorded action at frame t is the expert's plan at step t, noisy episode or not.
        np.testing.assert_array_equal(frames["action"], actions)
        # Replaying the same execution (clean, or clean + the same noise) gives the recorded observations,
        # the same end step and an evaluator-approved episode with N counted cycles.
        np.testing.assert_allclose(frames["observation.state"], states, atol=1e-6)
        assert end == meta["end_step"] and report.success and report.counted_cycles == meta["target_cycles"]
        assert meta["counted_cycles"] == meta["target_cycles"]
        # The still ending: the expert holds its final target; the arms barely move.
        assert np.all(frames["action"][-20:] == frames["action"][-1])
        assert np.abs(np.diff(frames["observation.state"][-20:], axis=0)).max() < 0.01
        if meta["noisy"]:
            # ...while a clean replay of the same plan sees other joint positions: the execution was noisy.
            _, clean_states, _, _ = replay(meta["seed"], meta["target_cycles"], length, None)
            arm = np.r_[0:6, 7:13]
            assert np.abs(frames["observation.state"][:, arm] - clean_states[:, arm]).max() > 0.01


def test_noise_process_statistics_and_switch_off():
    noise = ArmNoise(NoiseSpec(0.02, 0.9), seed=123)
    samples = np.array([noise.sample() for _ in range(20000)])
    assert np.all(samples[:, [6, 13]] == 0)  # never on the grippers
    assert np.std(samples[1000:, :6]) == pytest.approx(0.02, rel=0.1)  # stationary std = sigma
    lag1 = np.corrcoef(samples[1000:-1, 0], samples[1001:, 0])[0, 1]
    assert lag1 == pytest.approx(0.9, abs=0.03)
    last = samples[-1]
    off = [noise.sample(active=False) for _ in range(60)]
    np.testing.assert_allclose(off[0], 0.9 * last)  # no new noise: it decays
    assert np.abs(off[-1]).max() < 1e-3
    again = ArmNoise(NoiseSpec(0.02, 0.9), seed=123)
    np.testing.assert_array_equal(again.sample(), samples[0])  # seeded: reproducible


def test_noisy_episodes_spread_over_indices_and_counts():
    plan = GenerationPlan(task=TASK, episodes=32, cycles=(1, 8), repo_id="x/y", noise_sigma=SIGMA,
                          noise_fraction=0.5)
    noisy = [i for i in range(32) if plan.is_noisy(i)]
    assert len(noisy) == 16
    for n in range(1, 9):  # every N: half of its 4 episodes noisy
        assert sum(plan.target_cycles(i) == n for i in noisy) == 2
    for start in range(0, 32, 8):  # every round of 8: half noisy
        assert sum(start <= i < start + 8 for i in noisy) == 4
    one_n = GenerationPlan(task=TASK, episodes=10, cycles=(3, 3), repo_id="x/y", noise_sigma=SIGMA,
                           noise_fraction=0.3)
    assert [one_n.is_noisy(i) for i in range(10)] == [np.floor((i + 1) * 0.3) > np.floor(i * 0.3) for i in range(10)]
    every = GenerationPlan(task=TASK, episodes=5, cycles=(1, 8), repo_id="x/y", noise_sigma=SIGMA,
                           noise_fraction=1.0)
    assert all(every.is_noisy(i) for i in range(5))
    assert not any(GenerationPlan(task=TASK, episodes=5, cycles=(1, 8), repo_id="x/y").is_noisy(i) for i in range(5))


def test_noisy_attempts_have_their_own_limit_and_a_clear_error():
    env = make(TASK, obs_type="state", max_episode_steps=60)  # far too short: every attempt fails
    with pytest.raises(RuntimeError, match=r"noisy \(sigma 0.02 rad, rho 0.9\) expert failed 30 seeds") as err:
        record_expert_episode(env, index=0, target_cycles=2, base_seed=0, noise=NoiseSpec(SIGMA))
    assert "--noise" in str(err.value)


def test_noisy_attempts_are_checked_without_the_camera_and_recorded_with_it():
    # Episode 8 of the cpu_cloud preset's hammering data (seed 0, N = 1, noisy): its first noisy attempt strikes
    # no cycle. With a camera the recorder runs each noisy attempt unrendered first and records only one that
    # succeeded; that recording is the same episode as the camera-free one, frame for frame.
    noise, recorded = NoiseSpec(SIGMA), {}
    for obs_type in ("state", "point_cloud"):
        env = make("block_hammering", obs_type=obs_type, image_size=64, n_points=64)
        recorded[obs_type] = record_expert_episode(env, index=8, target_cycles=1, base_seed=0, noise=noise)
        env.close()
    state, cloud = recorded["state"], recorded["point_cloud"]
    assert cloud.attempts == state.attempts == 2 and cloud.skipped == state.skipped
    assert cloud.skipped[0]["reason"] == "counted 0 cycles, commanded 1"
    assert cloud.report == state.report and cloud.end_step == state.end_step and cloud.report["success"]
    assert set(cloud.frames) - set(state.frames) == {"observation.point_cloud"}
    for key, values in state.frames.items():
        np.testing.assert_array_equal(cloud.frames[key], values, err_msg=key)
    assert cloud.frames["observation.point_cloud"].shape == (cloud.length, 64, 6)


def test_bad_noise_flags_are_clear_errors(tmp_path):
    common = ["generate", "--task", TASK, "--episodes", 1, "--repo-id", "x/y", "--root", tmp_path / "x"]
    p = cli(*common, "--noise-fraction", 0.5, check=False)
    assert p.returncode != 0 and "--noise-fraction needs --noise SIGMA" in p.stderr
    p = cli(*common, "--noise", 0.02, "--noise-fraction", 1.5, check=False)
    assert p.returncode != 0 and "--noise-fraction must be in [0, 1]" in p.stderr
    p = cli(*common, "--noise", 0.02, "--noise-rho", 1.0, check=False)
    assert p.returncode != 0 and "--noise-rho must be in [0, 1)" in p.stderr
    p = cli(*common, "--hold-steps", -1, check=False)
    assert p.returncode != 0 and "--hold-steps must be >= 0" in p.stderr
    assert not (tmp_path / "x").exists()


def test_stock_policy_trains_on_it_and_lerobot_eval_runs_with_obs_type_state(dataset, tmp_path):
    """No image at all: a stock diffusion policy takes observation.environment_state as its ENV input, and
    lerobot-eval feeds it from `--env.obs_type=state` (nothing is rendered for the policy)."""
    root, *_ = dataset
    out = tmp_path / "train"
    train = [str(BIN / "lerobot-train"), "--policy.type=diffusion", "--policy.down_dims=[32,64]",
             "--policy.horizon=8", "--policy.n_action_steps=4", "--policy.n_obs_steps=2",
             "--policy.drop_n_last_frames=3", "--policy.num_inference_steps=3",
             "--policy.noise_scheduler_type=DDIM", "--policy.push_to_hub=false", "--policy.device=cpu",
             f"--dataset.repo_id={STATE_REPO}", f"--dataset.root={root}", f"--output_dir={out}",
             "--steps=2", "--batch_size=4", "--num_workers=0", "--log_freq=1", "--save_freq=2"]
    p = subprocess.run(train, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    ckpt = out / "checkpoints" / "last" / "pretrained_model"
    inputs = json.loads((ckpt / "config.json").read_text())["input_features"]
    assert inputs["observation.environment_state"]["shape"] == [environment_state_dim(TASK)]
    assert inputs["observation.environment_state"]["type"] == "ENV"
    ev = tmp_path / "eval"
    evaluate = [str(BIN / "lerobot-eval"), f"--policy.path={ckpt}", "--env.type=cyclemanip",
                "--env.task=BottleShaking-v0", "--env.obs_type=state", "--env.image_size=64",
                "--env.episode_length=12", "--eval.n_episodes=1", "--eval.batch_size=1", "--policy.device=cpu",
                f"--output_dir={ev}"]
    p = subprocess.run(evaluate, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    assert json.loads((ev / "eval_info.json").read_text())["overall"]["n_episodes"] == 1
