"""Validation: vertex-correspondence accuracy of image features against the neural meshes.

For every visible vertex r of a validation image, the feature f at its pixel is matched to
its nearest vertex feature argmax_j f . C_j in the category's memory. `acc` is the share with
j = r; `acc_near` also counts j within the loss's neighbour radius of r (adjacent vertices).
"""

from __future__ import annotations

from collections.abc import Iterable

import torch

from train.backbones import FeatureNet, sample_at_pixels
from train.memory import NeuralMeshBank

__all__ = ["correspondence_accuracy"]


@torch.no_grad()
def correspondence_accuracy(
    model: FeatureNet,
    bank: NeuralMeshBank,
    batches: Iterable[dict[str, torch.Tensor]],
    neighbours: list[torch.Tensor],
    amp: bool = False,
    amp_dtype: torch.dtype = torch.float16,
) -> dict[str, float]:
    """{acc, acc_near, n_vertices, n_images} over collated batches (train.data.collate);
    neighbours[c] (V_c, V_c) bool as in the loss; amp: the forward pass in amp_dtype
    autocast. The model is put in eval mode and back."""
    was_training = model.training
    model.eval()
    device = next(model.parameters()).device
    hits = near = total = images = 0
    cats = bank.categories
    try:
        for batch in batches:
            if not batch:
                continue
            img = batch["image"].to(device, non_blocking=True).float() / 255.0
            with torch.autocast(device.type, dtype=amp_dtype, enabled=amp):
                feats = model(model.normalize(img))
            H, W = img.shape[-2:]
            f = sample_at_pixels(feats.float(), batch["uv"].to(device), (H, W))  # (B, Vmax, C)
            vis = batch["visible"].to(device)
            cat = batch["category"].to(device)
            images += img.shape[0]
            for c, name in enumerate(cats):
                rows = cat == c
                if not bool(rows.any()):
                    continue
                mem = bank[name].vertex_features
                V = mem.shape[0]
                v = vis[rows][:, :V]
                labels = torch.nonzero(v, as_tuple=True)[1]
                best = (f[rows][:, :V][v] @ mem.T).argmax(1)
                ok = best == labels
                hits += int(ok.sum())
                near += int((ok | neighbours[c][labels, best]).sum())
                total += int(labels.numel())
    finally:
        model.train(was_training)
    return {
        "acc": hits / max(total, 1),
        "acc_near": near / max(total, 1),
        "n_vertices": float(total),
        "n_images": float(images),
    }
