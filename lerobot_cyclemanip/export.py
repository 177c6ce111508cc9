"""`cyclemanip export`: a bench training's checkpoint as a folder `--policy.path` takes, executed as validated.

A bench folder keeps every training's checkpoints (`train/<task>/<method>/checkpoints/<step>/pretrained_model`)
and, per training, the temporal-ensembling coefficient its validation seeds chose (`validation/.../choice.json`),
which is how its row in results.md was evaluated. Exporting copies the final checkpoint and writes that choice
into its config.json, so that `lerobot-eval` / `cyclemanip eval` / `cyclemanip deploy` run it as reported.

`half=True` stores the float weights as float16: a `cyclemanip` checkpoint holds the trained weights and their
moving average (the one it acts with), 6 MB at float32, 3 MB at float16. Loading casts them back into the
float32 model (torch's `load_state_dict` copies into the existing parameters), so nothing else changes; what it
costs in success is measured by benchmarks/half_precision_check.py (docs/half_precision.json).
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

WEIGHTS = "model.safetensors"


def bench_checkpoint(bench: Path, task: str, method: str) -> Path:
    """The final checkpoint of `method` on `task` in bench folder `bench`, with a clear error when it is not there."""
    settings = bench / "settings.json"
    if not settings.exists():
        raise FileNotFoundError(f"{bench}: not a bench folder (no settings.json; `cyclemanip bench --out` makes one)")
    preset = json.loads(settings.read_text())["settings"]
    # a task with its own steps in the preset (per_task) ends at those
    steps = preset.get("per_task", {}).get(task, {}).get("steps", preset["steps"])
    final = bench / "train" / task / method / "checkpoints" / f"{steps:06d}" / "pretrained_model"
    if not final.exists():
        trained = sorted(p.name for p in (bench / "train" / task).glob("*") if p.is_dir()) if (
            bench / "train" / task).exists() else []
        raise FileNotFoundError(f"{final}: {method} on {task} has not finished its {steps} steps in {bench} "
                                f"(trainings of {task} there: {', '.join(trained) or 'none'}); rerun its "
                                "`cyclemanip bench` command to finish it")
    return final


def validated_coeff(bench: Path, task: str, method: str) -> float | None:
    """The ensemble coefficient the validation chose for that training (None: no validation was run)."""
    choice = bench / "validation" / task / method / "choice.json"
    return json.loads(choice.read_text())["chosen"] if choice.exists() else None


def halve_weights(path: Path) -> None:
    """Rewrite a safetensors file with its float32 tensors as float16 (other dtypes, e.g. counters, kept)."""
    import torch
    from safetensors.torch import load_file, save_file

    tensors = load_file(str(path))
    save_file({k: v.half() if v.dtype == torch.float32 else v for k, v in tensors.items()}, str(path),
              metadata={"format": "pt"})


def export_checkpoint(bench: Path, task: str, method: str, out: Path, half: bool = False,
                      overwrite: bool = False) -> Path:
    """Copy the final checkpoint of `method` on `task` from `bench` to `out`, executed as validated; returns `out`."""
    source = bench_checkpoint(Path(bench), task, method)
    out = Path(out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        if not overwrite:
            raise FileExistsError(f"{out} exists and is not an empty folder; pass --overwrite to replace it "
                                  "(nothing was changed)")
        if out.is_dir():
            shutil.rmtree(out)
        else:
            out.unlink()
    shutil.copytree(source, out, dirs_exist_ok=True)
    config = json.loads((out / "config.json").read_text())
    config["pretrained_path"] = str(source)  # where it came from
    coeff = validated_coeff(Path(bench), task, method)
    if coeff is not None and "temporal_ensemble_coeff" in config:
        config["temporal_ensemble_coeff"] = coeff
    (out / "config.json").write_text(json.dumps(config, indent=4))
    if half:
        halve_weights(out / WEIGHTS)
    for f in out.glob("*.safetensors"):  # safetensors writes its files owner-only; a shipped folder is for everyone
        f.chmod(0o644)
    return out
