"""`c2f pack` (infer.pack): a packed model is the trained model, smaller, and cannot be mistaken
for a run or for another encoder's model."""

from __future__ import annotations

import pytest
import torch

from infer.pack import main as pack_main
from testing.presets import TINY_TRAIN as TINY
from train.checkpoint import (
    ENCODER_BY_REFERENCE,
    CheckpointError,
    load_model,
    read_checkpoint,
    save_checkpoint,
)
from train.config import ConfigError, DataSource, from_dict, load_config
from train.loop import train


def _run(root, data, *, frozen: bool):
    """A 2-step tiny run: EfficientNet-Lite0 from its ImageNet wheel with the encoder frozen
    (cpu_diverse.yaml's way), or the tiny preset's ResNet-18 learning from random init."""
    cfg = load_config(TINY)
    cfg.data.sources = [DataSource(str(data), 1.0, "toy")]
    if frozen:
        cfg.model.backbone, cfg.model.pretrained = "efficientnet_lite0", "imagenet"
        cfg.model.freeze_encoder_bn, cfg.optim.encoder_lr_ratio = True, 0.0
    train(cfg, root, progress=False)
    return root / "checkpoints" / "last.pt"


@pytest.fixture(scope="module")
def runs(tmp_path_factory, setup):
    """(the frozen-encoder run's checkpoint, the learnt one's): the learnt one is the run's
    shared tiny model (tests/infer/conftest.py), read only."""
    checkpoint, data, _ = setup
    frozen = _run(tmp_path_factory.mktemp("pack") / "frozen", data, frozen=True)
    return frozen, checkpoint


def _features(model, seed=0):
    g = torch.Generator().manual_seed(seed)
    x = torch.rand(1, 3, 64, 96, generator=g)
    with torch.no_grad():
        return model.model(model.model.normalize(x))


def test_frozen_encoder_is_packed_by_reference_and_rebuilds_the_same_model(runs, tmp_path):
    source, _ = runs
    (source.parent / "last.calibration.json").write_text('{"schema": "c2f-calibration/1"}')
    out = tmp_path / "car.pt"
    assert pack_main([str(source), "--out", str(out), "--note", "test model"]) == 0
    packed = read_checkpoint(out)
    assert packed["model_info"][ENCODER_BY_REFERENCE] == "imagenet"
    assert not any(k.startswith("encoder.") for k in packed["model"])
    assert "optimizer" not in packed and packed["packed"]["note"] == "test model"
    assert out.stat().st_size < 0.5 * source.stat().st_size
    # the calibration travels under the output's stem, where c2f infer looks for it
    assert (tmp_path / "car.calibration.json").read_text().startswith('{"schema"')
    a, b = load_model(source), load_model(out)
    sa, sb = a.model.state_dict(), b.model.state_dict()
    assert sa.keys() == sb.keys() and all(torch.equal(sa[k], sb[k]) for k in sa)
    for name in a.bank.categories:
        assert torch.equal(a.bank[name].vertex_features, b.bank[name].vertex_features)
        assert torch.equal(a.bank[name].clutter, b.bank[name].clutter)
    assert torch.equal(_features(a), _features(b))


def test_a_learnt_encoder_is_kept_whole(runs, tmp_path):
    _, source = runs
    out = tmp_path / "m.pt"
    assert pack_main([str(source), "--out", str(out)]) == 0
    packed = read_checkpoint(out)
    assert ENCODER_BY_REFERENCE not in packed["model_info"]
    assert packed["packed"]["encoder"] == "included"
    assert torch.equal(_features(load_model(source)), _features(load_model(out)))


def test_other_encoder_weights_than_the_trained_ones_are_refused(runs, tmp_path):
    source, _ = runs
    out = tmp_path / "car.pt"
    assert pack_main([str(source), "--out", str(out)]) == 0
    data = read_checkpoint(out)
    data["model_info"]["encoder_sha256"] = "0" * 64  # as if another wheel's weights were here
    bad = tmp_path / "bad.pt"
    save_checkpoint(bad, {k: v for k, v in data.items() if k not in ("kind", "schema_version")})
    with pytest.raises(CheckpointError, match="encoder_sha256"):
        load_model(bad)


def test_a_packed_model_is_not_resumed(runs, tmp_path):
    source, _ = runs
    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    assert pack_main([str(source), "--out", str(run / "checkpoints" / "last.pt")]) == 0
    cfg = from_dict(read_checkpoint(source)["config"], where="source")
    with pytest.raises(ConfigError, match="packed model"):
        train(cfg, run, resume=True, progress=False)


def test_pack_refuses_an_out_that_is_its_input(runs, capsys):
    source, _ = runs
    before = source.read_bytes()
    assert pack_main([str(source), "--out", str(source)]) == 2
    assert "--out" in capsys.readouterr().err
    assert source.read_bytes() == before


def test_pack_names_a_missing_checkpoint(tmp_path, capsys):
    assert pack_main([str(tmp_path / "none.pt"), "--out", str(tmp_path / "o.pt")]) == 2
    assert "none.pt: checkpoint not found" in capsys.readouterr().err
