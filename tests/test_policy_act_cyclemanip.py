"""`act_cyclemanip` (issue 13): LeRobot's ACT with CycleManip's dense history as an extra encoder token and the
progress head on it. Trained by the real `lerobot-train` (and resumed), evaluated by the real `lerobot-eval` /
`cyclemanip eval`, on a real state-only dataset; the history step and the history encoder are the ones the
`cyclemanip` policy uses."""

import json
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import STATE_REPO, build_policy, collate, run

BIN = Path(sys.executable).parent
REPO = STATE_REPO
TINY = dict(dim_model=32, n_heads=2, dim_feedforward=64, n_encoder_layers=1, n_decoder_layers=1,
            n_vae_encoder_layers=1, latent_dim=8, chunk_size=8, n_action_steps=1, temporal_ensemble_coeff=0.01,
            history_d_model=16, history_ff=32, pretrained_backbone_weights=None, device="cpu", push_to_hub=False)
TINY_FLAGS = ["--policy.type=act_cyclemanip"] + [
    f"--policy.{k}={'null' if v is None else str(v).lower() if isinstance(v, bool) else v}" for k, v in TINY.items()]


@pytest.fixture(scope="module")
def dataset(state_dataset):
    return state_dataset.root


def build(dataset, **overrides):
    from lerobot_policy_cyclemanip import ACTCycleManipConfig

    return build_policy(ACTCycleManipConfig(**{**TINY, **overrides}), dataset, REPO)


def test_shares_the_cyclemanip_history_step_and_encoder(dataset):
    from lerobot_policy_cyclemanip.encoders import DenseHistoryEncoder
    from lerobot_policy_cyclemanip.modeling_cyclemanip import CycleManipModel
    from lerobot_policy_cyclemanip.processor_cyclemanip import CycleManipHistoryStep

    ds, policy, pre, _ = build(dataset)
    assert type(policy.history_encoder) is DenseHistoryEncoder
    assert "DenseHistoryEncoder" in CycleManipModel.__init__.__code__.co_names  # the same class in both policies
    steps = [s for s in pre.steps if isinstance(s, CycleManipHistoryStep)]
    assert len(steps) == 1 and steps[0].n_recent == 0 and steps[0].high_overhead_key is None
    # per-sample history: every past ee pose of the sample's own episode, most recent first
    frames = [ds[i] for i in range(len(ds))]
    episode = np.array([int(f["episode_index"]) for f in frames])
    pose = np.stack([f["observation.ee_pose"].numpy() for f in frames])
    picks = [0, 40, len(ds) - 1]
    batch = pre(collate(ds, picks))
    hist, pad = batch["observation.ee_pose"], batch["observation.ee_pose_is_pad"]
    assert hist.dim() == 3 and hist.shape[0] == 3
    stats = ds.meta.stats["observation.ee_pose"]
    mean, std = (np.asarray(stats[k], dtype=np.float32) for k in ("mean", "std"))
    for row, i in enumerate(picks):
        past = np.flatnonzero(episode[: i + 1] == episode[i])[::-1]  # frame i back to the episode start
        assert int((~pad[row]).sum()) == len(past)
        np.testing.assert_allclose(hist[row, : len(past)].numpy(), (pose[past] - mean) / (std + 1e-8), atol=1e-4)
    # the current frame of the other keys is ACT's usual input; the chunk and the progress label are attached
    assert batch["observation.state"].shape == (3, 14) and batch["action"].shape == (3, 8, 14)
    assert batch["progress_label"].shape == (3,) and "action_is_pad" in batch
    loss, info = policy.forward(batch)
    assert torch.isfinite(loss) and {"l1_loss", "progress_loss", "progress_accuracy"} <= set(info)


