"""train.config and the CLI's flags: presets load, flags override, bad input names the key."""

from __future__ import annotations

import pytest
import yaml

from testing.presets import REPO_ROOT as ROOT
from train.cli import build_parser, resolve_config
from train.config import (
    ConfigError,
    TrainConfig,
    from_dict,
    leaf_fields,
    load_config,
    parse_data_source,
    set_field,
    to_dict,
)


@pytest.mark.parametrize("name", ["paper", "cpu", "tiny"])
def test_presets_load_and_validate(name):
    cfg = load_config(ROOT / "configs" / "train" / f"{name}.yaml")
    cfg.validate()
    # The resolved config is plain data: a safe YAML round trip gives it back.
    again = from_dict(yaml.safe_load(yaml.safe_dump(to_dict(cfg))))
    assert to_dict(again) == to_dict(cfg)


def test_preset_choices():
    paper = load_config(ROOT / "configs/train/paper.yaml")
    cpu = load_config(ROOT / "configs/train/cpu.yaml")
    assert paper.model.backbone == "resnet50" and paper.data.image_size == [320, 448]
    assert paper.memory.momentum == 0.96 and paper.loss.temperature == 0.07
    assert paper.optim.accumulate == 10
    assert cpu.model.backbone == "efficientnet_lite0" and cpu.model.pretrained == "imagenet"


def test_unknown_key_and_bad_type_name_the_key(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("optim:\n  lr: 1e-3\n  lrr: 2\n")
    with pytest.raises(ConfigError, match=r"optim: unknown key\(s\) \['lrr'\]"):
        load_config(p)
    p.write_text("optim:\n  batch_size: two\n")
    with pytest.raises(ConfigError, match="optim.batch_size: expected an integer"):
        load_config(p)
    with pytest.raises(ConfigError, match="not found"):
        load_config(tmp_path / "missing.yaml")
    cfg = TrainConfig()
    cfg.data.image_size = [100, 128]
    with pytest.raises(ConfigError, match="data.image_size"):
        cfg.validate()


def test_set_field_parses_values():
    cfg = TrainConfig()
    set_field(cfg, "optim.lr", "3e-4")
    set_field(cfg, "data.image_size", "[64, 96]")
    set_field(cfg, "model.pretrained", "none")
    set_field(cfg, "model.freeze_encoder_bn", "true")
    assert cfg.optim.lr == 3e-4 and cfg.data.image_size == [64, 96]
    assert cfg.model.pretrained == "none" and cfg.model.freeze_encoder_bn is True
    with pytest.raises(ConfigError, match="--optim.nope"):
        set_field(cfg, "optim.nope", "1")
    with pytest.raises(ConfigError, match="--optim.max_steps"):
        set_field(cfg, "optim.max_steps", "many")


def test_parse_data_source():
    s = parse_data_source("real=/data/p3d:0.25")
    assert (s.name, s.path, s.weight) == ("real", "/data/p3d", 0.25)
    s = parse_data_source("/data/synth")
    assert (s.name, s.path, s.weight) == ("synth", "/data/synth", 1.0)
    assert parse_data_source("/data/a:2").weight == 2.0
    with pytest.raises(ConfigError, match="weight"):
        parse_data_source("/data/a:0")


def test_cli_flags_override_the_preset():
    args = build_parser().parse_args(
        [
            "--config",
            str(ROOT / "configs/train/tiny.yaml"),
            "--data",
            "a=/x:0.5",
            "--data",
            "/y",
            "--out",
            "RUN",
            "--max-steps",
            "7",
            "--optim.lr",
            "0.01",
            "--pretrained",
            "none",
        ]
    )
    cfg = resolve_config(args)
    assert cfg.optim.max_steps == 7 and cfg.optim.lr == 0.01
    assert [(s.name, s.weight) for s in cfg.data.sources] == [("a", 0.5), ("y", 1.0)]
    # Every leaf field has a flag.
    flags = {a.dest for a in build_parser()._actions}
    for name, _, _ in leaf_fields():
        assert name == "device" or f"set::{name}" in flags
