"""Coarse stage against a direct projection, and closed loops of the whole estimator."""

import math

import numpy as np
import pytest
import torch

from infer import grid as grid_module
from infer.coarse import CoarseConfig, GridScorer, peaks
from infer.estimate import CategoryModel, EstimateConfig, compete, estimate
from infer.grid import GridConfig, build_cache
from posecore import metrics, pascal3d
from posecore.cuboid import make_cuboid
from posecore.diff import transform_points, vertex_visibility
from posecore.pascal3d import Viewpoint
from testing.features import smooth_vertex_features, synthetic_feature_map

H, W = 40, 56
K = np.array([[375.0, 0, 27.5], [0, 375.0, 19.5], [0, 0, 1]])
SMALL_GRID = GridConfig(azimuths=8, elevations=2, thetas=1, distances=5, locations=(9, 9))


@pytest.fixture(scope="module")
def mesh():
    return make_cuboid([-1.0, -0.45, -0.35], [1.0, 0.45, 0.35], 600)


@pytest.fixture(scope="module")
def vfeat(mesh):
    return smooth_vertex_features(mesh.vertices, 64, 0, length=0.2)


def test_cache_scores_equal_a_direct_projection(mesh, vfeat, tmp_path):
    rng = np.random.default_rng(0)
    cache = build_cache(mesh, SMALL_GRID, K, W, tmp_path)
    again = build_cache(mesh, SMALL_GRID, K, W, tmp_path)  # from disk
    np.testing.assert_array_equal(cache.offsets, again.offsets)
    gt = pascal3d.to_cam_from_obj(Viewpoint(0.7, 0.3, 0.0, 25.0, 28.0, 20.0, 375.0), K)
    fmap, clutter, _, _ = synthetic_feature_map(mesh, vfeat, gt, K, (H, W), rng, 0.06, 0.0)
    locs = SMALL_GRID.location_pixels(H, W)
    scorer = GridScorer(cache, (H, W), locs)
    scores = scorer(fmap, vfeat, clutter)
    margins = (vfeat @ fmap.reshape(64, -1) - clutter @ fmap.reshape(64, -1)).reshape(-1, H, W)
    # The cache holds the camera of its field-of-view bucket: project directly with that one.
    f = cache.fx_over_w * W
    dists = cache.distances(f, W)
    for r, k, li in [(0, 0, 40), (5, 2, 13), (11, 4, 77), (3, 1, 0)]:
        # Direct: the object on the axis of a camera whose principal point is the location.
        u, v = scorer.locations[li]
        R = torch.tensor(pascal3d.rotation_from_angles(*cache.angles[r]))[None]
        t = torch.tensor([[0.0, 0.0, dists[k]]], dtype=torch.float64)
        vc = transform_points(R, t, torch.tensor(mesh.vertices))
        # self-occlusion only: a canvas big enough to hold the whole object
        # visibility as the cache computes it: its reference camera and canvas
        f_ref = cache.fx_over_w * grid_module._REF_WIDTH
        side = int(3 * grid_module._REF_WIDTH * max(1.0, float(cache.sizes.max())))
        c = (side - 1) / 2
        big = torch.tensor([[f_ref, 0, c], [0, f_ref, c], [0, 0, 1]], dtype=torch.float64)
        t_ref = torch.tensor([[0.0, 0.0, cache.distances(f_ref, 64)[k]]], dtype=torch.float64)
        vc_ref = transform_points(R, t_ref, torch.tensor(mesh.vertices))
        vis = vertex_visibility(vc_ref, torch.tensor(mesh.faces), big, (side, side))[0].numpy()
        uv = (vc[0, :, :2] / vc[0, :, 2:] * f).numpy()
        px = np.rint(uv).astype(int) + [int(u), int(v)]
        total = 0.0
        for vi in np.flatnonzero(vis):
            x, y = px[vi]
            if 0 <= x < W and 0 <= y < H:
                total += float(margins[vi, y, x])
        assert float(scores[r, k, li]) == pytest.approx(total / max(1, vis.sum()), abs=1e-4)


