"""The cyclemanip policy end to end: its own data path on a real generated dataset, training by the real
`lerobot-train` (workers, resume), evaluation by the real `lerobot-eval` on our envs, checkpoints that load
back and reproduce actions, inference without labels, the per-frame feature cache, and an overfit run in
which both losses fall."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import CLOUD_REPO, build_policy, collate, run

BIN = Path(sys.executable).parent
REPO = CLOUD_REPO
TINY = ["--policy.type=cyclemanip", "--policy.preset=cpu", "--policy.down_dims=[32,64]",
        "--policy.num_points=64", "--policy.fusion_dim=64", "--policy.push_to_hub=false", "--policy.device=cpu"]


@pytest.fixture(scope="module")
def dataset(cloud_dataset):
    return cloud_dataset.root


def tiny_config(**overrides):
    from lerobot_policy_cyclemanip import CycleManipConfig

    kw = dict(preset="cpu", down_dims=(32, 64), num_points=64, fusion_dim=64, device="cpu", push_to_hub=False)
    kw.update(overrides)
    return CycleManipConfig(**kw)


def build(dataset, **overrides):
    return build_policy(tiny_config(**overrides), dataset, REPO, delta_timestamps=True)


def test_history_step_attaches_each_samples_own_history(dataset):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_cyclemanip.history_sampling import history_indices, progress_bins

    ds, policy, pre, _ = build(dataset)
    plain = LeRobotDataset(REPO, root=dataset)
    starts = [int(s) for s in plain.meta.episodes["dataset_from_index"]]
    ends = [int(e) for e in plain.meta.episodes["dataset_to_index"]]
    # the first frame of episode 1, a frame deep into episode 2, and the last frame of episode 3
    picks = [starts[1], starts[2] + 57, ends[3] - 1]
    batch = pre(collate(ds, picks))
    hist, pad = batch["observation.ee_pose"], batch["observation.ee_pose_is_pad"]
    # the batch's distinct clouds, and which of them each sample's 6 history frames are (each encoded once)
    distinct, which = batch["observation.point_cloud"], batch["observation.point_cloud_frames"]
    assert which.shape == (3, 6) and distinct.shape[1:] == (64, 3)
    assert len(torch.unique(distinct.reshape(len(distinct), -1), dim=0)) == len(distinct)  # no cloud twice
    assert len(distinct) < 3 * 6  # the episode start's 6 frames are all frame 0: one cloud
    clouds = distinct[which]
    assert hist.shape[:2] == pad.shape and hist.shape[1] == ends[3] - starts[3]
    for b, idx in enumerate(picks):
        ep = max(i for i, s in enumerate(starts) if s <= idx)
        c = idx - starts[ep]
        # dense history: every frame back to this sample's own episode start, most recent first
        assert int((~pad[b]).sum()) == c + 1
        expected = torch.stack([plain[idx - lag]["observation.ee_pose"] for lag in range(c + 1)])
        torch.testing.assert_close(hist[b, : c + 1], expected)
        assert torch.all(hist[b, c + 1:] == 0)
        # sparse history: the K frames of history_indices(t = c + 1), relative to the episode start
        for k, rel in enumerate(history_indices(c + 1, 6, "binary")):
            torch.testing.assert_close(clouds[b, k], plain[starts[ep] + int(rel)]["observation.point_cloud"][:64, :3])
        # recent states: the last 6 frames, the first frame repeated before the start
        assert batch["observation.state"].shape == (3, 6, 14)
        for r in range(6):
            torch.testing.assert_close(batch["observation.state"][b, r],
                                       plain[max(starts[ep], idx - 5 + r)]["observation.state"])
        assert int(batch["progress_label"][b]) == int(progress_bins(c, ends[ep] - starts[ep]))
    # the action chunk equals LeRobot's own delta query (last action repeated and padded past the end),
    # min/max normalised as the normaliser does
    chunked = LeRobotDataset(REPO, root=dataset, delta_timestamps={"action": [i / 20 for i in range(8)]})
    reference = collate(chunked, picks)
    lo, hi = (torch.as_tensor(ds.meta.stats["action"][k], dtype=torch.float32) for k in ("min", "max"))
    torch.testing.assert_close(batch["action"], (reference["action"] - lo) / (hi - lo + 1e-8) * 2 - 1)
    assert torch.equal(batch["action_is_pad"], reference["action_is_pad"]) and batch["action_is_pad"][2, 1:].all()
    # at the episode start everything the policy sees is frame 0
    assert torch.all(clouds[0] == clouds[0, :1])
    assert torch.allclose(batch["observation.state"][0], batch["observation.state"][0, :1].expand(6, -1))


def test_select_action_needs_no_labels_and_encodes_each_frame_once(dataset):
    ds, policy, pre, post = build(dataset)
    policy.eval()
    calls = []
    policy.model.high_encoder.register_forward_hook(lambda m, i, o: calls.append(i[0].shape[0]))
    item = ds[5]
    obs = {k: item[k].unsqueeze(0) for k in ("observation.state", "observation.ee_pose", "observation.point_cloud")}
    obs["task"] = [item["task"]]
    actions = []
    for _ in range(13):
        batch = pre(dict(obs))  # no index, no cycle.* or object.* labels: the history step passes through
        assert not any(k.startswith(("cycle.", "object.")) or k == "progress_label" for k in batch)
        actions.append(post(policy.select_action(batch)))
    assert actions[0].shape == (1, 14) and all(torch.isfinite(a).all() for a in actions)
    assert len(calls) == 13  # one encoder pass per new frame, never a re-encode of old frames
    assert policy._episode.frames == 13 and len(policy._episode.history) == 13
    policy.reset()
    assert policy._episode.frames == 0 and not policy._actions


def test_ablation_configs_change_the_model(dataset):
    _, full, _, _ = build(dataset)
    _, no_progress, _, _ = build(dataset, use_progress_head=False)
    _, no_history, _, _ = build(dataset, use_history=False)
    assert full.model.progress_head is not None and no_progress.model.progress_head is None
    assert not hasattr(no_history.model, "history_encoder") and no_history.model.progress_head is None
    assert no_history.config.n_high_frames == 2 and no_history.config.n_recent == 2  # a short window
    count = lambda p: sum(x.numel() for x in p.parameters())  # noqa: E731
    assert count(no_history) < count(no_progress) < count(full)
    ds, no_language, pre, _ = build(dataset, language_encoder="none")
    assert no_language.model.language_proj is None
    batch = pre(collate(ds, [0, 50]))
    batch.pop("task")  # without a text input the instruction is not needed
    loss, _ = no_language.forward(batch)
    assert torch.isfinite(loss)


def test_bad_configs_are_clear_errors(dataset):
    from lerobot_policy_cyclemanip import CycleManipConfig

    with pytest.raises(ValueError, match="high_sampling"):
        CycleManipConfig(high_sampling="random")
    with pytest.raises(ValueError, match="preset"):
        CycleManipConfig(preset="gpu")
    with pytest.raises(ValueError, match="observation.nope"):
        build(dataset, recent_key="observation.nope")


def test_overfit_a_few_episodes_both_losses_fall(dataset):
    torch.manual_seed(0)
    ds, policy, pre, _ = build(dataset, history_dropout=0.0)
    policy.train()
    opt = torch.optim.Adam(policy.get_optim_params(), lr=1e-3)
    gen = np.random.default_rng(0)
    # A fixed set of 8 x 32 samples from the 4 episodes, decoded once (video decoding would dominate).
    batches = [collate(ds, gen.integers(0, len(ds), 32)) for _ in range(8)]
    diff, prog = [], []
    for step in range(160):
        batch = pre(dict(batches[step % len(batches)]))
        loss, info = policy.forward(batch)
        opt.zero_grad()
        loss.backward()
        opt.step()
        diff.append(info["diffusion_loss"])
        prog.append(info["progress_loss"])
    first, last = slice(0, 16), slice(-16, None)
    assert np.mean(diff[last]) < 0.5 * np.mean(diff[first]), (diff[first], diff[last])
    assert np.mean(prog[last]) < 0.6 * np.mean(prog[first]), (prog[first], prog[last])


def test_lerobot_train_with_workers_resume_then_cyclemanip_eval(dataset, tmp_path):
    out = tmp_path / "train"
    common = [f"--dataset.repo_id={REPO}", f"--dataset.root={dataset}", f"--output_dir={out}", "--batch_size=4",
              "--log_freq=1"]
    run(BIN / "lerobot-train", *TINY, *common, "--steps=2", "--save_freq=2", "--num_workers=2")
    ckpt = out / "checkpoints" / "last" / "pretrained_model"
    cfg = json.loads((ckpt / "config.json").read_text())
    assert cfg["type"] == "cyclemanip" and cfg["preset_applied"] == "cpu" and cfg["num_points"] == 64
    pre_json = json.loads((ckpt / "policy_preprocessor.json").read_text())
    assert "cyclemanip_history" in [s.get("registry_name") for s in pre_json["steps"]]
    # resume from the checkpoint and train two more steps (the history step is rebuilt from its json)
    resumed = run(BIN / "lerobot-train", f"--config_path={ckpt / 'train_config.json'}", "--resume=true",
                  "--steps=4", "--save_freq=2", "--num_workers=0")
    assert "step:4" in resumed.stdout + resumed.stderr
    assert (out / "checkpoints" / "000004" / "pretrained_model" / "model.safetensors").exists()
    # `cyclemanip eval`: lerobot-eval (run as its child, with its flags) plus the cycle metrics it cannot report,
    # here with a synchronous vector env of batch 1 (lerobot-eval itself, with async envs, runs the cloud preset's
    # checkpoint in test_policy_cloud.py; the policy in rerun is in test_demo.py)
    cm = tmp_path / "cm_eval"
    run(BIN / "cyclemanip", "eval", f"--policy.path={out / 'checkpoints' / 'last' / 'pretrained_model'}",
        "--env.task=BottleShaking-v0", "--env.obs_type=point_cloud", "--env.image_size=64", "--env.n_points=256",
        "--env.episode_length=20", "--eval.n_episodes=3", "--eval.batch_size=1", "--eval.use_async_envs=false",
        "--policy.device=cpu", f"--output_dir={cm}")
    metrics = json.loads((cm / "cycle_metrics.json").read_text())
    assert metrics["overall"]["episodes"] == 3 and metrics["seeds"] == [1000, 1001, 1002]
    assert sorted(metrics["per_n"]) == ["1", "2", "3"]  # N = 1 + seed mod 8
    assert metrics["lerobot_pc_success"] == 100.0 * metrics["overall"]["success_rate"] / 100.0


def test_checkpoint_loads_back_and_reproduces_actions(dataset, tmp_path):
    from lerobot_policy_cyclemanip import CycleManipPolicy

    ds, policy, pre, _ = build(dataset)
    policy.eval()
    policy.save_pretrained(tmp_path / "ckpt")
    loaded = CycleManipPolicy.from_pretrained(tmp_path / "ckpt")
    loaded.eval()
    assert loaded.config.dataset_root == str(dataset)
    torch.testing.assert_close(loaded.model.history_diff_std, policy.model.history_diff_std)
    item = ds[30]
    obs = {k: item[k].unsqueeze(0) for k in ("observation.state", "observation.ee_pose", "observation.point_cloud")}
    obs["task"] = [item["task"]]
    outs = []
    for p in (policy, loaded):
        torch.manual_seed(7)
        p.reset()
        outs.append(torch.stack([p.select_action(pre(dict(obs))) for _ in range(8)]))
    torch.testing.assert_close(outs[0], outs[1])


def test_image_history_option_trains_and_acts(dataset):
    ds, policy, pre, _ = build(dataset, high_overhead_key="observation.images.head",
                               spatial_softmax_num_keypoints=8, vision_backbone="resnet18")
    batch = pre(collate(ds, [0, 40, 100]))
    assert batch["observation.images.head"].shape == (3, 6, 3, 64, 64)
    loss, info = policy.forward(batch)
    loss.backward()
    assert np.isfinite(info["diffusion_loss"])
    policy.eval()
    item = ds[3]
    obs = {k: item[k].unsqueeze(0) for k in ("observation.state", "observation.ee_pose", "observation.images.head")}
    obs["task"] = [item["task"]]
    assert policy.select_action(pre(obs)).shape == (1, 14)


def test_language_encoders(tmp_path):
    from transformers import AutoTokenizer, CLIPTextConfig, CLIPTextModelWithProjection

    from lerobot_policy_cyclemanip import language

    assert language.instruction_count("shake the bottle three times") == 3
    assert language.instruction_count("hit it 5 times, then put it back") == 5
    assert language.instruction_count("tap SOS on the button") is None
    a, b = language.encode(["shake it 3 times", "shake the bottle three times"], "minilm", "", "count")
    torch.testing.assert_close(a, b)  # count mode: both are "3"
    full = language.encode(["shake it 3 times", "shake the bottle three times"], "minilm", "", "full")
    assert full.shape == (2, 384) and not torch.allclose(full[0], full[1])
    # CLIP through its real loading path, on a tiny randomly initialised text tower made here
    tok = AutoTokenizer.from_pretrained(language._minilm_dir())
    tiny = CLIPTextModelWithProjection(CLIPTextConfig(vocab_size=tok.vocab_size, hidden_size=32, intermediate_size=64,
                                                      num_hidden_layers=1, num_attention_heads=2, projection_dim=16,
                                                      max_position_embeddings=64))
    tiny.save_pretrained(tmp_path / "clip")
    tok.save_pretrained(tmp_path / "clip")
    assert language.embedding_dim("clip", str(tmp_path / "clip")) == 16
    assert language.encode(["hammer 2 times"], "clip", str(tmp_path / "clip"), "full").shape == (1, 16)
    # Weights that are not here and cannot be downloaded: a clear error saying what to do.
    code = "from lerobot_policy_cyclemanip import language; language.embedding_dim('clip', 'nobody/no-clip')"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env=dict(os.environ, HF_HUB_OFFLINE="1"), timeout=300)
    assert proc.returncode != 0 and "--policy.language_encoder=minilm runs offline" in proc.stderr
