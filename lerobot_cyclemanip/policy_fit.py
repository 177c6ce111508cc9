"""Does a trained policy fit the env it is about to run in?

A checkpoint of one task run on another dies deep inside the model (`RuntimeError: The size of tensor a (32)
must match the size of tensor b (16)`), after the envs were built. `cyclemanip eval` asks `misfit` first and
refuses with what the checkpoint reads, what the env gives, the task the checkpoint was trained on and the
shipped checkpoint to use instead. The 1-D inputs are compared (joints, end-effector poses, object state: that
each exists and has the checkpoint's size), and the task the checkpoint learned (each task lays out its own
bodies in the object state; a cloud policy fits every task's shapes, and learned one task's motion). Images and clouds are checked only for being there, and only those a `cyclemanip` policy reads (its
high-overhead key): a policy's config lists every feature of its dataset, including those it does not read (the
point-cloud cyclemanip of an all-observation dataset lists the head camera), and policies resize and sample them.
"""

from __future__ import annotations

import json
from pathlib import Path


def policy_inputs(policy_dir: Path) -> dict[str, tuple[int, ...]]:
    """The input features a checkpoint's config.json declares: {key: shape}."""
    config = Path(policy_dir) / "config.json"
    if not config.exists():
        raise FileNotFoundError(f"--policy.path={policy_dir}: no config.json (a pretrained_model folder has one)")
    features = json.loads(config.read_text()).get("input_features") or {}
    return {key: tuple(f["shape"]) for key, f in features.items()}


def trained_task(policy_dir: Path) -> str | None:
    """The task a checkpoint was trained on: from its dataset's generation record when that dataset is here,
    else from the task name in the dataset's repo id (`cyclemanip generate` and the bench name them so)."""
    from gym_cyclemanip.tasks import TASKS

    train_config = Path(policy_dir) / "train_config.json"
    if not train_config.exists():
        return None
    dataset = json.loads(train_config.read_text()).get("dataset") or {}
    record = Path(dataset.get("root") or "/nonexistent") / "meta" / "cyclemanip.json"
    try:
        return json.loads(record.read_text())["plan"]["task"]
    except (OSError, ValueError, KeyError):
        pass
    repo = dataset.get("repo_id") or ""
    named = [t for t in TASKS if t in repo]
    return max(named, key=len) if named else None


def read_high_dim_inputs(policy_dir: Path) -> list[str]:
    """The image / cloud keys a checkpoint certainly reads: a cyclemanip policy's high-overhead key."""
    config = json.loads((Path(policy_dir) / "config.json").read_text())
    key = config.get("high_overhead_key") if config.get("type") == "cyclemanip" else None
    return [key] if key and len(policy_inputs(policy_dir).get(key, ())) > 1 else []


def misfit(policy_dir: Path, env_task_id: str, obs_type: str = "state") -> str | None:
    """None when the policy's inputs fit the env of `env_task_id` ("BlockHammering-v0") with observations
    `obs_type`, else a message naming each difference and what to run."""
    from gym_cyclemanip.environment_state import environment_state_names
    from gym_cyclemanip.episode_limits import task_class
    from lerobot_cyclemanip.env_features import FEATURES_MAP, policy_shapes

    wanted, given = policy_inputs(policy_dir), policy_shapes(env_task_id, obs_type, 1, 1)
    problems = []
    for key in read_high_dim_inputs(policy_dir):
        if key not in given:
            env_key = next((k for k, v in FEATURES_MAP.items() if v == key), key)
            problems.append(f"  {key}: the policy reads it, the env's --env.obs_type={obs_type} gives none "
                            f"(an obs_type with {env_key!r}: " + ("point_cloud or all" if env_key == "point_cloud"
                                                                  else "pixels or all") + ")")
    for key, shape in wanted.items():
        if len(shape) != 1:
            continue  # images and clouds: a config lists every dataset feature, not only those its policy reads
        if key not in given:
            problems.append(f"  {key} {shape}: the policy reads it, the env gives none")
        elif given[key] != shape:
            problems.append(f"  {key}: the policy reads {shape}, the env gives {given[key]}")
    task = trained_task(policy_dir)
    env_task = task_class(env_task_id).name
    state = "observation.environment_state"
    if task and task != env_task and state in wanted and not any(p.startswith(f"  {state}") for p in problems):
        # the same size is no fit: each task lays out its own bodies (environment_state_names)
        problems.append(f"  {state}: the policy reads {task}'s object state, the env gives {env_task}'s "
                        f"({', '.join(environment_state_names(env_task)[:2])}, ...)")
    elif task and task != env_task and not problems:
        # a cloud (or joints-only) policy fits any task's shapes, yet it learned one task's motion and counts
        problems.append(f"  the policy learned {task}'s demonstrations; the env runs {env_task}")
    if not problems:
        return None
    lines = [f"--policy.path={policy_dir}" + (f" (trained on {task})" if task else "") +
             f" does not fit --env.task={env_task_id}:", *problems]
    advice = []
    missing_views = [k for k in read_high_dim_inputs(policy_dir) if k not in given]
    if missing_views:
        view = "point_cloud" if "observation.point_cloud" in missing_views else "pixels"
        advice.append(f"pass --env.obs_type={view}")
    if task and task != env_task:
        advice.append(f"evaluate it on --env.task={task_class(task).gym_id}")
    shipped = None if missing_views else _shipped_checkpoint(env_task, obs_type)
    if shipped is not None and shipped.resolve() != Path(policy_dir).resolve():
        advice.append(f"evaluate --policy.path={shipped} on {env_task_id}")
    if advice:
        lines.append("What to do: " + "; or ".join(advice) + ".")
    return "\n".join(lines)


# The shipped checkpoints that read what each --env.obs_type gives (checkpoints/cpu: object state; cloud: clouds).
_KINDS_FOR_OBS = {"state": ["cpu"], "point_cloud": ["cloud"], "all": ["cloud", "cpu"]}


def _shipped_checkpoint(task: str, obs_type: str) -> Path | None:
    """The shipped checkpoint of `task` that fits the env's observations, if any."""
    from lerobot_cyclemanip.showcase import checkpoint

    for kind in _KINDS_FOR_OBS.get(obs_type, []):
        try:
            return checkpoint(task, kind)
        except FileNotFoundError:
            continue
    return None
