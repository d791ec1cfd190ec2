"""Closed loop for the fine stage: render features at a known pose, recover it."""

import numpy as np
import torch

from infer.config import RefineConfig
from infer.refine import ImageScores, refine, render_and_compare_loss
from posecore import metrics, se3
from posecore.cuboid import make_cuboid
from posecore.diff import rasterize, render_features, transform_points
from testing.features import smooth_vertex_features, synthetic_feature_map


def setup(rng):
    mesh = make_cuboid([-1.0, -0.45, -0.35], [1.0, 0.45, 0.35], 600)
    vfeat = smooth_vertex_features(mesh.vertices, 64, 0)
    K = np.array([[375.0, 0, 27.5], [0, 375.0, 19.5], [0, 0, 1]])
    gt = se3.make_transform(
        se3.rotation_about("x", -1.3) @ se3.rotation_about("z", 0.6), [0.3, -0.2, 24.0]
    )
    return mesh, vfeat, K, gt


def test_loss_matches_rendered_feature_formula(rng):
    mesh, vfeat, K, gt = setup(rng)
    fmap, clutter, _, _ = synthetic_feature_map(mesh, vfeat, gt, K, (40, 56), rng, 0.06, 0.0)
    T = torch.tensor(gt, dtype=torch.float32)[None]
    vc = transform_points(T[:, :3, :3], T[:, :3, 3], torch.tensor(mesh.vertices).float())
    faces = torch.tensor(mesh.faces)
    scores = ImageScores.compute(fmap, vfeat, clutter)
    loss = render_and_compare_loss(scores, vc, faces, torch.tensor(K).float())
    # independent: render the C-vectors, dot with the map, take the max with clutter
    frag = rasterize(vc, faces, torch.tensor(K).float(), (40, 56))
    obj = (render_features(frag, vfeat)[0] * fmap).sum(0)
    clut = torch.einsum("c,chw->hw", clutter, fmap)
    z = torch.where(frag.mask[0], torch.maximum(obj, clut), clut)
    np.testing.assert_allclose(float(loss[0]), float(1 - (z - clut).mean()), atol=1e-5)


def test_refine_recovers_pose_batched_and_with_occluder(rng):
    mesh, vfeat, K, gt = setup(rng)
    for occlude in (0.0, 0.3):
        fmap, clutter, _, _ = synthetic_feature_map(
            mesh, vfeat, gt, K, (40, 56), rng, noise=0.06, occlude=occlude
        )
        inits = []
        for axis in ([1, 0, 0], [0, 1, 0], [0, 0, 1]):
            init = gt.copy()
            init[:3, :3] = se3.axis_angle_to_matrix(np.radians(12) * np.array(axis)) @ gt[:3, :3]
            init[:3, 3] = gt[:3, 3] * 1.06
            inits.append(init)
        res = refine(
            ImageScores.compute(fmap, vfeat, clutter),
            torch.tensor(mesh.vertices).float(),
            torch.tensor(mesh.faces),
            torch.tensor(K).float(),
            torch.tensor(np.stack(inits)).float(),
            RefineConfig(),
        )
        est = res.cam_from_obj.double().numpy()
        rot = np.degrees(metrics.rotation_error(est[:, :3, :3], gt[:3, :3]))
        dist = np.abs(np.linalg.norm(est[:, :3, 3], axis=1) / np.linalg.norm(gt[:3, 3]) - 1)
        assert np.all(rot < 5.0), (occlude, rot)
        assert np.all(dist < 0.02), (occlude, dist)


def test_steps_and_milestones_of_one_call_leave_the_config_alone(rng):
    """refine(config, steps=n, milestones=m) is the run of a config with those values (the
    estimator's second round), and the config it was given still holds its own."""
    mesh, vfeat, K, gt = setup(rng)
    fmap, clutter, _, _ = synthetic_feature_map(mesh, vfeat, gt, K, (40, 56), rng, 0.06, 0.0)
    init = gt.copy()
    init[:3, :3] = se3.axis_angle_to_matrix(np.radians([8.0, 0, 0])) @ gt[:3, :3]
    scores = ImageScores.compute(fmap, vfeat, clutter)
    verts, faces = torch.tensor(mesh.vertices).float(), torch.tensor(mesh.faces)
    args = (scores, verts, faces, torch.tensor(K).float(), torch.tensor(init[None]).float())
    cfg = RefineConfig(steps=30, milestones=(10, 20), patience=1000)
    called = refine(*args, cfg, steps=12, milestones=())
    assert cfg.steps == 30 and cfg.milestones == (10, 20)
    direct = refine(*args, RefineConfig(steps=12, milestones=(), patience=1000))
    assert called.steps == direct.steps == 12
    assert called.history == direct.history
    torch.testing.assert_close(called.cam_from_obj, direct.cam_from_obj, rtol=0, atol=0)
    own = refine(*args, cfg)  # the config's schedule: lr x 0.2 after step 10
    assert own.history[:10] == called.history[:10] and own.history[11] != called.history[11]