def _one_object(mesh, vfeat, tmp_path, seed, azimuth):
    """A synthetic map of one object (elevation 0.3, distance 25, at pixel (28, 20)) and the
    small grid's cache, scorer, and margin and evidence scores (R, D, L)."""
    rng = np.random.default_rng(seed)
    cache = build_cache(mesh, SMALL_GRID, K, W, tmp_path)
    gt = pascal3d.to_cam_from_obj(Viewpoint(azimuth, 0.3, 0.0, 25.0, 28.0, 20.0, 375.0), K)
    fmap, clutter, _, _ = synthetic_feature_map(mesh, vfeat, gt, K, (H, W), rng, 0.06, 0.0)
    scorer = GridScorer(cache, (H, W), SMALL_GRID.location_pixels(H, W))
    margin = scorer(fmap, vfeat, clutter, objective="margin")
    evidence = scorer(fmap, vfeat, clutter, objective="evidence")
    return cache, fmap, clutter, scorer, margin, evidence


def test_evidence_objective_is_the_silhouette_area_times_the_margin(mesh, vfeat, tmp_path):
    """evidence = margin x area fraction, the area being the rendered silhouette's (checked
    against the rasterizer for a few grid poses, on-axis at the cache's camera)."""
    from posecore.diff import rasterize

    cache, _, _, scorer, margin, evidence = _one_object(mesh, vfeat, tmp_path, 1, 0.7)
    area = scorer.area_fraction.reshape(margin.shape[0], margin.shape[1], 1)
    torch.testing.assert_close(evidence, margin * area)
    f = cache.fx_over_w * W
    big = torch.tensor([[f, 0, 2 * W], [0, f, 2 * W], [0, 0, 1]], dtype=torch.float64)
    dists = cache.distances(f, W)
    for r, k in [(0, 0), (5, 2), (11, 4), (3, 1)]:
        R = torch.tensor(pascal3d.rotation_from_angles(*cache.angles[r]))[None]
        t = torch.tensor([[0.0, 0.0, dists[k]]], dtype=torch.float64)
        vc = transform_points(R, t, torch.tensor(mesh.vertices))
        frag = rasterize(vc, torch.tensor(mesh.faces), big, (4 * W, 4 * W))
        pixels = int(frag.mask.sum())
        assert float(area[r, k, 0]) * H * W == pytest.approx(pixels, rel=0.08, abs=6)


def test_threshold_applies_to_the_margin_of_the_best_evidence_hypothesis(mesh, vfeat, tmp_path):
    from infer.coarse import propose

    cache, fmap, clutter, scorer, margin, evidence = _one_object(mesh, vfeat, tmp_path, 4, 0.7)
    evidence, margin = evidence.reshape(-1, 81), margin.reshape(-1, 81)
    top = int(evidence.max(0).values.argmax())
    m_star = float(margin[int(evidence[:, top].argmax()), top])
    for threshold, expected in ((m_star - 1e-4, True), (m_star + 1e-4, False)):
        cfg = CoarseConfig(grid=SMALL_GRID, threshold=threshold, min_peaks=0)
        props = propose(fmap, vfeat, clutter, cache, K, cfg, scorer=scorer)
        assert (top in {p.peak for p in props}) == expected, (threshold, m_star)


def test_rotations_by_margin_ranks_rotations_by_margin_at_their_evidence_distance(
    mesh, vfeat, tmp_path
):
    from infer.coarse import propose

    cache, fmap, clutter, scorer, margin, evidence = _one_object(mesh, vfeat, tmp_path, 5, 2.0)
    cfg = CoarseConfig(grid=SMALL_GRID, rotations_by="margin", per_peak=16, max_peaks=1,
                       min_rotation_gap_deg=0.0)  # fmt: skip
    props = propose(fmap, vfeat, clutter, cache, K, cfg, scorer=scorer)
    li = props[0].peak
    assert li == int(evidence.reshape(-1, 81).max(0).values.argmax())  # located by evidence
    ranked = margin[:, :, li].max(1).values.argsort(descending=True).tolist()
    assert [p.rotation_index for p in props] == ranked
    for p in props:
        assert p.distance_index == int(evidence[p.rotation_index, :, li].argmax())
    with pytest.raises(ValueError, match="rotations_by"):
        CoarseConfig(rotations_by="size")


