"""The simulated twins end to end, the way a user runs the real robots: `lerobot-record` with
`bi_piper_sim` + `gello_sim`, `lerobot-teleoperate`, `cyclemanip annotate`, stock `lerobot-train` on the result, `lerobot-rollout`
of the trained policy on the twin, and a hardware loss in the middle of a recording."""

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

BIN = Path(sys.executable).parent
TASK = "shake the bottle once"


def run(args, timeout=600, check=True, **kw):
    proc = subprocess.run([str(a) for a in args], capture_output=True, text=True, timeout=timeout,
                          stdin=subprocess.DEVNULL, **kw)
    if check and proc.returncode != 0:
        raise AssertionError(f"{args[0]} failed ({proc.returncode}):\n{proc.stdout[-3000:]}\n{proc.stderr[-5000:]}")
    return proc


def record(root, *extra, episodes=2, seconds=10, check=True):
    return run([BIN / "lerobot-record", "--robot.type=bi_piper_sim", "--robot.id=twin",
                "--robot.task=bottle_shaking", "--robot.target_cycles=1", "--robot.image_size=48",
                "--teleop.type=gello_sim", "--dataset.repo_id=local/twin", f"--dataset.root={root}",
                f"--dataset.num_episodes={episodes}", f"--dataset.episode_time_s={seconds}",
                "--dataset.reset_time_s=0.5", "--dataset.fps=20", f"--dataset.single_task={TASK}",
                "--dataset.push_to_hub=false", "--play_sounds=false", "--display_data=false", *extra],
               check=check)


def load(root):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    return LeRobotDataset("local/twin", root=root)


def per_episode(ds, key):
    values = np.stack(ds.hf_dataset.with_format("numpy")[key])
    ep = np.asarray(ds.hf_dataset["episode_index"])
    return [values[ep == k] for k in np.unique(ep)]


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """Two episodes; the operator forgets to press the cycle key on every 2nd cycle (the 2nd episode)."""
    root = tmp_path_factory.mktemp("rec") / "twin"
    p = record(root, "--teleop.forget_every=2")
    root.with_suffix(".log").write_text(p.stdout + p.stderr)
    return root


def test_lerobot_record_on_the_twin_writes_a_dataset_with_cycle_marks(recorded):
    from lerobot_cyclemanip.robots import BiPiperFollowerConfig
    from lerobot_cyclemanip.robots.bi_piper_follower import BiPiperFollower

    ds = load(recorded)
    assert ds.meta.total_episodes == 2 and ds.fps == 20 and ds.meta.robot_type == "bi_piper_sim"
    assert ds.meta.total_frames >= 2 * 150  # >= 7.5 s of 10 s at 20 fps, even on a loaded machine
    real = BiPiperFollower(BiPiperFollowerConfig(left_arm_can="can_left", right_arm_can="can_right"))
    assert ds.features["observation.state"]["names"] == list(real.observation_features)
    assert ds.features["action"]["names"] == [*real.observation_features, "cycle.marks"]
    assert tuple(ds.features["observation.images.head"]["shape"]) == (48, 48, 3)
    assert ds[0]["task"] == TASK
    log = recorded.with_suffix(".log").read_text()
    # the twin's own evaluator (physics, not the operator) judged both demonstrations successful
    assert "twin BiPiperSim: scene episode 0: counted 1/1 cycles, success=True" in log
    assert "twin BiPiperSim: scene episode 1: counted 1/1 cycles, success=True" in log
    marks = [a[:, -1] for a in per_episode(ds, "action")]
    assert marks[0][0] == 0 and marks[0][-1] == 1  # the cycle of episode 0 was marked...
    assert marks[1][0] == 1 and marks[1][-1] == 1  # ...the one of episode 1 was forgotten
    # each episode starts at home with a fresh layout: the arm that works differs or the start repeats
    state = per_episode(ds, "observation.state")
    for s in state:
        from gym_cyclemanip.workcell import home_joint_vector
        assert np.allclose(s[0], home_joint_vector(), atol=1e-3)
        assert np.ptp(s[:, :14], axis=0).max() > 0.3  # the arm moved


