"""Class 2 of issue #27: signals in every long command. c2f.cli.main runs each subcommand under
posecore.interrupt.stop_signals: SIGINT, SIGTERM (and SIGHUP) end it with one line on stderr
and exit 128 + the signal number, no traceback; a closed stdout ends it quietly.

- The table: each command, in-process, gets a real signal (os.kill of this process) from inside
  its run (when it first reads dataset.json, or for import and demo when their work starts).
- Mid-run: `c2f train` and `c2f infer` get SIGINT after their first checkpoint / predicted
  image (in this process), then SIGTERM in a fresh process resuming them; the same command
  then resumes to the end, and its outputs equal an uninterrupted run's (weights bit for bit;
  predictions but for time_s).
- `c2f check ... | head` with the reader gone: no BrokenPipeError traceback, exit 141.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from c2f.cli import main as c2f_main
from testing.presets import REPO_ROOT, TINY_TRAIN
from testing.toydata import write_toy_dataset

SIGNALS = (signal.SIGINT, signal.SIGTERM)


def _signal_when_called(monkeypatch, target: str, signum: int) -> None:
    """Patch module:function so that its first call sends `signum` to this process."""
    import importlib

    module_name, attr = target.split(":")
    module = importlib.import_module(module_name)
    real = getattr(module, attr)
    sent = []

    def wrapper(*args, **kwargs):
        if not sent:
            sent.append(signum)
            os.kill(os.getpid(), signum)
            time.sleep(1.0)  # the handler runs at the next bytecode
        return real(*args, **kwargs)

    monkeypatch.setattr(module, attr, wrapper)


READ = "posecore.records.dataset_info:read_json"
ROWS = {  # command -> (argv, what sends the signal)
    "check": ("check {DS} --no-projection", READ),
    "augment": ("augment --in {DS} --out {W}/a --scales 1 --quiet", READ),
    "occlude": ("occlude --in {DS} --out {W}/o --level 1 --quiet", READ),
    "export": ("export coco {DS} --out {W}/c.json --quiet", READ),
    "import": ("import pascal3d --root {W}/p3d --out {W}/i", "datasets.importers.cli:run"),
    "eval": ("eval --pred {PRED} --gt {DS}", READ),
    "calibrate": ("calibrate --checkpoint {CKPT} --data {DS} --out {W}/c.json", READ),
    "infer": ("infer --checkpoint {CKPT} --input {DS} --out {W}/p.json", READ),
    "train": ("train --config {TINY} --data {DS} --out {W}/run --device cpu --no-progress", READ),
    "viz": ("viz landscape --checkpoint {CKPT} --input {DS} --split test --out {W}/l.png", READ),
    "demo": ("demo --out {W}/d --tiny", "c2f.demo:_run"),
}


@pytest.mark.parametrize("signum", SIGNALS, ids=lambda s: signal.Signals(s).name)
@pytest.mark.parametrize("command", sorted(ROWS))
def test_a_signal_ends_every_command_with_one_line(hardening_inputs, tmp_path, capfd,
                                                   monkeypatch, command, signum):  # fmt: skip
    argv, target = ROWS[command]
    where = {**hardening_inputs, "W": tmp_path, "TINY": TINY_TRAIN}
    _signal_when_called(monkeypatch, target, signum)
    capfd.readouterr()
    code = c2f_main([a.format(**where) for a in argv.split()])
    out, err = capfd.readouterr()
    assert "Traceback" not in out + err, err
    assert code == 128 + signum, (code, err)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    name = signal.Signals(signum).name
    assert len(lines) == 1 and f"stopped by {name}" in lines[0], err
    assert lines[0].startswith(f"c2f {command}"), err
    # the handlers in force before the command are back
    assert signal.getsignal(signal.SIGTERM) == signal.SIG_DFL


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(REPO_ROOT), "OMP_WAIT_POLICY": "PASSIVE"}


def _stop_when(argv: list[str], ready, signum: int) -> tuple[int, str]:
    """Run `c2f argv` in a fresh process, send `signum` once ready() holds; (code, stderr)."""
    cmd = [sys.executable, "-m", "c2f", *argv]
    proc = subprocess.Popen(cmd, cwd=REPO_ROOT, env=_env(), stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)  # fmt: skip
    try:
        deadline = time.monotonic() + 120
        while not ready() and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        assert proc.poll() is None, "the run ended before it could be interrupted"
        proc.send_signal(signum)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return proc.returncode, err


def _one_line(err: str, prefix: str, signum: int) -> None:
    assert "Traceback" not in err, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    name = signal.Signals(signum).name
    assert len(lines) == 1 and lines[0].startswith(prefix) and name in lines[0], err


TRAIN_FLAGS = ["--max-steps", "8", "--checkpoint_every", "2", "--device", "cpu", "--no-progress"]


@pytest.fixture(scope="module")
def toy(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("signals")
    write_toy_dataset(root / "train_ds", n_images=6, seed=4, images_per_scene=6)
    write_toy_dataset(root / "test_ds", n_images=4, seed=5, split="test", images_per_scene=4)
    return root


def _train_argv(toy: Path, run: Path) -> list[str]:
    return ["train", "--config", str(TINY_TRAIN), "--data", f"toy={toy / 'train_ds'}",
            *TRAIN_FLAGS, "--out", str(run)]  # fmt: skip


@pytest.fixture(scope="module")
def reference_run(toy) -> Path:
    run = toy / "reference"
    assert c2f_main(_train_argv(toy, run)) == 0
    return run


def _weights(run: Path) -> dict:
    from train.checkpoint import read_checkpoint

    data = read_checkpoint(run / "checkpoints" / "last.pt")
    return {"step": data["step"], "model": data["model"], "memory": data["memory"]}


def _logged_step(run: Path) -> int:
    try:
        lines = (run / "metrics.csv").read_text().split("\n")[1:-1]
    except FileNotFoundError:
        return 0
    return max((int(ln.split(",")[0]) for ln in lines if ln[:1].isdigit()), default=0)


def _in_process_stop(monkeypatch, target: str, after: int, signum: int, argv: list[str],
                     capfd) -> tuple[int, str]:  # fmt: skip
    """Run `c2f argv` in this process, sending `signum` to it right after the after-th call of
    module:function returns (a real signal, mid-run); (code, stderr)."""
    import importlib

    module_name, attr = target.split(":")
    owner = importlib.import_module(module_name)
    for part in attr.split(".")[:-1]:
        owner = getattr(owner, part)
    name = attr.split(".")[-1]
    real, calls = getattr(owner, name), []

    def wrapper(*args, **kwargs):
        result = real(*args, **kwargs)
        calls.append(1)
        if len(calls) == after:
            os.kill(os.getpid(), signum)
        return result

    monkeypatch.setattr(owner, name, wrapper)
    capfd.readouterr()
    code = c2f_main(argv)
    monkeypatch.setattr(owner, name, real)
    return code, capfd.readouterr().err


@pytest.mark.slow
def test_train_stopped_mid_run_resumes_exactly(toy, reference_run, tmp_path, monkeypatch, capfd):
    """SIGINT after the first checkpoint (in this process), SIGTERM to the resumed run after
    the second (a fresh process), then a resume to the end: the weights of an uninterrupted
    run, bit for bit."""
    import torch

    run = tmp_path / "run"
    argv = _train_argv(toy, run)
    code, err = _in_process_stop(monkeypatch, "train.loop:save_checkpoint", 1, signal.SIGINT,
                                 argv, capfd)  # fmt: skip
    assert code == 130, (code, err)
    _one_line(err, "c2f train: stopped by", signal.SIGINT)

    def ready():
        return (run / "checkpoints" / "last.pt").is_file() and _logged_step(run) >= 5

    code, err = _stop_when([*argv, "--resume"], ready, signal.SIGTERM)
    assert code == 143, (code, err)
    _one_line(err, "c2f train: stopped by", signal.SIGTERM)
    assert c2f_main([*argv, "--resume"]) == 0
    got, want = _weights(run), _weights(reference_run)
    assert got["step"] == want["step"] == 8
    for part in ("model", "memory"):
        for k, v in want[part].items():
            assert torch.equal(got[part][k], v), (part, k)


@pytest.fixture(scope="module")
def model(reference_run) -> Path:
    return reference_run  # a trained model for c2f infer


def _infer_argv(toy: Path, model: Path, out: Path) -> list[str]:
    return ["infer", "--checkpoint", str(model), "--input", str(toy / "test_ds"), "--out",
            str(out), "--device", "cpu", "--quiet"]  # fmt: skip


@pytest.fixture(scope="module")
def reference_predictions(toy, model) -> Path:
    ref = toy / "ref.json"
    assert c2f_main(_infer_argv(toy, model, ref)) == 0
    return ref


def _entries(path: Path) -> list[dict]:
    images = json.loads(path.read_text())["images"]
    return [{k: v for k, v in im.items() if k != "time_s"} for im in images]


@pytest.mark.slow
def test_infer_stopped_mid_run_resumes_exactly(toy, model, reference_predictions, tmp_path,
                                               monkeypatch, capfd):  # fmt: skip
    """SIGINT after one image (in this process), SIGTERM to the resumed run after the second
    (a fresh process), then a resume: the predictions of an uninterrupted run (but time_s)."""
    out = tmp_path / "p.json"
    partial = Path(f"{out}.partial.jsonl")
    argv = _infer_argv(toy, model, out)
    code, err = _in_process_stop(monkeypatch, "infer.runs:PartialWriter.append", 1,
                                 signal.SIGINT, argv, capfd)  # fmt: skip
    assert code == 130, (code, err)
    _one_line(err, "c2f infer: stopped by", signal.SIGINT)
    assert partial.read_bytes().count(b"\n") == 2 and not out.exists()  # header + 1 image
    ready = lambda: partial.read_bytes().count(b"\n") >= 3  # noqa: E731
    code, err = _stop_when(argv, ready, signal.SIGTERM)
    assert code == 143, (code, err)
    _one_line(err, "c2f infer: stopped by", signal.SIGTERM)
    assert partial.is_file() and not out.exists()
    assert c2f_main(argv) == 0
    assert _entries(out) == _entries(reference_predictions)


def test_a_closed_stdout_ends_quietly(hardening_inputs):
    proc = subprocess.Popen([sys.executable, "-m", "c2f", "check", str(hardening_inputs["DS"]),
                             "--no-projection"], cwd=REPO_ROOT, env=_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)  # fmt: skip
    proc.stdout.close()  # the reader is gone before anything is written (c2f check | head -0)
    err = proc.stderr.read().decode()
    proc.wait(timeout=60)
    assert "Traceback" not in err and "BrokenPipe" not in err, err
    assert proc.returncode == 128 + signal.SIGPIPE, (proc.returncode, err)