def test_peaks_window_and_threshold():
    m = np.zeros((9, 9))
    m[2, 2], m[2, 3], m[7, 7] = 1.0, 0.9, 0.5
    assert peaks(m, 5, 0.1) == [2 * 9 + 2, 7 * 9 + 7]
    assert peaks(m, 3, 0.6) == [2 * 9 + 2]


def test_competition_gives_overlap_to_the_stronger():
    score = torch.zeros(2, 4, 4)
    mask = torch.zeros(2, 4, 4, dtype=torch.bool)
    mask[0, :, :3] = True
    mask[1, :, 1:] = True
    score[0][mask[0]] = 1.0
    score[1][mask[1]] = 0.5
    out = compete(score, mask)
    assert not (out[0] & out[1]).any()
    assert out[0].sum() == 12 and out[1].sum() == 4  # object 0 wins the shared columns 1-2


def _closed_loop(mesh, vfeat, vps, occlude, multi_object=True, coarse=None):
    rng = np.random.default_rng(7)
    gts = [pascal3d.to_cam_from_obj(vp, K) for vp in vps]
    fmap, clutter, _, _ = synthetic_feature_map(mesh, vfeat, gts, K, (H, W), rng, 0.06, occlude)
    model = CategoryModel("car", mesh, vfeat, clutter, GridConfig())
    config = EstimateConfig(coarse or CoarseConfig(), multi_object=multi_object)
    ests = estimate(fmap, K, [model], config)
    errs = []
    for g in gts:
        best = min(ests, key=lambda e: np.linalg.norm(e.cam_from_obj[:3, 3] - g[:3, 3]))
        rot = math.degrees(float(metrics.rotation_error(best.cam_from_obj[:3, :3], g[:3, :3])))
        dist = abs(np.linalg.norm(best.cam_from_obj[:3, 3]) / np.linalg.norm(g[:3, 3]) - 1)
        errs.append((rot, dist))
    return ests, errs


def test_closed_loop_one_object_with_occluder(mesh, vfeat):
    vp = Viewpoint(2.2, 0.25, 0.05, 26.0, 30.0, 21.0, 375.0)
    _, errs = _closed_loop(mesh, vfeat, [vp], occlude=0.25)
    ((rot, dist),) = errs
    assert rot < 5.0 and dist < 0.02, errs


def test_closed_loop_with_the_margin_objective(mesh, vfeat):
    vp = Viewpoint(2.2, 0.25, 0.05, 26.0, 30.0, 21.0, 375.0)
    coarse = CoarseConfig(objective="margin")
    _, errs = _closed_loop(mesh, vfeat, [vp], occlude=0.25, coarse=coarse)
    ((rot, dist),) = errs
    assert rot < 5.0 and dist < 0.02, errs


def test_closed_loop_with_reranked_proposals(mesh, vfeat):
    vp = Viewpoint(2.2, 0.25, 0.05, 26.0, 30.0, 21.0, 375.0)
    for by in ("loss", "evidence"):
        coarse = CoarseConfig(rerank_candidates=24, rerank_by=by)
        _, errs = _closed_loop(mesh, vfeat, [vp], occlude=0.25, coarse=coarse)
        ((rot, dist),) = errs
        assert rot < 5.0 and dist < 0.02, (by, errs)


