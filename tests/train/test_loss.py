"""train.loss: known values on tiny inputs, gradients (gradcheck, float64), bad input."""

from __future__ import annotations

import math

import pytest
import torch
import torch.nn.functional as F

from train.loss import (
    background_loss,
    batch_contrastive_loss,
    contrastive_logits,
    subsample_visible,
    vertex_loss,
)
from train.memory import neighbour_mask


def _unit(*rows):
    return F.normalize(torch.tensor(rows, dtype=torch.float64), dim=1)


def test_contrastive_logits_known_values():
    f = _unit([1.0, 0.0])
    mem = _unit([1.0, 0.0], [0.0, 1.0], [-1.0, 0.0])
    clutter = _unit([0.0, -1.0])
    nb = torch.zeros(3, 3, dtype=torch.bool)
    logits = contrastive_logits(f, torch.tensor([0]), mem, clutter, nb, 0.5, 0.25)
    expected = torch.tensor([[2.0, 0.0, -2.0, 0.0 + math.log(0.25)]], dtype=torch.float64)
    torch.testing.assert_close(logits, expected)


def test_vertex_loss_known_value_and_neighbour_exclusion():
    f = _unit([1.0, 0.0])
    mem = _unit([1.0, 0.0], [1.0, 0.0], [0.0, 1.0])
    clutter = _unit([0.0, 1.0])
    T, w = 0.1, 0.005
    none = torch.zeros(3, 3, dtype=torch.bool)
    # Without exclusion vertex 1 (identical to 0) is a negative: log(2 e^10 + e^0 + w e^0) - 10.
    got = vertex_loss(f, torch.tensor([0]), mem, clutter, none, T, w)
    want = math.log(2 * math.exp(10) + 1 + w) - 10
    assert got.item() == pytest.approx(want, rel=1e-12)
    # Vertex 1 as a neighbour of 0 is masked out: log(e^10 + 1 + w) - 10.
    nb = none.clone()
    nb[0, 1] = nb[1, 0] = True
    got = vertex_loss(f, torch.tensor([0]), mem, clutter, nb, T, w)
    assert got.item() == pytest.approx(math.log(math.exp(10) + 1 + w) - 10, rel=1e-12)


def test_background_loss_known_value():
    bg = _unit([1.0, 0.0], [0.0, 1.0])
    mem = _unit([1.0, 0.0], [1.0, 0.0], [0.0, 1.0], [0.0, -1.0])
    # mean over (g, C): g1 . C = (1, 1, 0, 0), g2 . C = (0, 0, 1, -1) -> mean 2 / 8.
    assert background_loss(bg, mem).item() == pytest.approx(0.25)
    assert background_loss(bg[:0], mem).item() == 0.0


def test_gradcheck_vertex_and_background_loss():
    g = torch.Generator().manual_seed(0)
    f = F.normalize(torch.randn(4, 5, generator=g, dtype=torch.float64), dim=1)
    f.requires_grad_(True)
    mem = F.normalize(torch.randn(6, 5, generator=g, dtype=torch.float64), dim=1)
    clutter = F.normalize(torch.randn(3, 5, generator=g, dtype=torch.float64), dim=1)
    labels = torch.tensor([0, 2, 5, 2])
    nb = torch.zeros(6, 6, dtype=torch.bool)
    nb[0, 1] = nb[1, 0] = nb[2, 3] = nb[3, 2] = True
    assert torch.autograd.gradcheck(
        lambda x: vertex_loss(x, labels, mem, clutter, nb, 0.07, 0.005), (f,)
    )
    assert torch.autograd.gradcheck(lambda x: background_loss(x, mem), (f,))


def test_vertex_loss_equals_cross_entropy_of_the_written_out_logits():
    """The fused cross-entropy against F.cross_entropy over contrastive_logits (the loss's
    definition): values and gradients, float64, with masked neighbours."""
    g = torch.Generator().manual_seed(2)
    f = F.normalize(torch.randn(50, 8, generator=g, dtype=torch.float64), dim=1)
    mem = F.normalize(torch.randn(30, 8, generator=g, dtype=torch.float64), dim=1)
    clutter = F.normalize(torch.randn(20, 8, generator=g, dtype=torch.float64), dim=1)
    labels = torch.randint(0, 30, (50,), generator=g)
    nb = torch.cdist(mem, mem) < 1.0
    nb.fill_diagonal_(False)
    assert nb.sum() > 60  # many masked negatives
    a, b = f.clone().requires_grad_(True), f.clone().requires_grad_(True)
    fused = vertex_loss(a, labels, mem, clutter, nb, 0.07, 0.005)
    ref = F.cross_entropy(
        contrastive_logits(b, labels, mem, clutter, nb, 0.07, 0.005), labels, reduction="none"
    )
    assert torch.allclose(fused, ref, rtol=1e-12, atol=1e-12)
    weights = torch.rand(50, generator=g, dtype=torch.float64)
    (fused * weights).sum().backward()
    (ref * weights).sum().backward()
    assert torch.allclose(a.grad, b.grad, rtol=1e-10, atol=1e-12)


def test_gradcheck_vertex_loss_with_other_categories_negatives():
    """The hand-written backward with another category's vertices as negatives (their values
    against the written-out logits: tests/train/test_multi_category.py)."""
    g = torch.Generator().manual_seed(3)
    f = F.normalize(torch.randn(6, 5, generator=g, dtype=torch.float64), dim=1)
    mem, other, clutter = (
        F.normalize(torch.randn(n, 5, generator=g, dtype=torch.float64), dim=1) for n in (7, 4, 3)
    )
    labels = torch.tensor([0, 2, 6, 2, 5, 1])
    nb = torch.cdist(mem, mem) < 0.9
    nb.fill_diagonal_(False)
    assert torch.autograd.gradcheck(
        lambda x: vertex_loss(x, labels, mem, clutter, nb, 0.1, 0.01, negatives=other),
        (f.requires_grad_(True),),
    )


