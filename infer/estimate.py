"""Coarse-to-fine estimation of every object of the model's categories in one feature map,
with multi-object reasoning (docs/method.md sections 5 and 6).

    proposals (coarse grid, or one per 2D box)
    -> round 1: all proposals refined together as one batch
    -> duplicates merged (their object masks overlap)
    -> flip check: each new object against its front/back flip (a half turn about its
       vertical axis, refined from its refined location and distance), and against any
       other turns of `estimate.check_turns`; the best is kept
    -> pixel competition: each object's mask = pixels where its score beats clutter and 0;
       an overlap goes to the object with the higher sum over the overlap + 0.5 x the sum over
       the rest of its mask
    -> round 2 under the assigned masks
    -> confidence = sum over the object's silhouette of (object - clutter) score (or, as in
       the reference, the sum of the object score over its winning pixels).

Everything happens at the feature-map resolution with the feature map's own K; poses are the
same 3D poses the full image shows. Everything happens on the feature map's device (CPU or
GPU, the same code): scores, rendering, masks and the pixel competition; only the estimates
returned (and a trace's poses) are brought to the host.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from infer.coarse import GridScorer, Proposal, propose
from infer.config import ConfidenceRule, GridConfig, InferConfig, RefineConfig
from infer.grid import PoseCache, build_cache, fov_bucket
from infer.refine import ClutterBank, ImageScores, object_scores, refine
from posecore.conventions import HALF_TURN_Z
from posecore.cuboid import CuboidMesh
from posecore.diff import transform_points


@dataclass
class CategoryModel:
    """What the estimator needs of one category: its cuboid, vertex features (V, C) and the
    clutter mean (C,) (and for the fine stage, optionally the clutter bank); coarse caches and
    scorers are made on demand per grid, camera shape and map size, kept in memory and (when
    cache_dir is set) on disk. The vertex features' device
    is the model's: caches are built and scorers kept there."""

    name: str
    mesh: CuboidMesh
    vertex_features: torch.Tensor
    clutter: torch.Tensor
    cache_dir: Path | None = None
    #: the fine stage's background model when RefineConfig.clutter is 'bank' (else None)
    clutter_bank: ClutterBank | None = None
    _caches: dict = field(default_factory=dict, repr=False)
    _scorers: dict = field(default_factory=dict, repr=False)

    def cache(self, K: np.ndarray, width: int, grid: GridConfig) -> PoseCache:
        """The vertex cache of `grid` for feature maps of this K (3, 3) and width."""
        key = (grid, fov_bucket(K[0, 0] / width), fov_bucket(K[1, 1] / width))
        if key not in self._caches:
            self._caches[key] = build_cache(self.mesh, grid, K, width, self.cache_dir, self.device)
        return self._caches[key]

    @property
    def device(self) -> torch.device:
        """The model's device (its vertex features')."""
        return self.vertex_features.device

    def scorer(
        self, K: np.ndarray, size: tuple[int, int], grid: GridConfig
    ) -> tuple[PoseCache, GridScorer]:
        """The (cache, grid scorer) of `grid` for feature maps of this K (3, 3) and size (H, W)."""
        H, W = size
        cache = self.cache(K, W, grid)
        key = (grid, fov_bucket(K[0, 0] / W), fov_bucket(K[1, 1] / W), H, W)
        if key not in self._scorers:
            self._scorers[key] = GridScorer(cache, size, grid.location_pixels(H, W), self.device)
        return cache, self._scorers[key]


@dataclass
class Estimate:
    """One detected object: category, pose cam_from_obj (4, 4), confidence, mask (H, W)."""

    category: str
    cam_from_obj: np.ndarray
    score: float
    mask: np.ndarray
    coarse_score: float = 0.0
    extra: dict = field(default_factory=dict)