def test_rerank_orders_each_peak_by_the_rendered_loss(mesh, vfeat):
    """Candidates at two locations (as from two boxes): rerank keeps, per location and in
    location order, per_peak rotations >= the gap apart, the first being the candidate of
    lowest render-and-compare loss (computed here directly), and none of the others better
    than a candidate it skipped unless too close in rotation to one kept."""
    from infer.coarse import propose_at
    from infer.estimate import rerank
    from infer.refine import ImageScores, render_and_compare_loss

    rng = np.random.default_rng(5)
    gt = pascal3d.to_cam_from_obj(Viewpoint(1.0, 0.2, 0.0, 26.0, 25.0, 20.0, 375.0), K)
    fmap, clutter, _, _ = synthetic_feature_map(mesh, vfeat, [gt], K, (H, W), rng, 0.06, 0.0)
    model = CategoryModel("car", mesh, vfeat, clutter, SMALL_GRID)
    cache, _ = model.scorer(K, (H, W))
    cfg = CoarseConfig(grid=SMALL_GRID, per_peak=3, rerank_candidates=12, min_rotation_gap_deg=40)
    cands = propose_at(fmap, vfeat, clutter, cache, K, np.array([[25.0, 20.0], [10.0, 8.0]]), cfg)
    assert len(cands) == 24 and [c.peak for c in cands] == [0] * 12 + [1] * 12
    scores = ImageScores.compute(fmap, vfeat, clutter)
    Kt = torch.as_tensor(K, dtype=fmap.dtype)
    kept = rerank(cands, scores, model, Kt, cfg)
    assert [p.peak for p in kept] == [0, 0, 0, 1, 1, 1]

    def loss(p):
        T = torch.as_tensor(p.cam_from_obj, dtype=fmap.dtype)[None]
        vc = transform_points(T[:, :3, :3], T[:, :3, 3], torch.as_tensor(mesh.vertices).float())
        return float(render_and_compare_loss(scores, vc, torch.as_tensor(mesh.faces), Kt)[0])

    for peak in (0, 1):
        group = [c for c in cands if c.peak == peak]
        mine = [p for p in kept if p.peak == peak]
        assert loss(mine[0]) == pytest.approx(min(loss(c) for c in group), abs=1e-6)
        losses = [loss(p) for p in mine]
        assert losses == sorted(losses)
        for i, a in enumerate(mine):
            for b in mine[i + 1 :]:
                assert _angle(a, b) >= 40.0
        # a candidate better than the last kept one was skipped only for being too close
        kept_ids = {(p.rotation_index, p.distance_index) for p in mine}
        for c in group:
            if (c.rotation_index, c.distance_index) not in kept_ids and loss(c) < losses[-1]:
                assert min(_angle(c, m) for m in mine if loss(m) <= loss(c)) < 40.0


def _angle(a, b) -> float:
    Ra, Rb = a.cam_from_obj[:3, :3], b.cam_from_obj[:3, :3]
    return math.degrees(float(metrics.rotation_error(Ra, Rb)))


def test_box_initialisation_gives_per_peak_distinct_rotations(mesh, vfeat):
    from infer.coarse import propose_at

    rng = np.random.default_rng(2)
    gt = pascal3d.to_cam_from_obj(Viewpoint(1.0, 0.2, 0.0, 26.0, 25.0, 20.0, 375.0), K)
    fmap, clutter, _, _ = synthetic_feature_map(mesh, vfeat, [gt], K, (H, W), rng, 0.06, 0.0)
    model = CategoryModel("car", mesh, vfeat, clutter, SMALL_GRID)
    cache, _ = model.scorer(K, (H, W))
    cfg = CoarseConfig(grid=SMALL_GRID, per_peak=2, min_rotation_gap_deg=45)
    props = propose_at(fmap, vfeat, clutter, cache, K, np.array([[25.0, 20.0]]), cfg)
    assert len(props) == 2 and props[0].score >= props[1].score
    assert _angle(props[0], props[1]) >= 45.0
    assert props[0].location == (25.0, 20.0)


def test_closed_loop_two_overlapping_objects(mesh, vfeat):
    vps = [Viewpoint(0.9, 0.2, 0.0, 24.0, 20.0, 20.0, 375.0),
           Viewpoint(4.0, 0.35, 0.1, 34.0, 35.0, 19.0, 375.0)]  # fmt: skip
    ests, errs = _closed_loop(mesh, vfeat, vps, occlude=0.0)
    assert len(ests) >= 2
    for rot, dist in errs:
        assert rot < 5.0 and dist < 0.02, errs