def test_the_history_token_enters_acts_encoder_and_changes_the_actions(dataset):
    torch.manual_seed(0)
    ds, policy, pre, post = build(dataset)
    policy.eval()
    seen = []
    handle = policy.model.encoder.register_forward_hook(lambda m, a, out: seen.append(out.shape[0]))
    item = ds[30]
    obs = {k: item[k].unsqueeze(0) for k in ("observation.state", "observation.ee_pose",
                                               "observation.environment_state")}
    obs["task"] = ["shake the bottle 2 times"]
    policy.reset()
    a1 = post(policy.select_action(pre(dict(obs))))
    handle.remove()
    # ACT's tokens (latent, joints, object state) plus the history and the instruction tokens
    assert seen == [5] and a1.shape == (1, 14) and policy.model.encoder_1d_feature_pos_embed.num_embeddings == 3
    # no label, no index at inference: only observations, and the history is the policy's own memory
    assert len(policy._frames) == 1
    # the same current frame after another past gives another action: the history reaches the output
    policy.temporal_ensembler.reset()
    fresh = post(policy.select_action(pre(dict(obs))))  # past = [frame 30, frame 30]
    policy.reset()
    for j in (0, 10, 20):
        other = {k: ds[j][k].unsqueeze(0) for k in obs if k != "task"}
        policy.select_action(pre({**other, "task": obs["task"]}))
    policy.temporal_ensembler.reset()
    moved = post(policy.select_action(pre(dict(obs))))
    assert not torch.allclose(fresh, moved)
    assert len(policy._frames) == 4
    # ... and another commanded count, with the same history, another action: the instruction reaches it too
    policy.temporal_ensembler.reset()
    policy._frames.pop()
    recount = post(policy.select_action(pre({**obs, "task": ["shake the bottle 7 times"]})))
    assert not torch.allclose(recount, moved)
    policy.reset()
    assert len(policy._frames) == 0


def test_missing_history_key_and_unlabelled_training_batches_are_clear_errors(dataset):
    from lerobot_policy_cyclemanip import ACTCycleManipConfig

    with pytest.raises(ValueError, match="history_key"):
        build(dataset, history_key="observation.nothing")
    ds, policy, _, _ = build(dataset)
    with pytest.raises(KeyError, match="per-sample history"):
        policy.forward(collate(ds, [0, 1]))  # a stock batch, not from the policy's preprocessor
    with pytest.raises(ValueError, match="max_history"):
        ACTCycleManipConfig(max_history=0)


@pytest.fixture(scope="module")
def trained(dataset, tmp_path_factory):
    """One real lerobot-train -> resume chain, shared by the tests below: 3 steps with two DataLoader workers
    (the history step attaches each sample's history inside them) and a weight average (decay 0.5, a rate
    high enough that the average visibly lags), then resumed to step 6."""
    out = tmp_path_factory.mktemp("act_cyclemanip_train") / "train"
    common = [f"--dataset.repo_id={REPO}", f"--dataset.root={dataset}", f"--output_dir={out}", "--batch_size=8",
              "--log_freq=1", "--policy.ema_decay=0.5", "--policy.optimizer_lr=1e-2"]
    first = run(BIN / "lerobot-train", *TINY_FLAGS, *common, "--steps=3", "--save_freq=3", "--num_workers=2")
    ckpt3 = out / "checkpoints" / "000003" / "pretrained_model"
    resumed = run(BIN / "lerobot-train", f"--config_path={ckpt3 / 'train_config.json'}", "--resume=true",
                  "--steps=6", "--save_freq=3", "--num_workers=0")
    return out, first.stdout + first.stderr, resumed.stdout + resumed.stderr


def _weights(out, step):
    from safetensors.torch import load_file

    return load_file(out / "checkpoints" / f"{step:06d}" / "pretrained_model" / "model.safetensors")


def test_lerobot_train_resume_then_lerobot_eval(trained, tmp_path):
    out, first, resumed = trained
    assert "progress_accuracy:" in first and "l1_loss:" in first
    ckpt = out / "checkpoints" / "last" / "pretrained_model"
    cfg = json.loads((ckpt / "config.json").read_text())
    assert cfg["type"] == "act_cyclemanip" and cfg["use_progress_head"]
    assert "step:6" in resumed
    w3, w6 = _weights(out, 3), _weights(out, 6)
    assert any(k.startswith("history_encoder.") for k in w6) and "history_diff_scale" in w6
    assert not torch.equal(w3["history_pos_embed.weight"], w6["history_pos_embed.weight"])  # it trains
    torch.testing.assert_close(w3["history_diff_scale"], w6["history_diff_scale"])
    ev = tmp_path / "eval"
    run(BIN / "cyclemanip", "eval", f"--policy.path={ckpt}", "--env.task=BottleShaking-v0", "--env.obs_type=state",
        "--env.episode_length=25", "--eval.n_episodes=2", "--eval.batch_size=2", "--eval.use_async_envs=false",
        "--policy.device=cpu", f"--output_dir={ev}")
    metrics = json.loads((ev / "cycle_metrics.json").read_text())
    assert metrics["overall"]["episodes"] == 2 and sorted(metrics["per_n"]) == ["1", "2"]


