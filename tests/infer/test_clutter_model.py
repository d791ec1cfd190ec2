"""The clutter model of inference (InferConfig.clutter): the queue's mean b scores a pixel
feature f as b . f, the bank as max_k b_k . f; known values, the same map through ImageScores
and the coarse stage's margins, and a checkpoint's queue with unfilled (zero) rows."""

from __future__ import annotations

import torch
import torch.nn.functional as F

from infer.predictor import clutter_model
from infer.refine import ImageScores, clutter_score_map


def test_mean_and_bank_known_values():
    f = torch.tensor([[1.0, 0.0, 0.6], [0.0, 1.0, 0.8]])  # 3 pixel features, C = 2
    mean = torch.tensor([1.0, 0.0])
    bank = torch.tensor([[1.0, 0.0], [0.0, 1.0]])
    assert torch.equal(clutter_score_map(mean, f), torch.tensor([1.0, 0.0, 0.6]))
    assert torch.allclose(clutter_score_map(bank, f), torch.tensor([1.0, 1.0, 0.8]))


def test_image_scores_with_a_bank_take_each_pixels_best_background_feature():
    g = torch.Generator().manual_seed(0)
    fmap = F.normalize(torch.randn(8, 3, 4, generator=g), dim=0)
    verts = F.normalize(torch.randn(5, 8, generator=g), dim=1)
    bank = F.normalize(torch.randn(7, 8, generator=g), dim=1)
    s = ImageScores.compute(fmap, verts, bank)
    f = fmap.reshape(8, -1)
    slow = torch.tensor([max(float(b @ f[:, i]) for b in bank) for i in range(12)])
    assert torch.allclose(s.clutter_score, slow, atol=1e-6)
    assert torch.allclose(s.vertex_scores, verts @ f)
    # one row: the bank is its mean
    one = ImageScores.compute(fmap, verts, bank[:1])
    assert torch.allclose(
        one.clutter_score, ImageScores.compute(fmap, verts, bank[0]).clutter_score
    )


class _Mesh:
    def __init__(self, clutter):
        self.clutter = clutter

    @property
    def clutter_mean(self):
        return F.normalize(self.clutter.mean(0), dim=0)


def test_a_checkpoints_queue_without_its_unfilled_rows():
    q = torch.zeros(6, 4)
    q[1] = torch.tensor([1.0, 0, 0, 0])
    q[4] = torch.tensor([0, 1.0, 0, 0])
    mesh = _Mesh(q)
    assert torch.equal(clutter_model(mesh, "bank"), q[[1, 4]])
    assert torch.allclose(clutter_model(mesh, "mean"), F.normalize(q.mean(0), dim=0))
    empty = _Mesh(torch.zeros(3, 4))
    try:
        clutter_model(empty, "bank")
    except ValueError as exc:
        assert "clutter: 'bank' needs background features" in str(exc)
    else:
        raise AssertionError("an empty queue was accepted")