def test_evidence_confidence_ranks_the_true_pose_above_an_oversized_one(mesh, vfeat):
    """On a map showing one object, a hypothesis 40% closer (so larger) covers more pixels; the
    evidence (object - clutter over the silhouette) counts its unsupported pixels against it,
    and equals a direct sum over the rendered pixels."""
    from infer.estimate import _confidence, _Hypothesis
    from infer.refine import ImageScores

    rng = np.random.default_rng(3)
    vp = Viewpoint(2.2, 0.25, 0.05, 26.0, 28.0, 20.0, 375.0)
    gt = pascal3d.to_cam_from_obj(vp, K)
    fmap, clutter, _, _ = synthetic_feature_map(mesh, vfeat, [gt], K, (H, W), rng, 0.06, 0.0)
    model = CategoryModel("car", mesh, vfeat, clutter, SMALL_GRID)
    scores = ImageScores.compute(fmap, vfeat, clutter)
    big = gt.copy()
    big[:3, 3] *= 0.6
    conf = {}
    for name, pose in (("true", gt), ("big", big)):
        h = _Hypothesis(model, scores, torch.tensor(pose, dtype=fmap.dtype), 0.0, 0.0)
        h.update_masks(torch.as_tensor(K, dtype=fmap.dtype))
        area = int((~torch.isnan(h.score_map)).sum())
        conf[name] = {r: _confidence(h, h.mask, r) for r in ("paper", "evidence")} | {"area": area}
    assert conf["big"]["area"] > 2 * conf["true"]["area"]
    assert conf["true"]["evidence"] > 0 > conf["big"]["evidence"], conf
    assert conf["true"]["paper"] > 0
    # direct: render the true pose's features, dot with the map, minus clutter, over the mask
    from posecore.diff import rasterize, render_features

    T = torch.tensor(gt, dtype=torch.float32)[None]
    vc = transform_points(T[:, :3, :3], T[:, :3, 3], torch.tensor(mesh.vertices).float())
    frag = rasterize(vc, torch.tensor(mesh.faces), torch.tensor(K).float(), (H, W))
    feat = render_features(frag, vfeat.float())[0]  # (C, H, W)
    direct = ((feat * fmap).sum(0) - torch.einsum("c,chw->hw", clutter, fmap))[frag.mask[0]]
    assert abs(float(direct.sum()) - conf["true"]["evidence"]) < 1e-3 * abs(float(direct.sum()))


def test_duplicates_kept_by_confidence_or_by_the_shared_pixels():
    """Two duplicates (mask IoU 0.67): A covers rows 0-5 with object score 1.0, B rows 0-8 with
    0.8, clutter 0.2. B's evidence is larger (90 x 0.6 = 54 > 60 x 0.8 = 48) only for its size;
    over the pixels both cover A scores higher (60 x 0.2 = 12 more), so the shared-pixel rule
    keeps A. A third hypothesis elsewhere is kept by both rules."""
    from infer.estimate import _Hypothesis, _merge_duplicates
    from infer.refine import ImageScores

    n = 12
    scores = ImageScores(torch.zeros(1, n * n), torch.full((n * n,), 0.2), (n, n))

    def hyp(rows, cols, value):
        s = torch.full((n, n), float("nan"))
        s[rows, cols] = value
        return _Hypothesis(None, scores, torch.eye(4), 0.0, 0.0, s, ~torch.isnan(s) & (s > 0.2))

    a = hyp(slice(0, 6), slice(0, 10), 1.0)
    b = hyp(slice(0, 9), slice(0, 10), 0.8)
    c = hyp(slice(10, 12), slice(0, 12), 0.9)
    by_conf = _merge_duplicates([a, b, c], 0.5, "evidence")
    assert [h is b for h in by_conf] == [True, False]
    by_shared = _merge_duplicates([a, b, c], 0.5, "evidence", shared_pixels=True)
    assert {id(h) for h in by_shared} == {id(a), id(c)}
