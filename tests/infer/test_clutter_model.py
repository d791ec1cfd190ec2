"""The fine stage's clutter bank (RefineConfig.clutter = 'bank'): a pixel feature f scores
T log(w sum_k exp(f . b_k / T)) over the checkpoint's clutter queue; known values against a
slow sum, the loss using it while the masks and confidence keep the mean, a checkpoint's
queue without its unfilled rows, and the default ('mean') leaving the loss as it was."""

from __future__ import annotations

import math

import pytest
import torch
import torch.nn.functional as F

from infer.config import RefineConfig
from infer.predictor import clutter_bank
from infer.refine import ClutterBank, ImageScores, render_and_compare_loss


def _features(seed=0, C=8, H=3, W=4, V=5, K=7):
    g = torch.Generator().manual_seed(seed)
    fmap = F.normalize(torch.randn(C, H, W, generator=g), dim=0)
    verts = F.normalize(torch.randn(V, C, generator=g), dim=1)
    bank = F.normalize(torch.randn(K, C, generator=g), dim=1)
    return fmap, verts, bank


def test_bank_score_known_values_against_a_slow_sum():
    fmap, _, bank = _features()
    f = fmap.reshape(8, -1)
    T, w = 0.07, 5e-4
    got = ClutterBank(bank, T, w).score_map(f)
    slow = [T * math.log(w * sum(math.exp(float(b @ f[:, i]) / T) for b in bank))
            for i in range(f.shape[1])]  # fmt: skip
    assert torch.allclose(got, torch.tensor(slow), atol=1e-5)
    # one feature of weight 1: the bank is that feature's dot product
    one = ClutterBank(bank[:1], T, 1.0).score_map(f)
    assert torch.allclose(one, bank[0] @ f, atol=1e-6)


def test_image_scores_keep_the_mean_and_give_the_loss_the_bank():
    fmap, verts, bank = _features(1)
    mean = F.normalize(bank.mean(0), dim=0)
    plain = ImageScores.compute(fmap, verts, mean)
    banked = ImageScores.compute(fmap, verts, mean, ClutterBank(bank, 0.07, 5e-4))
    assert torch.equal(banked.clutter_score, plain.clutter_score)  # masks and confidence
    assert torch.equal(plain.loss_clutter_score, plain.clutter_score)
    f = fmap.reshape(8, -1)
    assert torch.allclose(banked.loss_clutter_score, ClutterBank(bank, 0.07, 5e-4).score_map(f))


def test_the_loss_compares_the_object_with_the_banks_score():
    """A cuboid covering pixels of one score: with a clutter score above the object's there
    is no gain; with the mean's below it, the gain is object - clutter."""
    from posecore.cuboid import make_cuboid

    mesh = make_cuboid([-1.0, -1.0, -1.0], [1.0, 1.0, 1.0], 26)
    V, n = mesh.vertices.shape[0], 16
    verts_cam = torch.tensor(mesh.vertices, dtype=torch.float32)[None] + torch.tensor([0, 0, 6.0])
    K = torch.tensor([[20.0, 0, 7.5], [0, 20.0, 7.5], [0, 0, 1]])
    faces = torch.tensor(mesh.faces)
    obj = torch.full((V, n * n), 0.5)
    low = ImageScores(obj, torch.full((n * n,), 0.2), (n, n))
    high = ImageScores(obj, torch.full((n * n,), 0.2), (n, n), torch.full((n * n,), 0.9))
    loss_low = render_and_compare_loss(low, verts_cam, faces, K)
    loss_high = render_and_compare_loss(high, verts_cam, faces, K)
    assert float(loss_high) == pytest.approx(1.0)  # nothing beats the bank's 0.9
    assert float(loss_low) < 1.0


class _Mesh:
    def __init__(self, clutter):
        self.clutter = clutter


def test_a_checkpoints_queue_without_its_unfilled_rows():
    q = torch.zeros(6, 4)
    q[1] = torch.tensor([1.0, 0, 0, 0])
    q[4] = torch.tensor([0, 1.0, 0, 0])
    bank = clutter_bank(_Mesh(q), RefineConfig(clutter="bank", clutter_weight=0.01), 0.07)
    assert torch.equal(bank.features, q[[1, 4]])
    assert (bank.temperature, bank.weight) == (0.07, 0.01)
    assert clutter_bank(_Mesh(q), RefineConfig(), 0.07) is None  # 'mean': no bank
    with pytest.raises(ValueError, match="refine.clutter: 'bank' needs the checkpoint's"):
        clutter_bank(_Mesh(torch.zeros(3, 4)), RefineConfig(clutter="bank"), 0.07)
