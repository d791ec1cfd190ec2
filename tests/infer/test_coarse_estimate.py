"""Coarse stage against a direct projection, and closed loops of the whole estimator."""

import math

import numpy as np
import pytest
import torch

from infer import grid as grid_module
from infer.coarse import GridScorer, peaks
from infer.config import CoarseConfig, EstimateConfig, GridConfig, InferConfig, RefineConfig
from infer.estimate import CategoryModel, Trace, compete, estimate, turn_about_z
from infer.grid import build_cache
from posecore import metrics, pascal3d
from posecore.conventions import HALF_TURN_Z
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
    scores = scorer(fmap, vfeat, clutter, "margin")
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
    margin = scorer(fmap, vfeat, clutter, "margin")
    evidence = scorer(fmap, vfeat, clutter, "evidence")
    return cache, fmap, clutter, scorer, margin, evidence


def test_the_scorer_takes_the_objective_it_is_given(mesh, vfeat, tmp_path):
    """No default of its own: the objective must be passed, and only a known one."""
    cache, fmap, clutter, scorer, margin, _ = _one_object(mesh, vfeat, tmp_path, 1, 0.7)
    with pytest.raises(TypeError):
        scorer(fmap, vfeat, clutter)
    with pytest.raises(ValueError, match="objective.*'gain'"):
        scorer(fmap, vfeat, clutter, "gain")
    torch.testing.assert_close(scorer(fmap, vfeat, clutter, "margin"), margin)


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
        cfg = CoarseConfig(threshold=threshold, min_peaks=0)
        props = propose(fmap, vfeat, clutter, cache, K, cfg, SMALL_GRID, scorer=scorer)
        assert (top in {p.peak for p in props}) == expected, (threshold, m_star)
    # above the threshold, min_peaks keeps the best peak anyway; the call's min_peaks wins
    cfg = CoarseConfig(threshold=m_star + 1e-4, min_peaks=1)
    props = propose(fmap, vfeat, clutter, cache, K, cfg, SMALL_GRID, scorer=scorer)
    assert props and props[0].peak == top
    assert propose(fmap, vfeat, clutter, cache, K, cfg, SMALL_GRID, scorer=scorer,
                   min_peaks=0) == []  # fmt: skip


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
    model = CategoryModel("car", mesh, vfeat, clutter)
    config = InferConfig(
        coarse=coarse or CoarseConfig(), estimate=EstimateConfig(multi_object=multi_object)
    )
    ests = estimate(fmap, K, [model], config)
    errs = []
    for g in gts:
        best = min(ests, key=lambda e: np.linalg.norm(e.cam_from_obj[:3, 3] - g[:3, 3]))
        rot = math.degrees(float(metrics.rotation_error(best.cam_from_obj[:3, :3], g[:3, :3])))
        dist = abs(np.linalg.norm(best.cam_from_obj[:3, 3]) / np.linalg.norm(g[:3, 3]) - 1)
        errs.append((rot, dist))
    return ests, errs


@pytest.mark.slow
def test_closed_loop_one_object_with_occluder(mesh, vfeat):
    vp = Viewpoint(2.2, 0.25, 0.05, 26.0, 30.0, 21.0, 375.0)
    _, errs = _closed_loop(mesh, vfeat, [vp], occlude=0.25)
    ((rot, dist),) = errs
    assert rot < 5.0 and dist < 0.02, errs


@pytest.mark.slow
def test_closed_loop_with_the_margin_objective(mesh, vfeat):
    vp = Viewpoint(2.2, 0.25, 0.05, 26.0, 30.0, 21.0, 375.0)
    coarse = CoarseConfig(objective="margin")
    _, errs = _closed_loop(mesh, vfeat, [vp], occlude=0.25, coarse=coarse)
    ((rot, dist),) = errs
    assert rot < 5.0 and dist < 0.02, errs


def _angle(a, b) -> float:
    Ra, Rb = a.cam_from_obj[:3, :3], b.cam_from_obj[:3, :3]
    return math.degrees(float(metrics.rotation_error(Ra, Rb)))


def test_box_initialisation_gives_per_peak_distinct_rotations(mesh, vfeat):
    from infer.coarse import propose_at

    rng = np.random.default_rng(2)
    gt = pascal3d.to_cam_from_obj(Viewpoint(1.0, 0.2, 0.0, 26.0, 25.0, 20.0, 375.0), K)
    fmap, clutter, _, _ = synthetic_feature_map(mesh, vfeat, [gt], K, (H, W), rng, 0.06, 0.0)
    model = CategoryModel("car", mesh, vfeat, clutter)
    cache = model.cache(K, W, SMALL_GRID)
    cfg = CoarseConfig(per_peak=2, min_rotation_gap_deg=45)
    props = propose_at(fmap, vfeat, clutter, cache, K, np.array([[25.0, 20.0]]), cfg)
    assert len(props) == 2 and props[0].score >= props[1].score
    assert _angle(props[0], props[1]) >= 45.0
    assert props[0].location == (25.0, 20.0)


