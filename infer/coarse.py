"""Coarse stage: generative 6D proposals by scoring a sparse pose grid (docs/method.md section 5).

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

import typing
from collections.abc import Iterable, Iterator
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

from infer.config import CoarseConfig, GridConfig, Objective
from infer.grid import PoseCache
from posecore import pascal3d
from posecore.pascal3d import Viewpoint

OBJECTIVES: tuple[str, ...] = typing.get_args(Objective)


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

    Its index tensors live on `device` (the estimator passes the model's); scoring runs on
    the feature map's device, moving them there if it is another.
    """

    def __init__(
        self,
        cache: PoseCache,
        size: tuple[int, int],
        locations: np.ndarray,
        device: torch.device | str = "cpu",
    ):
        H, W = size
        self.device = dev = torch.device(device)
        self.size = size
        self.locations = np.rint(locations).astype(np.int64)  # (L, 2) integer pixels (u, v)
        # (R, D, V, 2) pixels. An offset that puts its vertex off the map from every location
        # reads 0 (the padding) whatever its size, so it is clipped to the first such value:
        # the padding, and the memory, stay bounded by the map for any field of view (a wide
        # camera's near vertices project thousands of map widths away).
        lo, hi = self.locations.min(0), self.locations.max(0)
        far = float(W + H)  # off the map from anywhere (a vertex behind the camera, say)
        offs = np.nan_to_num(cache.offsets * W, nan=far, posinf=far, neginf=-far)
        offs[..., 0] = np.clip(offs[..., 0], -(hi[0] + 1), W - lo[0])
        offs[..., 1] = np.clip(offs[..., 1], -(hi[1] + 1), H - lo[1])
        offs = np.rint(offs).astype(np.int64)
        self.n_r, self.n_d, V = offs.shape[:3]
        self.pad = pad = int(np.abs(offs).max()) + 1
        self.Hp, self.Wp = H + 2 * pad, W + 2 * pad
        P = self.n_r * self.n_d
        offs = offs.reshape(P, V, 2)
        vis = cache.visible.reshape(P, V)
        self.counts = torch.as_tensor(np.maximum(vis.sum(1), 1), dtype=torch.float32, device=dev)
        # silhouette area over the map's, per pose (the evidence objective's factor)
        area = cache.silhouette_areas.reshape(P) * W / H  # (width^2 units) * W^2 / (H W)
        self.area_fraction = torch.as_tensor(area, dtype=torch.float32, device=dev)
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
        self.start = torch.as_tensor(start, device=dev)

    def to(self, device: torch.device | str) -> GridScorer:
        """Move the index tensors to `device` (in place); returns self."""
        self.device = torch.device(device)
        self.counts = self.counts.to(self.device)
        self.area_fraction = self.area_fraction.to(self.device)
        self.start = self.start.to(self.device)
        return self

    def __call__(
        self,
        feature_map: torch.Tensor,
        vertex_features: torch.Tensor,
        clutter: torch.Tensor,
        objective: Objective,
        explained: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Scores (R, D, L), on the feature map's device, for feature_map (C, H, W),
        vertex_features (V, C), clutter (C,):
        per hypothesis the mean margin over clutter of its visible vertices ("margin"), or
        that times its silhouette's fraction of the map ("evidence"); the objective is the
        configured one (CoarseConfig.objective), there is no default here.

        explained: optional (H, W) bool of pixels already explained by found objects; their
        margins are set to 0 (neutral) so that further objects can emerge beside and behind.
        """
        if objective not in OBJECTIVES:
            raise ValueError(f"objective: expected one of {list(OBJECTIVES)}, got {objective!r}")
        C, H, W = feature_map.shape
        if (H, W) != tuple(self.size):
            raise ValueError(f"feature_map: expected size {self.size}, got {(H, W)}")
        dev = feature_map.device
        if dev != self.device:
            self.to(dev)
        f = feature_map.reshape(C, H * W).float()
        margins = vertex_features.to(dev).float() @ f - (clutter.to(dev).float() @ f)[None, :]
        if explained is not None:
            margins = margins * (~explained.to(dev).reshape(1, H * W)).float()
        p = self.pad
        flat = F.pad(margins.reshape(-1, H, W), (p, p, p, p)).reshape(-1)
        flat = torch.cat([flat, torch.zeros(self.Hp * self.Wp, device=dev)])
        out = torch.empty(len(self.shifts), self.start.shape[0], device=dev)
        for li, shift in enumerate(self.shifts):
            out[li] = F.embedding_bag(self.start, flat[shift:, None], mode="sum")[:, 0]
        out = out.T / self.counts[:, None]
        if objective == "evidence":
            out = out * self.area_fraction[:, None]
        return out.reshape(self.n_r, self.n_d, len(self.shifts))


def peaks(location_scores: np.ndarray, window: int, threshold: float) -> list[int]:
    """Indices of local maxima (in a window x window neighbourhood) of a (ny, nx) map that
    exceed `threshold`, best first."""
    t = torch.as_tensor(location_scores, device="cpu")[None, None]  # a small host map
    pooled = F.max_pool2d(t, window, stride=1, padding=window // 2)[0, 0].cpu().numpy()
    keep = (location_scores >= pooled) & (location_scores > threshold)
    idx = np.flatnonzero(keep.ravel())
    return [int(i) for i in idx[np.argsort(-location_scores.ravel()[idx], kind="stable")]]


def _proposals_at(
    scores_rd: torch.Tensor, li: int, cache: PoseCache, locations, K, W
) -> Iterator[Proposal]:
    """The (rotation, distance) hypotheses at location li of scores (R, D, L), best first, as
    Proposals tagged with li as their peak (made lazily: callers take a few)."""
    n_d = scores_rd.shape[1]
    flat = scores_rd[:, :, li].reshape(-1)
    u, v = (float(x) for x in locations[li])
    dists = cache.distances(K[0, 0], W)
    for best in torch.argsort(flat, descending=True).tolist():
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


def _select_at(scores, li, cache, locations, K, W, config: CoarseConfig) -> list[Proposal]:
    """At location li: the per_peak best rotations at least min_rotation_gap_deg apart."""
    ranked = _proposals_at(scores, li, cache, locations, K, W)
    return distinct_rotations(ranked, config.per_peak, config.min_rotation_gap_deg)


def propose(
    feature_map: torch.Tensor,
    vertex_features: torch.Tensor,
    clutter: torch.Tensor,
    cache: PoseCache,
    K: np.ndarray,
    config: CoarseConfig,
    grid: GridConfig,
    scorer: GridScorer | None = None,
    explained: torch.Tensor | None = None,
    min_peaks: int | None = None,
) -> list[Proposal]:
    """Proposals for one feature map (C, H, W) with intrinsics K (3, 3) of that map: peaks of
    the location map (max over rotation and distance), best first.

    grid: the grid the cache was built for (its locations). scorer: a GridScorer for this
    cache, map size and the grid's locations (built here when not given; reuse it across
    images of one size). explained: see GridScorer. min_peaks: peaks kept below the threshold
    (default config.min_peaks; the estimator's later proposal rounds pass 0).
    """
    C, H, W = feature_map.shape
    if scorer is None:
        scorer = GridScorer(cache, (H, W), grid.location_pixels(H, W), feature_map.device)
    # Scored on the feature map's device; the (R, D, L) scores then come to the host in one
    # read, for the few peaks and proposals picked from them.
    scores = scorer(feature_map, vertex_features, clutter, config.objective, explained).cpu()
    flat = scores.reshape(-1, scores.shape[2])  # (R * D, L)
    loc_map, best = flat.max(dim=0)
    nx, ny = grid.locations
    top = peaks(loc_map.cpu().numpy().reshape(ny, nx), config.nms_window, -np.inf)
    # the threshold is on the mean margin of each peak's best hypothesis
    if config.objective == "margin":
        support = loc_map
    else:  # evidence = margin x area fraction: the margin without a second pass
        support = loc_map / scorer.area_fraction.cpu().clamp(min=1e-12)[best]
    n_min = config.min_peaks if min_peaks is None else min_peaks
    above = [li for li in top if float(support[li]) > config.threshold]
    top = above + [li for li in top if li not in above][: max(0, n_min - len(above))]
    out = []
    for li in top[: config.max_peaks]:
        out += _select_at(scores, li, cache, scorer.locations, K, W, config)
    return out


def propose_at(
    feature_map: torch.Tensor,
    vertex_features: torch.Tensor,
    clutter: torch.Tensor,
    cache: PoseCache,
    K: np.ndarray,
    locations: np.ndarray,
    config: CoarseConfig,
) -> list[Proposal]:
    """Proposals at given locations (L, 2), pixels of the object origin (box initialisation:
    the location is a 2D box's centre): at each, what a peak of the generative search gives
    (the best `config.per_peak` distinct rotations), so that both initialisations give the
    fine stage the same starts per object."""
    C, H, W = feature_map.shape
    scorer = GridScorer(cache, (H, W), locations, feature_map.device)
    scores = scorer(feature_map, vertex_features, clutter, config.objective).cpu()
    out = []
    for li in range(len(locations)):
        out += _select_at(scores, li, cache, scorer.locations, K, W, config)
    return out
