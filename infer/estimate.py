"""Coarse-to-fine estimation of every object of the model's categories in one feature map,
with multi-object reasoning (METHOD.md sections 5 and 6).

    proposals (coarse grid, or one per 2D box)
    -> round 1: all proposals refined together as one batch
    -> duplicates merged (their object masks overlap)
    -> pixel competition: each object's mask = pixels where its score beats clutter and 0;
       an overlap goes to the object with the higher sum over the overlap + 0.5 x the sum over
       the rest of its mask
    -> round 2 under the assigned masks
    -> confidence = sum over the object's silhouette of (object - clutter) score (or, as in
       the reference, the sum of the object score over its winning pixels).

Everything happens at the feature-map resolution with the feature map's own K; poses are the
same 3D poses the full image shows.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import torch

from infer.coarse import CoarseConfig, GridScorer, Proposal, distinct_rotations, propose
from infer.grid import GridConfig, PoseCache, build_cache, fov_bucket
from infer.refine import (
    ImageScores,
    RefineConfig,
    object_scores,
    refine,
    render_and_compare_loss,
)
from posecore.cuboid import CuboidMesh
from posecore.diff import transform_points


@dataclass(frozen=True)
class EstimateConfig:
    coarse: CoarseConfig = CoarseConfig()
    refine: RefineConfig = RefineConfig()
    #: pixel competition and a second round (False: one round, the ablation)
    multi_object: bool = True
    #: steps of the second round (under the assigned masks)
    second_round_steps: int = 100
    #: object masks overlapping more than this (IoU) are one object: the better is kept
    duplicate_iou: float = 0.5
    #: objects whose confidence per feature-map pixel is below this are dropped, before the
    #: pixel competition and at the end (-inf: none)
    min_confidence: float = float("-inf")
    #: coarse searches with found objects explained away (1 = the reference's single search)
    proposal_rounds: int = 2
    #: "evidence": sum over the object's rendered silhouette of (object - clutter) score, so
    #: that silhouette pixels the features do not support count against it; "paper": sum of
    #: the object score over its winning pixels (the reference), which grows with the
    #: rendered area and let oversized hypotheses outrank the true objects (README, Results).
    #: Duplicates are resolved by the same rule (evidence, or the paper's lowest loss).
    confidence: str = "evidence"
    #: which of two duplicates is kept: "confidence" (the rule above), or "shared_pixels":
    #: the one whose object score is higher over the pixels both silhouettes cover
    duplicates_by: str = "confidence"

    def __post_init__(self) -> None:
        if self.confidence not in ("evidence", "paper"):
            raise ValueError(f"confidence: expected 'evidence' or 'paper', got {self.confidence!r}")
        if self.duplicates_by not in ("confidence", "shared_pixels"):
            raise ValueError(
                "duplicates_by: expected 'confidence' or 'shared_pixels', "
                f"got {self.duplicates_by!r}"
            )


@dataclass
class CategoryModel:
    """What the estimator needs of one category: its cuboid, vertex features (V, C) and the
    clutter mean (C,); coarse caches and scorers are made on demand per camera shape and map
    size, kept in memory and (when cache_dir is set) on disk."""

    name: str
    mesh: CuboidMesh
    vertex_features: torch.Tensor
    clutter: torch.Tensor
    grid: GridConfig = field(default_factory=GridConfig)
    cache_dir: Path | None = None
    _caches: dict = field(default_factory=dict, repr=False)
    _scorers: dict = field(default_factory=dict, repr=False)

    def scorer(self, K: np.ndarray, size: tuple[int, int]) -> tuple[PoseCache, GridScorer]:
        """The (cache, grid scorer) for feature maps of this K (3, 3) and size (H, W)."""
        H, W = size
        ckey = (fov_bucket(K[0, 0] / W), fov_bucket(K[1, 1] / W))
        if ckey not in self._caches:
            self._caches[ckey] = build_cache(self.mesh, self.grid, K, W, self.cache_dir)
        skey = (ckey, H, W)
        if skey not in self._scorers:
            cache = self._caches[ckey]
            self._scorers[skey] = GridScorer(cache, size, self.grid.location_pixels(H, W))
        return self._caches[ckey], self._scorers[skey]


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
    B = poses.shape[0]
    verts = torch.as_tensor(model.mesh.vertices, dtype=poses.dtype)
    faces = torch.as_tensor(model.mesh.faces)
    with torch.no_grad():
        vc = transform_points(poses[:, :3, :3], poses[:, :3, 3], verts)
        obj, idx = object_scores(scores, vc, faces, K.to(poses.dtype))
    score = torch.full((B * H * W,), float("nan"), dtype=obj.dtype)
    score[idx] = obj
    score = score.reshape(B, H, W)
    clutter = scores.clutter_score.reshape(1, H, W).to(score.dtype)
    mask = (score > clutter) & (score > 0)
    return score, mask


def rerank(
    props: list[Proposal],
    scores: ImageScores,
    model: CategoryModel,
    K: torch.Tensor,
    config: CoarseConfig,
) -> list[Proposal]:
    """The candidates of each peak (Proposal.peak) rendered at their grid pose and ordered by
    config.rerank_by (the render-and-compare loss, lowest first, or the evidence, highest
    first); then the per_peak best distinct rotations of each peak, peaks in their order.

    Why: the coarse score samples the map at the vertices only (with the margin objective
    it favoured small hypotheses inside the object); rendering counts every pixel.
    """
    if not props:
        return props
    poses = torch.as_tensor(np.stack([p.cam_from_obj for p in props]), dtype=K.dtype)
    with torch.no_grad():
        if config.rerank_by == "loss":
            verts = torch.as_tensor(model.mesh.vertices, dtype=K.dtype)
            vc = transform_points(poses[:, :3, :3], poses[:, :3, 3], verts)
            key = render_and_compare_loss(scores, vc, torch.as_tensor(model.mesh.faces), K)
        else:
            key = -_evidence(_masks_and_scores(scores, model, poses, K)[0], scores)
    groups: dict[int, list[int]] = {}
    for i, p in enumerate(props):
        groups.setdefault(p.peak, []).append(i)
    out: list[Proposal] = []
    for ids in groups.values():
        ordered = sorted(ids, key=lambda i: float(key[i]))
        out += distinct_rotations([props[i] for i in ordered], config.per_peak,
                                  config.min_rotation_gap_deg)  # fmt: skip
    return out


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
        pose = h.pose.detach().double().numpy()
        category = h.model.name if h.model is not None else None
        self.events.append({"event": event, "id": h.hid, "round": h.round, "category": category,
                            "pose": np.round(pose, 6).tolist(), **extra})  # fmt: skip

    def note_all(self, event: str, hyps: list[_Hypothesis], rule: str) -> None:
        for h in hyps:
            self.note(
                event, h, loss=round(h.loss, 6), evidence=round(_confidence(h, h.mask, rule), 4)
            )


def _refine_batch(hyps: list[_Hypothesis], K, cfg: RefineConfig, pixel_masks=None) -> None:
    """Refine hypotheses in place, one batch per category."""
    for model in {id(h.model): h.model for h in hyps}.values():
        ids = [i for i, h in enumerate(hyps) if h.model is model]
        poses = torch.stack([hyps[i].pose for i in ids])
        verts = torch.as_tensor(model.mesh.vertices, dtype=poses.dtype)
        faces = torch.as_tensor(model.mesh.faces)
        pm = None if pixel_masks is None else pixel_masks[ids]
        res = refine(hyps[ids[0]].scores, verts, faces, K, poses, cfg, pixel_mask=pm)
        for j, i in enumerate(ids):
            hyps[i].pose, hyps[i].loss = res.cam_from_obj[j], float(res.loss[j])
            hyps[i].update_masks(K)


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
    rule: str,
    shared_pixels: bool = False,
    trace: Trace | None = None,
) -> list[_Hypothesis]:
    """Keep hypotheses (best first: the highest evidence, or with rule "paper" the lowest
    loss) whose masks overlap no kept one above iou, and drop those with empty masks; with
    shared_pixels, a later duplicate replaces the kept one it beats on their common pixels."""
    kept: list[_Hypothesis] = []

    def rank(h: _Hypothesis) -> float:
        return h.loss if rule == "paper" else -_confidence(h, h.mask, rule)

    for h in sorted(hyps, key=rank):
        if not h.mask.any():
            if trace:
                trace.note("dropped", h, reason="no_mask")
            continue
        dup = None
        for i, k in enumerate(kept):
            union = (h.mask | k.mask).sum().item()
            if union and (h.mask & k.mask).sum().item() / union > iou:
                dup = i
                break
        if dup is None:
            kept.append(h)
            continue
        loser = h
        if shared_pixels and _shared_pixel_margin(h, kept[dup]) > 0:
            kept[dup], loser = h, kept[dup]
        if trace:
            trace.note("dropped", loser, reason="duplicate", by=kept[dup].hid)
    return kept


def _shared_pixel_margin(a: _Hypothesis, b: _Hypothesis) -> float:
    """Sum of a's object score minus b's over the pixels both silhouettes cover: which of two
    duplicates explains the same pixels better, whatever the size of their silhouettes."""
    both = ~(torch.isnan(a.score_map) | torch.isnan(b.score_map))
    return float((a.score_map[both] - b.score_map[both]).sum())


def _confidence(h: _Hypothesis, winning: torch.Tensor, rule: str) -> float:
    """A hypothesis' confidence from its score map (H, W) and winning pixels (H, W) bool."""
    if rule == "paper":
        return float((torch.nan_to_num(h.score_map, nan=0.0) * winning).sum())
    return float(_evidence(h.score_map[None], h.scores)[0])


