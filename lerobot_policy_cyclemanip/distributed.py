"""What the policies need to know about data-parallel training (`accelerate launch`, several processes)."""

from __future__ import annotations

import torch


def mean_over_processes(info: dict[str, float], device: torch.device | str = "cpu") -> dict[str, float]:
    """The logged training metrics averaged over the processes of a data-parallel run (LeRobot logs the main
    process's only); unchanged in a single process. Every process calls it in the same step, as DDP needs.
    `device`: where the collective runs (the loss's device: NCCL reduces CUDA tensors only)."""
    import torch.distributed as dist

    if not (dist.is_available() and dist.is_initialized()) or dist.get_world_size() == 1 or not info:
        return info
    keys = sorted(info)
    values = torch.tensor([float(info[k]) for k in keys], dtype=torch.float64, device=device)
    dist.all_reduce(values)
    return {k: float(v) / dist.get_world_size() for k, v in zip(keys, values, strict=True)}
