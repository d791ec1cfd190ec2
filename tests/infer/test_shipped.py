"""The shipped model (infer.shipped): `c2f infer` without --checkpoint loads it from the
package, its encoder from the EfficientNet-Lite0 wheel, and says which model it used."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

from infer import shipped
from infer.calibration import Calibration
from train.checkpoint import ENCODER_BY_REFERENCE, load_model, read_checkpoint


def test_the_shipped_model_is_a_packed_car_model_with_its_calibration():
    data = read_checkpoint(shipped.DEFAULT_MODEL)
    assert data["model_info"].get(ENCODER_BY_REFERENCE) == "imagenet"
    assert sorted(data["categories"]) == ["car"]
    assert shipped.DEFAULT_MODEL.stat().st_size <= 20e6
    Calibration.read(shipped.DEFAULT_MODEL.with_name("car.calibration.json"))
    loaded = load_model(shipped.DEFAULT_MODEL)  # the encoder's digest is checked here
    assert loaded.bank["car"].vertex_features.shape[1] == loaded.model.feature_dim


@pytest.mark.slow(seconds=20)
def test_infer_without_checkpoint_runs_the_shipped_model(tmp_path):
    """A fresh install's `c2f infer photo --out p.json`: the shipped model runs, and is named
    on stderr and in the predictions file."""
    rng = np.random.default_rng(0)
    img = tmp_path / "tiny.png"
    Image.fromarray(rng.integers(0, 255, (96, 128, 3), dtype=np.uint8)).save(img)
    conf = tmp_path / "fast.yaml"
    conf.write_text(json.dumps({
        "grid": {"azimuths": 4, "elevations": 1, "thetas": 1, "locations": [2, 2],
                 "distances": 1},
        "refine": {"steps": 2, "milestones": [1]},
        "estimate": {"second_round_steps": 1, "proposal_rounds": 1},
        "cache_dir": str(tmp_path / "cache")}))  # fmt: skip
    out = tmp_path / "p.json"
    res = subprocess.run(
        [sys.executable, "-m", "c2f", "infer", "--input", str(img), "--out", str(out),
         "--config", str(conf), "--fov", "55"],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert "no --checkpoint: the shipped model" in res.stderr and "car.pt" in res.stderr
    assert "car.calibration.json" in res.stderr  # its calibration is found beside it
    pred = json.loads(out.read_text())
    assert pred["checkpoint"] == str(shipped.DEFAULT_MODEL)
    assert pred["categories"] == ["car"]


def test_a_missing_shipped_model_is_named(monkeypatch, tmp_path):
    monkeypatch.setattr(shipped, "DEFAULT_MODEL", tmp_path / "nothing.pt")
    with pytest.raises(ValueError, match="--checkpoint: not given"):
        shipped.default_model()