def _evidence(score_maps: torch.Tensor, scores: ImageScores) -> torch.Tensor:
    """(B,) the sum over each silhouette of (object - clutter) score, from object score maps
    (B, H, W) that are NaN where the hypothesis is not rendered."""
    clutter = scores.clutter_score.reshape(1, *scores.size).to(score_maps.dtype)
    return torch.nansum((score_maps - clutter).flatten(1), dim=1)


def estimate(
    feature_map: torch.Tensor,
    K: np.ndarray,
    models: list[CategoryModel],
    config: EstimateConfig = EstimateConfig(),
    init: dict[str, list[Proposal]] | None = None,
    trace: Trace | None = None,
) -> list[Estimate]:
    """Every object of the models' categories in a feature map (C, H, W) with intrinsics K.

    init: optional proposals per category name (box initialisation); otherwise the coarse
    stage proposes, in up to `config.proposal_rounds` rounds: after each, the pixels the
    found objects explain are neutralised and the grid is searched again, so that objects
    next to or behind stronger ones still get proposals. Returns estimates by confidence.
    trace: optional Trace that records every hypothesis' path (Trace).
    """
    C, H, W = feature_map.shape
    floor = config.min_confidence * H * W
    Kt = torch.as_tensor(K, dtype=feature_map.dtype)
    scores = {
        m.name: ImageScores.compute(feature_map, m.vertex_features, m.clutter) for m in models
    }
    found: list[_Hypothesis] = []
    n_made = 0
    rounds = 1 if init is not None else config.proposal_rounds
    for round_index in range(rounds):
        explained = None
        if found:
            explained = torch.stack([h.mask for h in found]).any(0)
        new: list[_Hypothesis] = []
        for model in models:
            if init is not None:
                props = init.get(model.name, [])
            else:
                cache, scorer = model.scorer(K, (H, W))
                # later rounds only add objects whose evidence clears the threshold
                coarse = replace(config.coarse, grid=model.grid,
                                 min_peaks=config.coarse.min_peaks if not found else 0)  # fmt: skip
                props = propose(feature_map, model.vertex_features, model.clutter, cache, K,
                                coarse, scorer=scorer, explained=explained)  # fmt: skip
            if config.coarse.rerank_candidates:
                props = rerank(props, scores[model.name], model, Kt, config.coarse)
            for p in props:
                pose = torch.tensor(p.cam_from_obj, dtype=feature_map.dtype)
                h = _Hypothesis(model, scores[model.name], pose, p.score, float("inf"),
                                hid=n_made, round=round_index)  # fmt: skip
                n_made += 1
                new.append(h)
                if trace:
                    trace.note("proposed", h, coarse_score=round(p.score, 6))
        if not new:
            break
        _refine_batch(new, Kt, config.refine)
        if trace:
            trace.note_all("refined", new, config.confidence)
        before = len(found)
        found = _merge_duplicates(found + new, config.duplicate_iou, config.confidence,
                                  config.duplicates_by == "shared_pixels", trace)  # fmt: skip
        if len(found) == before:
            break  # nothing new: the evidence is explained
    # Unsupported hypotheses take no part in the pixel competition (they would take pixels
    # from the true objects and bend their second round).
    supported = []
    for h in found:
        if _confidence(h, h.mask, config.confidence) >= floor:
            supported.append(h)
        elif trace:
            trace.note("dropped", h, reason="confidence")
    found = supported
    if not found:
        return []
    if config.multi_object and len(found) > 1:
        assigned = compete(
            torch.stack([h.score_map for h in found]), torch.stack([h.mask for h in found])
        )
        cfg2 = replace(config.refine, steps=config.second_round_steps, milestones=())
        _refine_batch(found, Kt, cfg2, pixel_masks=assigned)
        if trace:
            trace.note_all("round2", found, config.confidence)
        final_masks = compete(
            torch.stack([h.score_map for h in found]), torch.stack([h.mask for h in found])
        )
    else:
        final_masks = torch.stack([h.mask for h in found])
    out = []
    for h, m in zip(found, final_masks, strict=True):
        conf = _confidence(h, m, config.confidence)
        if conf < floor or not m.any():
            if trace:
                trace.note("dropped", h, reason="confidence" if conf < floor else "no_mask")
            continue
        if trace:
            trace.note("final", h, confidence=round(conf, 4))
        out.append(Estimate(h.model.name, h.pose.detach().double().numpy(), conf, m.numpy(),
                            h.coarse_score, {"loss": h.loss}))  # fmt: skip
    out.sort(key=lambda e: -e.score)
    return out