def test_gradcheck_batch_loss_through_normalised_features():
    g = torch.Generator().manual_seed(1)
    raw = torch.randn(2, 4, 3, generator=g, dtype=torch.float64, requires_grad=True)
    bg_raw = torch.randn(2, 2, 3, generator=g, dtype=torch.float64, requires_grad=True)
    mem = F.normalize(torch.randn(4, 3, generator=g, dtype=torch.float64), dim=1)
    clutter = F.normalize(torch.randn(5, 3, generator=g, dtype=torch.float64), dim=1)
    nb = torch.zeros(4, 4, dtype=torch.bool)
    visible = torch.tensor([[True, False, True, True], [False, True, True, False]])
    valid = torch.tensor([[True, True], [True, False]])

    def fn(a, b):
        return batch_contrastive_loss(
            F.normalize(a, dim=-1),
            visible,
            torch.tensor([0, 0]),
            F.normalize(b, dim=-1),
            valid,
            [(mem, clutter, nb)],
        ).total

    assert torch.autograd.gradcheck(fn, (raw, bg_raw))


def test_batch_loss_averages_over_categories():
    g = torch.Generator().manual_seed(2)
    m0 = F.normalize(torch.randn(3, 4, generator=g, dtype=torch.float64), dim=1)
    m1 = F.normalize(torch.randn(5, 4, generator=g, dtype=torch.float64), dim=1)
    clutter = F.normalize(torch.randn(2, 4, generator=g, dtype=torch.float64), dim=1)
    feats = F.normalize(torch.randn(2, 5, 4, generator=g, dtype=torch.float64), dim=-1)
    vis = torch.tensor([[True, True, False, False, False], [False, True, True, True, True]])
    bg = F.normalize(torch.randn(2, 1, 4, generator=g, dtype=torch.float64), dim=-1)
    valid = torch.ones(2, 1, dtype=torch.bool)
    nb0, nb1 = torch.zeros(3, 3, dtype=torch.bool), torch.zeros(5, 5, dtype=torch.bool)
    parts = batch_contrastive_loss(
        feats, vis, torch.tensor([0, 1]), bg, valid, [(m0, clutter, nb0), (m1, clutter, nb1)]
    )
    ce0 = vertex_loss(feats[0, :2], torch.tensor([0, 1]), m0, clutter, nb0)
    ce1 = vertex_loss(feats[1, 1:], torch.tensor([1, 2, 3, 4]), m1, clutter, nb1)
    want_v = torch.cat([ce0, ce1]).mean()
    want_b = (background_loss(bg[0], m0) + background_loss(bg[1], m1)) / 2
    assert parts.n_vertices == 6 and parts.n_background == 2
    assert parts.vertex == pytest.approx(float(want_v))
    torch.testing.assert_close(parts.total, want_v + 0.1 * want_b)


def test_neighbour_mask():
    v = torch.tensor([[0.0, 0, 0], [0.1, 0, 0], [1.0, 0, 0]])
    nb = neighbour_mask(v, 0.15)
    assert nb.tolist() == [[False, True, False], [True, False, False], [False, False, False]]


def test_bad_input_raises_naming_the_argument():
    f = torch.zeros(2, 3)
    mem = torch.zeros(4, 3)
    nb = torch.zeros(4, 4, dtype=torch.bool)
    with pytest.raises(ValueError, match="vertex_memory"):
        contrastive_logits(f, torch.tensor([0, 1]), torch.zeros(4, 2), mem, nb)
    with pytest.raises(ValueError, match="labels"):
        contrastive_logits(f, torch.tensor([0, 9]), mem, mem, nb)
    with pytest.raises(ValueError, match="neighbours"):
        contrastive_logits(f, torch.tensor([0, 1]), mem, mem, torch.zeros(3, 3, dtype=torch.bool))
    with pytest.raises(ValueError, match="temperature"):
        contrastive_logits(f, torch.tensor([0, 1]), mem, mem, nb, temperature=0.0)


def test_subsample_visible_keeps_a_uniform_subset_of_the_visible():
    visible = torch.zeros(4, 50, dtype=torch.bool)
    visible[0, :30] = visible[2, 10:40] = visible[3, 45:] = True  # 65 visible
    g = torch.Generator().manual_seed(3)
    sub = subsample_visible(visible, 20, g)
    assert sub.shape == visible.shape and int(sub.sum()) == 20
    assert not (sub & ~visible).any()  # only visible vertices are kept
    again = subsample_visible(visible, 20, torch.Generator().manual_seed(3))
    assert torch.equal(sub, again)  # a function of the generator's seed
    other = subsample_visible(visible, 20, torch.Generator().manual_seed(4))
    assert not torch.equal(sub, other)
    # no more than asked: the mask itself; 0: all
    assert subsample_visible(visible, 65, g) is visible
    assert subsample_visible(visible, 0, g) is visible
    # uniform: over many draws every visible entry is kept about 20 / 65 of the time
    counts = torch.zeros(visible.shape)
    for s in range(400):
        counts += subsample_visible(visible, 20, torch.Generator().manual_seed(s)).float()
    share = counts[visible] / 400
    assert abs(float(share.mean()) - 20 / 65) < 1e-6
    assert float(share.min()) > 0.2 and float(share.max()) < 0.42
    with pytest.raises(ValueError, match="max_count"):
        subsample_visible(visible, -1, g)
