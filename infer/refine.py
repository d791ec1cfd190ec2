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

import contextlib
import math
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass

import torch

from infer.config import RefineConfig
from posecore.diff.checks import check_tensor
from posecore.diff.coverage import Coverage, cover_planar
from posecore.diff.rasterizer import _perspective_correct, _screen_barycentrics, check_inputs
from posecore.diff.transforms import _axis_angle_to_matrix, _project, _transform_points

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
    (H * W,) f(p) . b, the clutter mean's (proposals' masks, pixel competition, confidence);
    refine_clutter_score: (H * W,) the clutter score of the fine stage's loss, None: the same
    clutter_score (RefineConfig.clutter); size: (H, W).
    """

    vertex_scores: torch.Tensor
    clutter_score: torch.Tensor
    size: tuple[int, int]
    refine_clutter_score: torch.Tensor | None = None

    @classmethod
    def compute(
        cls,
        feature_map: torch.Tensor,
        vertex_features: torch.Tensor,
        clutter: torch.Tensor,
        bank: ClutterBank | None = None,
    ) -> ImageScores:
        """From a feature map (C, H, W), vertex features (V, C), the clutter mean (C,) and,
        for the fine stage's loss, optionally the clutter bank (ClutterBank), on the feature
        map's device."""
        C, H, W = feature_map.shape
        check_tensor(vertex_features, "vertex_features", (None, C))
        check_tensor(clutter, "clutter", (C,))
        f = feature_map.reshape(C, H * W)
        vf = vertex_features.to(f.device, f.dtype)
        refine = None if bank is None else bank.score_map(f)
        return cls(vf @ f, clutter.to(f.device, f.dtype) @ f, (H, W), refine)

    @property
    def loss_clutter_score(self) -> torch.Tensor:
        """(H * W,) the clutter score the fine stage's loss compares the object with."""
        return (
            self.clutter_score if self.refine_clutter_score is None else self.refine_clutter_score
        )


@dataclass(frozen=True)
class ClutterBank:
    """The clutter queue of training as the fine stage's background model
    (RefineConfig.clutter = 'bank'): a pixel feature f scores

        T * log(w * sum_k exp(f . b_k / T))

    over the queue's features b_k (K, C): the background term of the training's contrastive
    loss (each clutter logit f . b_k / T + log w, train/loss.py) in dot-product units, which
    the object score f . C_v is compared with. Unlike the mean's f . b, it is high wherever f
    resembles any background feature of training, so that occluders and background claimed
    by a hypothesis do not pay off as object pixels (docs/results.md, "The clutter bank in the
    fine stage").

    features (K, C) unit rows; temperature T (the checkpoint's loss.temperature); weight w
    (RefineConfig.clutter_weight; the training's loss.clutter_weight is 0.005).
    """

    features: torch.Tensor
    temperature: float
    weight: float

    def score_map(self, f: torch.Tensor) -> torch.Tensor:
        """(N,) the bank's score of N pixel features f (C, N), in f's dtype and device."""
        b = self.features.to(f.device, f.dtype)
        t = self.temperature
        return t * torch.logsumexp((b @ f) / t, dim=0) + t * math.log(self.weight)

    def to(self, device: torch.device | str) -> ClutterBank:
        return ClutterBank(self.features.to(device), self.temperature, self.weight)


@dataclass(frozen=True)
class _Tables:
    """Index tables of one mesh for a batch of B (made once per refinement): for the flat
    (B V 2,) projected vertices, the (B F 3 2,) face-corner entries (`uv`); for the flat
    (B V,) depths, the (B F 3,) corners (`z`) and the planar (3, B F) rows (`planar`)."""

    faces: torch.Tensor
    uv: torch.Tensor
    z: torch.Tensor
    planar: torch.Tensor

    @classmethod
    def make(cls, faces: torch.Tensor, B: int, V: int) -> _Tables:
        rows = torch.arange(B, device=faces.device)[:, None, None] * V + faces  # (B, F, 3)
        uv = (rows[..., None] * 2 + torch.arange(2, device=faces.device)).reshape(-1)
        return cls(faces, uv, rows.reshape(-1), rows.reshape(-1, 3).T.contiguous())


