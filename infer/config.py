"""Every inference option, declared once with its help: `InferConfig` and its sections.

    grid      the coarse stage's pose grid (infer.grid)
    coarse    how the grid is scored and proposals are picked (infer.coarse)
    refine    the fine stage's optimiser (infer.refine)
    estimate  rounds, duplicates, multi-object reasoning and confidence (infer.estimate)

plus the top-level keys image_size, image_scale, cache_dir, calibration and autocast
(infer.predictor). No
section nests another: a function that needs several takes them separately or the whole
InferConfig. Presets are YAML files (configs/infer/*.yaml) read by `load_infer_config` through
the shared loader posecore.config: an unknown key anywhere, a value of the wrong type and a
value out of range are a ConfigError naming the file and the dotted key. Built in Python, every
section checks itself the same way (types by posecore.config.coerce, then its ranges).
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import math
import os
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from posecore.camera import MAX_IMAGE_SIDE
from posecore.config import ConfigError, coerce, from_plain, read_yaml
from posecore.config import option as _f
from train.config import CANVAS_MULTIPLE

__all__ = [
    "Autocast",
    "CoarseConfig",
    "ConfidenceRule",
    "ConfigError",
    "EstimateConfig",
    "GridConfig",
    "InferConfig",
    "Objective",
    "RefineConfig",
    "default_cache_dir",
    "load_infer_config",
]

#: what ranks the coarse grid (CoarseConfig.objective)
Objective = Literal["evidence", "margin"]
#: how an object's confidence is computed (EstimateConfig.confidence)
ConfidenceRule = Literal["evidence", "paper"]
#: the backbone's mixed precision (InferConfig.autocast)
Autocast = Literal["none", "bf16"]


@functools.cache
def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _check_types(cfg: Any, section: str) -> None:
    """Type-check the fields of a section built in Python as a preset's values are checked,
    normalising them the same way (lists to tuples, integers to floats).

    Raises:
        ConfigError: naming `section.key`, the expected type and the value found.
    """
    hints = _hints(type(cfg))
    for f in dataclasses.fields(cfg):
        where = f"{section}.{f.name}" if section else f.name
        object.__setattr__(cfg, f.name, coerce(getattr(cfg, f.name), hints[f.name], where))


def _require(ok: bool, key: str, expected: str, got: Any) -> None:
    if not ok:
        raise ConfigError(f"{key}: expected {expected}, got {got!r}")


def _span(rng: tuple[float, float], n: int) -> np.ndarray:
    return np.array([(rng[0] + rng[1]) / 2]) if n == 1 else np.linspace(rng[0], rng[1], n)


@dataclass(frozen=True)
class GridConfig:
    """The coarse stage's pose grid: rotations (PASCAL3D+ azimuth x elevation x theta, in
    degrees) x distances (as apparent sizes) x image locations of the object origin. The
    paper's grid is the default (12 x 3 x 3 rotations, 9 x 9 locations, 9 distances); finer
    rotation and location grids helped, at a cost in time (docs/results.md, "Ablations")."""

    azimuths: int = _f(12, "azimuths of the rotation grid, evenly spaced over 360 degrees")
    elevations: int = _f(3, "elevations of the rotation grid, evenly spaced over elevation_range")
    thetas: int = _f(3, "in-plane rotations of the grid, evenly spaced over theta_range")
    elevation_range: tuple[float, float] = _f(
        (-15.0, 45.0), "[lo, hi] degrees of the elevations (one elevation: their mean)"
    )
    theta_range: tuple[float, float] = _f(
        (-20.0, 20.0), "[lo, hi] degrees of the in-plane rotations (one theta: their mean)"
    )
    locations: tuple[int, int] = _f(
        (9, 9),
        "[nx, ny] locations of the object origin: the centres of an nx x ny partition of the "
        "feature map",
    )
    distances: int = _f(9, "distances per rotation, as apparent sizes log-spaced over size_range")
    size_range: tuple[float, float] = _f(
        (0.15, 1.0),
        "[lo, hi] apparent size = the cuboid's diameter over the feature map's width (so that "
        "one grid serves every category and camera)",
    )

    def __post_init__(self) -> None:
        _check_types(self, "grid")
        for key in ("azimuths", "elevations", "thetas", "distances"):
            _require(getattr(self, key) >= 1, f"grid.{key}", "an integer >= 1", getattr(self, key))
        _require(min(self.locations) >= 1, "grid.locations", "[nx, ny] >= 1", list(self.locations))
        for key in ("elevation_range", "theta_range"):
            lo, hi = getattr(self, key)
            _require(lo <= hi, f"grid.{key}", "[lo, hi] with lo <= hi", [lo, hi])
        lo, hi = self.size_range
        _require(0 < lo <= hi, "grid.size_range", "[lo, hi] with 0 < lo <= hi", [lo, hi])

    def angles(self) -> np.ndarray:
        """(R, 3) radians: every (azimuth, elevation, theta) of the grid."""
        az = np.arange(self.azimuths) * 2 * math.pi / self.azimuths
        el = _span(self.elevation_range, self.elevations)
        th = _span(self.theta_range, self.thetas)
        A, E, T = np.meshgrid(az, np.radians(el), np.radians(th), indexing="ij")
        return np.stack([A.ravel(), E.ravel(), T.ravel()], axis=1)

    def sizes(self) -> np.ndarray:
        """(D,) apparent sizes."""
        lo, hi = self.size_range
        if self.distances == 1:
            return np.array([math.sqrt(lo * hi)])
        return np.geomspace(lo, hi, self.distances)

    def location_pixels(self, height: int, width: int) -> np.ndarray:
        """(L, 2) pixel (u, v) of each location: centres of an nx x ny partition of the map."""
        nx, ny = self.locations
        us = (np.arange(nx) + 0.5) * width / nx - 0.5
        vs = (np.arange(ny) + 0.5) * height / ny - 0.5
        U, V = np.meshgrid(us, vs, indexing="xy")  # (ny, nx)
        return np.stack([U.ravel(), V.ravel()], axis=1)


@dataclass(frozen=True)
class CoarseConfig:
    """How the grid is scored and which hypotheses become proposals: the locations are searched
    first (max over rotation and distance), local maxima are kept, then the best distinct
    rotations at each peak (or 2D box centre) are proposed."""

    objective: Objective = _f(
        "evidence",
        "what ranks locations, rotations and distances, sampled at each hypothesis' visible "
        "vertices: 'evidence', the silhouette's share of the map times the mean margin over "
        "clutter (the confidence rule's sum over the silhouette of object - clutter score); "
        "'margin', the mean margin alone (the reference's kind of score, kept for ablations): "
        "it favours small hypotheses inside an object, and the proposal nearest each target "
        "lay at a median 2.6 times the true distance against 1.08 with the evidence "
        "(docs/results.md)",
    )
    threshold: float = _f(
        0.05,
        "minimum mean margin over clutter (of a peak's best hypothesis, whatever the "
        "objective) for a peak to become a proposal",
    )
    nms_window: int = _f(5, "non-maximum suppression window over the locations (odd, in locations)")
    max_peaks: int = _f(6, "at most this many peaks (best first) make proposals")
    min_peaks: int = _f(
        1,
        "this many peaks are kept even below the threshold (the best ones), so that an image "
        "always gets proposals; the refined confidence ranks them afterwards (first proposal "
        "round only)",
    )
    per_peak: int = _f(
        2,
        "proposals per peak (or 2D box): its best rotations at least min_rotation_gap_deg "
        "apart, each at its best distance; 3 gained a target or two per level on the 40-scene "
        "set but lost on the demo set (docs/results.md)",
    )
    min_rotation_gap_deg: float = _f(
        45.0, "rotations at one peak closer than this (degrees) count as one"
    )

    def __post_init__(self) -> None:
        _check_types(self, "coarse")
        w = self.nms_window
        _require(w >= 1 and w % 2 == 1, "coarse.nms_window", "an odd integer >= 1", w)
        _require(self.max_peaks >= 1, "coarse.max_peaks", "an integer >= 1", self.max_peaks)
        _require(self.min_peaks >= 0, "coarse.min_peaks", "an integer >= 0", self.min_peaks)
        _require(self.per_peak >= 1, "coarse.per_peak", "an integer >= 1", self.per_peak)
        gap = self.min_rotation_gap_deg
        _require(0 <= gap <= 180, "coarse.min_rotation_gap_deg", "degrees in [0, 180]", gap)


@dataclass(frozen=True)
class RefineConfig:
    """The fine stage's optimiser: Adam on every hypothesis of an image in one batch (the
    reference's settings are the default)."""

    steps: int = _f(300, "Adam steps of the first round (the reference: 300)")
    lr: float = _f(
        0.05,
        "Adam's learning rate: about lr radians, lr x 10 feature-map pixels and a factor "
        "exp(lr) in distance per step (the reference: 0.05)",
    )
    betas: tuple[float, float] = _f((0.4, 0.6), "Adam's betas (the reference: 0.4, 0.6)")
    milestones: tuple[int, ...] = _f(
        (100, 200), "steps at which the learning rate is multiplied by gamma (first round)"
    )
    gamma: float = _f(0.2, "learning-rate factor at each milestone (the reference: 0.2)")
    tol: float = _f(
        1e-6,
        "early stop when the summed best loss improved less than tol per hypothesis over "
        "`patience` steps",
    )
    patience: int = _f(
        50,
        "steps without improvement before the early stop; checked only after the first "
        "milestone (at the initial lr Adam oscillates), and every milestone restarts the count",
    )

    clutter: Literal["mean", "bank"] = _f(
        "mean",
        "the background model of the loss: 'mean', f . b with b the normalised mean of the "
        "checkpoint's clutter queue (the paper's rule); 'bank', T log(w sum_k exp(f . b_k / T)) "
        "over the queue's features (the training loss's background term, T its temperature, "
        "w clutter_weight), high wherever f resembles any background feature of training. "
        "Proposals, the pixel competition and the confidence keep the mean",
    )
    clutter_weight: float = _f(
        5e-4,
        "with clutter 'bank': each queue feature's weight w (the training loss gives 0.005 "
        "to each of its 2560; lower weakens the background)",
    )

    def __post_init__(self) -> None:
        _check_types(self, "refine")
        _require(self.steps >= 1, "refine.steps", "an integer >= 1", self.steps)
        _require(self.lr > 0, "refine.lr", "a number > 0", self.lr)
        b = list(self.betas)
        _require(all(0 <= x < 1 for x in b), "refine.betas", "two numbers in [0, 1)", b)
        m = list(self.milestones)
        ok = all(a < b for a, b in itertools.pairwise(m)) and all(x >= 1 for x in m)
        _require(ok, "refine.milestones", "increasing steps >= 1", m)
        _require(self.gamma > 0, "refine.gamma", "a number > 0", self.gamma)
        _require(self.tol >= 0, "refine.tol", "a number >= 0", self.tol)
        _require(self.patience >= 1, "refine.patience", "an integer >= 1", self.patience)
        w = self.clutter_weight
        _require(math.isfinite(w) and w > 0, "refine.clutter_weight", "a number > 0", w)


