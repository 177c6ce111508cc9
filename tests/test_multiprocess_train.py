"""Data-parallel training (issue 12): `accelerate launch` with 2 CPU processes (gloo) runs the real
`lerobot-train` for `cyclemanip`: every process builds its own per-sample history, gradients are synchronised
by LeRobot's accelerate path, logged metrics are averaged over the processes, one checkpoint is written, it
resumes with 2 processes and loads as `lerobot-eval` loads it. Stock `diffusion` through the same command is the
control."""

import os
import re
import socket
import sys
import warnings
from pathlib import Path

import pytest
import torch
from conftest import STATE_REPO, run

from lerobot_cyclemanip.launch_watch import run_launch

BIN = Path(sys.executable).parent
REPO = STATE_REPO
TINY = ["--policy.type=cyclemanip", "--policy.preset=cpu_state", "--policy.fusion_dim=32",
        "--policy.regression_hidden=32", "--policy.history_d_model=16", "--policy.history_ff=32",
        "--policy.language_dim=16", "--policy.push_to_hub=false", "--policy.device=cpu"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def launch(*args, log: Path, processes=2):
    """The documented CPU command: accelerate's multi-process launcher, its processes told to use the CPU.
    Each launch rendezvouses on its own free port (not the default 29500 of the launch before). A process
    that finished training but hangs in PyTorch's gloo teardown is ended (lerobot_cyclemanip.launch_watch) and
    the test goes on to check what was written; a hang during training fails with every process's stack."""
    env = dict(os.environ, MUJOCO_GL="egl", HF_HUB_OFFLINE="1", ACCELERATE_USE_CPU="true", OMP_NUM_THREADS="1")
    cmd = [BIN / "accelerate", "launch", "--multi_gpu", "--num_processes", str(processes), "--num_machines", "1",
           "--main_process_port", str(_free_port()), "--mixed_precision", "no", "--dynamo_backend", "no",
           BIN / "lerobot-train", *args]
    result = run_launch(cmd, log, env, timeout_s=600, exit_grace_s=60)
    text = log.read_text()
    if result["teardown_hang"]:
        warnings.warn(f"a process hung after 'End of training' (PyTorch gloo teardown) and was ended: {log}")
    elif result["returncode"] != 0:
        raise AssertionError(f"{' '.join(map(str, cmd))} failed:\n{text[-6000:]}")
    return text


def losses(log: str, key: str) -> list[float]:
    return [float(m) for m in re.findall(rf" {key}:([-\d.]+)", log)]


@pytest.fixture(scope="module")
def dataset(state_dataset):
    return state_dataset.root


def test_two_processes_train_resume_and_evaluate(dataset, tmp_path):
    out = tmp_path / "ddp"
    common = [f"--dataset.repo_id={REPO}", f"--dataset.root={dataset}", "--batch_size=16", "--log_freq=1",
              "--num_workers=0", "--policy.optimizer_lr=1e-3", "--policy.scheduler_warmup_steps=0"]
    log = launch(*TINY, *common, f"--output_dir={out}", "--steps=200", "--save_freq=200", log=tmp_path / "ddp.log")
    assert "Effective batch size: 16 x 2 = 32" in log
    loss = losses(log, "loss")
    assert len(loss) == 200 and sum(loss[-20:]) / 20 < 0.8 * sum(loss[:5]) / 5  # it learns
    assert [p.name for p in (out / "checkpoints").iterdir() if p.name != "last"] == ["000200"]  # one writer
    # the same files, weights and shapes as a single-process checkpoint
    single = tmp_path / "single"
    run(BIN / "lerobot-train", *TINY, *common, f"--output_dir={single}", "--steps=2", "--save_freq=2")
    ddp_ckpt = out / "checkpoints" / "000200" / "pretrained_model"
    one_ckpt = single / "checkpoints" / "000002" / "pretrained_model"
    assert sorted(p.name for p in ddp_ckpt.iterdir()) == sorted(p.name for p in one_ckpt.iterdir())
    from safetensors.torch import load_file

    a, b = load_file(ddp_ckpt / "model.safetensors"), load_file(one_ckpt / "model.safetensors")
    assert {k: v.shape for k, v in a.items()} == {k: v.shape for k, v in b.items()}
    assert not any(k.startswith("module.") for k in a)  # saved unwrapped, loadable by anyone
    assert int(a["ema_updates"]) == 200
    # resume with 2 processes
    resumed = launch(f"--config_path={ddp_ckpt / 'train_config.json'}", "--resume=true", "--steps=204",
                     "--save_freq=204", "--num_workers=0", log=tmp_path / "resume.log")
    assert "step:204" in resumed and "Effective batch size: 16 x 2 = 32" in resumed
    # the resumed checkpoint loads the way lerobot-eval loads a policy and its processors, EMA carried on (a
    # single-process checkpoint of this preset runs in lerobot-eval in test_policy_state.py)
    from lerobot.policies.factory import make_pre_post_processors

    from lerobot_policy_cyclemanip import CycleManipPolicy

    last = out / "checkpoints" / "last" / "pretrained_model"
    policy = CycleManipPolicy.from_pretrained(last)
    pre, _ = make_pre_post_processors(policy.config, pretrained_path=str(last))
    assert int(policy.state_dict()["ema_updates"]) == 204 and pre.steps


def test_stock_diffusion_through_the_same_command(dataset, tmp_path):
    log = launch("--policy.type=diffusion", "--policy.down_dims=[16,32]", "--policy.n_obs_steps=2",
                 "--policy.horizon=8", "--policy.n_action_steps=4", "--policy.drop_n_last_frames=1",
                 "--policy.push_to_hub=false", "--policy.device=cpu", f"--dataset.repo_id={REPO}",
                 f"--dataset.root={dataset}", f"--output_dir={tmp_path / 'diffusion'}", "--batch_size=4",
                 "--steps=3", "--save_freq=3", "--log_freq=1", "--num_workers=0", log=tmp_path / "diffusion.log")
    assert "Effective batch size: 4 x 2 = 8" in log and "step:3" in log


def _reduce_in_process(rank: int, path: str):
    import torch.distributed as dist

    from lerobot_policy_cyclemanip.distributed import mean_over_processes

    dist.init_process_group("gloo", init_method=f"file://{path}", rank=rank, world_size=2)
    out = mean_over_processes({"progress_accuracy": float(rank), "progress_loss": 2.0 + 2 * rank})
    assert out == {"progress_accuracy": 0.5, "progress_loss": 3.0}, out
    dist.destroy_process_group()


def test_logged_metrics_are_averaged_over_processes(tmp_path):
    from lerobot_policy_cyclemanip.distributed import mean_over_processes

    assert mean_over_processes({"a": 1.0}) == {"a": 1.0}  # one process: unchanged
    torch.multiprocessing.spawn(_reduce_in_process, args=(str(tmp_path / "rendezvous"),), nprocs=2, join=True)
