"""`c2f train` exit codes (docs/design.md, "Command line"): bad input exits 2 with one line on
stderr naming the file, field or flag, no traceback, and no run folder; a run that fails after
it began writing exits 1."""

from __future__ import annotations

import subprocess
import sys

import pytest
import torch

from testing.presets import REPO_ROOT as ROOT
from testing.presets import TINY_TRAIN as TINY
from testing.toydata import write_toy_dataset
from train.cli import check_pretrained, main
from train.config import ConfigError, load_config


def _bad_input(argv: list[str], capsys) -> str:
    """Run main(argv): exit 2, one stderr line without a traceback; returns that line."""
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2, err
    assert "Traceback" not in err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith("c2f train: error: ")
    return lines[0]


def _yaml(tmp_path, text: str):
    p = tmp_path / "preset.yaml"
    p.write_text(f"model:\n  backbone: resnet18\n  pretrained: none\n{text}")
    return p


@pytest.mark.parametrize(
    ("preset", "expected"),
    [
        ('optim:\n  lr: "fast"\n', "preset.yaml.optim.lr: expected a number, got 'fast'"),
        ("optim:\n  batch_size: 2.5\n", "preset.yaml.optim.batch_size: expected an integer"),
        ("optim:\n  lrr: 1\n", "preset.yaml.optim: unknown key(s) ['lrr']"),
        ("optim:\n  lr: -1\n", "optim.lr: expected a number > 0, got -1.0"),
        ("log_every: 0\n", "log_every: expected an integer >= 1, got 0"),
        ("augment:\n  hflip_p: 1.5\n", "augment.hflip_p: expected a number in [0, 1], got 1.5"),
        ("device: gpu7\n", "device (--device): expected auto | cpu | cuda | cuda:N, got 'gpu7'"),
    ],
)
def test_bad_config_values_exit_2_naming_the_field(preset, expected, toy_dataset, tmp_path, capsys):
    run = tmp_path / "run"
    argv = ["--config", str(_yaml(tmp_path, preset)), "--data", str(toy_dataset), "--out", str(run)]
    assert expected in _bad_input(argv, capsys)
    assert not run.exists()


def test_bad_flags_exit_2_naming_the_flag(toy_dataset, tmp_path, capsys):
    run = tmp_path / "run"
    base = ["--config", str(TINY), "--data", str(toy_dataset), "--out", str(run)]
    line = _bad_input([*base, "--device", "gpu7"], capsys)
    assert "--device" in line and "expected auto | cpu | cuda | cuda:N, got 'gpu7'" in line
    assert "--optim.lr: expected a number, got 'fast'" in _bad_input(
        [*base, "--optim.lr", "fast"], capsys
    )
    assert "optim.lr: expected a number > 0" in _bad_input([*base, "--optim.lr", "-1"], capsys)
    assert "--stop-at-step: expected an integer >= 1" in _bad_input(
        [*base, "--stop-at-step", "0"], capsys
    )
    if not torch.cuda.is_available():
        assert "CUDA is not available" in _bad_input([*base, "--device", "cuda"], capsys)
    assert not run.exists()
    # argparse's own usage errors exit 2 as well (usage lines, then the one error line)
    assert main([*base, "--max-steps", "many"]) == 2
    err = capsys.readouterr().err
    assert (
        err.splitlines()[-1] == "c2f train: error: argument --max-steps: invalid int value: 'many'"
    )
    assert "Traceback" not in err


def test_missing_or_unusable_inputs_exit_2_naming_them(toy_dataset, tmp_path, capsys):
    run = tmp_path / "run"
    line = _bad_input(["--config", str(TINY), "--out", str(run)], capsys)
    assert "--data: no dataset given" in line
    line = _bad_input(["--config", str(tmp_path / "nope.yaml"), "--out", str(run)], capsys)
    assert "nope.yaml: config file not found" in line
    line = _bad_input(["--config", str(TINY), "--data", str(tmp_path), "--out", str(run)], capsys)
    assert f"--data {tmp_path}: no dataset.json" in line
    line = _bad_input(["--data", str(toy_dataset), "--out", str(run), "--resume"], capsys)
    assert "checkpoint not found" in line
    (tmp_path / "file").write_text("")
    line = _bad_input(
        ["--config", str(TINY), "--data", str(toy_dataset), "--out", str(tmp_path / "file")], capsys
    )
    assert "--out: expected a run folder" in line
    assert not run.exists()


