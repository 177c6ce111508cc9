"""Pushing a generated dataset to the Hugging Face Hub, with errors that say what to do.

Pushing happens after the dataset is complete on disk and never modifies it, so a failed push (no
token, no network, no permission) leaves the local dataset exactly as it was.
"""

from __future__ import annotations

from pathlib import Path


class HubPushError(RuntimeError):
    pass


def push_dataset(root: Path, repo_id: str, private: bool = False) -> str:
    """Upload the dataset at `root` as `repo_id` with its card; returns the dataset URL."""
    from huggingface_hub import get_token

    from lerobot_cyclemanip.cards import card_kwargs, load_generation_record
    from lerobot_cyclemanip.generate import GenerationPlan

    root = Path(root)
    retry = (f"the local dataset at {root} is intact; push it later with "
             f"`cyclemanip push --root {root} --repo-id {repo_id}`")
    if get_token() is None:
        raise HubPushError(f"no Hugging Face token found: run `hf auth login` or set HF_TOKEN, then retry; {retry}")
    record = load_generation_record(root)
    plan_dict = dict(record["plan"], repo_id=repo_id)
    plan_dict["cycles"] = tuple(plan_dict["cycles"])
    plan = GenerationPlan(**plan_dict)
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    try:
        ds = LeRobotDataset(repo_id, root=root)
        ds.push_to_hub(private=private, **card_kwargs(plan, record["episodes"], record.get("command")))
    except Exception as err:  # network, auth or hub errors all end the same way for the user
        raise HubPushError(f"pushing to the Hub as {repo_id} failed ({type(err).__name__}: {err}); {retry}") from err
    return f"https://huggingface.co/datasets/{repo_id}"