@dataclass(frozen=True)
class EstimateConfig:
    """Proposal rounds, duplicate merging, multi-object reasoning and the confidence rule
    (docs/method.md sections 5 and 6)."""

    multi_object: bool = _f(
        True,
        "pixel competition between the objects found and a second refinement round under "
        "the pixels each won (false: one round, the paper's ablation; --no-multi-object)",
    )
    second_round_steps: int = _f(
        100, "Adam steps of the second round (constant lr, the refine section's other settings)"
    )
    duplicate_iou: float = _f(
        0.5, "objects whose masks overlap more than this (IoU) are one object: the better is kept"
    )
    flip_steps: int = _f(
        60,
        "each object a proposal round finds is checked against its front/back flip (a half "
        "turn about its vertical axis at its refined location and distance), refined for this "
        "many Adam steps at the initial learning rate; the better by the duplicate rule is kept "
        "(0: no check)",
    )
    check_turns: tuple[float, ...] = _f(
        (180.0,),
        "the turns about the object's vertical axis (degrees, right-handed: + lowers the azimuth) "
        "the flip check starts from, each refined for flip_steps steps; the best of the object "
        "and its turns by the duplicate rule is kept. 180 is the front/back flip; [180, 45, "
        "-45] also restarts refinement from the neighbouring azimuths of the grid, which "
        "refinement does not reach from an occluded object's proposal (docs/results.md)",
    )
    min_confidence: float = _f(
        0.0,
        "objects whose evidence per feature-map pixel is below this are dropped: before the "
        "pixel competition their own, at the end the evidence of the pixels no other object "
        "won (0: an object needs net support; -inf: keep all, the reference)",
    )
    min_probability: float = _f(
        0.0,
        "with a calibration (c2f calibrate), estimates whose probability of being a real "
        "object is below this are dropped (0: keep all, each with its probability; a "
        "calibration fitted in domain underrates real objects out of domain, docs/results.md)",
    )
    proposal_rounds: int = _f(
        2,
        "coarse searches, each with the pixels the objects found so far explain neutralised, "
        "so that objects next to or behind stronger ones get proposals (1: the reference's "
        "single search)",
    )
    confidence: ConfidenceRule = _f(
        "evidence",
        "'evidence': the sum over the object's rendered silhouette of (object - clutter) "
        "score, so that silhouette pixels the features do not support count against it; "
        "'paper': the sum of the object score over its winning pixels (the reference, kept "
        "for ablations), which grows with the rendered area: oversized hypotheses spanning a "
        "car and its occluders took the top rank in 43 of 146 images (docs/results.md). "
        "Duplicates are resolved by the same rule (the highest evidence, or with 'paper' the "
        "lowest loss)",
    )

    def __post_init__(self) -> None:
        _check_types(self, "estimate")
        n = self.second_round_steps
        _require(n >= 1, "estimate.second_round_steps", "an integer >= 1", n)
        iou = self.duplicate_iou
        _require(0 <= iou <= 1, "estimate.duplicate_iou", "a number in [0, 1]", iou)
        _require(
            not math.isnan(self.min_confidence),
            "estimate.min_confidence",
            "a number or -inf",
            self.min_confidence,
        )
        n = self.proposal_rounds
        _require(n >= 1, "estimate.proposal_rounds", "an integer >= 1", n)
        n = self.flip_steps
        _require(n >= 0, "estimate.flip_steps", "an integer >= 0", n)
        turns = self.check_turns
        _require(
            all(0 < abs(t) < 360 for t in turns) and len(set(turns)) == len(turns),
            "estimate.check_turns",
            "distinct degrees with 0 < |turn| < 360",
            list(turns),
        )
        p = self.min_probability
        _require(0 <= p <= 1, "estimate.min_probability", "a number in [0, 1]", p)


