"""Synthetic feature maps with known answers: what a perfect backbone would output.

Each cuboid vertex gets a unit feature that varies smoothly over the surface (random Fourier
features of its 3D position, as learned features do); a feature map is rendered from them at
known poses, noise is added and part of each object may be replaced by clutter (an occluder).
Used by the closed-loop mode (infer.closed_loop), the infer tests and bench/infer_speed.py,
so that they need no trained checkpoint. `synthetic_scene_map` composes objects of several
meshes (categories), each with its own vertex features, for the multi-category closed loops.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from posecore.diff import rasterize, render_features, transform_points

__all__ = ["smooth_vertex_features", "synthetic_feature_map", "synthetic_scene_map"]


def smooth_vertex_features(
    vertices: np.ndarray, channels: int, seed: int, length: float = 0.2
) -> torch.Tensor:
    """Unit features (V, C) varying smoothly over the surface: random Fourier features of the
    vertex positions (V, 3) with a correlation length of `length` object units, so that a pose
    a few degrees off still overlaps in feature space (learned features are smooth likewise)."""
    g = torch.Generator().manual_seed(seed)
    freqs = torch.randn(3, channels, generator=g) / length
    phase = 2 * math.pi * torch.rand(channels, generator=g)
    pos = torch.as_tensor(vertices, dtype=torch.float32)
    return torch.nn.functional.normalize(torch.cos(pos @ freqs + phase), dim=1)


def synthetic_feature_map(mesh, vertex_features, cam_from_obj, K, size, rng, noise, occlude):
    """Features (C, H, W) of one or several objects (cam_from_obj (4, 4) or a list of them,
    the nearest surface winning each pixel): rendered vertex features + noise, clutter-like
    features elsewhere and in an occluded block covering the right `occlude` share of the
    objects' image extent. Returns (features, clutter mean (C,), full masks (N, H, W),
    visible masks (N, H, W))."""
    poses = [cam_from_obj] if np.ndim(cam_from_obj) == 2 else list(cam_from_obj)
    C = vertex_features.shape[1]
    H, W = size
    g = torch.Generator().manual_seed(int(rng.integers(2**31)))
    clutter_dir = torch.nn.functional.normalize(torch.randn(C, generator=g), dim=0)
    fmap = clutter_dir[:, None, None] + 0.06 * torch.randn(C, H, W, generator=g)
    T = torch.tensor(np.stack(poses), dtype=torch.float32)
    vc = transform_points(T[:, :3, :3], T[:, :3, 3], torch.tensor(mesh.vertices).float())
    frag = rasterize(vc, torch.tensor(mesh.faces), torch.tensor(K).float(), size)
    feats = render_features(frag, vertex_features)  # (N, C, H, W)
    depth = torch.where(frag.mask, frag.zbuf, torch.full_like(frag.zbuf, float("inf")))
    front = depth.argmin(0)
    visible = frag.mask & (torch.arange(len(poses))[:, None, None] == front[None])
    if occlude > 0:
        cols = torch.nonzero(frag.mask.any(0).any(0)).flatten()
        cut = int(cols.max() - occlude * (cols.max() - cols.min()))
        visible[:, :, cut:] = False
    for i in range(len(poses)):
        obj = feats[i] + noise * torch.randn(C, H, W, generator=g)
        fmap = torch.where(visible[i][None], obj, fmap)
    return torch.nn.functional.normalize(fmap, dim=0), clutter_dir, frag.mask, visible


def synthetic_scene_map(objects, K, size, rng, noise):
    """Features (C, H, W) of objects of several meshes: objects = [(mesh, vertex_features
    (V_i, C), cam_from_obj (4, 4)), ...], each mesh rasterised at its pose, the nearest surface
    winning each pixel, its rendered features + noise there, clutter-like features elsewhere
    (as synthetic_feature_map, without the occluding block). Returns (features, clutter mean
    (C,), full masks (N, H, W), visible masks (N, H, W))."""
    C = objects[0][1].shape[1]
    H, W = size
    g = torch.Generator().manual_seed(int(rng.integers(2**31)))
    clutter_dir = torch.nn.functional.normalize(torch.randn(C, generator=g), dim=0)
    fmap = clutter_dir[:, None, None] + 0.06 * torch.randn(C, H, W, generator=g)
    Kt = torch.tensor(K).float()
    full, depth, rendered = [], [], []
    for mesh, vfeat, pose in objects:
        T = torch.tensor(np.asarray(pose), dtype=torch.float32)[None]
        vc = transform_points(T[:, :3, :3], T[:, :3, 3], torch.tensor(mesh.vertices).float())
        frag = rasterize(vc, torch.tensor(mesh.faces), Kt, size)
        rendered.append(render_features(frag, vfeat.float())[0])  # (C, H, W)
        full.append(frag.mask[0])
        depth.append(
            torch.where(frag.mask[0], frag.zbuf[0], torch.full_like(frag.zbuf[0], math.inf))
        )
    masks = torch.stack(full)
    front = torch.stack(depth).argmin(0)
    visible = masks & (torch.arange(len(objects))[:, None, None] == front[None])
    for i, feat in enumerate(rendered):
        obj = feat + noise * torch.randn(C, H, W, generator=g)
        fmap = torch.where(visible[i][None], obj, fmap)
    return torch.nn.functional.normalize(fmap, dim=0), clutter_dir, masks, visible