@pytest.mark.slow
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
    model = CategoryModel("car", mesh, vfeat, clutter)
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


def test_duplicates_kept_by_the_confidence_rule():
    """Two duplicates (mask IoU 0.67): A covers rows 0-5 with object score 1.0, B rows 0-8 with
    0.8, clutter 0.2. B's evidence is larger (90 x 0.6 = 54 > 60 x 0.8 = 48), so the evidence
    rule keeps B; the paper's rule keeps the lower loss (A's here). A third hypothesis
    elsewhere is kept by both; the trace names the duplicate dropped and the one kept."""
    from infer.estimate import _Hypothesis, _merge_duplicates
    from infer.refine import ImageScores

    n = 12
    scores = ImageScores(torch.zeros(1, n * n), torch.full((n * n,), 0.2), (n, n))

    def hyp(rows, cols, value, loss, hid):
        s = torch.full((n, n), float("nan"))
        s[rows, cols] = value
        mask = ~torch.isnan(s) & (s > 0.2)
        return _Hypothesis(None, scores, torch.eye(4), 0.0, loss, s, mask, hid=hid)

    a = hyp(slice(0, 6), slice(0, 10), 1.0, 0.1, 0)
    b = hyp(slice(0, 9), slice(0, 10), 0.8, 0.2, 1)
    c = hyp(slice(10, 12), slice(0, 12), 0.9, 0.3, 2)

    def kept(*args):
        return [h.hid for h in _merge_duplicates([a, b, c], *args)]

    trace = Trace()
    assert kept(0.5, "evidence", trace) == [1, 2]
    assert [(e["event"], e["id"], e["reason"], e["by"]) for e in trace.events] == [
        ("dropped", 0, "duplicate", 1)
    ]
    assert kept(0.5, "paper") == [0, 2]
    assert kept(0.7, "evidence") == [1, 0, 2]  # IoU 0.67: not duplicates


def test_explained_evidence_leaves_out_the_pixels_other_objects_won():
    """Known values: A spans rows 0-5 of a 12 x 12 map (object score 1.0, clutter 0.2:
    evidence 60 x 0.8 = 48), B rows 3-8 (0.6: 60 x 0.4 = 24). With rows 3-5 won by A, B's
    explained evidence is its rows 6-8 alone, 30 x 0.4 = 12, and A's is unchanged (B won none
    of its pixels); an object with no pixel of its own left has no evidence at all."""
    from infer.estimate import _claimed_by_others, _confidence, _Hypothesis
    from infer.refine import ImageScores

    n = 12
    scores = ImageScores(torch.zeros(1, n * n), torch.full((n * n,), 0.2), (n, n))

    def hyp(rows, value):
        s = torch.full((n, n), float("nan"))
        s[rows, :10] = value
        return _Hypothesis(None, scores, torch.eye(4), 0.0, 0.0, s, ~torch.isnan(s))

    a, b = hyp(slice(0, 6), 1.0), hyp(slice(3, 9), 0.6)
    won = compete(torch.stack([a.score_map, b.score_map]), torch.stack([a.mask, b.mask]))
    assert won[0].sum() == 60 and won[1].sum() == 30
    taken = _claimed_by_others(won)
    assert taken[0].sum() == 30 and taken[1].sum() == 60
    assert _confidence(a, won[0], "evidence", taken[0]) == pytest.approx(48.0)
    assert _confidence(b, won[1], "evidence") == pytest.approx(24.0)  # its own silhouette
    assert _confidence(b, won[1], "evidence", taken[1]) == pytest.approx(12.0)
    everything = torch.ones(n, n, dtype=torch.bool)
    assert _confidence(b, won[1], "evidence", everything) == 0.0


