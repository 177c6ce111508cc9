"""The CPU-scale cyclemanip (`--policy.preset=cpu_state`, issue 11): the object state as the sparsely sampled
input, the regression head, actions relative to the current joints, temporal ensembling and EMA weights; trained
by the real `lerobot-train` (and resumed) on a real state-only, noise-injected dataset, evaluated by the real
`lerobot-eval` / `cyclemanip eval` on state observations."""

import json
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import STATE_REPO, build_policy, collate, run

BIN = Path(sys.executable).parent
REPO = STATE_REPO
TINY = ["--policy.type=cyclemanip", "--policy.preset=cpu_state", "--policy.fusion_dim=64",
        "--policy.regression_hidden=64", "--policy.history_d_model=32", "--policy.history_ff=64",
        "--policy.language_dim=16", "--policy.push_to_hub=false", "--policy.device=cpu"]


@pytest.fixture(scope="module")
def dataset(state_dataset):
    return state_dataset.root


def build(dataset, **overrides):
    from lerobot_policy_cyclemanip import CycleManipConfig

    kw = dict(preset="cpu_state", fusion_dim=64, regression_hidden=64, history_d_model=32, history_ff=64,
              language_dim=16, device="cpu", push_to_hub=False)
    return build_policy(CycleManipConfig(**{**kw, **overrides}), dataset, REPO)


def test_preset_reads_the_object_state_and_predicts_relative_chunks(dataset):
    from lerobot_policy_cyclemanip.history_store import relative_action_stats

    ds, policy, pre, _ = build(dataset)
    c = policy.config
    assert c.high_overhead_key == "observation.environment_state" and c.uses_lowdim_history
    assert c.head == "regression" and c.relative_actions and c.n_action_steps == 1
    assert not hasattr(policy.model, "unet") and policy.ema_model is not None
    batch = pre(collate(ds, [0, 37, len(ds) - 1]))
    env_dim = ds.meta.features["observation.environment_state"]["shape"][0]
    assert batch["observation.environment_state"].shape == (3, c.n_high_frames, env_dim)
    assert batch["action"].shape == (3, c.horizon, 14)  # raw actions: the model scales relative ones itself
    # the relative-action statistics: computed by hand from the dataset's frames
    frames = [ds[i] for i in range(len(ds))]
    episode = np.array([int(f["episode_index"]) for f in frames])
    q = np.stack([f["observation.state"].numpy() for f in frames])
    a = np.stack([f["action"].numpy() for f in frames])
    k = 3
    ahead = np.array([i + k if i + k < len(a) and episode[i + k] == episode[i] else
                      np.flatnonzero(episode == episode[i]).max() for i in range(len(a))])
    mean, std = relative_action_stats(dataset, "observation.state", c.horizon)
    np.testing.assert_allclose(mean[k], (a[ahead] - q).mean(0), atol=1e-5)
    np.testing.assert_allclose(std[k], np.maximum((a[ahead] - q).std(0), 1e-3), atol=1e-5)
    torch.testing.assert_close(policy.model.action_std, torch.from_numpy(std))
    # the target the head learns maps back exactly to the absolute chunk
    current = batch["observation.state"][:, -1]
    target = policy.model.actions_to_model(batch["action"], current)
    torch.testing.assert_close(policy.model.actions_from_model(target, current), batch["action"])
    loss, info = policy.forward(batch)
    assert torch.isfinite(loss) and "regression_loss" in info and "progress_accuracy" in info


