"""Fine stage: batched gradient refinement of 6D poses by render-and-compare of neural
features (docs/method.md section 6).

Every hypothesis of an image is refined in one batch through posecore.diff at the feature-map
resolution, with a true 3D translation and one camera K. The pose is parameterised around its
initial value: R = exp(omega) R0 (omega axis-angle in the camera frame, radians), and the
object origin t = d * ray(u, v) with (u, v) its feature-map pixel and d its distance, so that
Adam's per-step size (lr) means about lr radians, lr * UV_SCALE pixels and a factor exp(lr) in
distance for every object, near or far.

Device-agnostic: everything runs on the device of the image's scores (ImageScores), CPU or GPU,
through the same code; every tensor made here is made there, and one host read per step (the
loss history and the early-stop total together) is all the loop waits for.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from infer.config import RefineConfig
from posecore.diff import axis_angle_to_matrix, rasterize, transform_points
from posecore.diff.checks import check_tensor

#: Feature-map pixels per unit of the (u, v) parameters.
UV_SCALE = 10.0


@dataclass(frozen=True)
class RefineResult:
    """Refined poses (B, 4, 4), final losses (B,), and the number of steps taken."""

    cam_from_obj: torch.Tensor
    loss: torch.Tensor
    steps: int
    history: list[float]


@dataclass(frozen=True)
class ImageScores:
    """Per-image dot products, computed once and shared by every step and hypothesis.

    vertex_scores: (V, H * W) f(p) . C_v for every vertex feature and pixel; clutter_score:
    (H * W,) f(p) . b; size: (H, W).
    """

    vertex_scores: torch.Tensor
    clutter_score: torch.Tensor
    size: tuple[int, int]

    @classmethod
    def compute(
        cls, feature_map: torch.Tensor, vertex_features: torch.Tensor, clutter: torch.Tensor
    ) -> ImageScores:
        """From a feature map (C, H, W), vertex features (V, C) and the clutter mean (C,), on
        the feature map's device."""
        C, H, W = feature_map.shape
        check_tensor(vertex_features, "vertex_features", (None, C))
        check_tensor(clutter, "clutter", (C,))
        f = feature_map.reshape(C, H * W)
        vf = vertex_features.to(f.device, f.dtype)
        return cls(vf @ f, clutter.to(f.device, f.dtype) @ f, (H, W))


def object_scores(scores: ImageScores, verts_cam, faces, K):
    """Object score f . F_bar at every covered pixel of every hypothesis.

    F_bar is the barycentric interpolation of the vertex features; since the dot product is
    linear, f . F_bar = sum_i bary_i (f . C_vi), read from the precomputed vertex scores.
    Returns (values (N,) differentiable w.r.t. the vertices, flat index (N,) into B * H * W).
    """
    H, W = scores.size
    frag = rasterize(verts_cam, faces, K, (H, W), cull_backfaces=True)
    flat = frag.pix_to_face.reshape(-1)
    idx = torch.nonzero(flat >= 0, as_tuple=True)[0]
    pix = idx % (H * W)
    vids = faces[flat[idx]]  # (N, 3)
    per_vertex = scores.vertex_scores[vids, pix[:, None]]  # (N, 3)
    obj = (frag.bary.reshape(-1, 3)[idx] * per_vertex.to(frag.bary.dtype)).sum(-1)
    return obj, idx