def test_bad_pretrained_files_exit_2_naming_the_file(toy_dataset, tmp_path, capsys):
    import torchvision

    run = tmp_path / "run"
    base = ["--config", str(TINY), "--data", str(toy_dataset), "--out", str(run), "--pretrained"]
    line = _bad_input([*base, str(tmp_path / "missing.pt")], capsys)
    assert "--pretrained (model.pretrained): expected imagenet, none or a state-dict file" in line
    assert "missing.pt" in line
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a torch file")
    assert "junk.pt is not a PyTorch state-dict file" in _bad_input([*base, str(junk)], capsys)
    listed = tmp_path / "list.pt"
    torch.save([1, 2], listed)
    assert "list.pt: expected a state dict" in _bad_input([*base, str(listed)], capsys)
    state = torchvision.models.resnet18(weights=None).state_dict()
    other = tmp_path / "other.pt"
    torch.save({**state, "extra.weight": torch.zeros(1)}, other)
    line = _bad_input([*base, str(other)], capsys)
    assert "other.pt does not fit model.backbone 'resnet18'" in line
    assert "1 unexpected key(s), e.g. 'extra.weight'" in line
    assert not run.exists()
    # ...and a state dict that fits passes the same check.
    good = tmp_path / "resnet18.pt"
    torch.save(state, good)
    cfg = load_config(TINY)
    cfg.model.pretrained = str(good)
    check_pretrained(cfg)
    cfg.model.pretrained = str(other)
    with pytest.raises(ConfigError, match="does not fit"):
        check_pretrained(cfg)
    check_pretrained(cfg, resume=True)  # a resumed run loads its checkpoint's weights instead


def test_a_run_that_fails_after_it_started_exits_1(tmp_path, capsys):
    """Every image unreadable: the labels index fine, the samples fail during the run."""
    root = write_toy_dataset(tmp_path / "broken", n_images=4, seed=2)
    for png in root.glob("train/*/rgb/*.png"):
        png.write_bytes(b"not a png")
    run = tmp_path / "run"
    argv = ["--config", str(TINY), "--data", str(root), "--out", str(run), "--device", "cpu",
            "--data.max_resample", "2", "--no-progress"]  # fmt: skip
    with pytest.warns(UserWarning, match="skipping a bad sample"):
        code = main(argv)
    err = capsys.readouterr().err
    assert code == 1, err
    assert f"c2f train: failed (run {run}): DataError: no usable sample" in err
    assert "Traceback" not in err
    assert (run / "config.yaml").is_file()  # it had begun writing the run: not bad input


@pytest.mark.slow  # 6 s: a fresh interpreter imports torch
def test_the_console_script_reports_bad_input_without_a_traceback(tmp_path):
    """The reported bug: a ConfigError used to end in an UnboundLocalError traceback."""
    preset = _yaml(tmp_path, "optim:\n  lrr: 1\n")
    cmd = [sys.executable, "-m", "c2f", "train", "--config", str(preset), "--out", str(tmp_path)]
    res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert res.returncode == 2, res.stderr
    assert res.stderr.strip().splitlines() == [
        "c2f train: error: " + str(preset) + ".optim: unknown key(s) ['lrr']; expected some of "
        "['accumulate', 'amp', 'amp_dtype', 'batch_size', 'betas', 'clip_grad_norm', "
        "'encoder_lr_ratio', 'lr', 'max_steps', 'min_lr_ratio', 'optimizer', 'schedule', "
        "'warmup_steps', 'weight_decay']"
    ]
