"""Interruption trials of `c2f train`: SIGKILL a tiny CLI run at seeded random moments, then
`--resume` it to the end. Each trial checks that the resumed run starts at the last checkpoint
the killed one wrote, and that every step's logged losses and learning rate, its validation
and its final weights and memory equal those of one uninterrupted run (shared by the trials).

A kill before the first checkpoint leaves nothing to resume: `--resume` must then refuse with
exit 2 naming the missing checkpoint, and a fresh start (no --resume) in the same folder must
still reproduce the reference. A kill during a checkpoint write must leave the previous
checkpoint whole (the write is atomic); its temporary is deleted by the resumed run.
"""

from __future__ import annotations

import csv
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from c2f.cli import main as c2f_main
from testing.presets import REPO_ROOT, TINY_TRAIN
from testing.toydata import write_toy_dataset
from train.checkpoint import read_checkpoint, temp_pattern

pytestmark = pytest.mark.slow  # about 50 CPU-s

#: 6 steps: checkpoints at 2, 4 and 6, so that a kill finds none or one to resume from (8 steps
#: gave one more resume point for 40% more CPU time in every run: 5.2 against 3.7 CPU-s of
#: training in-process, 2026-12-22).
MAX_STEPS = 6
#: A checkpoint every 2 steps and a cosine schedule with warm-up (the learning rate differs per
#: step, so resuming at a wrong step would show in the log).
FLAGS = ["--max-steps", str(MAX_STEPS), "--checkpoint_every", "2", "--optim.schedule", "cosine",
         "--optim.warmup_steps", "3", "--device", "cpu", "--no-progress"]  # fmt: skip
#: Columns that must be identical to the uninterrupted run's (the others are timings).
EXACT = ("step", "lr", "loss", "loss_vertex", "loss_background", "val_acc", "val_acc_near")
TRIALS = 5
SEED = 20240611


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    return write_toy_dataset(tmp_path_factory.mktemp("toy") / "cars", n_images=8, seed=3)


def _args(dataset: Path, run: Path) -> list[str]:
    return ["train", "--config", str(TINY_TRAIN), "--data", f"toy={dataset}", *FLAGS,
            "--out", str(run)]  # fmt: skip


def _rows(run: Path) -> list[dict[str, str]]:
    path = run / "metrics.csv"
    if not path.is_file():
        return []
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _logged_steps(run: Path) -> int:
    """The last training step logged so far (a half-written last line is ignored)."""
    try:
        text = (run / "metrics.csv").read_text()
    except FileNotFoundError:
        return 0
    lines = text.split("\n")[1:-1]  # after the header; the last piece may be half written
    steps = [ln.split(",") for ln in lines]
    return max((int(c[0]) for c in steps if len(c) > 2 and c[2]), default=0)  # loss rows


def _exact(rows: list[dict[str, str]]) -> list[tuple[str, ...]]:
    return [tuple(r[k] for k in EXACT) for r in rows]


@pytest.fixture(scope="module")
def reference(dataset, tmp_path_factory):
    """The uninterrupted run: (its metrics rows, its final checkpoint, mean seconds per step)."""
    run = tmp_path_factory.mktemp("reference") / "run"
    assert c2f_main(_args(dataset, run)) == 0
    rows = _rows(run)
    times = [float(r["elapsed_s"]) for r in rows if r["loss"]]
    assert [int(r["step"]) for r in rows if r["loss"]] == list(range(1, MAX_STEPS + 1))
    step_s = (times[-1] - times[0]) / (len(times) - 1)
    return rows, read_checkpoint(run), step_s


def _same_state(a: dict, b: dict, what: str) -> None:
    assert a.keys() == b.keys(), what
    for k in a:
        assert torch.equal(a[k], b[k]), f"{what}: {k}"


