"""The one inference config tree: presets load to known values, and what a preset would not
use, or could not, is a ConfigError naming the file and the dotted key."""

from __future__ import annotations

from pathlib import Path

import pytest

from infer.config import (
    CoarseConfig,
    ConfigError,
    EstimateConfig,
    GridConfig,
    InferConfig,
    RefineConfig,
    load_infer_config,
)
from posecore.config import from_plain, leaf_fields, to_plain

ROOT = Path(__file__).resolve().parents[2]

#: every key of InferConfig, with its type: a key added or removed must be added here too
KEYS = {
    "grid.azimuths": int,
    "grid.elevations": int,
    "grid.thetas": int,
    "grid.elevation_range": tuple[float, float],
    "grid.theta_range": tuple[float, float],
    "grid.locations": tuple[int, int],
    "grid.distances": int,
    "grid.size_range": tuple[float, float],
    "coarse.objective": "Literal['evidence', 'margin']",
    "coarse.threshold": float,
    "coarse.nms_window": int,
    "coarse.max_peaks": int,
    "coarse.min_peaks": int,
    "coarse.per_peak": int,
    "coarse.min_rotation_gap_deg": float,
    "refine.steps": int,
    "refine.lr": float,
    "refine.betas": tuple[float, float],
    "refine.milestones": tuple[int, ...],
    "refine.gamma": float,
    "refine.tol": float,
    "refine.patience": int,
    "refine.clutter": "Literal['mean', 'bank']",
    "refine.clutter_weight": float,
    "estimate.multi_object": bool,
    "estimate.second_round_steps": int,
    "estimate.duplicate_iou": float,
    "estimate.flip_steps": int,
    "estimate.check_turns": tuple[float, ...],
    "estimate.min_confidence": float,
    "estimate.min_probability": float,
    "estimate.proposal_rounds": int,
    "estimate.confidence": "Literal['evidence', 'paper']",
    "image_size": tuple[int, int] | None,
    "image_scale": float | None,
    "cache_dir": str | None,
    "calibration": str | None,
    "autocast": "Literal['none', 'bf16']",
}


