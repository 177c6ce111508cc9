"""An earlier commit's source tree beside this one, for the benchmarks that time the same command on both.

`baseline_tree(rev, out)` checks `rev` out under OUT/baseline_src with `git worktree add` and removes it (and its
registration in the repository) when the block ends, also when it ends with an error. Run a child process from it
with `PYTHONPATH=<tree>` and `cwd=<tree>` so that it imports that tree's packages before the installed ones.
"""

from __future__ import annotations

import subprocess
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]


def short_rev(rev: str) -> str:
    return subprocess.run(["git", "rev-parse", "--short", rev], cwd=REPO_ROOT, check=True, capture_output=True,
                          text=True).stdout.strip()


@contextmanager
def baseline_tree(rev: str, out: Path) -> Iterator[Path]:
    tree = out.resolve() / "baseline_src"
    if tree.exists():  # a checkout left by an interrupted run: start from a clean one
        subprocess.run(["git", "worktree", "remove", "--force", str(tree)], cwd=REPO_ROOT, check=False)
        subprocess.run(["rm", "-rf", str(tree)], check=True)
    subprocess.run(["git", "worktree", "add", "--detach", str(tree), short_rev(rev)], cwd=REPO_ROOT, check=True)
    try:
        yield tree
    finally:
        subprocess.run(["git", "worktree", "remove", "--force", str(tree)], cwd=REPO_ROOT, check=False)