def _loss_terms(scores: ImageScores, verts_cam: torch.Tensor, K: torch.Tensor, tab: _Tables):
    """The covered pixels of posed vertices verts_cam (B, V, 3) with the feature map's K
    (B, 3, 3), back faces culled: (Coverage, differentiable 3D barycentrics (N, 3), vertex ids
    (N, 3)).

    The differentiable part is the graph of posecore.diff.rasterize op for op (the per-face
    tables, then the covered faces' rows, screen barycentrics, perspective correction), so
    that gradients are bit-identical to it; the face selection reads planar copies
    (posecore.diff.coverage.cover_planar) and the steps' input checks are done once.
    """
    H, W = scores.size
    B, V = verts_cam.shape[:2]
    F = tab.faces.shape[0]
    uv = _project(verts_cam, K)  # (B, V, 2)
    z = verts_cam[..., 2]
    # flat gathers: their backward is a serial index_add in the corners' order, the
    # accumulation order of the (B, F, 3, 2) advanced index it replaces
    tri_uv = uv.reshape(-1).index_select(0, tab.uv).reshape(B * F, 3, 2)
    tri_z = z.reshape(-1).index_select(0, tab.z).reshape(B * F, 3)
    with torch.no_grad():
        uvd = uv.detach()
        zd = z.detach().reshape(-1)
        u = uvd[..., 0].reshape(-1).index_select(0, tab.planar.reshape(-1)).reshape(3, -1)
        v = uvd[..., 1].reshape(-1).index_select(0, tab.planar.reshape(-1)).reshape(3, -1)
        zp = zd.index_select(0, tab.planar.reshape(-1)).reshape(3, -1)
        cov = cover_planar(u, v, zp, B, H, W, cull_backfaces=True)
    lam = _screen_barycentrics(tri_uv.index_select(0, cov.row), cov.pix)
    bary, _ = _perspective_correct(lam, tri_z.index_select(0, cov.row))
    vids = tab.faces.index_select(0, cov.row % F)
    return cov, bary, vids


def _scores_at(scores: ImageScores, cov: Coverage, vids: torch.Tensor) -> torch.Tensor:
    """(N, 3) the vertex scores f . C_v of each covered pixel's three vertices."""
    HW = scores.size[0] * scores.size[1]
    flat = (vids * HW + (cov.pixel % HW)[:, None]).reshape(-1)
    return scores.vertex_scores.reshape(-1).index_select(0, flat).reshape(-1, 3)


def object_scores(scores: ImageScores, verts_cam, faces, K):
    """Object score f . F_bar at every covered pixel of every hypothesis (back faces culled).

    F_bar is the barycentric interpolation of the vertex features; since the dot product is
    linear, f . F_bar = sum_i bary_i (f . C_vi), read from the precomputed vertex scores.
    verts_cam (B, V, 3), faces (F, 3), K (3, 3) of the feature map. Returns (values (N,)
    differentiable w.r.t. the vertices, flat index (N,) into B * H * W, increasing).
    """
    faces, KB, _ = check_inputs(verts_cam, faces, K, scores.size)
    tab = _Tables.make(faces, *verts_cam.shape[:2])
    cov, bary, vids = _loss_terms(scores, verts_cam, KB, tab)
    return (bary * _scores_at(scores, cov, vids).to(bary.dtype)).sum(-1), cov.pixel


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
    faces, KB, _ = check_inputs(verts_cam, faces, K, scores.size)
    tab = _Tables.make(faces, *verts_cam.shape[:2])
    return _loss(scores, verts_cam, KB, tab, pixel_mask)