def test_a_duplicate_that_loses_the_competition_is_dropped_for_want_of_its_own_support(mesh, vfeat):
    """One object on the map, its true pose proposed twice (the second 0.2 units aside, with
    evidence of its own > 0): the pixel competition gives the true pose the shared pixels,
    and what the twin keeps has no net support, so min_confidence 0 drops it for its
    confidence (the explained evidence), where the reference's -inf keeps it into the end."""
    from infer.coarse import Proposal

    rng = np.random.default_rng(3)
    gt = pascal3d.to_cam_from_obj(Viewpoint(2.2, 0.25, 0.05, 26.0, 28.0, 20.0, 375.0), K)
    fmap, clutter, _, _ = synthetic_feature_map(mesh, vfeat, [gt], K, (H, W), rng, 0.06, 0.0)
    model = CategoryModel("car", mesh, vfeat, clutter)
    twin = gt.copy()
    twin[0, 3] += 0.2
    init = {"car": [Proposal(gt, 1.0, 0, 0, (0.0, 0.0)), Proposal(twin, 0.9, 0, 0, (0.0, 0.0))]}
    fine = RefineConfig(steps=2, milestones=(1,))
    events = {}
    for floor in (0.0, -math.inf):
        est = EstimateConfig(min_confidence=floor, duplicate_iou=1.0, second_round_steps=1)
        trace = Trace()
        found = estimate(fmap, K, [model], InferConfig(refine=fine, estimate=est), init, trace)
        assert len(found) == 1
        assert float(metrics.rotation_error(found[0].cam_from_obj[:3, :3], gt[:3, :3])) < 0.05
        assert found[0].extra["evidence_explained"] == pytest.approx(found[0].score)
        events[floor] = {(e["event"], e["id"]): e for e in trace.events}
    assert events[0.0][("refined", 1)]["evidence"] > 0  # supported on its own
    assert events[0.0][("dropped", 1)]["reason"] == "confidence"  # not once explained away
    assert ("round2", 1) in events[-math.inf]  # kept through the competition


def test_a_trace_only_records(mesh, vfeat):
    """The same estimates with a Trace as with the default (recording nothing), the final
    events being those estimates; the config is read, never changed (the second round's
    schedule is computed, not written into it)."""
    rng = np.random.default_rng(7)
    vps = [Viewpoint(0.9, 0.2, 0.0, 24.0, 20.0, 20.0, 375.0),
           Viewpoint(4.0, 0.35, 0.1, 34.0, 35.0, 19.0, 375.0)]  # fmt: skip
    gts = [pascal3d.to_cam_from_obj(vp, K) for vp in vps]
    fmap, clutter, _, _ = synthetic_feature_map(mesh, vfeat, gts, K, (H, W), rng, 0.06, 0.0)
    model = CategoryModel("car", mesh, vfeat, clutter)
    config = InferConfig(grid=SMALL_GRID, refine=RefineConfig(steps=60, milestones=(30,)),
                         estimate=EstimateConfig(second_round_steps=10))  # fmt: skip
    snapshot = repr(config)
    plain = estimate(fmap, K, [model], config)
    trace = Trace()
    traced = estimate(fmap, K, [model], config, trace=trace)
    assert repr(config) == snapshot
    assert len(plain) == len(traced) >= 2
    finals = [e for e in trace.events if e["event"] == "final"]
    assert len(finals) == len(traced)
    for a, b, f in zip(plain, traced, sorted(finals, key=lambda e: -e["confidence"]), strict=True):
        np.testing.assert_array_equal(a.cam_from_obj, b.cam_from_obj)
        assert a.score == b.score and f["confidence"] == round(b.score, 4)
        np.testing.assert_allclose(np.asarray(f["pose"]), b.cam_from_obj, atol=1e-6)
    assert {e["event"] for e in trace.events} >= {"proposed", "refined", "round2", "final"}


def _flip_run(mesh, vfeat, start: np.ndarray, flip_steps: int, turns=(180.0,)):
    """One object on the map at gt; the estimator started at `start` (a box proposal) with
    the flip check on (flip_steps > 0) or off, checking the turns `turns` (degrees), every
    hypothesis kept whatever its support (min_confidence -inf, so that a wrong one is seen);
    returns (gt, estimates, events)."""
    from infer.coarse import Proposal

    rng = np.random.default_rng(11)
    gt = pascal3d.to_cam_from_obj(Viewpoint(2.2, 0.25, 0.05, 26.0, 28.0, 20.0, 375.0), K)
    fmap, clutter, _, _ = synthetic_feature_map(mesh, vfeat, [gt], K, (H, W), rng, 0.06, 0.0)
    model = CategoryModel("car", mesh, vfeat, clutter)
    pose = start(gt) if callable(start) else start
    init = {"car": [Proposal(pose, 1.0, 0, 0, (0.0, 0.0))]}
    est = EstimateConfig(second_round_steps=1, flip_steps=flip_steps, check_turns=turns,
                         min_confidence=-math.inf)  # fmt: skip
    config = InferConfig(refine=RefineConfig(steps=40, milestones=(30,)), estimate=est)
    trace = Trace()
    found = estimate(fmap, K, [model], config, init, trace)
    return gt, found, trace.events


def _flipped(pose: np.ndarray) -> np.ndarray:
    """pose turned half about the object's vertical axis (azimuth + pi)."""
    out = pose.copy()
    out[:3, :3] = out[:3, :3] @ HALF_TURN_Z
    return out