@pytest.fixture(scope="module")
def annotated(recorded, tmp_path_factory):
    """The recording annotated in place (on a copy), as a user runs it."""
    root = tmp_path_factory.mktemp("annotated") / "twin"
    shutil.copytree(recorded, root)
    out = run([BIN / "cyclemanip", "annotate", "--dataset", root, "--task", "bottle_shaking"]).stdout
    return root, out


def test_annotate_adds_counts_and_repairs_the_forgotten_mark(annotated, tmp_path):
    root, out = annotated
    assert "agree" in out and "repaired" in out
    report = json.loads((root / "meta" / "cyclemanip_annotation.json").read_text())["episodes"]
    assert [(e["marks"], e["detector"], e["used"]) for e in report] == [(1, 1, "marks"), (0, 1, "detector")]
    assert not root.with_name("twin.annotating").exists() and not root.with_name("twin.old").exists()
    ds = load(root)
    assert ds.meta.total_episodes == 2
    assert ds.features["action"]["shape"] == (14,) and "cycle.marks" not in ds.features["action"]["names"]
    assert ds.meta.stats["action"]["mean"].shape == (14,)
    assert float(ds.meta.stats["cycle.count"]["max"][0]) == 1.0
    # end-effector poses by forward kinematics agree with the simulator's own (recorded at home: frame 0)
    from gym_cyclemanip.workcell import EE_NAMES

    assert ds.features["observation.ee_pose"]["names"] == list(EE_NAMES)
    ee0 = per_episode(ds, "observation.ee_pose")[0][0]
    assert ee0[2] == pytest.approx(0.75 + 0.25, abs=0.01) and ee0[10] == pytest.approx(1.0, abs=0.01)
    for counts, target, progress in zip(per_episode(ds, "cycle.count"), per_episode(ds, "cycle.target"),
                                        per_episode(ds, "cycle.progress")):
        counts = counts.reshape(-1)
        assert counts[0] == 0 and counts[-1] == 1 and set(np.diff(counts)) <= {0, 1}
        assert set(target.reshape(-1)) == {1}
        assert progress.reshape(-1)[0] == 0 and np.all(np.diff(progress.reshape(-1)) > 0)
    # annotating an annotated dataset replaces its labels (here into a new folder, from the trajectory)
    again = run([BIN / "cyclemanip", "annotate", "--dataset", root, "--task", "bottle_shaking",
                 "--source", "detector", "--output", tmp_path / "re"]).stdout
    assert again.count("detector") >= 2
    re_ds = load(tmp_path / "re")
    assert re_ds.meta.total_episodes == 2 and list(re_ds.features).count("cycle.count") == 1
    assert [c.reshape(-1)[-1] for c in per_episode(re_ds, "cycle.count")] == [1, 1]


def test_annotate_errors_name_the_fix(recorded, tmp_path):
    p = run([BIN / "cyclemanip", "annotate", "--dataset", tmp_path], check=False)
    assert p.returncode != 0 and "not a LeRobotDataset" in p.stderr
    p = run([BIN / "cyclemanip", "annotate", "--dataset", recorded, "--task", "juggling"], check=False)
    assert p.returncode != 0 and "no trajectory counter for task 'juggling'" in p.stderr
    assert "bottle_shaking" in p.stderr


