"""Pre/post-processors of `act_cyclemanip`: ACT's own steps (rename, batch dim, device, LeRobot's normaliser
with ACT's MEAN_STD statistics), plus the `cyclemanip` policy's history step before the normaliser. The step
attaches the dense ee-pose history, the progress label and the action chunk to training batches (it is the
same class, configured without the recent-state window and without a sparse key) and passes inference
observations through."""

from __future__ import annotations

from lerobot.processor.factory import make_default_policy_processor_steps, make_policy_processor_pipelines

from lerobot_policy_cyclemanip.configuration_act_cyclemanip import ACTCycleManipConfig
from lerobot_policy_cyclemanip.processor_cyclemanip import CycleManipHistoryStep


def make_act_cyclemanip_pre_post_processors(config: ACTCycleManipConfig, dataset_stats=None, dataset_meta=None):
    steps = make_default_policy_processor_steps(config, dataset_stats, normalizer_device=config.device)
    root = getattr(dataset_meta, "root", None) or config.dataset_root
    history = CycleManipHistoryStep(
        dataset_root=None if root is None else str(root),
        repo_id=getattr(dataset_meta, "repo_id", None) or config.dataset_repo_id,
        history_key=config.history_key, recent_key=None, high_overhead_key=None, n_recent=0,
        max_history=config.max_history, progress_bins=config.progress_bins, horizon=config.chunk_size)
    return make_policy_processor_pipelines(
        input_steps=[steps.rename_observations, steps.add_batch_dim, history, steps.to_device, steps.normalize],
        output_steps=[steps.unnormalize, steps.to_cpu],
    )
