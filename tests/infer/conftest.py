"""Fixtures of the infer tests: the run's 2-step checkpoint of the tiny preset on a toy
dataset (testing.shared.tiny_model: trained once per pytest run, shared by the xdist
workers and by the test files that only read it)."""

from __future__ import annotations

import json

import pytest

from testing.shared import tiny_model

FAST = {"grid": {"azimuths": 4, "elevations": 1, "thetas": 1, "locations": [3, 3],
                 "distances": 2}, "refine": {"steps": 3, "milestones": [1]},
        "estimate": {"second_round_steps": 1, "proposal_rounds": 1}}  # fmt: skip


@pytest.fixture(scope="session")
def setup(tmp_path_factory):
    """(checkpoint path, toy dataset, a fast infer config file): read only (the checkpoint's
    folder and the dataset are shared; the coarse caches go to the shared cache folder)."""
    model = tiny_model(tmp_path_factory)
    conf = tmp_path_factory.mktemp("infer_cli") / "fast.yaml"
    conf.write_text(json.dumps({**FAST, "cache_dir": str(model.cache)}))
    return model.checkpoint, model.data, conf
