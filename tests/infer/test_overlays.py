"""infer.overlays: a calibrated estimate under CONFIDENT is drawn thin and grey, a confident
one in its palette colour with its probability printed."""

from __future__ import annotations

import numpy as np
import torch

from infer import overlays
from infer.estimate import CategoryModel, Estimate
from infer.predictor import Prepared
from posecore import records
from posecore.cuboid import make_cuboid


def _estimate(x: float, p: float | None, h: int, w: int) -> Estimate:
    T = np.eye(4)
    T[:3, 3] = [x, 0.0, 12.0]
    extra = {} if p is None else {"probability": p}
    return Estimate("car", T, 10.0, np.zeros((h // 8, w // 8), bool), 0.0, extra)


def test_unconfident_estimates_are_grey_and_thin(tmp_path):
    H, W = 96, 128
    K = np.array([[150.0, 0, 63.5], [0, 150.0, 47.5], [0, 0, 1]])
    fmap = torch.randn(8, H // 8, W // 8)
    mesh = make_cuboid([-1.0, -0.5, -0.4], [1.0, 0.5, 0.4], 100)
    model = CategoryModel("car", mesh, torch.randn(len(mesh.vertices), 8), torch.randn(8))
    prep = Prepared(fmap, K, 1.0, (0, 0), 0.0)
    rgb = np.zeros((H, W, 3), np.uint8)
    cuboids = {"car": (mesh.lower, mesh.upper)}
    path = tmp_path / "o.png"

    def panel(estimates):
        overlays.write_overlay(path, rgb, K, estimates, cuboids, prep, [model])
        return records.read_rgb(path)[:H, :W]  # the predictions panel

    def count(img, colour):
        """Pixels of this colour, as anti-aliased over the black image: a x colour, a > 0.3."""
        c = np.array(colour, float)
        x = img.reshape(-1, 3).astype(float)
        a = x @ c / (c @ c)
        close = np.linalg.norm(x - a[:, None] * c, axis=1) < 12
        return int((close & (a > 0.3)).sum())

    sure = panel([_estimate(-3.0, 0.9, H, W)])
    unsure = panel([_estimate(-3.0, 0.2, H, W)])
    plain = panel([_estimate(-3.0, None, H, W)])
    red = overlays._PALETTE[0]
    assert count(sure, red) > 0 and count(sure, overlays._UNSURE) == 0
    assert count(unsure, red) == 0 and count(unsure, overlays._UNSURE) > 0
    assert count(unsure, (0, 0, 255)) == 0  # no axes on an unconfident estimate
    assert count(plain, red) > 0  # uncalibrated: drawn as before
    # thin: fewer grey pixels than the confident one has palette pixels
    assert count(unsure, overlays._UNSURE) < count(sure, red)