def render_and_compare_loss(
    scores: ImageScores,
    verts_cam: torch.Tensor,
    faces: torch.Tensor,
    K: torch.Tensor,
    pixel_mask: torch.Tensor | None = None,
) -> torch.Tensor:
    """Loss per hypothesis (B,): 1 - mean over pixels of (max(object, clutter) - clutter).

    Args:
        scores: the image's precomputed dot products (ImageScores).
        verts_cam: (B, V, 3) posed cuboid vertices; faces (F, 3); K (3, 3) of the feature map.
        pixel_mask: optional (B, H, W) bool: pixels each hypothesis may claim (multi-object
            reasoning); elsewhere the clutter score stands.
    """
    H, W = scores.size
    obj, idx = object_scores(scores, verts_cam, faces, K)
    gain = torch.relu(obj - scores.clutter_score[idx % (H * W)].to(obj.dtype))
    if pixel_mask is not None:
        gain = gain * pixel_mask.reshape(-1)[idx].to(gain.dtype)
    B = verts_cam.shape[0]
    total = torch.zeros(B, dtype=gain.dtype, device=gain.device).index_add(0, idx // (H * W), gain)
    return 1.0 - total / (H * W)


def refine(
    scores: ImageScores,
    verts: torch.Tensor,
    faces: torch.Tensor,
    K: torch.Tensor,
    cam_from_obj_init: torch.Tensor,
    config: RefineConfig | None = None,
    pixel_mask: torch.Tensor | None = None,
    *,
    steps: int | None = None,
    milestones: tuple[int, ...] | None = None,
) -> RefineResult:
    """Refine B initial poses (B, 4, 4) against one image's scores (ImageScores).

    verts (V, 3) are the cuboid vertices in the object frame; K (3, 3) is the feature map's
    intrinsics (the image's K scaled by the stride). steps and milestones, when given, are
    this call's instead of the config's (the estimator's second round: its own steps at a
    constant lr); the config is not changed. Returns the poses with the lowest loss seen per
    hypothesis.
    """
    cfg = config or RefineConfig()
    n_steps = cfg.steps if steps is None else int(steps)
    stones = list(cfg.milestones if milestones is None else milestones)
    check_tensor(cam_from_obj_init, "cam_from_obj_init", (None, 4, 4))
    B = cam_from_obj_init.shape[0]
    dt, dev = scores.vertex_scores.dtype, scores.vertex_scores.device
    R0 = cam_from_obj_init[:, :3, :3].to(dev, dt)
    t0 = cam_from_obj_init[:, :3, 3].to(dev, dt)
    K = K.to(dev)
    verts, faces = verts.to(dev), faces.to(dev)
    if pixel_mask is not None:
        pixel_mask = pixel_mask.to(dev)
    if bool((t0[:, 2] <= 0).any()):
        raise ValueError("cam_from_obj_init: expected every object in front of the camera")
    Kinv = torch.linalg.inv(K.to(dt))
    uv0 = (t0 @ K.to(dt).T)[:, :2] / t0[:, 2:3]
    logd0 = t0.norm(dim=1).log()
    omega = torch.zeros(B, 3, dtype=dt, device=dev, requires_grad=True)
    duv = torch.zeros(B, 2, dtype=dt, device=dev, requires_grad=True)
    dlogd = torch.zeros(B, dtype=dt, device=dev, requires_grad=True)
    ones = torch.ones(B, 1, dtype=dt, device=dev)
    opt = torch.optim.Adam([omega, duv, dlogd], lr=cfg.lr, betas=cfg.betas)
    sched = torch.optim.lr_scheduler.MultiStepLR(opt, stones, cfg.gamma)

    def pose():
        R = axis_angle_to_matrix(omega) @ R0
        uv = uv0 + UV_SCALE * duv
        ray = torch.cat([uv, ones], 1) @ Kinv.T
        t = ray / ray.norm(dim=1, keepdim=True) * (logd0 + dlogd).exp()[:, None]
        return R, t

    best_loss = torch.full((B,), float("inf"), dtype=dt, device=dev)
    best_R, best_t = R0.clone(), t0.clone()
    history: list[float] = []
    last_improvement, reference_best = 0, float("inf")
    step = 0
    for step in range(1, n_steps + 1):
        R, t = pose()
        loss = render_and_compare_loss(scores, transform_points(R, t, verts), faces, K, pixel_mask)
        with torch.no_grad():
            better = loss < best_loss
            best_loss = torch.where(better, loss, best_loss)
            best_R = torch.where(better[:, None, None], R, best_R)
            best_t = torch.where(better[:, None], t, best_t)
            # one host read per step: the mean loss (history) and the summed best (early stop)
            mean_loss, total_best = torch.stack([loss.mean(), best_loss.sum()]).tolist()
        history.append(mean_loss)
        opt.zero_grad()
        loss.sum().backward()
        opt.step()
        sched.step()
        if step in stones:
            last_improvement = step  # a smaller lr gets a fresh `patience` to improve
        if total_best < reference_best - cfg.tol * B:
            reference_best, last_improvement = total_best, step
        elif step - last_improvement >= cfg.patience and step > min(stones, default=0):
            break
    out = torch.zeros(B, 4, 4, dtype=dt, device=dev)
    out[:, :3, :3] = best_R
    out[:, :3, 3] = best_t
    out[:, 3, 3] = 1.0
    return RefineResult(out, best_loss, step, history)
