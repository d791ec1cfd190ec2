"""`c2f occlude --level 1|2|3`: a 2D occlusion stress set on any dataset, by the Occluded
PASCAL3D+ protocol (docs/method.md section 8).

Occluder cut-outs are pasted onto every image so that each target object's occlusion ratio
lands in the level's bin and the background share in the level's background bin:

    level   occ_ratio of each target    bg_occ_ratio of the image
    1       [0.2, 0.4)                  [0.0, 0.2)
    2       [0.4, 0.6)                  [0.2, 0.4)
    3       [0.6, 0.8)                  [0.4, 0.6)

* occ_ratio is the dataset format's (docs/design.md): (full silhouette inside the image -
  visible) / full silhouette inside the image, after pasting; occlusion already present in the
  source counts too.
* bg_occ_ratio (Occluded PASCAL3D+'s background occlusion): the share of the background area
  covered by pasted occluders; background = the image pixels outside the full silhouette of
  every object that has a mask (0 when the objects cover the whole image).

Targets are objects of role "target" with both a full and a visible mask; objects without
masks cannot be measured and are counted in the summary. Cut-outs come from a folder of RGBA
PNG images (`--occluders`, alpha > 127 = the occluder), or, by default, from the dataset's own
images with their exact visible masks: objects of other images only, and of categories absent
from the image where the dataset has any (a pasted car on a car image would be an unlabelled
car). Each try places, for each target in random order, up to 3 cut-outs centred inside its
unoccluded visible part (deep inside preferred), each scaled by bisection to the target's aim
ratio, then up to 6 background cut-outs centred away from the objects, each scaled to the
background aim without pushing any target out of its bin; angles are uniform, with random
horizontal flips. The best of at most `--tries` tries is kept (the first that puts everything
in its bins, or as close as targets already occluded past their bin allow).

Output per image, besides the format's files: `<scene>/occluder/<im_id:06d>.png`, the pasted
occluder mask (0/255); mask_visib/ = old visible mask minus that mask (mask/ is unchanged);
scene_gt_info, occ_ratio, level (the bin the measured occ_ratio falls in, null between bins),
occluders recomputed; scene_gt_c2f `occlude` {level, bg_occ_ratio, pasted_ratio, in_bin,
bg_in_bin, seed, tries, cutouts (names of the pasted cut-outs)}. Every source image is written
at every level: the random stream of an image derives from (seed, level, split, scene, image),
never from the processing order, and an image whose objects cannot reach the bins keeps its
best try, counted in the summary. Depth is kept where the input has it, 0 (no depth) under the
pasted occluders, which are 2D cut-outs without a surface (`occluded_depth`); dataset.json
declares the input's `files` and records the level bins its levels are in (the input's).
A one-image dataset without `--occluders` is refused (cut-outs come from other images).
The cut-out pools are in `datasets.cutouts`.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import math
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from tqdm import tqdm

from datasets.cutouts import (
    Cutout,
    DatasetCutouts,
    FolderCutouts,
    NoCutout,
    _Exclude,
    _LazyCutouts,
)
from datasets.derive import (
    InputError,
    SourceImage,
    c2f_or_default,
    check_input_dataset,
    check_output,
    copy_models,
    finish_infos,
    gt_info_from_masks,
    is_target,
    mask_of,
    occ_ratio_of,
    occluder_pixels,
    read_image,
    resolve_splits,
    run_command,
    seed_for,
    source_level_bins,
    write_header_last,
    write_image_files,
)
from posecore import records
from posecore.levels import DEFAULT_LEVEL_BINS, level_of
from posecore.records import DatasetInfo, FrameRecord, ObjectRecord

__all__ = [
    "BACKGROUND_BINS",
    "OBJECT_BINS",
    "Cutout",
    "DatasetCutouts",
    "FolderCutouts",
    "NoCutout",
    "OccludeConfig",
    "OccludeSummary",
    "main",
    "occlude_image",
    "occluder_mask_path",
    "run",
]

#: level -> [lo, hi) of each target's occ_ratio (Occluded PASCAL3D+).
OBJECT_BINS: dict[int, tuple[float, float]] = {k: DEFAULT_LEVEL_BINS[k] for k in (1, 2, 3)}
#: level -> [lo, hi) of the image's background occlusion ratio (Occluded PASCAL3D+).
BACKGROUND_BINS: dict[int, tuple[float, float]] = {1: (0.0, 0.2), 2: (0.2, 0.4), 3: (0.4, 0.6)}

#: Aims are drawn inside the bins, this share of the bin width away from each edge.
_AIM_MARGIN = 0.15
#: Bisection steps on an occluder's scale.
_BISECT_STEPS = 12


def occluder_mask_path(scene: Path, im_id: int) -> Path:
    """Where the pasted-occluder mask of an image lives: <scene>/occluder/<im_id:06d>.png."""
    return Path(scene) / "occluder" / f"{int(im_id):06d}.png"


# --------------------------------------------------------------------------- placement


@dataclass
class _Paste:
    """A cut-out placed on the canvas: its region [y0:y0+h, x0:x0+w], mask and colours."""

    y0: int
    x0: int
    mask: np.ndarray
    rgb: np.ndarray
    name: str

    @property
    def window(self) -> tuple[slice, slice]:
        h, w = self.mask.shape
        return slice(self.y0, self.y0 + h), slice(self.x0, self.x0 + w)


def _place(cut: Cutout, z: float, angle: float, centre: np.ndarray, H: int, W: int):
    """`cut` scaled by z, turned by `angle` (radians) about its centre, centred at `centre`
    (u, v) on an (H, W) canvas; None when it misses the canvas."""
    h, w = cut.mask.shape
    c, s = math.cos(angle) * z, math.sin(angle) * z
    A = np.array([[c, -s, 0.0], [s, c, 0.0]])
    pc = np.array([(w - 1) / 2.0, (h - 1) / 2.0])
    A[:, 2] = centre - A[:, :2] @ pc
    corners = np.array([[-0.5, -0.5], [w - 0.5, -0.5], [-0.5, h - 0.5], [w - 0.5, h - 0.5]])
    warped = corners @ A[:, :2].T + A[:, 2]
    x0 = max(0, int(math.floor(warped[:, 0].min())))
    y0 = max(0, int(math.floor(warped[:, 1].min())))
    x1 = min(W, int(math.ceil(warped[:, 0].max())) + 1)
    y1 = min(H, int(math.ceil(warped[:, 1].max())) + 1)
    if x1 <= x0 or y1 <= y0:
        return None
    M = A.copy()
    M[:, 2] -= (x0, y0)
    size = (x1 - x0, y1 - y0)
    alpha = cv2.warpAffine(cut.mask.astype(np.uint8) * 255, M, size, flags=cv2.INTER_LINEAR)
    mask = alpha > 127
    if not mask.any():
        return None
    rgb = cv2.warpAffine(cut.rgb, M, size, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return _Paste(y0, x0, mask, rgb, cut.name)


class _Canvas:
    """Pasted-occluder state of one try and the ratios it gives.

    full: (N, H, W) full masks of the targets; vis: (N, H, W) their visible masks (inside full);
    bg: (H, W) background.
    """

    def __init__(self, rgb: np.ndarray, full: np.ndarray, vis: np.ndarray, bg: np.ndarray):
        self.rgb = rgb.copy()
        self.full, self.vis, self.bg = full, vis, bg
        self.occ = np.zeros(bg.shape, bool)
        self.names: list[str] = []  # the cut-outs pasted, in order
        self.n_full = full.reshape(len(full), -1).sum(1).astype(np.int64)
        self.vis_free = vis.reshape(len(vis), -1).sum(1).astype(np.int64)
        self.n_bg = int(bg.sum())
        self.bg_free = self.n_bg
        # Background cut-outs are centred far from the objects: weight = distance to them^2.
        if bg.all() or not bg.any():
            self.bg_weights = bg.astype(np.float32)
        else:
            self.bg_weights = cv2.distanceTransform(bg.astype(np.uint8), cv2.DIST_L2, 3) ** 2

    def fresh(self) -> _Canvas:
        """A copy with the same masks and no occluder yet."""
        out = copy.copy(self)
        out.rgb = self.rgb.copy()
        out.occ = self.occ.copy()
        out.vis_free = self.vis_free.copy()
        out.names = []
        return out

    def _gains(self, p: _Paste) -> tuple[np.ndarray, int]:
        win = p.window
        new = p.mask & ~self.occ[win]
        gains = (self.vis[(slice(None), *win)] & new).reshape(len(self.vis), -1).sum(1)
        return gains, int((self.bg[win] & new).sum())

    def ratios(self, p: _Paste | None = None) -> tuple[np.ndarray, float]:
        """(occ_ratio (N,), bg_occ_ratio) now, or with paste `p` added."""
        vis_free, bg_free = self.vis_free, self.bg_free
        if p is not None:
            g, gb = self._gains(p)
            vis_free, bg_free = vis_free - g, bg_free - gb
        occ = 1.0 - vis_free / np.maximum(self.n_full, 1)
        bg = 1.0 - bg_free / self.n_bg if self.n_bg else 0.0
        return occ, float(bg)

    def apply(self, p: _Paste) -> None:
        g, gb = self._gains(p)
        self.vis_free = self.vis_free - g
        self.bg_free -= gb
        win = p.window
        self.occ[win] |= p.mask
        self.names.append(p.name)
        self.rgb[win] = np.where(p.mask[..., None], p.rgb, self.rgb[win])


def _bin_distance(x: float, lo: float, hi: float) -> float:
    """0 inside [lo, hi), else the distance to the bin."""
    return 0.0 if lo <= x < hi else (lo - x if x < lo else x - hi + 1e-12)


def _sample_pixel(rng: np.random.Generator, weights: np.ndarray) -> np.ndarray | None:
    """A pixel (u, v) drawn with probability proportional to `weights` (H, W) >= 0."""
    flat = weights.ravel().astype(np.float64)
    total = flat.sum()
    if not total > 0:
        return None
    i = int(np.searchsorted(np.cumsum(flat), rng.uniform(0, total), side="right"))
    i = min(i, flat.size - 1)
    return np.array([i % weights.shape[1], i // weights.shape[1]], dtype=np.float64)


def _interior_weights(mask: np.ndarray, power: float) -> np.ndarray:
    """Distance to the mask's outside (pixels) to the given power; 0 outside the mask."""
    if not mask.any():
        return np.zeros(mask.shape, np.float32)
    dt = cv2.distanceTransform(mask.astype(np.uint8), cv2.DIST_L2, 3)
    return dt**power