def _yaml(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "preset.yaml"
    path.write_text(text)
    return path


def test_every_key_once_with_its_type_and_help():
    fields = leaf_fields(InferConfig)
    names = [name for name, _, _ in fields]
    assert len(names) == len(set(names))
    got = {name: tp for name, tp, _ in fields}
    assert set(got) == set(KEYS)
    for name, tp in KEYS.items():
        assert (str(got[name]).replace("typing.", "") if isinstance(tp, str) else got[name]) == tp
    for name, _, help_ in fields:
        assert len(help_) > 20, name


def test_presets_load_to_their_values(tmp_path):
    assert load_infer_config(ROOT / "configs/infer/default.yaml") == InferConfig()
    assert load_infer_config(None) == InferConfig()
    fast = load_infer_config(ROOT / "configs/infer/fast.yaml")
    assert fast == InferConfig(
        grid=GridConfig(azimuths=8, elevations=2, thetas=1, distances=7),
        coarse=CoarseConfig(max_peaks=4),
        refine=RefineConfig(steps=150, milestones=(60, 110), patience=25, clutter="bank"),
        estimate=EstimateConfig(second_round_steps=40, flip_steps=40),
        image_scale=1.0,
    )
    # and back: plain data (YAML, JSON) of a config loads to the same config
    path = _yaml(tmp_path, "")
    assert load_infer_config(path) == InferConfig()
    assert from_plain(InferConfig, to_plain(fast)) == fast


@pytest.mark.parametrize(
    "text, key",
    [
        ("estimate:\n  coarse:\n    max_peaks: 3\n", "coarse"),  # sections do not nest
        ("estimate:\n  refine: {steps: 3}\n", "refine"),
        ("coarse:\n  grid: {azimuths: 4}\n", "grid"),
        ("grid:\n  azimuth: 8\n", "azimuth"),
        ("multi_object: false\n", "multi_object"),
    ],
)
def test_a_key_that_would_be_ignored_is_an_error(tmp_path, text, key):
    path = _yaml(tmp_path, text)
    with pytest.raises(ConfigError, match=rf"preset\.yaml.*unknown key.*'{key}'"):
        load_infer_config(path)


@pytest.mark.parametrize(
    "text, where, got",
    [
        ("coarse:\n  objective: gain\n", "coarse.objective", "'gain'"),
        ("estimate:\n  confidence: loudest\n", "estimate.confidence", "'loudest'"),
        ("grid:\n  azimuths: many\n", "grid.azimuths", "'many'"),
        ("coarse:\n  nms_window: 4\n", "coarse.nms_window", "4"),
        ("refine:\n  milestones: [200, 100]\n", "refine.milestones", r"\[200, 100\]"),
        ("estimate:\n  duplicate_iou: 1.5\n", "estimate.duplicate_iou", "1.5"),
        ("estimate:\n  flip_steps: -1\n", "estimate.flip_steps", "-1"),
        ("estimate:\n  check_turns: [180, 0]\n", "estimate.check_turns", r"\[180.0, 0.0\]"),
        ("estimate:\n  check_turns: [45, 45]\n", "estimate.check_turns", r"\[45.0, 45.0\]"),
        ("image_size: [200, 256]\n", "image_size", r"\[200, 256\]"),
        ("image_scale: 0\n", "image_scale", "0"),
        ("autocast: fp8\n", "autocast", "'fp8'"),
        ("refine:\n  clutter: max\n", "refine.clutter", "'max'"),
        ("refine:\n  clutter_weight: 0\n", "refine.clutter_weight", "0"),
    ],
)
def test_a_bad_value_names_file_key_expected_and_value(tmp_path, text, where, got):
    path = _yaml(tmp_path, text)
    with pytest.raises(ConfigError, match=rf"preset\.yaml\.{where}: expected .*got {got}"):
        load_infer_config(path)


def test_sections_built_in_python_check_themselves():
    with pytest.raises(ConfigError, match=r"coarse\.objective: expected one of.*got 'gain'"):
        CoarseConfig(objective="gain")
    with pytest.raises(ConfigError, match=r"estimate\.confidence: .*got 'loudest'"):
        EstimateConfig(confidence="loudest")
    with pytest.raises(ConfigError, match=r"grid\.size_range: expected .*got \[0\.0, 1\.0\]"):
        GridConfig(size_range=(0.0, 1.0))
    with pytest.raises(ConfigError, match="grid: expected a GridConfig"):
        InferConfig(grid=CoarseConfig())
    # values are normalised as a preset's are: lists become tuples (hashable), ints floats
    r = RefineConfig(milestones=[5, 9], lr=1)
    assert (
        r.milestones == (5, 9)
        and isinstance(r.lr, float)
        and hash(r) == hash(RefineConfig(milestones=(5, 9), lr=1.0))
    )
    e = load_infer_config(None).estimate
    assert e.min_confidence == 0.0  # an object needs net support
    assert e.min_probability == 0.0  # with a calibration: annotate, drop nothing


def test_a_missing_or_malformed_file_is_named(tmp_path):
    with pytest.raises(ConfigError, match="nope.yaml: config file not found"):
        load_infer_config(tmp_path / "nope.yaml")
    with pytest.raises(ConfigError, match="preset.yaml: expected a mapping"):
        load_infer_config(_yaml(tmp_path, "- grid\n"))


def test_cache_dir_default_and_off(tmp_path, monkeypatch):
    monkeypatch.setenv("C2F_CACHE", str(tmp_path))
    assert InferConfig().cache_path() == tmp_path / "coarse"
    assert InferConfig(cache_dir=None).cache_path() is None
    assert InferConfig(cache_dir=str(tmp_path / "x")).cache_path() == tmp_path / "x"
    assert load_infer_config(_yaml(tmp_path, "cache_dir:\n")).cache_path() is None
