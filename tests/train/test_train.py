"""The training loop end to end on the toy dataset: CLI smoke, learning, exact resume,
checkpoint contents, bad input."""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import time

import pytest
import torch

from testing.presets import REPO_ROOT as ROOT
from testing.presets import TINY_TRAIN as TINY
from testing.presets import tiny_train_config as make_tiny_config
from train.backbones import build_feature_net
from train.checkpoint import (
    CheckpointError,
    load_model,
    read_checkpoint,
    remove_stale_temporaries,
    save_checkpoint,
)
from train.cli import main
from train.config import ConfigError
from train.loop import lr_at, parameter_groups, train

#: One 12-step run, as CLI flags and as a config (the resume tests compare against it).
RUN12_FLAGS = ["--max-steps", "12", "--checkpoint_every", "2", "--optim.schedule", "cosine",
               "--optim.warmup_steps", "3", "--device", "cpu", "--no-progress"]  # fmt: skip
RUN12 = {"optim__max_steps": 12, "checkpoint_every": 2, "optim__schedule": "cosine",
         "optim__warmup_steps": 3, "device": "cpu"}  # fmt: skip


@pytest.fixture(scope="module")
def whole_run(toy_dataset, tmp_path_factory):
    """An uninterrupted 12-step run: its folder."""
    run = tmp_path_factory.mktemp("whole") / "run"
    train(make_tiny_config(toy_dataset, **RUN12), run, progress=False)
    return run


@pytest.fixture(scope="module")
def two_step_run(toy_dataset, tmp_path_factory):
    """A finished 2-step run (read only): (folder, TrainResult)."""
    run = tmp_path_factory.mktemp("two") / "run"
    return run, train(make_tiny_config(toy_dataset), run, progress=False)


def _rows(run):
    with open(run / "metrics.csv", newline="") as f:
        return list(csv.DictReader(f))


def _env():
    return {**os.environ, "PYTHONPATH": str(ROOT), "OMP_WAIT_POLICY": "PASSIVE"}


def test_two_steps_through_the_cli(toy_dataset, tmp_path):
    run = tmp_path / "run"
    rc = main(["--config", str(TINY), "--data", f"toy={toy_dataset}", "--out", str(run),
               "--device", "cpu", "--no-progress"])  # fmt: skip
    assert rc == 0
    ck = read_checkpoint(run)
    assert ck["step"] == 2 and ck["schema_version"] == 1
    assert {"model", "memory", "optimizer", "config", "step", "schema_version"} <= set(ck)
    assert (run / "config.yaml").is_file() and (run / "tensorboard").is_dir()
    rows = _rows(run)
    assert [r["step"] for r in rows if r["loss"]] == ["1", "2"]
    assert any(r["val_acc"] for r in rows)


def test_same_seed_gives_identical_weights(toy_dataset, two_step_run, tmp_path):
    """Stability: a second run of the same config and seed on this machine gives bit-identical
    network weights, vertex memory and validation figures."""
    again = train(make_tiny_config(toy_dataset), tmp_path / "run", progress=False)
    first = two_step_run[1]
    _same_state(first.model.state_dict(), again.model.state_dict())
    _same_state(first.bank.state_dict(), again.bank.state_dict())
    assert first.val == again.val


def test_loss_max_vertices_is_reproducible_and_changes_the_steps(toy_dataset, tmp_path):
    """loss.max_vertices draws from (seed, step, micro-batch): the same run twice gives the
    same weights; the draw changes what is learnt (against the full loss)."""
    few = {"optim__max_steps": 3, "loss__max_vertices": 40}
    a = train(make_tiny_config(toy_dataset, **few), tmp_path / "a", progress=False)
    b = train(make_tiny_config(toy_dataset, **few), tmp_path / "b", progress=False)
    _same_state(a.model.state_dict(), b.model.state_dict())
    _same_state(a.bank.state_dict(), b.bank.state_dict())
    full = train(make_tiny_config(toy_dataset, optim__max_steps=3), tmp_path / "c", progress=False)
    pa, pf = a.model.state_dict(), full.model.state_dict()
    assert any(not torch.equal(pa[k], pf[k]) for k in pa if pa[k].is_floating_point())