@dataclass
class _Candidate:
    """A cut-out with its angle (radians) and centre (u, v): a paste at any scale."""

    cut: Cutout
    angle: float
    centre: np.ndarray
    H: int
    W: int

    def at(self, z: float) -> _Paste | None:
        return _place(self.cut, z, self.angle, self.centre, self.H, self.W)


def _random_candidate(
    rng: np.random.Generator, cuts: _LazyCutouts, exclude: _Exclude, weights: np.ndarray
) -> _Candidate | None:
    """A random cut-out (flipped half the time), angle, and a centre drawn by `weights`."""
    cut = cuts.sample(rng, exclude)
    if rng.integers(0, 2):
        cut = Cutout(cut.rgb[:, ::-1], cut.mask[:, ::-1], cut.name)
    angle = float(rng.uniform(-math.pi, math.pi))
    centre = _sample_pixel(rng, weights)
    if centre is None:
        return None
    return _Candidate(cut, angle, centre, *weights.shape)


def _fit_scale(
    cand: _Candidate, value: Callable[[_Paste], float], aim: float, z_lo: float, z_hi: float
) -> _Paste | None:
    """The paste whose value is nearest `aim` over scales [z_lo, z_hi], by bisection in log
    scale (a covered share grows with the scale); None when every scale misses the canvas."""
    best: tuple[float, _Paste | None] = (math.inf, None)
    lo, hi = math.log(z_lo), math.log(z_hi)
    for _ in range(_BISECT_STEPS):
        mid = 0.5 * (lo + hi)
        paste = cand.at(math.exp(mid))
        r = value(paste) if paste is not None else -math.inf
        if paste is not None and abs(r - aim) < best[0]:
            best = (abs(r - aim), paste)
        lo, hi = (mid, hi) if r < aim else (lo, mid)
    return best[1]


