"""The refinement's fast step is the step of before, bit for bit: its loss and gradients
against the loss written with posecore.diff.rasterize (the path it replaced), its Adam and
learning-rate schedule against torch.optim's, and its thread setting."""

import numpy as np
import torch

from infer.refine import (
    ImageScores,
    _Adam,
    _MultiStepLR,
    object_scores,
    one_thread,
    render_and_compare_loss,
)
from posecore import se3
from posecore.cuboid import make_cuboid
from posecore.diff import rasterize, transform_points
from testing.features import smooth_vertex_features, synthetic_feature_map


def _rasterized_loss(scores, verts_cam, faces, K, pixel_mask=None):
    """The render-and-compare loss through rasterize's Fragments and autograd (the earlier
    implementation of infer.refine, kept here as the reference)."""
    H, W = scores.size
    frag = rasterize(verts_cam, faces, K, (H, W), cull_backfaces=True)
    flat = frag.pix_to_face.reshape(-1)
    idx = torch.nonzero(flat >= 0, as_tuple=True)[0]
    pix = idx % (H * W)
    per_vertex = scores.vertex_scores[faces[flat[idx]], pix[:, None]]
    obj = (frag.bary.reshape(-1, 3)[idx] * per_vertex.to(frag.bary.dtype)).sum(-1)
    gain = torch.relu(obj - scores.clutter_score[pix].to(obj.dtype))
    if pixel_mask is not None:
        gain = gain * pixel_mask.reshape(-1)[idx].to(gain.dtype)
    total = torch.zeros(verts_cam.shape[0], dtype=gain.dtype).index_add(0, idx // (H * W), gain)
    return 1.0 - total / (H * W), obj, idx


def _problem(rng, B=3):
    mesh = make_cuboid([-1.0, -0.45, -0.35], [1.0, 0.45, 0.35], 1100)
    vf = smooth_vertex_features(mesh.vertices, 32, 0)
    K = np.array([[300.0, 0, 19.5], [0, 300.0, 15.5], [0, 0, 1]])
    poses = []
    for b in range(B):
        R = se3.rotation_about("x", -1.2 + 0.1 * b) @ se3.rotation_about("z", 0.5 + b)
        poses.append(se3.make_transform(R, [0.3 * b - 0.3, -0.2, 14.0 + 2 * b]))
    fmap, clutter, _, _ = synthetic_feature_map(mesh, vf, poses[0], K, (32, 40), rng, 0.06, 0.0)
    scores = ImageScores.compute(fmap, vf, clutter)
    T = torch.tensor(np.stack(poses)).float()
    vc = transform_points(T[:, :3, :3], T[:, :3, 3], torch.tensor(mesh.vertices).float())
    return scores, vc, torch.tensor(mesh.faces), torch.tensor(K).float()


def test_loss_and_gradients_bit_identical_to_the_rasterized_loss(rng):
    scores, vc, faces, K = _problem(rng)
    H, W = scores.size
    mask = torch.tensor(rng.random((vc.shape[0], H, W)) > 0.3)
    for pixel_mask in (None, mask):
        grads, losses = [], []
        for fn in (render_and_compare_loss, lambda *a: _rasterized_loss(*a)[0]):
            v = vc.clone().requires_grad_(True)
            loss = fn(scores, v, faces, K, pixel_mask)
            (loss * torch.tensor([1.0, 0.5, 2.0])).sum().backward()
            losses.append(loss.detach())
            grads.append(v.grad)
        assert torch.all(losses[0] < 1.0)  # the objects are seen
        assert torch.equal(losses[0], losses[1])
        assert grads[0].abs().sum() > 0
        assert torch.equal(grads[0], grads[1])


def test_object_scores_bit_identical_to_the_rasterized_scores(rng):
    scores, vc, faces, K = _problem(rng)
    obj, idx = object_scores(scores, vc, faces, K)
    _, ref_obj, ref_idx = _rasterized_loss(scores, vc, faces, K)
    assert torch.equal(idx, ref_idx) and torch.equal(obj, ref_obj)


def test_adam_and_schedule_bit_identical_to_torch_optim():
    g = torch.Generator().manual_seed(3)
    shapes = [(5, 3), (5, 2), (5,)]
    mine = [torch.zeros(s, requires_grad=True) for s in shapes]
    ref = [torch.zeros(s, requires_grad=True) for s in shapes]
    stones = [4, 9, 9]  # a milestone listed twice: gamma squared
    opt = _Adam(mine, (0.4, 0.6))
    lr = _MultiStepLR(0.05, stones, 0.2)
    topt = torch.optim.Adam(ref, lr=0.05, betas=(0.4, 0.6))
    sched = torch.optim.lr_scheduler.MultiStepLR(topt, stones, 0.2)
    for _ in range(15):
        grads = [torch.randn(s, generator=g) * 10 ** torch.randn(1, generator=g) for s in shapes]
        opt.zero_grad()
        topt.zero_grad()
        for p, q, gr in zip(mine, ref, grads, strict=True):
            (p * gr).sum().backward()
            (q * gr).sum().backward()
        opt.step(lr.lr)
        lr.step()
        topt.step()
        sched.step()
        assert lr.lr == topt.param_groups[0]["lr"]
        for p, q in zip(mine, ref, strict=True):
            assert torch.equal(p, q)
    assert lr.lr == 0.05 * 0.2 * 0.2**2


def test_one_thread_inside_and_restored_after():
    before = torch.get_num_threads()
    with one_thread(torch.device("cpu")):
        assert torch.get_num_threads() == 1
    assert torch.get_num_threads() == before
    try:
        with one_thread(torch.device("cpu")):
            raise RuntimeError("inside")
    except RuntimeError:
        pass
    assert torch.get_num_threads() == before