def test_relative_actions_train_on_offsets_from_the_joints_and_act_in_absolute_targets(dataset, tmp_path):
    from lerobot_policy_cyclemanip.history_store import relative_action_stats
    from lerobot_policy_cyclemanip.modeling_act_cyclemanip import ACTCycleManipPolicy

    torch.manual_seed(0)
    ds, policy, pre, post = build(dataset, relative_actions=True)
    mean, std = relative_action_stats(dataset, "observation.state", TINY["chunk_size"])
    np.testing.assert_allclose(policy.relative_mean.numpy(), mean)
    np.testing.assert_allclose(policy.relative_std.numpy(), std)
    # the normaliser leaves actions raw (the policy scales them per chunk offset); its target is a - q[t]
    picks = [3, 50]
    batch = pre(collate(ds, picks))
    raw = torch.stack([ds[i + k]["action"] for i in picks for k in range(8)]).reshape(2, 8, 14)
    torch.testing.assert_close(batch["action"], raw)
    q = torch.stack([ds[i]["observation.state"] for i in picks])
    torch.testing.assert_close(policy._joints(batch), q, atol=1e-5, rtol=0)
    targets = []
    handle = policy.model.register_forward_pre_hook(lambda m, a: targets.append(a[0]["action"].clone()))
    loss, _ = policy.forward(batch)
    handle.remove()
    assert torch.isfinite(loss)
    torch.testing.assert_close(targets[0], (raw - q.unsqueeze(1) - policy.relative_mean) / policy.relative_std)
    # acting: a zero model output is the mean offset from the current joints, in absolute joint targets
    policy.eval()
    handle = policy.model.action_head.register_forward_hook(lambda m, a, out: torch.zeros_like(out))
    item = ds[30]
    obs = {k: item[k].unsqueeze(0) for k in ("observation.state", "observation.ee_pose",
                                               "observation.environment_state")}
    chunk = policy.predict_action_chunk(pre({**obs, "task": ["shake the bottle 2 times"]}))
    handle.remove()
    torch.testing.assert_close(chunk[0], item["observation.state"] + policy.relative_mean, atol=1e-5, rtol=0)
    # the scales travel with the checkpoint
    policy.save_pretrained(tmp_path / "rel")
    loaded = ACTCycleManipPolicy.from_pretrained(tmp_path / "rel")
    assert loaded.config.relative_actions
    torch.testing.assert_close(loaded.relative_std, policy.relative_std)
    torch.testing.assert_close(loaded.state_mean, policy.state_mean)
    with pytest.raises(ValueError, match="observation.state"):
        build(dataset, relative_actions=True, input_features={
            k: v for k, v in policy.config.input_features.items() if k != "observation.state"})


def test_weight_average_acts_in_eval_mode_and_travels_with_checkpoints(dataset, trained, tmp_path):
    from lerobot_policy_cyclemanip.modeling_act_cyclemanip import ACTCycleManipPolicy

    out, _, _ = trained
    saved = _weights(out, 3)
    assert int(saved["weight_average.updates"]) == 3 and not bool(saved["weight_average.swapped_in"])
    trained_w, average = saved["history_pos_embed.weight"], saved["weight_average.avg__history_pos_embed__weight"]
    assert not torch.equal(trained_w, average)  # the average lags the trained weights
    # lerobot-eval's loader: eval mode acts with the average, train mode gets the trained weights back
    policy = ACTCycleManipPolicy.from_pretrained(out / "checkpoints" / "000003" / "pretrained_model")
    assert not policy.training
    torch.testing.assert_close(policy.history_pos_embed.weight, average)
    # saved while acting with the average, it loads the same
    policy.save_pretrained(tmp_path / "in_eval")
    again = ACTCycleManipPolicy.from_pretrained(tmp_path / "in_eval")
    torch.testing.assert_close(again.history_pos_embed.weight, average)
    again.train()
    torch.testing.assert_close(again.history_pos_embed.weight, trained_w)
    with pytest.raises(RuntimeError, match="eval mode"):
        policy.weight_average.update()
    # the resumed run (3 -> 6) continued the average from the checkpoint's: a new one would count 3
    assert int(_weights(out, 6)["weight_average.updates"]) == 6
    with pytest.raises(ValueError, match="ema_decay"):
        build(dataset, ema_decay=1.5)
