"""What the bench scripts that drive the `c2f` commands share: running a command, and the
seconds-sized model of their --smoke modes."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from testing.presets import REPO_ROOT, TINY_TRAIN
from testing.toydata import write_toy_dataset

__all__ = ["check_checkpoint_and_out", "run_c2f", "smoke_checkpoint"]


def run_c2f(*args: str) -> None:
    """Run `c2f ARGS` in the repository root; SystemExit with its exit code and the end of its
    stderr when it fails (a bench stops at the first failed stage)."""
    out = subprocess.run([sys.executable, "-m", "c2f", *args], cwd=REPO_ROOT, capture_output=True,
                         text=True)  # fmt: skip
    if out.returncode != 0:
        raise SystemExit(f"c2f {args[0]} failed ({out.returncode}):\n{out.stderr[-4000:]}")


def check_checkpoint_and_out(checkpoint: str | None, out: str | None) -> str | None:
    """The bad-input message for a bench's --checkpoint / --out, or None when both are usable
    (--checkpoint an existing file, --out given)."""
    if checkpoint is None or out is None:
        return "--checkpoint and --out: required (or --smoke)"
    if not Path(checkpoint).is_file():
        return f"--checkpoint: {checkpoint} not found"
    return None


def smoke_checkpoint(folder: Path) -> str:
    """A 2-step tiny model on a 6-image toy dataset under `folder` (seconds): the figures mean
    nothing, a smoke run checks the plumbing. Returns the checkpoint's path."""
    data = write_toy_dataset(folder / "toy", n_images=6, seed=1)
    run_c2f("train", "--config", str(TINY_TRAIN), "--data", str(data), "--out",
            str(folder / "run"), "--max-steps", "2", "--no-progress")  # fmt: skip
    return str(folder / "run" / "checkpoints" / "last.pt")