def _masks_and_scores(
    scores: ImageScores, model: CategoryModel, poses: torch.Tensor, K: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Per hypothesis (B, H, W): the object score (NaN where not rendered) and its mask
    (score > clutter and score > 0)."""
    H, W = scores.size
    B, dev = poses.shape[0], poses.device
    verts = torch.as_tensor(model.mesh.vertices, dtype=poses.dtype, device=dev)
    faces = torch.as_tensor(model.mesh.faces, device=dev)
    with torch.no_grad():
        vc = transform_points(poses[:, :3, :3], poses[:, :3, 3], verts)
        obj, idx = object_scores(scores, vc, faces, K.to(dev, poses.dtype))
    score = torch.full((B * H * W,), float("nan"), dtype=obj.dtype, device=dev)
    score[idx] = obj
    score = score.reshape(B, H, W)
    clutter = scores.clutter_score.reshape(1, H, W).to(score.dtype)
    mask = (score > clutter) & (score > 0)
    return score, mask


@dataclass
class _Hypothesis:
    """An object hypothesis during estimation (pose (4, 4) tensor, feature-map K)."""

    model: CategoryModel
    scores: ImageScores
    pose: torch.Tensor
    coarse_score: float
    loss: float
    score_map: torch.Tensor | None = None  # (H, W), NaN where not rendered
    mask: torch.Tensor | None = None  # (H, W) bool
    hid: int = 0  # identifies it in a trace
    round: int = 0  # the proposal round that made it

    def update_masks(self, K: torch.Tensor) -> None:
        s, m = _masks_and_scores(self.scores, self.model, self.pose[None], K)
        self.score_map, self.mask = s[0], m[0]


class Trace:
    """What happened to every hypothesis of one image (`c2f infer --trace`), as events in
    order: dicts with "event" (proposed, refined, dropped, round2, final), "id", and per event
    the pose (cam_from_obj 4 x 4, the image's 3D frame), coarse score, loss, evidence (the
    confidence rule's sum), and for "dropped" the reason (duplicate, no_mask, confidence)
    with "by" (the id of the duplicate kept). infer.trace reads them against the ground truth.
    """

    def __init__(self) -> None:
        self.events: list[dict] = []

    def note(self, event: str, h: _Hypothesis, **extra) -> None:
        pose = h.pose.detach().cpu().double().numpy()
        category = h.model.name if h.model is not None else None
        self.events.append({"event": event, "id": h.hid, "round": h.round, "category": category,
                            "pose": np.round(pose, 6).tolist(), **extra})  # fmt: skip

    def note_all(self, event: str, hyps: list[_Hypothesis], rule: ConfidenceRule) -> None:
        for h in hyps:
            self.note(
                event, h, loss=round(h.loss, 6), evidence=round(_confidence(h, h.mask, rule), 4)
            )


class NullTrace:
    """A Trace that records nothing (the estimator's default): the same methods, no work."""

    def note(self, event: str, h: _Hypothesis, **extra) -> None:
        pass

    def note_all(self, event: str, hyps: list[_Hypothesis], rule: ConfidenceRule) -> None:
        pass


#: the do-nothing trace `estimate` and `Predictor.predict` default to
NULL_TRACE = NullTrace()


def _refine_batch(
    hyps: list[_Hypothesis],
    K: torch.Tensor,
    config: RefineConfig,
    steps: int,
    milestones: tuple[int, ...],
    pixel_masks: torch.Tensor | None = None,
) -> None:
    """Refine hypotheses in place, one batch per category, for `steps` steps with the
    learning rate cut at `milestones` (the config's other settings)."""
    for model in {id(h.model): h.model for h in hyps}.values():
        ids = [i for i, h in enumerate(hyps) if h.model is model]
        poses = torch.stack([hyps[i].pose for i in ids])
        verts = torch.as_tensor(model.mesh.vertices, dtype=poses.dtype, device=poses.device)
        faces = torch.as_tensor(model.mesh.faces, device=poses.device)
        pm = None if pixel_masks is None else pixel_masks[ids]
        res = refine(hyps[ids[0]].scores, verts, faces, K, poses, config, pixel_mask=pm,
                     steps=steps, milestones=milestones)  # fmt: skip
        # the masks of the whole batch in one rendering
        score_maps, masks = _masks_and_scores(hyps[ids[0]].scores, model, res.cam_from_obj, K)
        for j, (i, loss) in enumerate(zip(ids, res.loss.tolist(), strict=True)):
            hyps[i].pose, hyps[i].loss = res.cam_from_obj[j], loss
            hyps[i].score_map, hyps[i].mask = score_maps[j], masks[j]


def compete(score: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Pixel competition: (B, H, W) scores and masks -> (B, H, W) disjoint assigned masks.

    Each pixel claimed by several objects goes to the one with the highest
    sum(score over the overlap) + 0.5 * sum(score over the rest of its own mask), computed per
    pair of overlapping objects (the reference's rule), the winner of a pixel being the object
    that wins every pairwise comparison it is part of there (ties to the lower index).
    """
    B = score.shape[0]
    s = torch.nan_to_num(score, nan=0.0) * mask
    assigned = mask.clone()
    for i in range(B):
        for j in range(i + 1, B):
            overlap = mask[i] & mask[j]
            if not overlap.any():
                continue
            si = s[i][overlap].sum() + 0.5 * s[i][mask[i] & ~overlap].sum()
            sj = s[j][overlap].sum() + 0.5 * s[j][mask[j] & ~overlap].sum()
            loser = j if si >= sj else i
            assigned[loser] &= ~overlap
    return assigned


def _merge_duplicates(
    hyps: list[_Hypothesis],
    iou: float,
    rule: ConfidenceRule,
    trace: Trace | NullTrace = NULL_TRACE,
) -> list[_Hypothesis]:
    """Keep hypotheses (best first: the highest evidence, or with rule "paper" the lowest
    loss) whose masks overlap no kept one above iou, and drop those with empty masks."""
    kept: list[_Hypothesis] = []
    for h in sorted(hyps, key=lambda h: _rank(h, rule)):
        if not h.mask.any():
            trace.note("dropped", h, reason="no_mask")
            continue
        dup = None
        for k in kept:
            union = (h.mask | k.mask).sum().item()
            if union and (h.mask & k.mask).sum().item() / union > iou:
                dup = k
                break
        if dup is None:
            kept.append(h)
        else:
            trace.note("dropped", h, reason="duplicate", by=dup.hid)
    return kept


def turn_about_z(degrees: float) -> np.ndarray:
    """(3, 3) obj_from_obj rotation by `degrees` (right-handed) about the object's up (z)
    axis: cam_from_obj[:3, :3] @ turn_about_z(a) is the pose whose PASCAL3D+ azimuth is a
    degrees smaller; 180 gives HALF_TURN_Z exactly (the flip check's default stays bit for
    bit)."""
    if degrees % 360 == 180:
        return np.array(HALF_TURN_Z)
    a = math.radians(degrees)
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _check_turns(
    found: list[_Hypothesis],
    check: list[_Hypothesis],
    first_id: int,
    K: torch.Tensor,
    config: RefineConfig,
    steps: int,
    turns: tuple[float, ...],
    rule: ConfidenceRule,
    trace: Trace | NullTrace = NULL_TRACE,
) -> list[_Hypothesis]:
    """found with each hypothesis h of `check` (a sublist) replaced by the best of h and its
    turns about its vertical axis (`turns`, degrees), each refined for `steps` steps at the
    initial learning rate from h's refined location and distance, by the duplicate rule's
    ranking; the turned hypotheses take ids first_id, first_id + 1, ... (h by h, turn by turn).

    Why: a car's cuboid is nearly symmetric front to back, so a hypothesis refined into the
    wrong facing is a local minimum that refinement does not leave; its flip (180) at the
    same location and distance starts where the right answer is, which the coarse grid's
    second proposal at the peak does not (its distance is the grid's, not the refined one).
    Under occlusion refinement also fails to turn a proposal one grid azimuth off (45
    degrees) into the right pose; a turn of that size starts inside the right pose's basin.
    """
    if not check or not turns:
        return found
    pose0 = check[0].pose
    rotations = [torch.tensor(turn_about_z(t), dtype=pose0.dtype, device=pose0.device)
                 for t in turns]  # fmt: skip
    turned = []
    for i, h in enumerate(check):
        for j, (t, rot) in enumerate(zip(turns, rotations, strict=True)):
            pose = h.pose.detach().clone()
            pose[:3, :3] = pose[:3, :3] @ rot
            f = _Hypothesis(h.model, h.scores, pose, h.coarse_score, float("inf"),
                            hid=first_id + i * len(turns) + j, round=h.round)  # fmt: skip
            trace.note("proposed", f, coarse_score=round(h.coarse_score, 6), flip_of=h.hid,
                       turn_deg=t)  # fmt: skip
            turned.append(f)
    _refine_batch(turned, K, config, steps, ())
    trace.note_all("refined", turned, rule)
    better = {}
    for i, h in enumerate(check):
        candidates = turned[i * len(turns) : (i + 1) * len(turns)]
        best = min([h, *candidates], key=lambda x: _rank(x, rule))  # the first of equals: h
        for x in [h, *candidates]:
            if x is not best:
                trace.note("dropped", x, reason="duplicate", by=best.hid)
        if best is not h:
            better[id(h)] = best
    return [better.get(id(h), h) for h in found]


def _rank(h: _Hypothesis, rule: ConfidenceRule) -> float:
    """The duplicate rule's order, best first: the highest evidence, or with rule "paper" the
    lowest loss."""
    return h.loss if rule == "paper" else -_confidence(h, h.mask, rule)


def _confidence(
    h: _Hypothesis,
    winning: torch.Tensor,
    rule: ConfidenceRule,
    claimed: torch.Tensor | None = None,
) -> float:
    """A hypothesis' confidence from its score map (H, W) and winning pixels (H, W) bool;
    claimed (H, W) bool: pixels other objects won, left out of the evidence (None: none)."""
    if rule == "paper":
        return float((torch.nan_to_num(h.score_map, nan=0.0) * winning).sum())
    score_map = h.score_map if claimed is None else h.score_map.masked_fill(claimed, math.nan)
    return float(_evidence(score_map[None], h.scores)[0])


def _claimed_by_others(masks: torch.Tensor) -> torch.Tensor:
    """(B, H, W) bool: for each object, the pixels one of the others holds in masks (B, H, W)."""
    count = masks.sum(0, dtype=torch.int32)
    return (count - masks.int()) > 0


def _evidence(score_maps: torch.Tensor, scores: ImageScores) -> torch.Tensor:
    """(B,) the sum over each silhouette of (object - clutter) score, from object score maps
    (B, H, W) that are NaN where the hypothesis is not rendered."""
    clutter = scores.clutter_score.reshape(1, *scores.size).to(score_maps.dtype)
    return torch.nansum((score_maps - clutter).flatten(1), dim=1)


def estimate(
    feature_map: torch.Tensor,
    K: np.ndarray,
    models: list[CategoryModel],
    config: InferConfig,
    init: dict[str, list[Proposal]] | None = None,
    trace: Trace | NullTrace = NULL_TRACE,
) -> list[Estimate]:
    """Every object of the models' categories in a feature map (C, H, W) with intrinsics K.

    config: its grid, coarse, refine and estimate sections (read, never changed).
    init: optional proposals per category name (box initialisation); otherwise the coarse
    stage proposes, in up to `estimate.proposal_rounds` rounds: after each, the pixels the
    found objects explain are neutralised and the grid is searched again, so that objects
    next to or behind stronger ones still get proposals (later rounds keep only peaks that
    clear the threshold: min_peaks 0). Returns estimates by confidence.
    trace: a Trace records every hypothesis' path; the default NullTrace records nothing.
    """
    grid, coarse, fine, est = config.grid, config.coarse, config.refine, config.estimate
    rule = est.confidence
    # the two refinement rounds: the refine section's schedule, then the second round's steps
    # at the initial learning rate (no milestones)
    first_round = (fine.steps, fine.milestones)
    second_round = (est.second_round_steps, ())
    C, H, W = feature_map.shape
    floor = est.min_confidence * H * W
    dev = feature_map.device
    Kt = torch.as_tensor(K, dtype=feature_map.dtype, device=dev)
    scores = {
        m.name: ImageScores.compute(feature_map, m.vertex_features, m.clutter, m.clutter_bank)
        for m in models
    }
    found: list[_Hypothesis] = []
    n_made = 0
    rounds = 1 if init is not None else est.proposal_rounds
    for round_index in range(rounds):
        explained = None
        if found:
            explained = torch.stack([h.mask for h in found]).any(0)
        new: list[_Hypothesis] = []
        for model in models:
            if init is not None:
                props = init.get(model.name, [])
            else:
                cache, scorer = model.scorer(K, (H, W), grid)
                props = propose(feature_map, model.vertex_features, model.clutter, cache, K,
                                coarse, grid, scorer=scorer, explained=explained,
                                min_peaks=0 if found else coarse.min_peaks)  # fmt: skip
            for p in props:
                pose = torch.tensor(p.cam_from_obj, dtype=feature_map.dtype, device=dev)
                h = _Hypothesis(model, scores[model.name], pose, p.score, float("inf"),
                                hid=n_made, round=round_index)  # fmt: skip
                n_made += 1
                new.append(h)
                trace.note("proposed", h, coarse_score=round(p.score, 6))
        if not new:
            break
        _refine_batch(new, Kt, fine, *first_round)
        trace.note_all("refined", new, rule)
        before = len(found)
        found = _merge_duplicates(found + new, est.duplicate_iou, rule, trace)
        grew = len(found) > before
        added = [h for h in found if h.round == round_index]
        if est.flip_steps and added:
            found = _check_turns(found, added, n_made, Kt, fine, est.flip_steps,
                                 est.check_turns, rule, trace)  # fmt: skip
            n_made += len(added) * len(est.check_turns)
            # a flip may now cover an object found earlier
            found = _merge_duplicates(found, est.duplicate_iou, rule, trace)
        if not grew:
            break  # nothing new: the evidence is explained
    # Unsupported hypotheses take no part in the pixel competition (they would take pixels
    # from the true objects and bend their second round).
    supported = []
    for h in found:
        if _confidence(h, h.mask, rule) >= floor:
            supported.append(h)
        else:
            trace.note("dropped", h, reason="confidence")
    found = supported
    if not found:
        return []
    if est.multi_object and len(found) > 1:
        assigned = compete(
            torch.stack([h.score_map for h in found]), torch.stack([h.mask for h in found])
        )
        _refine_batch(found, Kt, fine, *second_round, pixel_masks=assigned)
        trace.note_all("round2", found, rule)
        final_masks = compete(
            torch.stack([h.score_map for h in found]), torch.stack([h.mask for h in found])
        )
    else:
        final_masks = torch.stack([h.mask for h in found])
    # Explaining away: pixels another object won count for neither side of an object's
    # evidence, so that a duplicate or a hypothesis spanning a car and its neighbour keeps
    # only the support no other object explains better.
    claimed = _claimed_by_others(final_masks)
    out = []
    for h, m, taken in zip(found, final_masks, claimed, strict=True):
        conf = _confidence(h, m, rule)
        explained = _confidence(h, m, rule, taken) if rule != "paper" else conf
        stats = {"loss": h.loss, "silhouette_cells": int(torch.isfinite(h.score_map).sum()),
                 "mask_cells": int(m.sum()), "evidence_explained": explained}  # fmt: skip
        if explained < floor or not m.any():
            trace.note("dropped", h, reason="confidence" if explained < floor else "no_mask")
            continue
        trace.note("final", h, confidence=round(conf, 4))
        out.append(Estimate(h.model.name, h.pose.detach().cpu().double().numpy(), conf,
                            m.cpu().numpy(), h.coarse_score, stats))  # fmt: skip
    out.sort(key=lambda e: -e.score)
    return out