def _largest_safe_scale(
    cand: _Candidate, safe: Callable[[_Paste], bool], z_lo: float, z_hi: float
) -> float | None:
    """The largest scale in [z_lo, z_hi] whose paste is `safe` (bisection; None if none)."""

    def ok(z: float) -> bool:
        p = cand.at(z)
        return p is None or safe(p)

    if not ok(z_lo):
        return None
    if ok(z_hi):
        return z_hi
    a, b = math.log(z_lo), math.log(z_hi)
    for _ in range(_BISECT_STEPS):
        mid = 0.5 * (a + b)
        a, b = (mid, b) if ok(math.exp(mid)) else (a, mid)
    return math.exp(a)


def _target_value(canvas: _Canvas, i: int, p: _Paste) -> float:
    return float(canvas.ratios(p)[0][i])


def _bg_value(canvas: _Canvas, p: _Paste) -> float:
    return canvas.ratios(p)[1]


def _keeps_targets(canvas: _Canvas, occ_now: np.ndarray, hi: float, p: _Paste) -> bool:
    """No target pushed to or past `hi` (one already there gets no more)."""
    occ_p = canvas.ratios(p)[0]
    return bool(np.all((occ_p < hi) | (occ_p <= occ_now)))


@dataclass
class _Try:
    score: float
    canvas: _Canvas
    bg: float