def _kill_at_random(dataset: Path, run: Path, rng: random.Random, step_s: float) -> int:
    """Start the CLI run in a fresh process and SIGKILL it at a random moment: after a random
    number of logged steps (0: during start-up, within 6 s) plus a random part of a step.
    Returns the process's exit status (-9 when killed, 0 when it finished first)."""
    wait_steps = rng.randrange(0, MAX_STEPS - 1)
    extra = rng.uniform(0.0, 6.0 if wait_steps == 0 else 1.2 * step_s)
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT), "OMP_WAIT_POLICY": "PASSIVE"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "c2f", *_args(dataset, run)],
        cwd=REPO_ROOT,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    deadline = time.monotonic() + 120
    first = None  # (time, step) when the log first showed a step
    while wait_steps and _logged_steps(run) < wait_steps and proc.poll() is None:
        assert time.monotonic() < deadline, "the run logged no step within 120 s"
        if first is None and _logged_steps(run):
            first = (time.monotonic(), _logged_steps(run))
        time.sleep(0.01)
    done = _logged_steps(run)
    if wait_steps and first is not None and done > first[1]:
        # The same share of a step, at this run's own pace when it is faster than the
        # reference's: on a machine whose load fell since the reference ran, the reference's
        # step time let runs finish before their kill.
        own = (time.monotonic() - first[0]) / (done - first[1])
        extra *= min(1.0, own / step_s)
    time.sleep(extra)
    proc.send_signal(signal.SIGKILL)
    _, err = proc.communicate()
    assert proc.returncode in (0, -signal.SIGKILL), err.decode(errors="replace")
    return proc.returncode


@pytest.mark.slow(seconds=40)
def test_kill_9_at_random_moments_then_resume_equals_an_uninterrupted_run(
    dataset, reference, tmp_path, capsys
):
    ref_rows, ref_ckpt, step_s = reference
    rng = random.Random(SEED)
    outcomes = []
    for trial in range(TRIALS):
        run = tmp_path / f"trial{trial}"
        rc = _kill_at_random(dataset, run, rng, step_s)
        ckpt = run / "checkpoints" / "last.pt"
        temps = [p for p in ckpt.parent.glob("*") if temp_pattern(ckpt).fullmatch(p.name)]
        before = _rows(run)
        capsys.readouterr()
        if ckpt.exists():
            # The last checkpoint is whole whatever the kill interrupted.
            at = read_checkpoint(ckpt)["step"]
            assert at % 2 == 0 and 2 <= at <= MAX_STEPS, (trial, at)
            assert c2f_main([*_args(dataset, run), "--resume"]) == 0, capsys.readouterr().err
            after = _rows(run)
            # It resumed at `at`: the rows up to it are the killed run's, timings included;
            # rows logged after it by the killed run were logged anew (other timings).
            kept = [r for r in before if int(r["step"]) <= at]
            assert after[: len(kept)] == kept, trial
            redone = {r["step"]: r["elapsed_s"] for r in before if int(r["step"]) > at}
            assert all(redone[r["step"]] != r["elapsed_s"] for r in after if r["step"] in redone)
        else:
            at = 0
            assert rc == -signal.SIGKILL
            assert c2f_main([*_args(dataset, run), "--resume"]) == 2
            err = capsys.readouterr().err
            assert "last.pt: checkpoint not found" in err and "Traceback" not in err, err
            assert c2f_main(_args(dataset, run)) == 0  # a fresh start in the same folder
            after = _rows(run)
        assert not [p for p in ckpt.parent.iterdir() if temp_pattern(ckpt).fullmatch(p.name)]
        # Every step once, and the same losses, learning rates and validation as the reference.
        assert _exact(after) == _exact(ref_rows), trial
        final = read_checkpoint(run)
        assert final["step"] == MAX_STEPS
        _same_state(final["model"], ref_ckpt["model"], f"trial {trial} model")
        _same_state(final["memory"], ref_ckpt["memory"], f"trial {trial} memory")
        for k, st in ref_ckpt["optimizer"]["state"].items():
            assert torch.equal(st["exp_avg_sq"], final["optimizer"]["state"][k]["exp_avg_sq"])
        outcomes.append((rc, at, len(temps)))
    killed = [o for o in outcomes if o[0] == -signal.SIGKILL]
    assert len(killed) >= TRIALS - 1, outcomes  # at most one run may finish before its kill
    print("trials (exit status, resumed at step, stale temporaries):", outcomes)
