"""Coarse stage: generative 6D proposals by scoring a sparse pose grid (METHOD.md section 5).

Nothing is rendered per image: with the cached vertex offsets and visibility of every
(rotation, distance) (infer.grid), a hypothesis at location l scores

    margin(r, k, l) = mean over vertices visible at (r, k) of  f(l + o_v) . C_v - f(l + o_v) . b
    evidence(r, k, l) = area(r, k) / (H W) * margin(r, k, l)

(the mean margin of the vertex features over the clutter model at the vertices' pixels, a
vertex falling off the map contributing 0; area the silhouette's, the convex hull of the
cuboid's projected vertices). The evidence, the default, samples the confidence rule's sum
over the silhouette of (object - clutter) score, so that the true size beats a small
hypothesis inside the object. The 2D locations are searched first (max over rotation and
distance), local maxima in a window of locations are kept when the mean margin of their best
hypothesis clears the threshold (one threshold for every mesh), then the best rotations and
distances at each peak make proposals.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable, Iterator
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

from infer.grid import GridConfig, PoseCache
from posecore import pascal3d
from posecore.pascal3d import Viewpoint


@dataclass(frozen=True)
class CoarseConfig:
    grid: GridConfig = GridConfig()
    #: what ranks locations, rotations and distances, per hypothesis, sampled at its visible
    #: vertices: "evidence" (default), the silhouette's area over the map's times the mean
    #: margin over clutter, i.e. the confidence rule's sum over the silhouette of (object -
    #: clutter) score; "margin", the mean margin alone (the reference's kind of score), which
    #: favours small hypotheses inside an object (all their vertices on it) and put proposals
    #: at 2.6 times the true distance (median, README "Results"); "gain", the area times the
    #: mean max(margin, 0) (the fine stage's 1 - loss), which favours oversized ones (0.45).
    objective: str = "evidence"
    #: minimum mean margin over clutter (of the best hypothesis at a peak, whatever the
    #: objective) for a peak to become a proposal
    threshold: float = 0.05
    #: non-maximum suppression window, in grid locations
    nms_window: int = 5
    #: proposals kept: peaks (best first) x the best distinct rotations at each peak
    max_peaks: int = 6
    #: peaks kept even below the threshold (the best ones), so that an image always gets
    #: this many proposals; the confidence of the refined result ranks them afterwards
    min_peaks: int = 1
    per_peak: int = 2
    #: rotations at one peak closer than this (degrees) count as one
    min_rotation_gap_deg: float = 45.0
    #: 0: the per_peak rotations at a peak are the best by coarse score. n > 0: the n best
    #: grid hypotheses at each peak are rendered and the per_peak rotations taken in the
    #: order of `rerank_by` (infer.estimate): a rendered check of the coarse score, measured
    #: only with the margin objective (README, "Commands").
    rerank_candidates: int = 0
    #: "loss": the fine stage's render-and-compare loss; "evidence": the confidence rule's
    #: sum over the silhouette of (object - clutter) score
    rerank_by: str = "loss"
    #: what orders the rotations at a peak (or box), each at its best distance by the
    #: objective: "objective" (the objective itself) or "margin" (the mean margin of the
    #: visible vertices, which judges the match of the features without the size)
    rotations_by: str = "objective"

    def __post_init__(self) -> None:
        if self.objective not in ("margin", "gain", "evidence"):
            raise ValueError(
                f"objective: expected 'margin', 'gain' or 'evidence', got {self.objective!r}"
            )
        if self.rerank_by not in ("loss", "evidence"):
            raise ValueError(f"rerank_by: expected 'loss' or 'evidence', got {self.rerank_by!r}")
        if self.rotations_by not in ("objective", "margin"):
            raise ValueError(
                f"rotations_by: expected 'objective' or 'margin', got {self.rotations_by!r}"
            )
        if self.rotations_by == "margin" and self.objective == "gain":
            raise ValueError("rotations_by 'margin' needs objective 'evidence' or 'margin'")
        if self.rerank_candidates < 0:
            raise ValueError(f"rerank_candidates: expected >= 0, got {self.rerank_candidates}")


@dataclass(frozen=True)
class Proposal:
    """A coarse hypothesis: pose (4, 4) under the feature-map K, its score and grid indices."""

    cam_from_obj: np.ndarray
    score: float
    rotation_index: int
    distance_index: int
    location: tuple[float, float]
    #: which peak (or box) of the image it belongs to
    peak: int = 0


class GridScorer:
    """Scores every grid hypothesis of one (cache, feature-map size, locations), with the
    index work done once.

    The margin maps f . C_v - f . b (V, H, W) are padded with zeros by the largest offset and
    flattened, so a vertex off the map reads 0 without a bounds test. Each pose's visible
    vertices become one index vector (padded to the longest with an index into a zero block);
    a location only adds a constant to it, so scoring one location for all poses is a single
    `embedding_bag` sum over a shifted view of the flat maps.
    """

    def __init__(self, cache: PoseCache, size: tuple[int, int], locations: np.ndarray):
        H, W = size
        self.size = size
        self.locations = np.rint(locations).astype(np.int64)  # (L, 2) integer pixels (u, v)
        offs = np.rint(cache.offsets * W).astype(np.int64)  # (R, D, V, 2) pixels
        self.n_r, self.n_d, V = offs.shape[:3]
        self.pad = pad = int(np.abs(offs).max()) + 1
        self.Hp, self.Wp = H + 2 * pad, W + 2 * pad
        P = self.n_r * self.n_d
        offs = offs.reshape(P, V, 2)
        vis = cache.visible.reshape(P, V)
        self.counts = torch.as_tensor(np.maximum(vis.sum(1), 1), dtype=torch.float32)
        # silhouette area over the map's, per pose (the evidence objective's factor)
        area = cache.silhouette_areas.reshape(P) * W / H  # (width^2 units) * W^2 / (H W)
        self.area_fraction = torch.as_tensor(area, dtype=torch.float32)
        base = (self.locations[:, 1] + pad) * self.Wp + (self.locations[:, 0] + pad)
        b0 = int(base.min())
        self.shifts = (base - b0).tolist()  # per location, >= 0 and < Hp * Wp
        self.zero_block = V * self.Hp * self.Wp
        # Visible vertices first in each row (stable), the rest pointing at the zero block.
        vmax = int(vis.sum(1).max())
        order = np.argsort(~vis, axis=1, kind="stable")[:, :vmax]  # (P, vmax)
        rows = np.arange(P)[:, None]
        flat_idx = (np.arange(V) * (self.Hp * self.Wp) + b0)[order] + offs[rows, order, 1] * self.Wp
        flat_idx += offs[rows, order, 0]
        start = np.where(vis[rows, order], flat_idx, self.zero_block)
        self.start = torch.as_tensor(start)

    def __call__(
        self,
        feature_map: torch.Tensor,
        vertex_features: torch.Tensor,
        clutter: torch.Tensor,
        explained: torch.Tensor | None = None,
        objective: str = "margin",
    ) -> torch.Tensor:
        """Scores (R, D, L) for feature_map (C, H, W), vertex_features (V, C), clutter (C,):
        per hypothesis the mean margin over clutter of its visible vertices ("margin"), that
        times its silhouette's fraction of the map ("evidence"), or the area fraction times
        their mean max(margin, 0) ("gain"); see CoarseConfig.objective.

        explained: optional (H, W) bool of pixels already explained by found objects; their
        margins are set to 0 (neutral) so that further objects can emerge beside and behind.
        """
        C, H, W = feature_map.shape
        if (H, W) != tuple(self.size):
            raise ValueError(f"feature_map: expected size {self.size}, got {(H, W)}")
        f = feature_map.reshape(C, H * W).float()
        margins = vertex_features.float() @ f - (clutter.float() @ f)[None, :]
        if explained is not None:
            margins = margins * (~explained.reshape(1, H * W)).float()
        if objective == "gain":
            margins = margins.clamp(min=0.0)
        p = self.pad
        flat = F.pad(margins.reshape(-1, H, W), (p, p, p, p)).reshape(-1)
        flat = torch.cat([flat, torch.zeros(self.Hp * self.Wp)])
        out = torch.empty(len(self.shifts), self.start.shape[0])
        for li, shift in enumerate(self.shifts):
            out[li] = F.embedding_bag(self.start, flat[shift:, None], mode="sum")[:, 0]
        out = out.T / self.counts[:, None]
        if objective in ("gain", "evidence"):
            out = out * self.area_fraction[:, None]
        return out.reshape(self.n_r, self.n_d, len(self.shifts))


def peaks(location_scores: np.ndarray, window: int, threshold: float) -> list[int]:
    """Indices of local maxima (in a window x window neighbourhood) of a (ny, nx) map that
    exceed `threshold`, best first."""
    t = torch.as_tensor(location_scores)[None, None]
    pooled = F.max_pool2d(t, window, stride=1, padding=window // 2)[0, 0].numpy()
    keep = (location_scores >= pooled) & (location_scores > threshold)
    idx = np.flatnonzero(keep.ravel())
    return [int(i) for i in idx[np.argsort(-location_scores.ravel()[idx], kind="stable")]]


def _proposals_at(
    scores_rd: torch.Tensor,
    li: int,
    cache: PoseCache,
    locations,
    K,
    W,
    rotation_key: torch.Tensor | None = None,
) -> Iterator[Proposal]:
    """The (rotation, distance) hypotheses at location li of scores (R, D, L), best first, as
    Proposals tagged with li as their peak (made lazily: callers take a few).

    rotation_key: optional (R, D, L) scores that rank the rotations instead (each rotation at
    its best distance by scores_rd): e.g. the mean margin, while the evidence picks the size.
    """  # fmt: skip
    n_d = scores_rd.shape[1]
    flat = scores_rd[:, :, li].reshape(-1)
    u, v = (float(x) for x in locations[li])
    dists = cache.distances(K[0, 0], W)
    if rotation_key is None:
        order = torch.argsort(flat, descending=True).tolist()
    else:
        best_d = scores_rd[:, :, li].argmax(dim=1)  # (R,)
        by_rot = rotation_key[:, :, li].max(dim=1).values  # (R,)
        order = [int(r) * n_d + int(best_d[r]) for r in torch.argsort(by_rot, descending=True)]
    for best in order:
        ri, ki = divmod(best, n_d)
        a, e, th = (float(x) for x in cache.angles[ri])
        vp = Viewpoint(a, e, th, float(dists[ki]), u, v, float(K[0, 0]))
        yield Proposal(pascal3d.to_cam_from_obj(vp, K), float(flat[best]), ri, ki, (u, v), li)


def distinct_rotations(proposals: Iterable[Proposal], k: int, gap_deg: float) -> list[Proposal]:
    """The first k of `proposals` (best first) whose rotations are at least gap_deg apart, so
    that the fine stage gets distinct starts."""
    out: list[Proposal] = []
    for p in proposals:
        R = p.cam_from_obj[:3, :3]
        if any(_angle_deg(R, q.cam_from_obj[:3, :3]) < gap_deg for q in out):
            continue
        out.append(p)
        if len(out) == k:
            break
    return out


def _angle_deg(Ra: np.ndarray, Rb: np.ndarray) -> float:
    c = (np.trace(Ra.T @ Rb) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def propose(
    feature_map: torch.Tensor,
    vertex_features: torch.Tensor,
    clutter: torch.Tensor,
    cache: PoseCache,
    K: np.ndarray,
    config: CoarseConfig = CoarseConfig(),
    scorer: GridScorer | None = None,
    explained: torch.Tensor | None = None,
) -> list[Proposal]:
    """Proposals for one feature map (C, H, W) with intrinsics K (3, 3) of that map: peaks of
    the location map (max over rotation and distance), best first.

    scorer: a GridScorer for this cache, map size and the grid's locations (built here when
    not given; reuse it across images of one size). explained: see GridScorer.
    """
    C, H, W = feature_map.shape
    if scorer is None:
        scorer = GridScorer(cache, (H, W), config.grid.location_pixels(H, W))
    scores = scorer(feature_map, vertex_features, clutter, explained, config.objective)
    flat = scores.reshape(-1, scores.shape[2])  # (R * D, L)
    loc_map, best = flat.max(dim=0)
    nx, ny = config.grid.locations
    top = peaks(loc_map.numpy().reshape(ny, nx), config.nms_window, -np.inf)
    # the threshold is on the mean margin of each peak's best hypothesis
    if config.objective == "margin":
        support = loc_map
    elif config.objective == "evidence":  # evidence = margin x area: no second pass
        support = loc_map / scorer.area_fraction.clamp(min=1e-12)[best]
    else:
        margin = scorer(feature_map, vertex_features, clutter, explained).reshape(flat.shape)
        support = margin.gather(0, best[None])[0]
    above = [li for li in top if float(support[li]) > config.threshold]
    top = above + [li for li in top if li not in above][: max(0, config.min_peaks - len(above))]
    key = _rotation_key(scores, scorer, config)
    out = []
    for li in top[: config.max_peaks]:
        out += _select_at(scores, li, cache, scorer.locations, K, W, config, key)
    return out


def _rotation_key(scores, scorer: GridScorer, config: CoarseConfig) -> torch.Tensor | None:
    """The (R, D, L) scores that order the rotations at a peak when they are not the
    objective's own (CoarseConfig.rotations_by), else None."""
    if config.rotations_by != "margin" or config.objective == "margin":
        return None
    # evidence = margin x area fraction: the margins without a second pass
    return scores / scorer.area_fraction.clamp(min=1e-12).reshape(scores.shape[:2])[:, :, None]