@pytest.mark.slow  # 9 s
def test_loss_decreases_over_30_steps(tiny_config, tmp_path):
    cfg = tiny_config(optim__max_steps=30, checkpoint_every=0)
    train(cfg, tmp_path / "run", progress=False)
    losses = [float(r["loss"]) for r in _rows(tmp_path / "run") if r["loss"]]
    assert len(losses) == 30
    first, last = sum(losses[:5]) / 5, sum(losses[-5:]) / 5
    assert last < first - 0.3, (first, last)


def _same_state(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), k


@pytest.mark.slow  # 7 s, and 6 s for the whole_run fixture
def test_resume_after_a_stop_equals_an_uninterrupted_run(tiny_config, whole_run, tmp_path):
    cfg = tiny_config(**RUN12)
    first = train(cfg, tmp_path / "split", stop_at_step=6, progress=False)
    assert first.step == 6 and read_checkpoint(tmp_path / "split")["step"] == 6
    rest = train(cfg, tmp_path / "split", resume=True, progress=False)
    assert rest.step == 12
    a, b = read_checkpoint(whole_run), read_checkpoint(tmp_path / "split")
    assert a["step"] == b["step"] == 12
    _same_state(a["model"], b["model"])
    _same_state(a["memory"], b["memory"])
    assert a["optimizer"]["state"].keys() == b["optimizer"]["state"].keys()
    for k, st in a["optimizer"]["state"].items():
        assert torch.equal(st["exp_avg"], b["optimizer"]["state"][k]["exp_avg"])
    # The log has each step once.
    steps = [int(r["step"]) for r in _rows(tmp_path / "split") if r["loss"]]
    assert steps == list(range(1, 13))


@pytest.mark.slow  # 13 s: a CLI run in a subprocess, killed, resumed
def test_resume_after_a_kill(toy_dataset, whole_run, tmp_path):
    """SIGKILL a CLI run right after a checkpoint appears; resuming reproduces the weights of
    an uninterrupted run (the checkpoint write is atomic, so the kill can land anywhere)."""
    args = ["--config", str(TINY), "--data", f"toy={toy_dataset}", *RUN12_FLAGS]
    run = tmp_path / "killed"
    proc = subprocess.Popen(
        [sys.executable, "-m", "train.cli", *args, "--out", str(run)],
        cwd=ROOT,
        env=_env(),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.time() + 60
    while not (run / "checkpoints" / "last.pt").exists() and proc.poll() is None:
        assert time.time() < deadline, "no checkpoint within 60 s"
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    killed_at = read_checkpoint(run)["step"]
    assert main([*args, "--out", str(run), "--resume"]) == 0
    a, b = read_checkpoint(run), read_checkpoint(whole_run)
    assert a["step"] == b["step"] == 12 and killed_at <= 12
    _same_state(a["model"], b["model"])
    _same_state(a["memory"], b["memory"])


@pytest.mark.slow  # 5 s: a fresh interpreter imports torch
def test_checkpoint_rebuilds_the_model_in_a_fresh_process(two_step_run, tmp_path):
    run, result = two_step_run
    net = result.model.eval()
    x = torch.rand(1, 3, 64, 96)
    with torch.no_grad():
        want = net(net.normalize(x))
    torch.save({"x": x, "want": want}, tmp_path / "io.pt")
    code = f"""
import torch
from train.checkpoint import load_model
model, bank, config = load_model({str(run)!r}, "cpu")
io = torch.load({str(tmp_path / "io.pt")!r}, weights_only=True)
with torch.no_grad():
    got = model(model.normalize(io["x"]))
assert torch.allclose(got, io["want"], atol=1e-6), (got - io["want"]).abs().max()
car = bank["car"]
assert car.vertex_features.shape == (car.vertices.shape[0], 128)
assert car.clutter_mean.shape == (128,) and model.stride == 8
assert config.model.backbone == "resnet18" and len(car.cuboid().vertices) == car.num_vertices
print("ok")
"""
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, env=_env(), capture_output=True, text=True
    )
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr


def test_checkpoint_of_another_schema_is_refused(two_step_run, tmp_path):
    run, _ = two_step_run
    data = read_checkpoint(run)
    data.pop("schema_version")
    path = tmp_path / "old.pt"
    save_checkpoint(path, data)
    raw = torch.load(path, weights_only=True)
    raw["schema_version"] = 999
    torch.save(raw, path)
    with pytest.raises(CheckpointError, match=r"old\.pt: checkpoint schema_version 999"):
        load_model(path)
    torch.save({"weights": torch.zeros(1)}, path)
    with pytest.raises(CheckpointError, match="not a c2f-pose training checkpoint"):
        load_model(path)
    with pytest.raises(CheckpointError, match="not found"):
        load_model(tmp_path / "missing.pt")


def test_resume_refuses_another_config_and_fresh_run_refuses_overwrite(
    two_step_run, tiny_config, tmp_path
):
    run, _ = two_step_run
    with pytest.raises(ConfigError, match="optim.lr"):
        train(tiny_config(optim__lr=0.5), run, resume=True, progress=False)
    with pytest.raises(ConfigError, match="--resume"):
        train(tiny_config(), run, progress=False)
    with pytest.raises(CheckpointError, match="not found"):
        train(tiny_config(), tmp_path / "other", resume=True, progress=False)


#: save_checkpoint's temporaries of last.pt (tempfile.mkstemp names), and names that are not
STALE = [".last.pt.k2j_9xq1.tmp", ".last.pt.a1b2c3d4.tmp"]
NOT_OURS = [".last.pt.tmp", "last.pt.k2j_9xq1.tmp", ".best.pt.k2j_9xq1.tmp", "notes.tmp",
            ".last.pt.k2j_9xq1.tmp.keep", ".last.pt.k2j 9xq1.tmp"]  # fmt: skip


def _litter(folder):
    folder.mkdir(parents=True, exist_ok=True)
    for name in STALE + NOT_OURS:
        (folder / name).write_bytes(b"half a checkpoint")
    (folder / ".last.pt.dir12345.tmp").mkdir(exist_ok=True)  # a folder: not ours either


def test_remove_stale_temporaries_only_ours(tmp_path):
    ck = tmp_path / "checkpoints"
    _litter(ck)
    removed = remove_stale_temporaries(ck / "last.pt")
    assert sorted(p.name for p in removed) == sorted(STALE)
    assert sorted(p.name for p in ck.iterdir()) == sorted(NOT_OURS + [".last.pt.dir12345.tmp"])
    assert remove_stale_temporaries(tmp_path / "missing" / "last.pt") == []
    # save_checkpoint's own temporary matches the pattern (and is gone after the write).
    import tempfile

    fd, tmp = tempfile.mkstemp(prefix=".last.pt.", suffix=".tmp", dir=ck)
    os.close(fd)
    assert [p.name for p in remove_stale_temporaries(ck / "last.pt")] == [os.path.basename(tmp)]


@pytest.mark.slow  # 5 s: two 1-2 step runs
def test_a_run_removes_stale_checkpoint_temporaries_at_start(tiny_config, tmp_path, capsys):
    """A kill during a checkpoint write leaves `.last.pt.*.tmp` (up to a checkpoint's size);
    the next start, fresh or --resume, deletes those and nothing else."""
    run = tmp_path / "run"
    ck = run / "checkpoints"
    _litter(ck)
    train(tiny_config(), run, stop_at_step=1, progress=False)
    assert "removed 2 stale checkpoint temporary file(s)" in capsys.readouterr().err
    left = sorted(p.name for p in ck.iterdir())
    assert left == sorted(NOT_OURS + [".last.pt.dir12345.tmp", "last.pt"])
    (ck / STALE[0]).write_bytes(b"half a checkpoint")
    assert train(tiny_config(), run, resume=True, progress=False).step == 2
    assert not (ck / STALE[0]).exists() and read_checkpoint(run)["step"] == 2
    assert all((ck / n).is_file() for n in NOT_OURS)