def _one_try(
    rng: np.random.Generator,
    canvas: _Canvas,
    cuts: _LazyCutouts,
    exclude: _Exclude,
    cfg: OccludeConfig,
) -> _Try:
    """One placement of occluders on a fresh canvas, scored by the distance to the bins."""
    lo, hi = OBJECT_BINS[cfg.level]
    blo, bhi = BACKGROUND_BINS[cfg.level]
    margin, bmargin = _AIM_MARGIN * (hi - lo), _AIM_MARGIN * (bhi - blo)
    # Targets first: occluders centred deep inside the still-visible part, each scaled (area
    # 1% to 16x the target's) to an aim inside the bin.
    for i in rng.permutation(len(canvas.full)):
        aim = rng.uniform(lo + margin, hi - margin)
        for _ in range(cfg.max_per_target):
            if canvas.ratios()[0][i] >= lo:
                break
            free = canvas.vis[i] & ~canvas.occ
            cand = _random_candidate(rng, cuts, exclude, _interior_weights(free, 1.0))
            if cand is None:
                break
            z0 = math.sqrt(canvas.n_full[i] / max(cand.cut.pixels, 1))
            paste = _fit_scale(cand, partial(_target_value, canvas, i), aim, 0.1 * z0, 4.0 * z0)
            if paste is not None:
                canvas.apply(paste)
    # Then the background, far from the objects, never pushing a target past its bin.
    bg_aim = rng.uniform(blo + bmargin, bhi - bmargin)
    for _ in range(cfg.max_background):
        occ_now, bg_now = canvas.ratios()
        if bg_now >= bg_aim or canvas.n_bg == 0:
            break
        cand = _random_candidate(rng, cuts, exclude, canvas.bg_weights * (canvas.bg & ~canvas.occ))
        if cand is None:
            break
        z0 = math.sqrt((bg_aim - bg_now) * canvas.n_bg / max(cand.cut.pixels, 1))
        safe = partial(_keeps_targets, canvas, occ_now, hi)
        z_hi = _largest_safe_scale(cand, safe, 0.1 * z0, 4.0 * z0)
        if z_hi is None:
            continue
        paste = _fit_scale(cand, partial(_bg_value, canvas), bg_aim, 0.1 * z0, z_hi)
        if paste is not None:
            canvas.apply(paste)
    occ, bg = canvas.ratios()
    score = sum(_bin_distance(float(r), lo, hi) for r in occ) + _bin_distance(bg, blo, bhi)
    return _Try(score, canvas, bg)


# --------------------------------------------------------------------------- per image