def _select_at(
    scores, li, cache, locations, K, W, config: CoarseConfig, rotation_key=None
) -> list[Proposal]:
    """At location li: the per_peak best distinct rotations, or (rerank_candidates > 0) the
    rerank_candidates best hypotheses for the estimator to render and choose from."""
    ranked = _proposals_at(scores, li, cache, locations, K, W, rotation_key)
    if config.rerank_candidates:
        return list(itertools.islice(ranked, config.rerank_candidates))
    return distinct_rotations(ranked, config.per_peak, config.min_rotation_gap_deg)


def propose_at(
    feature_map: torch.Tensor,
    vertex_features: torch.Tensor,
    clutter: torch.Tensor,
    cache: PoseCache,
    K: np.ndarray,
    locations: np.ndarray,
    config: CoarseConfig = CoarseConfig(),
) -> list[Proposal]:
    """Proposals at given locations (L, 2), pixels of the object origin (box initialisation:
    the location is a 2D box's centre): at each, what a peak of the generative search gives
    (the best `config.per_peak` distinct rotations, or the candidates to rerank), so that
    both initialisations give the fine stage the same starts per object."""
    C, H, W = feature_map.shape
    scorer = GridScorer(cache, (H, W), locations)
    scores = scorer(feature_map, vertex_features, clutter, objective=config.objective)
    key = _rotation_key(scores, scorer, config)
    out = []
    for li in range(len(locations)):
        out += _select_at(scores, li, cache, scorer.locations, K, W, config, key)
    return out