@pytest.fixture(scope="module")
def trained(annotated, tmp_path_factory):
    root, _ = annotated
    out = tmp_path_factory.mktemp("train") / "run"
    p = run([BIN / "lerobot-train", "--policy.type=diffusion", "--policy.down_dims=[32,64]",
             "--policy.horizon=8", "--policy.n_action_steps=4", "--policy.n_obs_steps=2",
             "--policy.drop_n_last_frames=3", "--policy.pretrained_backbone_weights=null",
             "--policy.use_group_norm=true", "--policy.num_inference_steps=3",
             "--policy.noise_scheduler_type=DDIM", "--policy.spatial_softmax_num_keypoints=8",
             "--policy.crop_shape=[40,40]", "--policy.push_to_hub=false", "--policy.device=cpu",
             "--dataset.repo_id=local/twin", f"--dataset.root={root}", f"--output_dir={out}",
             "--steps=4", "--batch_size=4", "--num_workers=0", "--log_freq=2", "--save_freq=4"])
    assert "loss:" in p.stdout + p.stderr
    return out / "checkpoints" / "last" / "pretrained_model"


def test_stock_diffusion_trains_on_the_annotated_recording(trained):
    assert (trained / "model.safetensors").exists()
    cfg = json.loads((trained / "config.json").read_text())
    assert cfg["type"] == "diffusion" and cfg["output_features"]["action"]["shape"] == [14]


def test_lerobot_rollout_runs_the_trained_policy_on_the_twin(trained, tmp_path):
    p = run([BIN / "lerobot-rollout", "--strategy.type=base", f"--policy.path={trained}",
             "--policy.device=cpu", "--robot.type=bi_piper_sim", "--robot.id=deploy",
             "--robot.task=bottle_shaking", "--robot.target_cycles=1", "--robot.image_size=48",
             "--robot.cycle_marks=false", f"--task={TASK}", "--duration=3", "--fps=20",
             "--play_sounds=false", "--display_data=false"], cwd=tmp_path)
    log = p.stdout + p.stderr
    assert "deploy BiPiperSim connected" in log and "action_keys=14" in log
    commands = int(re.search(r"deploy BiPiperSim disconnected after (\d+) commands", log).group(1))
    assert commands >= 5  # the policy's actions (and the return to the start pose) reached the twin


def deploy(ckpt, cwd, *extra):
    p = run([BIN / "cyclemanip", "deploy", f"--policy.path={ckpt}", "--policy.num_inference_steps=2",
             "--robot.type=bi_piper_sim", "--robot.id=deploy", "--robot.task=bottle_shaking",
             "--robot.target_cycles=1", "--robot.image_size=48", f"--task={TASK}", "--steps=6",
             "--duration_s=300", "--fps=20", *extra], cwd=cwd)
    return json.loads(p.stdout[p.stdout.index("{"):])


def test_cyclemanip_deploy_runs_the_trained_policy_in_closed_loop(trained, tmp_path):
    result = deploy(trained, tmp_path)
    assert result["steps"] == 6
    [report] = result["cycle_reports"]  # the twin's evaluator saw the policy's 6 actions
    assert report["steps"] == 6 and report["target_cycles"] == 1


def test_lerobot_train_cyclemanip_on_the_recording_and_deploy_it(annotated, tmp_path):
    """The cyclemanip policy reads observation.ee_pose, which `cyclemanip annotate` adds to the recording
    and `cyclemanip deploy` computes on the robot (forward kinematics)."""
    root, _ = annotated
    out = tmp_path / "run"
    run([BIN / "lerobot-train", "--policy.type=cyclemanip", "--policy.preset=cpu",
         "--policy.high_overhead_key=observation.images.head", "--policy.push_to_hub=false",
         "--policy.device=cpu", "--dataset.repo_id=local/twin", f"--dataset.root={root}", f"--output_dir={out}",
         "--steps=2", "--batch_size=4", "--num_workers=0", "--log_freq=1", "--save_freq=2"])
    ckpt = out / "checkpoints" / "last" / "pretrained_model"
    assert json.loads((ckpt / "config.json").read_text())["type"] == "cyclemanip"
    result = deploy(ckpt, tmp_path)
    assert result["steps"] == 6 and result["cycle_reports"][0]["steps"] == 6