def test_cli_reports_bad_input(tmp_path, capsys):
    assert main(["--config", str(TINY), "--data", str(tmp_path), "--out", str(tmp_path / "r")]) == 2
    assert "no dataset.json" in capsys.readouterr().err


def test_schedule_does_not_collapse(tiny_config):
    cfg = tiny_config(optim__max_steps=1000, optim__warmup_steps=10, optim__schedule="cosine")
    lrs = [lr_at(s, cfg) for s in range(1000)]
    lo = cfg.optim.lr * cfg.optim.min_lr_ratio
    assert lrs[9] == pytest.approx(cfg.optim.lr) and lrs[0] < lrs[9]
    assert min(lrs) >= lo - 1e-12 and lrs[500] > 0.4 * cfg.optim.lr


def test_parameter_groups_split_encoder_and_decoder():
    net = build_feature_net("resnet18", 16, 16, None)
    (one,) = parameter_groups(net, 1.0)
    assert one["lr_ratio"] == 1.0 and len(one["params"]) == len(list(net.parameters()))
    enc, rest = parameter_groups(net, 0.25)
    assert enc["lr_ratio"] == 0.25 and rest["lr_ratio"] == 1.0
    assert {id(p) for p in enc["params"]} == {id(p) for p in net.encoder.parameters()}
    assert len(enc["params"]) + len(rest["params"]) == len(list(net.parameters()))
    assert rest["params"] and {id(p) for p in rest["params"]}.isdisjoint(map(id, enc["params"]))
    net.encoder.requires_grad_(False)  # what the loop does at ratio 0
    (only,) = parameter_groups(net, 0.0)
    assert only["lr_ratio"] == 1.0 and len(only["params"]) == len(rest["params"])


def _encoder_and_rest(net) -> tuple[dict, dict]:
    params = {n: p.detach().clone() for n, p in net.named_parameters()}
    enc = {n: p for n, p in params.items() if n.startswith("encoder.")}
    return enc, {n: p for n, p in params.items() if not n.startswith("encoder.")}


def _changed(a: dict, b: dict) -> bool:
    return any(not torch.equal(a[k], b[k]) for k in a)


@pytest.mark.slow  # 8 s: four 1-2 step runs
def test_encoder_lr_ratio_scales_only_the_encoders_steps(tiny_config, tmp_path):
    """A 1-step and a 2-step run share their first step, so what the second step changes
    shows which rates it had: ratio 0 leaves the encoder's weights exact (frozen), ratio 1
    moves them; the decoder moves in both."""
    runs, buffers = {}, []
    for ratio in (0.0, 1.0):
        for steps in (1, 2):
            cfg = tiny_config(optim__max_steps=steps, optim__warmup_steps=1,
                              optim__encoder_lr_ratio=ratio, checkpoint_every=0)  # fmt: skip
            net = train(cfg, tmp_path / f"r{ratio}_{steps}", progress=False).model
            runs[ratio, steps] = _encoder_and_rest(net)
            if ratio == 0.0:
                assert not any(p.requires_grad for p in net.encoder.parameters())
                buffers.append({n: b.clone() for n, b in net.encoder.named_buffers()})
    (enc1, rest1), (enc2, rest2) = runs[0.0, 1], runs[0.0, 2]
    assert not _changed(enc1, enc2) and _changed(rest1, rest2)
    assert not _changed(*buffers)  # BatchNorm statistics too: the encoder is frozen
    (enc1, rest1), (enc2, rest2) = runs[1.0, 1], runs[1.0, 2]
    assert _changed(enc1, enc2) and _changed(rest1, rest2)