def test_progress_target_cycles_learns_the_datasets_cycle_count(dataset, tmp_path):
    """progress_target=cycles: the head's labels are each frame's `cycle.count` (the paper's default, the
    per-episode time fraction, for the same frames differs); a dataset without cycle counts is refused by name."""
    import shutil

    import pyarrow.parquet as pq

    from lerobot_policy_cyclemanip.processor_cyclemanip import PROGRESS_LABEL

    ds, policy, pre, _ = build(dataset, progress_target="cycles")
    idx = [0, 30, 60, len(ds) // 2, len(ds) - 1]
    batch = pre(collate(ds, idx))
    counts = [int(ds[i]["cycle.count"]) for i in idx]
    assert batch[PROGRESS_LABEL].tolist() == counts and max(counts) >= 1
    _, _, time_pre, _ = build(dataset)
    assert time_pre(collate(ds, idx))[PROGRESS_LABEL].tolist() != counts
    loss, info = policy.forward(batch)
    assert torch.isfinite(loss) and "progress_accuracy" in info
    with pytest.raises(ValueError, match="progress_target='frames': choose one of"):
        build(dataset, progress_target="frames")
    # the same dataset without its cycle labels (a robot recording not yet annotated)
    bare = tmp_path / "bare"
    shutil.copytree(dataset, bare)
    for f in (bare / "data").glob("*/*.parquet"):
        pq.write_table(pq.read_table(f).drop(["cycle.count"]), f)
    info = json.loads((bare / "meta" / "info.json").read_text())
    del info["features"]["cycle.count"]
    (bare / "meta" / "info.json").write_text(json.dumps(info))
    ds2, _, pre2, _ = build(bare, progress_target="cycles")
    with pytest.raises(KeyError, match="cyclemanip annotate"):
        pre2(collate(ds2, [0, 1]))


def test_temporal_ensemble_averages_the_chunks_that_cover_now():
    from lerobot_policy_cyclemanip.modeling_cyclemanip import TemporalEnsemble

    ens = TemporalEnsemble(coeff=0.5, horizon=3)
    c0 = torch.tensor([[[0.0], [1.0], [2.0]]])  # predicted at t = 0 for t = 0, 1, 2
    c1 = torch.tensor([[[10.0], [11.0], [12.0]]])  # at t = 1 for t = 1, 2, 3
    c2 = torch.tensor([[[20.0], [21.0], [22.0]]])
    c3 = torch.tensor([[[30.0], [31.0], [32.0]]])
    w = np.exp(-0.5 * np.arange(3))
    assert ens.update(c0).item() == pytest.approx(0.0)
    assert ens.update(c1).item() == pytest.approx((w[0] * 1 + w[1] * 10) / w[:2].sum())
    assert ens.update(c2).item() == pytest.approx((w[0] * 2 + w[1] * 11 + w[2] * 20) / w.sum())
    # c0 no longer covers t = 3: only c1, c2, c3 count, c1 now the oldest
    assert ens.update(c3).item() == pytest.approx((w[0] * 12 + w[1] * 21 + w[2] * 30) / w.sum())


def test_ema_follows_training_and_is_what_acts(dataset):
    torch.manual_seed(0)
    ds, policy, pre, post = build(dataset)
    policy.train()
    opt = torch.optim.Adam(policy.get_optim_params(), lr=1e-3)
    trained = [p for group in policy.get_optim_params() for p in group["params"]]
    assert not any(p is q for p in trained for q in policy.ema_model.parameters())
    # every trainable weight once; the instruction's projection without weight decay (it died under it)
    assert len({id(p) for p in trained}) == len(trained) == sum(1 for p in policy.parameters() if p.requires_grad)
    no_decay = [g for g in policy.get_optim_params() if g.get("weight_decay") == 0.0]
    assert [id(p) for g in no_decay for p in g["params"]] == [id(p) for p in policy.model.language_proj.parameters()]
    batch = pre(collate(ds, np.random.default_rng(0).integers(0, len(ds), 16)))
    for _ in range(30):
        loss, _ = policy.forward(dict(batch))
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert int(policy.ema_updates) == 30
    trained = dict(policy.model.named_parameters())
    averaged = dict(policy.ema_model.named_parameters())
    name = "regression_head.mlp.4.weight"
    assert not torch.allclose(trained[name], averaged[name])  # the average lags behind
    policy.eval()
    assert policy._net() is policy.ema_model
    item = ds[20]
    obs = {k: item[k].unsqueeze(0) for k in ("observation.state", "observation.ee_pose",
                                               "observation.environment_state")}
    obs["task"] = [item["task"]]
    chunk_ema = policy.predict_action_chunk(pre(collate(ds, [20])))
    policy.ema_model, saved = policy.model, policy.ema_model  # act with the trained weights instead
    chunk_raw = policy.predict_action_chunk(pre(collate(ds, [20])))
    policy.ema_model = saved
    assert not torch.allclose(chunk_ema, chunk_raw)
    policy.reset()
    actions = [post(policy.select_action(pre(dict(obs)))) for _ in range(5)]
    assert all(a.shape == (1, 14) and torch.isfinite(a).all() for a in actions)
    assert len(policy._ensemble.chunks) == 5  # a chunk every step


def test_bad_head_and_ensemble_settings_are_clear_errors():
    from lerobot_policy_cyclemanip import CycleManipConfig

    with pytest.raises(ValueError, match="head"):
        CycleManipConfig(head="flow")
    with pytest.raises(ValueError, match="n_action_steps=1"):
        CycleManipConfig(temporal_ensemble_coeff=0.01, n_action_steps=4)
    with pytest.raises(ValueError, match="ema_decay"):
        CycleManipConfig(ema_decay=1.5)


def test_an_explicit_head_beats_the_presets():
    """The preset fills what was left unset: `--policy.preset=cpu_state --policy.head=diffusion` (the bench's
    cyclemanip_diffusion) must train the diffusion head, although diffusion is also the head without a preset."""
    from lerobot_policy_cyclemanip import CycleManipConfig

    assert CycleManipConfig().head == "diffusion"
    assert CycleManipConfig(preset="cpu_state").head == "regression"
    explicit = CycleManipConfig(preset="cpu_state", head="diffusion")
    assert explicit.head == "diffusion" and explicit.relative_actions  # the rest of the preset still applies
    assert explicit.clip_sample_range != 1.0  # relative chunks get the diffusion head's wider clip


def test_lerobot_train_resume_then_lerobot_eval_on_state_observations(dataset, tmp_path):
    out = tmp_path / "train"
    common = [f"--dataset.repo_id={REPO}", f"--dataset.root={dataset}", f"--output_dir={out}", "--batch_size=8",
              "--log_freq=1", "--num_workers=0"]
    # --policy.history_patch=5 gives the paper default back: a flag on the command line beats the preset (10)
    first = run(BIN / "lerobot-train", *TINY, *common, "--steps=3", "--save_freq=3", "--policy.history_patch=5")
    assert "regression_loss:" in first.stdout + first.stderr
    ckpt = out / "checkpoints" / "last" / "pretrained_model"
    cfg = json.loads((ckpt / "config.json").read_text())
    assert cfg["head"] == "regression" and cfg["preset_applied"] == "cpu_state"
    assert cfg["history_patch"] == 5 and cfg["history_dropout"] == 0.0  # named: kept; unnamed: the preset's
    assert cfg["normalization_mapping"]["ACTION"] == "IDENTITY"
    resumed = run(BIN / "lerobot-train", f"--config_path={ckpt / 'train_config.json'}", "--resume=true",
                  "--steps=6", "--save_freq=3", "--num_workers=0")
    assert "step:6" in resumed.stdout + resumed.stderr
    from safetensors.torch import load_file

    weights = load_file(out / "checkpoints" / "000006" / "pretrained_model" / "model.safetensors")
    assert int(weights["ema_updates"]) == 6  # the average was carried through the resume
    ev = tmp_path / "eval"
    run(BIN / "cyclemanip", "eval", f"--policy.path={out / 'checkpoints' / 'last' / 'pretrained_model'}",
        "--env.task=BottleShaking-v0", "--env.obs_type=state", "--env.episode_length=25", "--eval.n_episodes=2",
        "--eval.batch_size=2", "--eval.use_async_envs=false", "--policy.device=cpu", f"--output_dir={ev}")
    metrics = json.loads((ev / "cycle_metrics.json").read_text())
    assert metrics["overall"]["episodes"] == 2 and sorted(metrics["per_n"]) == ["1", "2"]
    assert json.loads((ev / "eval_info.json").read_text())["overall"]["n_episodes"] == 2


def test_lowdim_position_scale_divides_every_position_by_one_length(dataset):
    """`--policy.lowdim_position_scale`: the object state's positions (by the dataset's value names) share one
    scale, its directions and quaternions keep their own std; a dataset without names is a clear error."""
    from types import SimpleNamespace

    from lerobot_policy_cyclemanip.modeling_cyclemanip import position_dims

    _, plain, _, _ = build(dataset)
    ds, scaled, _, _ = build(dataset, lowdim_position_scale=0.03)
    names = ds.meta.features["observation.environment_state"]["names"]
    std, own = scaled.model.high_std.numpy(), plain.model.high_std.numpy()
    for i, name in enumerate(names):
        is_position = name[-2:] in ("_x", "_y", "_z") and "axis" not in name
        assert std[i] == pytest.approx(0.03 if is_position else own[i]), name
    assert {names[i] for i in position_dims(ds.meta, "observation.environment_state", len(names))} >= {
        "bottle_x", "bottle_minus_left_tcp_z"}
    meta = SimpleNamespace(features={"observation.environment_state": {"shape": [len(names)]}})
    with pytest.raises(ValueError, match="needs the names of 'observation.environment_state'"):
        position_dims(meta, "observation.environment_state", len(names))