@dataclass
class OccludeConfig:
    """Options of `c2f occlude`."""

    #: occlusion level 1, 2 or 3 (bins: OBJECT_BINS, BACKGROUND_BINS).
    level: int
    #: base seed; each image's seed derives from it, the level and the image's identity.
    seed: int = 0
    #: tries per image (the best is kept).
    tries: int = 20
    #: cut-outs per target per try.
    max_per_target: int = 3
    #: background cut-outs per try.
    max_background: int = 6
    #: cut-outs with fewer opaque pixels are not used.
    min_cutout_pixels: int = 64
    #: splits to process (None: all).
    splits: list[str] | None = None

    def validate(self) -> None:
        if self.level not in (1, 2, 3):
            raise InputError(f"--level: expected 1, 2 or 3, got {self.level!r}")
        for arg, v, least in (
            ("--tries", self.tries, 1),
            ("max_per_target", self.max_per_target, 1),
            ("max_background", self.max_background, 0),
            ("min_cutout_pixels", self.min_cutout_pixels, 1),
            ("--seed", self.seed, 0),
        ):
            if int(v) != v or v < least:
                raise InputError(f"{arg}: expected an integer >= {least}, got {v!r}")

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass
class OccludedImage:
    """The result for one image: new rgb, occluder mask, new visible masks, ratios."""

    rgb: np.ndarray
    occluder: np.ndarray
    masks_visib: list[np.ndarray | None] | None
    targets: list[int]
    bg_occ_ratio: float
    tries: int
    seed: int
    cutouts: list[str]


def occlude_image(
    src: SourceImage, info: DatasetInfo, cuts: _LazyCutouts, cfg: OccludeConfig, seed: int
) -> OccludedImage:
    """Paste occluders on one image (the best of cfg.tries tries; see the module docstring)."""
    img = src.image
    H, W = img.height, img.width
    rng = np.random.default_rng(seed)
    full_masks = img.masks if img.masks is not None else [None] * img.n_objects
    vis_masks = img.masks_visib if img.masks_visib is not None else [None] * img.n_objects
    targets, full_list, vis_list = [], [], []
    objects = np.zeros((H, W), bool)
    for i, o in enumerate(src.frame.objects):
        f, v = full_masks[i], vis_masks[i]
        m = f if f is not None else v
        if m is not None:
            objects |= m
        if is_target(o) and f is not None and v is not None and f.any():
            targets.append(i)
            full_list.append(f)
            vis_list.append(v & f)
    empty = np.zeros((0, H, W), bool)
    full = np.stack(full_list) if targets else empty
    vis = np.stack(vis_list) if targets else empty
    base = _Canvas(img.rgb, full, vis, ~objects)
    categories = frozenset(c2f_or_default(o, info).category for o in src.frame.objects)
    exclude = _Exclude((src.split, src.scene_id, src.frame.im_id), categories)
    # Pasting only adds occlusion: a target already past its bin stays there, which bounds
    # the best reachable score; stop as soon as a try reaches it.
    _, hi = OBJECT_BINS[cfg.level]
    floor = sum(_bin_distance(float(r), -math.inf, hi) for r in base.ratios()[0])
    best: _Try | None = None
    n_tries = 0
    for _ in range(cfg.tries):
        n_tries += 1
        t = _one_try(rng, base.fresh(), cuts, exclude, cfg)
        if best is None or t.score < best.score:
            best = t
        if best.score <= floor + 1e-9:
            break
    assert best is not None
    occ = best.canvas.occ
    new_vis = (
        None
        if img.masks_visib is None
        else [None if v is None else v & ~occ for v in img.masks_visib]
    )
    return OccludedImage(
        best.canvas.rgb, occ, new_vis, targets, best.bg, n_tries, seed, list(best.canvas.names)
    )


@dataclass
class OccludeSummary:
    """What one run did."""

    level: int
    images: int = 0
    targets: int = 0
    targets_in_bin: int = 0
    images_bg_in_bin: int = 0
    not_measurable: int = 0
    failed: list[str] = field(default_factory=list)
    failed_scenes: list[str] = field(default_factory=list)
    seconds: float = 0.0

    def format(self) -> str:
        lo, hi = OBJECT_BINS[self.level]
        blo, bhi = BACKGROUND_BINS[self.level]
        lines = [
            f"c2f occlude --level {self.level}: {self.images} image(s), {self.targets} target(s) "
            f"in {self.seconds:.1f} s",
            f"  {self.targets_in_bin}/{self.targets} target(s) with occ_ratio in "
            f"[{lo:.1f}, {hi:.1f}); {self.images_bg_in_bin}/{self.images} image(s) with "
            f"bg_occ_ratio in [{blo:.1f}, {bhi:.1f})",
        ]
        if self.failed:
            lines.append(
                f"  {len(self.failed)} target(s) kept outside their bin (measured level "
                f"written): {', '.join(self.failed[:5])}{' ...' if len(self.failed) > 5 else ''}"
            )
        if self.not_measurable:
            lines.append(
                f"  {self.not_measurable} target(s) without masks (or none in the image): "
                "not occluded"
            )
        for msg in self.failed_scenes[:10]:
            lines.append(f"  scene skipped: {msg}")
        return "\n".join(lines)