def default_cache_dir() -> Path:
    """The coarse caches' folder when cache_dir is '': $C2F_CACHE/coarse, or
    ~/.cache/c2f-pose/coarse."""
    return Path(os.environ.get("C2F_CACHE", Path.home() / ".cache" / "c2f-pose")) / "coarse"


@dataclass(frozen=True)
class InferConfig:
    """Inference settings (presets: configs/infer/*.yaml)."""

    grid: GridConfig = _f(GridConfig(), "the coarse stage's pose grid")
    coarse: CoarseConfig = _f(CoarseConfig(), "scoring the grid and picking proposals")
    refine: RefineConfig = _f(RefineConfig(), "the fine stage's optimiser")
    estimate: EstimateConfig = _f(EstimateConfig(), "rounds, duplicates, multi-object, confidence")
    image_size: tuple[int, int] | None = _f(
        None,
        "network input canvas [H, W] (multiples of 32) every image is fitted into, keeping "
        "its aspect ratio; null: the training canvas",
    )
    image_scale: float | None = _f(
        None,
        "resize every image by this factor and pad it to multiples of 32 instead (overrides "
        "image_size): the network is fully convolutional, and at 1.0 on the demo's 320 x 240 "
        "renders (trained fitted into 192 x 256) L0 accuracy at pi/6 rose from 0.71 to 0.95 at "
        "the same speed, the objects covering more stride-8 cells (docs/results.md)",
    )
    cache_dir: str | None = _f(
        "",
        "folder of the coarse stage's vertex caches (one per mesh, grid and field of view); "
        "'': $C2F_CACHE/coarse, or ~/.cache/c2f-pose/coarse; null: no disk cache",
    )
    calibration: str | None = _f(
        "",
        "the estimates' probability model (c2f calibrate): '' = the checkpoint's "
        "<stem>.calibration.json when it exists, else none; a path; null: none (no "
        "probabilities, nothing dropped by estimate.min_probability)",
    )
    autocast: Autocast = _f(
        "none",
        "mixed precision of the backbone's forward pass: 'none' (float32), or 'bf16' (bfloat16 "
        "autocast, on a GPU or the CPU); the feature map is float32 either way, and the coarse "
        "and fine stages always run in float32",
    )

    def __post_init__(self) -> None:
        sections = {"grid": GridConfig, "coarse": CoarseConfig, "refine": RefineConfig,
                    "estimate": EstimateConfig}  # fmt: skip
        for key, cls in sections.items():
            value = getattr(self, key)
            _require(isinstance(value, cls), key, f"a {cls.__name__}", value)
        for key in ("image_size", "image_scale", "cache_dir", "calibration", "autocast"):
            hint = _hints(InferConfig)[key]
            object.__setattr__(self, key, coerce(getattr(self, key), hint, key))
        if self.image_size is not None:
            size = list(self.image_size)
            ok = all(CANVAS_MULTIPLE <= s <= MAX_IMAGE_SIDE and s % CANVAS_MULTIPLE == 0
                     for s in size)  # fmt: skip
            want = f"[H, W], multiples of {CANVAS_MULTIPLE} up to {MAX_IMAGE_SIDE}, or null"
            _require(ok, "image_size", want, size)
        if self.image_scale is not None:
            s = self.image_scale
            _require(math.isfinite(s) and s > 0, "image_scale", "a number > 0 or null", s)

    def cache_path(self) -> Path | None:
        """The folder of the coarse caches (None: keep them in memory only)."""
        if self.cache_dir is None:
            return None
        return default_cache_dir() if self.cache_dir == "" else Path(self.cache_dir)


def load_infer_config(path: str | Path | None) -> InferConfig:
    """An InferConfig from a YAML preset (the defaults when path is None).

    Raises:
        ConfigError: the file is missing or not YAML, a key is unknown anywhere (e.g.
            `estimate: {coarse: ...}`: sections do not nest), or a value has the wrong type or
            is out of range; the message names the file and the dotted key.
    """
    if path is None:
        return InferConfig()
    data = read_yaml(path)
    try:
        return from_plain(InferConfig, data, where=str(path))
    except ConfigError as exc:
        msg = str(exc)
        if msg.startswith(str(path)):
            raise
        raise ConfigError(f"{path}.{msg}") from None  # a range check: "coarse.max_peaks: ..."