def _loss(scores, verts_cam, K, tab, pixel_mask):
    """`render_and_compare_loss` of checked inputs, K (B, 3, 3), the mesh's _Tables."""
    H, W = scores.size
    cov, bary, vids = _loss_terms(scores, verts_cam, K, tab)
    obj = (bary * _scores_at(scores, cov, vids).to(bary.dtype)).sum(-1)
    pix = cov.pixel % (H * W)
    gain = torch.relu(obj - scores.loss_clutter_score.index_select(0, pix).to(obj.dtype))
    if pixel_mask is not None:
        gain = gain * pixel_mask.reshape(-1).index_select(0, cov.pixel).to(gain.dtype)
    B = verts_cam.shape[0]
    total = torch.zeros(B, dtype=gain.dtype, device=gain.device)
    total = total.index_add(0, cov.pixel // (H * W), gain)
    return 1.0 - total / (H * W)


@contextlib.contextmanager
def one_thread(device: torch.device) -> Iterator[None]:
    """Run the body on one intra-op thread on a CPU (restored after; a GPU: no change).

    Why: every tensor of a refinement step is tiny (a few thousand numbers), so a second
    thread never shortens an op; but the ops that do enter a parallel region (MKL's bmm of the
    3 x 3 rotations, some element-wise kernels) make the other thread spin or wait for a core:
    on 2 cores shared with other jobs a step took 7x the CPU time and 4-7x the wall time
    (docs/performance.md, Inference). It also makes the refinement's results independent of
    the machine's core count: on 2 threads its float round-off differs from 1 thread's, and
    refinement amplifies round-off into different local minima for some hypotheses (on the
    96 ladder images of issue #26: accuracy per level equal within the eval's intervals).
    """
    if device.type != "cpu":
        yield
        return
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(n)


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
    hypothesis. On a CPU it runs on one thread (`one_thread`).
    """
    with one_thread(scores.vertex_scores.device):
        return _refine(scores, verts, faces, K, cam_from_obj_init, config, pixel_mask, steps,
                       milestones)  # fmt: skip


class _Adam:
    """torch.optim.Adam (no weight decay, amsgrad or maximize) for a few small parameters: its
    per-parameter arithmetic op for op (`_single_tensor_adam`, the CPU default), so that the
    poses are bit-identical to it, without its per-step bookkeeping, which cost a step about
    as much as the rasterizer's face selection."""

    def __init__(self, params: list[torch.Tensor], betas, eps: float = 1e-8) -> None:
        self.params = params
        self.beta1, self.beta2 = float(betas[0]), float(betas[1])
        self.eps = eps
        self.exp_avg = [torch.zeros_like(p) for p in params]
        self.exp_avg_sq = [torch.zeros_like(p) for p in params]
        self.n = 0

    def zero_grad(self) -> None:
        for p in self.params:
            p.grad = None

    @torch.no_grad()
    def step(self, lr: float) -> None:
        self.n += 1
        step = float(self.n)
        bias_correction1 = 1 - self.beta1**step
        bias_correction2 = 1 - self.beta2**step
        step_size = lr / bias_correction1
        bias_correction2_sqrt = bias_correction2**0.5
        for p, m, v in zip(self.params, self.exp_avg, self.exp_avg_sq, strict=True):
            g = p.grad
            if g is None:
                continue
            m.lerp_(g, 1 - self.beta1)
            v.mul_(self.beta2).addcmul_(g, g, value=1 - self.beta2)
            denom = (v.sqrt() / bias_correction2_sqrt).add_(self.eps)
            p.addcdiv_(m, denom, value=-step_size)


class _MultiStepLR:
    """torch.optim.lr_scheduler.MultiStepLR's learning rate: lr times gamma at each milestone
    (gamma to the power n for a milestone listed n times), the same float arithmetic."""

    def __init__(self, lr: float, milestones: list[int], gamma: float) -> None:
        self.counts = Counter(milestones)
        self.gamma = gamma
        self.epoch = 0
        self.lr = lr * gamma ** self.counts[0] if 0 in self.counts else lr

    def step(self) -> None:
        self.epoch += 1
        if self.epoch in self.counts:
            self.lr = self.lr * self.gamma ** self.counts[self.epoch]


def _refine(scores, verts, faces, K, cam_from_obj_init, config, pixel_mask, steps, milestones):
    """`refine`'s body (its arguments, on the caller's threads)."""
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
    check_tensor(verts, "verts", (None, 3))
    faces, KB, _ = check_inputs(verts[None].expand(B, -1, -1), faces, K, scores.size)
    tab = _Tables.make(faces, B, verts.shape[0])
    if pixel_mask is not None:
        check_tensor(pixel_mask, "pixel_mask", (B, *scores.size), floating=False)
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
    opt = _Adam([omega, duv, dlogd], cfg.betas)
    lr = _MultiStepLR(cfg.lr, stones, cfg.gamma)

    def pose():
        R = _axis_angle_to_matrix(omega) @ R0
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
        loss = _loss(scores, _transform_points(R, t, verts), KB, tab, pixel_mask)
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
        opt.step(lr.lr)
        lr.step()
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