def occluded_depth(depth: np.ndarray | None, res: OccludedImage) -> np.ndarray | None:
    """The depth (H, W) metres of an occluded image: the source's, and 0 (no depth) under the
    pasted occluders, whose surfaces (2D cut-outs) have none. Exact wherever it is not 0:
    the camera and the scene behind the pastes are the source's. None without source depth."""
    if depth is None:
        return None
    return np.where(res.occluder, np.float32(0.0), depth).astype(np.float32)


def _objects_after(
    src: SourceImage,
    res: OccludedImage,
    info: DatasetInfo,
    level: int,
    level_bins: dict[int, tuple[float, float]],
) -> list[ObjectRecord]:
    img = src.image
    lo, hi = OBJECT_BINS[level]
    blo, bhi = BACKGROUND_BINS[level]
    objs = []
    for j, o in enumerate(src.frame.objects):
        c = copy.deepcopy(c2f_or_default(o, info))
        full = mask_of(img.masks, j)
        vis_old = mask_of(img.masks_visib, j)
        vis = mask_of(res.masks_visib, j)
        gt_info = o.info
        meta: dict[str, Any] = {
            "level": level,
            "bg_occ_ratio": res.bg_occ_ratio,
            "bg_in_bin": bool(blo <= res.bg_occ_ratio < bhi),
            "seed": res.seed,
            "tries": res.tries,
            "cutouts": res.cutouts,
        }
        if full is not None and vis is not None and vis_old is not None:
            gt_info = gt_info_from_masks(full, vis)
            c.occ_ratio = occ_ratio_of(full, vis)
            c.level = None if c.occ_ratio is None else level_of(c.occ_ratio, level_bins)
            n_full = int(full.sum())
            pasted = int((full & vis_old & res.occluder).sum())
            meta["pasted_ratio"] = pasted / n_full if n_full else None
            if img.masks is not None and res.masks_visib is not None:
                c.occluders = occluder_pixels(j, img.masks, res.masks_visib)
            if j in res.targets:
                meta["in_bin"] = bool(c.occ_ratio is not None and lo <= c.occ_ratio < hi)
        c.extra = dict(c.extra)
        c.extra["occlude"] = meta
        objs.append(ObjectRecord(o.obj_id, o.cam_from_obj, gt_info, c))
    return objs


def _occlude_scene(
    scene: Path,
    out: Path,
    split: str,
    info: DatasetInfo,
    cfg: OccludeConfig,
    cuts: _LazyCutouts,
    summary: OccludeSummary,
) -> None:
    frames = records.read_scene_labels(scene)
    new_frames: list[FrameRecord] = []
    with records.scene_transaction(records.scene_dir(out, split, int(scene.name))) as tmp:
        for frame in frames:
            src = read_image(split, scene, frame)
            seed = seed_for(cfg.seed, "occlude", cfg.level, split, src.scene_id, frame.im_id)
            res = occlude_image(src, info, cuts, cfg, seed)
            objs = _objects_after(src, res, info, cfg.level, source_level_bins(info))
            image = dataclasses.replace(src.image, rgb=res.rgb, masks_visib=res.masks_visib)
            write_image_files(tmp, frame.im_id, image, src.ext, occluded_depth(src.depth, res))
            records.write_mask(occluder_mask_path(tmp, frame.im_id), res.occluder)
            camera = records.CameraRecord(
                frame.camera.K.copy(), frame.camera.depth_scale, frame.camera.world_from_cam
            )
            new_frames.append(FrameRecord(frame.im_id, camera, objs))
            summary.images += 1
            lo, hi = OBJECT_BINS[cfg.level]
            blo, bhi = BACKGROUND_BINS[cfg.level]
            summary.images_bg_in_bin += int(blo <= res.bg_occ_ratio < bhi)
            for j, o in enumerate(src.frame.objects):
                if not is_target(o):
                    continue
                if j not in res.targets:
                    summary.not_measurable += 1
                    continue
                summary.targets += 1
                r = objs[j].c2f.occ_ratio if objs[j].c2f else None
                if r is not None and lo <= r < hi:
                    summary.targets_in_bin += 1
                else:
                    summary.failed.append(f"{split}/{scene.name}/{frame.im_id}_{j}")
        finish_infos(new_frames)
        records.write_scene_labels(tmp, new_frames)