def test_the_flip_check_turns_a_hypothesis_refined_into_the_wrong_facing(mesh, vfeat):
    """Closed loop: started facing backwards at the true location and distance, refinement
    alone stays backwards (a local minimum of the near-symmetric cuboid: error > 150 deg);
    with the flip check the flip, refined from there, wins and the answer is right. The
    trace shows the flip proposed (flip_of the original) and the original dropped by it."""
    gt, plain, _ = _flip_run(mesh, vfeat, _flipped, flip_steps=0)
    assert len(plain) == 1
    assert math.degrees(metrics.rotation_error(plain[0].cam_from_obj[:3, :3], gt[:3, :3])) > 150
    gt, checked, events = _flip_run(mesh, vfeat, _flipped, flip_steps=20)
    assert len(checked) == 1
    assert math.degrees(metrics.rotation_error(checked[0].cam_from_obj[:3, :3], gt[:3, :3])) < 5
    assert checked[0].score > plain[0].score
    flip = next(e for e in events if e["event"] == "proposed" and "flip_of" in e)
    assert flip["flip_of"] == 0 and flip["id"] == 1
    dropped = [(e["id"], e["reason"], e["by"]) for e in events if e["event"] == "dropped"]
    assert dropped == [(0, "duplicate", 1)]


def test_the_flip_check_keeps_a_hypothesis_that_faces_the_right_way(mesh, vfeat):
    """Started at the true pose, the flip ranks lower and is dropped by the original."""
    gt, found, events = _flip_run(mesh, vfeat, lambda gt: gt, flip_steps=20)
    assert len(found) == 1
    assert math.degrees(metrics.rotation_error(found[0].cam_from_obj[:3, :3], gt[:3, :3])) < 5
    dropped = [(e["id"], e["reason"], e["by"]) for e in events if e["event"] == "dropped"]
    assert dropped == [(1, "duplicate", 0)]
    assert [e["id"] for e in events if e["event"] == "final"] == [0]


def test_turn_about_z_raises_the_azimuth_and_gives_the_half_turn_exactly():
    """Known values: 180 is HALF_TURN_Z bit for bit (the flip check's default unchanged);
    turning the object by a about its z (right-handed) lowers the PASCAL3D+ azimuth of the
    pose by a (the camera's azimuth is measured about the same axis)."""
    np.testing.assert_array_equal(turn_about_z(180.0), HALF_TURN_Z)
    np.testing.assert_array_equal(turn_about_z(-180.0), HALF_TURN_Z)
    np.testing.assert_allclose(turn_about_z(90.0), [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-15)
    vp = Viewpoint(0.7, 0.25, 0.05, 26.0, 28.0, 20.0, 375.0)
    pose = pascal3d.to_cam_from_obj(vp, K)
    turned = pose.copy()
    turned[:3, :3] = pose[:3, :3] @ turn_about_z(45.0)
    back = pascal3d.from_cam_from_obj(turned, K)
    assert back.azimuth == pytest.approx(0.7 - math.pi / 4 + 2 * math.pi, abs=1e-9)
    assert back.elevation == pytest.approx(0.25, abs=1e-9)
    assert back.theta == pytest.approx(0.05, abs=1e-9)


def test_the_turn_check_restarts_a_hypothesis_stuck_a_quarter_turn_off(mesh, vfeat):
    """Closed loop: started 90 degrees off in azimuth at the true location and distance,
    refinement and the flip check leave it more than 15 degrees off; with the turns
    [180, -45, 45] the -45 turn of the refined hypothesis wins and the answer is right. The
    trace names the winning turn (turn_deg) and every loser is dropped by it."""
    start = lambda gt: gt @ np.block([[turn_about_z(90.0), np.zeros((3, 1))],  # noqa: E731
                                      [np.zeros((1, 3)), np.ones((1, 1))]])  # fmt: skip
    gt, flip_only, _ = _flip_run(mesh, vfeat, start, flip_steps=20)
    assert len(flip_only) == 1
    assert math.degrees(metrics.rotation_error(flip_only[0].cam_from_obj[:3, :3], gt[:3, :3])) > 15
    gt, turned, events = _flip_run(mesh, vfeat, start, flip_steps=20, turns=(180.0, -45.0, 45.0))
    assert len(turned) == 1
    assert math.degrees(metrics.rotation_error(turned[0].cam_from_obj[:3, :3], gt[:3, :3])) < 5
    assert turned[0].score > flip_only[0].score
    proposed = {e["id"]: e for e in events if e["event"] == "proposed" and "flip_of" in e}
    assert {i: (e["flip_of"], e["turn_deg"]) for i, e in proposed.items()} == {
        1: (0, 180.0), 2: (0, -45.0), 3: (0, 45.0)}  # fmt: skip
    winner = [e["id"] for e in events if e["event"] == "final"]
    assert winner == [2]
    dropped = sorted((e["id"], e["by"]) for e in events if e["event"] == "dropped")
    assert dropped == [(0, 2), (1, 2), (3, 2)]