def test_lerobot_replay_of_a_recorded_episode_repeats_the_demonstration(recorded, tmp_path):
    """The twin's episode 0 has the same layout in every session, so replaying episode 0's recorded
    actions must make the evaluator count the same cycle again."""
    p = run([BIN / "lerobot-replay", "--robot.type=bi_piper_sim", "--robot.id=replay",
             "--robot.task=bottle_shaking", "--robot.target_cycles=1", "--robot.image_size=0",
             "--dataset.repo_id=local/twin", f"--dataset.root={recorded}", "--dataset.episode=0",
             "--dataset.fps=20", "--play_sounds=false"], cwd=tmp_path)
    assert "replay BiPiperSim: scene episode 0: counted 1/1 cycles, success=True" in p.stdout + p.stderr


def test_lerobot_teleoperate_drives_the_twin_from_the_simulated_leader(tmp_path):
    """`lerobot-teleoperate` with our robot and teleoperator: the leader performs one demonstration of two
    shakes while the loop runs (no recording), and the twin's evaluator counts both and the end condition."""
    p = run([BIN / "lerobot-teleoperate", "--robot.type=bi_piper_sim", "--robot.id=tele",
             "--robot.task=bottle_shaking", "--robot.target_cycles=2", "--robot.image_size=0",
             "--teleop.type=gello_sim", "--fps=20", "--teleop_time_s=14", "--display_data=false"], cwd=tmp_path)
    log = p.stdout + p.stderr
    assert "tele BiPiperSim: scene episode 0: counted 2/2 cycles, success=True" in log, log[-3000:]
    commands = int(re.search(r"tele BiPiperSim disconnected after (\d+) commands", log).group(1))
    assert 157 <= commands <= 14 * 20 + 5  # the expert's 157 steps at N = 2 fit in the 14 s loop


def test_hardware_lost_mid_recording_keeps_the_saved_episodes(tmp_path):
    root = tmp_path / "cut"
    # 3 episodes of 2 s at 20 fps; the arms "unplug" after 60 commands, in the middle of episode 2
    p = record(root, "--robot.fail_after_steps=60", episodes=3, seconds=2, check=False)
    assert p.returncode != 0 and "simulated hardware lost after 60 commands" in p.stderr
    ds = load(root)
    assert ds.meta.total_episodes == 1 and 20 <= ds.meta.total_frames <= 41
    assert len(ds) == ds.meta.total_frames and ds[ds.meta.total_frames - 1]["episode_index"] == 0


def test_twin_in_process_clamps_and_rejects_bad_actions():
    from lerobot_cyclemanip.robots import BiPiperSim, BiPiperSimConfig
    from lerobot_cyclemanip.teleoperators import GelloSim, GelloSimConfig

    robot = BiPiperSim(BiPiperSimConfig(id="unit", image_size=0, max_relative_target=0.05))
    leader = GelloSim(GelloSimConfig(scene="unit"))
    with pytest.raises(ValueError, match="--robot.task: unknown task 'juggling'"):
        BiPiperSim(BiPiperSimConfig(id="bad", task="juggling", image_size=0)).connect()
    robot.connect()
    leader.connect()
    try:
        obs = robot.get_observation()
        assert set(obs) == set(robot.observation_features) and "head" not in obs
        goal = {k: v + 1.0 for k, v in obs.items()}  # 1 rad away from everywhere
        sent = robot.send_action(goal)
        steps = np.array([sent[k] - obs[k] for k in obs])
        assert np.all(np.abs(steps) <= 0.05 + 1e-9) and np.abs(steps).max() > 0.04
        with pytest.raises(ValueError, match="NaN"):
            robot.send_action({**goal, "left_joint_1.pos": float("nan")})
        with pytest.raises(KeyError, match="missing"):
            robot.send_action({"left_joint_1.pos": 0.0})
        a = leader.get_action()
        assert set(a) == set(leader.action_features) and a["cycle.marks"] == 0.0
    finally:
        leader.disconnect()
        robot.disconnect()
    with pytest.raises(LookupError, match="no connected bi_piper_sim with id 'unit'"):
        leader.connect()
        leader.get_action()
