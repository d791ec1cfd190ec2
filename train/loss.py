"""The contrastive loss of docs/method.md section 3, as pure functions.

For a feature f (C,) sampled at the pixel of visible vertex r of a category with vertex memory
C (V, C) and clutter queue Q (K, C), all unit vectors:

    logits_j = f . C_j / T                  j = 1..V, minus infinity for j near r (j != r)
    logits_k = f . Q_k / T + log(w)         k = 1..K (each clutter term weighted by w = 0.005)
    loss_vertex(f) = cross-entropy(logits, label r)

plus, per image, the background term 0.1 * mean over (background feature g, vertex j) of
g . C_j. The memory is a constant here (no gradient); it is compared before it is updated.

With several categories and `cross_category` (what the training loop uses: docs/method.md
section 3, "Several categories") every vertex of the other categories' memories is one more
negative, unmasked and unweighted like a far vertex of the own mesh: logits_n = f . N_n / T,
n over the other categories' vertices. With one category there is none and the loss is the
single-category one, term for term.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from posecore.diff.checks import check_tensor

__all__ = [
    "LossParts",
    "background_loss",
    "batch_contrastive_loss",
    "contrastive_logits",
    "subsample_visible",
    "vertex_loss",
]


def _check_logit_inputs(
    features: torch.Tensor,
    labels: torch.Tensor,
    vertex_memory: torch.Tensor,
    clutter: torch.Tensor,
    neighbours: torch.Tensor,
    temperature: float,
    clutter_weight: float,
    negatives: torch.Tensor | None = None,
) -> None:
    """ValueError naming the first argument of contrastive_logits / vertex_loss that is wrong."""
    check_tensor(features, "features", (None, None))
    N, C = features.shape
    check_tensor(vertex_memory, "vertex_memory", (None, C))
    check_tensor(clutter, "clutter", (None, C))
    if negatives is not None:
        check_tensor(negatives, "negatives", (None, C))
    V = vertex_memory.shape[0]
    check_tensor(neighbours, "neighbours", (V, V), floating=False)
    if labels.shape != (N,) or labels.dtype != torch.long:
        raise ValueError(
            f"labels: expected int64 shape ({N},), got {labels.dtype} {tuple(labels.shape)}"
        )
    if N and (int(labels.min()) < 0 or int(labels.max()) >= V):
        raise ValueError(f"labels: expected values in [0, {V - 1}]")
    if not (temperature > 0 and clutter_weight > 0):
        raise ValueError(
            f"temperature, clutter_weight: expected > 0, got {temperature}, {clutter_weight}"
        )


def contrastive_logits(
    features: torch.Tensor,
    labels: torch.Tensor,
    vertex_memory: torch.Tensor,
    clutter: torch.Tensor,
    neighbours: torch.Tensor,
    temperature: float = 0.07,
    clutter_weight: float = 0.005,
    negatives: torch.Tensor | None = None,
) -> torch.Tensor:
    """Logits (N, V [+ M] + K) of N features against all vertices, the other categories'
    vertices and the clutter queue: the loss's definition, written out (vertex_loss computes
    its cross-entropy without building them).

    Args:
        features: (N, C) image features at visible vertices.
        labels: (N,) int64 vertex index of each feature, in [0, V).
        vertex_memory: (V, C) vertex features (treated as constants).
        clutter: (K, C) clutter features (constants).
        neighbours: (V, V) bool, True for distinct vertices too close to be negatives.
        temperature: T > 0.
        clutter_weight: w > 0; every clutter logit gets + log(w).
        negatives: (M, C) the other categories' vertex features (constants), or None.

    Returns:
        (N, V + M + K): columns 0..V-1 vertices (-inf where masked), then the M negatives'
        columns (none without negatives), then the K clutter columns.
    """
    _check_logit_inputs(
        features, labels, vertex_memory, clutter, neighbours, temperature, clutter_weight,
        negatives,
    )  # fmt: skip
    mem = vertex_memory.detach().to(features.dtype)
    clu = clutter.detach().to(features.dtype)
    lv = (features @ mem.T) / temperature  # (N, V)
    lv = lv.masked_fill(neighbours.to(features.device)[labels], float("-inf"))
    lc = (features @ clu.T) / temperature + math.log(clutter_weight)  # (N, K)
    if negatives is None:
        return torch.cat([lv, lc], dim=1)
    ln = (features @ negatives.detach().to(features.dtype).T) / temperature  # (N, M)
    return torch.cat([lv, ln, lc], dim=1)


class _VertexCrossEntropy(torch.autograd.Function):
    """vertex_loss's cross-entropy with a hand-written backward pass (gradient for the
    features only: the memory, clutter and negatives are constants).

    Forward: one (N, C) x (C, V + M + K) product for all logits, the neighbours masked, then a
    log-sum-exp done in place on that one (N, V + M + K) buffer, which ends as the softmax P.
    Backward: d loss_i / d logits_i = P_i - onehot(label_i), so the features' gradient is
    (g (P - onehot)) @ A / T, one more product. Autograd's version of the same loss keeps
    and re-reads about five buffers of that size (products, mask, the shifted logits, their
    exponentials, the gradient of each); on 2 CPU cores the loss and its backward took about
    half the time with this one (docs/performance.md, "The loss's own backward").
    """

    @staticmethod
    def forward(ctx, features, labels, table, bias, neighbours, n_masked, temperature):
        # features (N, C); table (V + M + K, C): the vertices, the other categories' vertices,
        # the clutter; bias (V + M + K,): log(w) on the clutter columns, 0 elsewhere;
        # neighbours (V, V) bool; n_masked = V (the columns the neighbour mask applies to).
        scaled = features / temperature
        logits = torch.addmm(bias, scaled, table.T)  # (N, V + M + K)
        own = logits.gather(1, labels[:, None])[:, 0]  # (N,), never masked
        logits[:, :n_masked].masked_fill_(neighbours[labels], float("-inf"))
        peak = logits.amax(dim=1, keepdim=True)  # finite: the own logit is there
        probs = logits.sub_(peak).exp_()  # in place: the buffer becomes exp(l - max)
        total = probs.sum(dim=1, keepdim=True)
        probs.div_(total)  # softmax P (N, V + M + K)
        ctx.save_for_backward(probs, labels, table)
        ctx.temperature = temperature
        return (peak + total.log())[:, 0] - own

    @staticmethod
    @torch.autograd.function.once_differentiable  # the backward itself is not differentiated
    def backward(ctx, grad):
        probs, labels, table = ctx.saved_tensors
        g = probs * grad[:, None]  # (N, V + M + K)
        g.scatter_add_(1, labels[:, None], -grad[:, None])  # minus the one-hot of the label
        grad_features = (g @ table) / ctx.temperature  # (N, C)
        return grad_features, None, None, None, None, None, None


def vertex_loss(
    features: torch.Tensor,
    labels: torch.Tensor,
    vertex_memory: torch.Tensor,
    clutter: torch.Tensor,
    neighbours: torch.Tensor,
    temperature: float = 0.07,
    clutter_weight: float = 0.005,
    negatives: torch.Tensor | None = None,
) -> torch.Tensor:
    """Per-feature cross-entropy (N,) of `contrastive_logits` with each feature's own vertex as
    the label (arguments as there).

    Computed without building the logits as a differentiable graph: one product for all
    columns, an in-place log-sum-exp and a hand-written backward (_VertexCrossEntropy). The
    same values and gradients as F.cross_entropy over contrastive_logits, to float rounding
    (a test checks both, float64, with masked neighbours and other categories' negatives).
    The own vertex is never masked (neighbours are distinct).
    """
    _check_logit_inputs(
        features, labels, vertex_memory, clutter, neighbours, temperature, clutter_weight,
        negatives,
    )  # fmt: skip
    parts = [vertex_memory] + ([negatives] if negatives is not None else []) + [clutter]
    table = torch.cat([p.detach().to(features.dtype) for p in parts])  # (V + M + K, C)
    V, K = vertex_memory.shape[0], clutter.shape[0]
    bias = torch.zeros(table.shape[0], dtype=features.dtype, device=features.device)
    bias[table.shape[0] - K :] = math.log(clutter_weight)
    nb = neighbours.to(features.device)
    return _VertexCrossEntropy.apply(features, labels, table, bias, nb, V, temperature)


def subsample_visible(
    visible: torch.Tensor, max_count: int, generator: torch.Generator
) -> torch.Tensor:
    """`visible` (B, V) bool with at most `max_count` True entries left: a uniform draw
    without replacement from `generator` among the True ones (`visible` itself, not a copy,
    when there are no more than max_count, or max_count is 0)."""
    check_tensor(visible, "visible", (None, None), floating=False)
    if max_count < 0:
        raise ValueError(f"max_count: expected >= 0, got {max_count}")
    flat = torch.nonzero(visible.reshape(-1)).squeeze(1)
    if max_count == 0 or flat.numel() <= max_count:
        return visible
    keep = flat[torch.randperm(flat.numel(), generator=generator)[:max_count]]
    out = torch.zeros_like(visible).reshape(-1)
    out[keep] = True
    return out.reshape(visible.shape)


def background_loss(background: torch.Tensor, vertex_memory: torch.Tensor) -> torch.Tensor:
    """Mean similarity () of background features (M, C) to every vertex feature (V, C)
    (constants): minimising it pushes background away from the object's features. 0 for M = 0.
    """
    check_tensor(background, "background", (None, None))
    check_tensor(vertex_memory, "vertex_memory", (None, background.shape[1]))
    if background.shape[0] == 0:
        return background.sum() * 0.0
    # mean_{m, j} g_m . C_j = mean_m g_m . mean_j C_j (one matrix-vector product).
    return (background @ vertex_memory.detach().to(background.dtype).mean(0)).mean()


@dataclass
class LossParts:
    """A batch's loss () and its parts as floats (for logs).

    Attributes:
        total: vertex + background_weight * background, differentiable.
        vertex: mean cross-entropy over all visible vertices of the batch.
        background: mean background similarity over the valid background samples.
        n_vertices: visible vertices used; n_background: background samples used.
    """

    total: torch.Tensor
    vertex: float
    background: float
    n_vertices: int
    n_background: int


def batch_contrastive_loss(
    vertex_features: torch.Tensor,
    visible: torch.Tensor,
    category: torch.Tensor,
    background: torch.Tensor,
    background_valid: torch.Tensor,
    memories: list[tuple[torch.Tensor, torch.Tensor, torch.Tensor]],
    temperature: float = 0.07,
    clutter_weight: float = 0.005,
    background_weight: float = 0.1,
    cross_category: bool = False,
) -> LossParts:
    """The loss of a batch whose images may belong to different categories.

    Args:
        vertex_features: (B, Vmax, C) features sampled at every vertex's pixel (padded).
        visible: (B, Vmax) bool, which of them are visible vertices.
        category: (B,) int64 index into `memories` of each image's category.
        background: (B, S, C) background features; background_valid (B, S) bool.
        memories: per category (vertex_memory (V_c, C), clutter (K, C), neighbours (V_c, V_c)).
        cross_category: a category's features also have every other category's vertices as
            negatives (module docstring); False: only its own vertices and clutter.

    Returns:
        LossParts: vertex cross-entropy averaged over all visible vertices of the batch, plus
        background_weight x the background term averaged over all valid background samples.
    """
    check_tensor(vertex_features, "vertex_features", (None, None, None))
    B, Vmax, C = vertex_features.shape
    check_tensor(visible, "visible", (B, Vmax), floating=False)
    check_tensor(background, "background", (B, None, C))
    check_tensor(background_valid, "background_valid", background.shape[:2], floating=False)
    ce_sum = vertex_features.sum() * 0.0
    bg_sum = vertex_features.sum() * 0.0
    n_v = n_b = 0
    for c, (mem, clutter, neighbours) in enumerate(memories):
        rows = category == c
        if not bool(rows.any()):
            continue
        V = mem.shape[0]
        vis = visible[rows][:, :V]
        if bool(visible[rows][:, V:].any()):
            raise ValueError(f"visible: vertices beyond category {c}'s {V} are marked visible")
        labels = torch.nonzero(vis, as_tuple=True)[1]
        feats = vertex_features[rows][:, :V][vis]  # (N_c, C)
        if feats.shape[0]:
            others = [m for k, (m, _, _) in enumerate(memories) if k != c and cross_category]
            negatives = torch.cat(others) if others else None
            ce = vertex_loss(feats, labels, mem, clutter, neighbours, temperature, clutter_weight,
                             negatives)  # fmt: skip
            ce_sum = ce_sum + ce.sum()
            n_v += feats.shape[0]
        bg = background[rows][background_valid[rows]]  # (M_c, C)
        if bg.shape[0]:
            bg_sum = bg_sum + background_loss(bg, mem) * bg.shape[0]
            n_b += bg.shape[0]
    vertex_term = ce_sum / max(n_v, 1)
    bg_term = bg_sum / max(n_b, 1)
    total = vertex_term + background_weight * bg_term
    return LossParts(total, float(vertex_term.detach()), float(bg_term.detach()), n_v, n_b)