def run(
    src: str | Path,
    out: str | Path,
    cfg: OccludeConfig,
    occluders: str | Path | None = None,
    overwrite: bool = False,
    progress: bool = True,
) -> OccludeSummary:
    """Write the occluded copy of dataset `src` to `out` (inputs checked first: InputError)."""
    t0 = time.perf_counter()
    src, out = Path(src), Path(out)
    cfg.validate()
    info = check_input_dataset(src)
    splits = resolve_splits(src, cfg.splits)
    check_output(src, out, overwrite, datasets=[("--occluders", occluders)])
    try:
        cuts: _LazyCutouts = (
            FolderCutouts(occluders, cfg.min_cutout_pixels)
            if occluders is not None
            else DatasetCutouts(src, splits, info, cfg.min_cutout_pixels)
        )
    except ValueError as exc:
        raise InputError(f"--occluders: {exc}") from None
    summary = OccludeSummary(cfg.level)
    out.mkdir(parents=True, exist_ok=True)
    copy_models(src, out)
    for split in splits:
        scenes = records.list_scenes(src, split)
        desc = f"occlude L{cfg.level} {split}"
        for scene in tqdm(scenes, desc=desc, unit="scene", disable=not progress):
            try:
                _occlude_scene(scene, out, split, info, cfg, cuts, summary)
            except (records.RecordError, OSError, NoCutout) as exc:
                warnings.warn(f"skipping scene {scene}: {exc}", stacklevel=1)
                summary.failed_scenes.append(f"{scene}: {exc}")
    config = {**cfg.to_dict(), "occluders": str(occluders) if occluders else "dataset"}
    # mask/ is copied, mask_visib/ recomputed for every object that has one, depth kept where
    # the source has it (occluded_depth).
    written = records.IMAGE_FILES
    write_header_last(out, src, info, f"occlude-l{cfg.level}", config, cfg.seed, written)
    summary.seconds = time.perf_counter() - t0
    return summary


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="c2f occlude",
        description="2D occlusion stress set (Occluded PASCAL3D+ protocol): paste occluder "
        "cut-outs so every target's occlusion and the background share land in the level's "
        "bins.",
    )
    p.add_argument("--in", dest="src", metavar="DIR", required=True, help="input dataset folder")
    p.add_argument(
        "--out", metavar="DIR", required=True, help="output dataset folder (new or empty)"
    )
    p.add_argument(
        "--level",
        type=int,
        required=True,
        choices=(1, 2, 3),
        help="1: 20-40%% of each target occluded (background 0-20%%), 2: 40-60%% (20-40%%), "
        "3: 60-80%% (40-60%%)",
    )
    p.add_argument(
        "--occluders",
        help="folder of RGBA PNG cut-outs (alpha = occluder); default: objects of the "
        "dataset's other images, cut with their visible masks",
    )
    p.add_argument("--seed", type=int, default=0, help="base seed (default 0)")
    p.add_argument("--tries", type=int, default=20, help="tries per image (default 20)")
    p.add_argument("--split", action="append", help="split to process (repeatable; default: all)")
    p.add_argument("--overwrite", action="store_true", help="write into a non-empty --out")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


def main(argv: list[str] | None = None) -> int:
    """`c2f occlude ...`; returns the exit code (datasets.derive.run_command)."""
    return run_command("occlude", _parser(), argv, _occlude)


def _occlude(args: argparse.Namespace):
    cfg = OccludeConfig(level=args.level, seed=args.seed, tries=args.tries, splits=args.split)
    return run(args.src, args.out, cfg, args.occluders, args.overwrite, progress=not args.quiet)
