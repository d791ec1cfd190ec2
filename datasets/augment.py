"""`c2f augment`: scale augmentation with texture padding (paper: scale-invariant features;
docs/method.md section 3).

For each labelled target object of each image, K object-centred copies are written (default
14): copy k shows the object as it would look at a target distance drawn uniformly in the k-th
of K equal bins of a distance range. Each copy is `posecore.imageops.scale_augment(...,
exact=True)`: the content is scaled by 1/s (s = target distance / source distance), the
object's origin pixel moves to the canvas centre, the uncovered canvas is filled with a random
texture, and the copy's camera is the source's zoomed by 1/s (K' = A K for the pixel map A:
fx' = fx / s, principal point moved with the content) while every pose is kept. So every label
of every object in the copy is exact, however far the object is from the target. (Keeping K
and moving each pose through its viewpoint to d * s instead, as the on-the-fly training
augmentation does for its one target, is only approximate and throws the labels of objects
far from the target far off their pixels: enlarged copies had neighbours with model IoU 0.)
Under the source's focal the target is at the drawn distance (d f / f' = d s); under the
copy's own focal, at the drawn reference distance or apparent size, exactly.

A copy knows each silhouette only to half a source pixel (1 / (2 s) of its own pixels): an
object whose resampled full mask is too coarse to agree with its exact label
(`posecore.imageops.mask_fidelity` below `MIN_MASK_FIDELITY`, c2f check's IoU threshold: thin
parts, slivers at the border and small objects, the more so the more a copy enlarges) keeps
its masks but loses its label in that copy (unlabelled, its augment record says
`label_dropped`); a copy whose target would lose it is not made. An object whose full mask
is empty in the copy (mask_fidelity 1.0: nothing to judge) keeps its label only where c2f
check's own projection test accepts it (`datasets.derived_labels.ProjectionTest`, check's one
definition), else is dropped the same way: a silhouette resampled off the canvas whose model
still reaches into the frame (model IoU 0) loses its label, a neighbour moved wholly off the
canvas (empty mask, empty projection) keeps its exact one. A copy whose target has more than
MAX_TARGET_TRUNCATION of its silhouette out of frame (its estimated trunc_ratio) is not made
either. All are counted in the summary.

The distance range is camera-independent, in one of two forms:

* `--range A,B`: reference distances, i.e. distances as they would be under a camera of focal
  `--ref-focal` (default 3000 px, PASCAL3D+'s): d = d_ref * f / ref_focal with f = sqrt(fx fy)
  of the image, in the dataset's length units. The default (4,32, the reference's setting) for
  datasets in PASCAL3D+ / ObjectNet3D CAD units, the only ones it fits: on a metric synthetic
  set it puts every target at a quarter to two metres, more than half out of frame.
* `--size-range A,B`: apparent sizes, a = f D / (d W): the category cuboid's diameter D
  (dataset.json) seen at distance d, over the image width W (the definition `c2f synth` uses
  for apparent_size); independent of camera, length unit and category. Distances
  d = f D / (a W) for a in [A, B]; the bins are equal in distance, as in the reference. The
  default (DEFAULT_SIZE_RANGE, 0.1,0.8) for datasets in metres.

Output: a dataset in our format; dataset.json is the input's with this command as generator
(resolved options, seed, source, the level bins used) and `files` the input's;
models/ are hard-linked (or copied). Output scene ids are the input's; images are numbered 0,
1, ... per scene in the order (source image, target, bin). Each copy's scene_gt_c2f entries
carry `augment` {src_split, src_scene_id, src_im_id, src_gt_id, target_gt_id, bin, distance
(the target's, under the source's K), s, seed, center}; the copy is regenerated alone from its
seed (distances from the object's seed, the texture from [seed, bin]). Depth, where the source
has it, is kept exact (`zoom_depth`: a change of camera keeps each surface's planar depth; 0
over the texture fill). Masks are resampled with the image (posecore.imageops, by coverage);
scene_gt_info, occ_ratio, level (in the bins the source recorded) and occluders are recomputed
from them; trunc_ratio is estimated from the source's (the part of the silhouette outside the
source image counts as outside).
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import math
import time
import warnings
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from datasets.check import MIN_IOU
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
    parse_pair,
    read_image,
    refuse_overlaps,
    resolve_splits,
    run_command,
    seed_for,
    source_level_bins,
    write_header_last,
    write_image_files,
)
from datasets.derived_labels import ProjectionTest
from datasets.user_assets import check_image_files, image_files
from posecore import pascal3d, records
from posecore.cuboid import diagonal
from posecore.imageops import LabelledImage, mask_fidelity, scale_augment, stratified_uniform
from posecore.levels import level_of
from posecore.pascal3d import PASCAL3D_VIEWPORT
from posecore.records import DatasetInfo, FrameRecord, GTInfo, ObjectRecord
from posecore.textures import TextureSource

__all__ = ["MIN_MASK_FIDELITY", "AugmentConfig", "AugmentSummary", "distance_bounds", "main", "run"]

#: An object's label is kept in a copy only where the estimated IoU of its resampled full mask
#: with its true silhouette (posecore.imageops.mask_fidelity) reaches c2f check's threshold.
MIN_MASK_FIDELITY = MIN_IOU
#: The reference's distance range (PASCAL3D+ CAD units at focal 3000 px), the default for
#: datasets in CAD units.
REFERENCE_RANGE = (4.0, 32.0)
CAD_UNITS = ("pascal3d_cad_unit", "objectnet3d_cad_unit")
#: The default apparent sizes (cuboid diameter over image width) of datasets in metres: the
#: reference's 8:1 ratio of distances, the largest copy's cuboid diagonal within the width.
DEFAULT_SIZE_RANGE = (0.1, 0.8)
#: A copy whose target has more than this share of its silhouette outside the frame
#: (trunc_ratio, estimated from the source's) is not made: it would teach mostly texture.
MAX_TARGET_TRUNCATION = 0.5
#: Why a label or a copy is dropped (summary lines).
_COARSE = "full mask too coarse after resampling (mask_fidelity < MIN_MASK_FIDELITY)"
_OFF_MASK = "the label does not project onto its full mask in the copy (c2f check's test)"
_TRUNCATED = (
    f"the target more than {MAX_TARGET_TRUNCATION:.0%} out of frame (a --range or --size-range "
    "too near for the dataset's units and cameras?)"
)


@dataclass
class AugmentConfig:
    """Options of `c2f augment` (see the module docstring for the range definitions)."""

    #: copies per labelled target object: one per equal bin of the distance range.
    scales: int = 14
    #: reference distances [A, B] (length units, at focal `ref_focal`); None: by the dataset's
    #: length unit (`resolve_range`).
    distance_range: tuple[float, float] | None = None
    #: apparent sizes [A, B] (cuboid diameter over image width); replaces distance_range.
    size_range: tuple[float, float] | None = None
    #: the focal (pixels) at which distance_range is expressed (PASCAL3D+: 3000).
    ref_focal: float = PASCAL3D_VIEWPORT
    #: move the object's origin pixel to the canvas centre (object-centred copies).
    center: bool = True
    #: base seed; each object's seed derives from it and the object's identity.
    seed: int = 0
    #: splits to process (None: all).
    splits: list[str] | None = None

    def validate(self) -> None:
        if int(self.scales) != self.scales or self.scales < 1:
            raise InputError(f"--scales: expected an integer >= 1, got {self.scales!r}")
        if not math.isfinite(self.ref_focal) or self.ref_focal <= 0:
            raise InputError(f"--ref-focal: expected a value > 0, got {self.ref_focal!r}")
        for arg, pair in (("--range", self.distance_range), ("--size-range", self.size_range)):
            if pair is not None and not (0 < pair[0] < pair[1] and math.isfinite(pair[1])):
                raise InputError(f"{arg}: expected 0 < A < B, got {pair!r}")
        if self.seed < 0:
            raise InputError(f"--seed: expected an integer >= 0, got {self.seed!r}")
        if self.distance_range is not None and self.size_range is not None:
            raise InputError("--range, --size-range: expected one of them, got both")

    def resolve_range(self, length_unit: str) -> AugmentConfig:
        """This config with its distance range made explicit: without either range, the
        reference's `--range 4,32` at `--ref-focal 3000` for a dataset in PASCAL3D+ /
        ObjectNet3D CAD units (the setting it was chosen for), else (metres: synthetic and
        BOP sets, whose objects at 4-32 x f / 3000 m would fill far more than the frame)
        `--size-range` DEFAULT_SIZE_RANGE, apparent sizes independent of unit and camera."""
        if self.distance_range is not None or self.size_range is not None:
            return self
        if length_unit in CAD_UNITS:
            return dataclasses.replace(self, distance_range=REFERENCE_RANGE)
        return dataclasses.replace(self, size_range=DEFAULT_SIZE_RANGE)

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        for k in ("distance_range", "size_range"):
            if d[k] is not None:
                d[k] = [float(x) for x in d[k]]
        return d


@dataclass
class AugmentSummary:
    """What one run did."""

    images: int = 0
    targets: int = 0
    copies: int = 0
    scenes_written: int = 0
    skipped_objects: Counter = field(default_factory=Counter)
    #: copies not made, by reason.
    skipped_copies: Counter = field(default_factory=Counter)
    #: labels of non-target objects dropped in copies (the objects kept unlabelled): masks too
    #: coarse, and labels that c2f check's projection test refuses in the copy.
    dropped_labels: int = 0
    dropped_off_mask: int = 0
    failed_scenes: list[str] = field(default_factory=list)
    seconds: float = 0.0

    @property
    def nothing_written(self) -> bool:
        """Targets were found but every copy was dropped: a failed run (exit 1; the reasons
        are in the summary), not a dataset to train on."""
        return self.targets > 0 and self.copies == 0

    def format(self) -> str:
        lines = [
            f"c2f augment: {self.copies} copies of {self.targets} target object(s) from "
            f"{self.images} image(s), {self.scenes_written} scene(s) written "
            f"in {self.seconds:.1f} s"
        ]
        for reason, n in self.skipped_objects.most_common():
            lines.append(f"  {n} object(s) not augmented: {reason}")
        for reason, n in self.skipped_copies.most_common():
            lines.append(f"  {n} copies not made: {reason}")
        if self.dropped_labels:
            lines.append(
                f"  {self.dropped_labels} label(s) of other objects dropped in copies (kept "
                f"unlabelled, with their masks): {_COARSE}"
            )
        if self.dropped_off_mask:
            lines.append(
                f"  {self.dropped_off_mask} label(s) of other objects dropped in copies (kept "
                f"unlabelled, with their masks): {_OFF_MASK}"
            )
        if self.nothing_written:
            lines.append("  no copy of any target was made: nothing to train on")
        for msg in self.failed_scenes[:10]:
            lines.append(f"  scene skipped: {msg}")
        if len(self.failed_scenes) > 10:
            lines.append(f"  ... and {len(self.failed_scenes) - 10} more scene(s) skipped")
        return "\n".join(lines)


class _NothingToWrite(Exception):
    """A scene without any labelled target: no output scene (its transaction is dropped)."""


def image_focal(K: np.ndarray) -> float:
    """One focal length (pixels) of a camera: sqrt(fx fy)."""
    return float(math.sqrt(K[0, 0] * K[1, 1]))


def distance_bounds(
    cfg: AugmentConfig, K: np.ndarray, width: int, diameter: float | None
) -> tuple[float, float]:
    """Target distance range (length units) for an object in an image with K (3, 3).

    Args:
        width: image width (pixels), for size_range.
        diameter: the category cuboid's diameter (length units), for size_range.
    """
    f = image_focal(K)
    if cfg.size_range is None:
        if cfg.distance_range is None:
            raise ValueError("cfg: no range (AugmentConfig.resolve_range first)")
        lo, hi = cfg.distance_range
        return lo * f / cfg.ref_focal, hi * f / cfg.ref_focal
    if diameter is None or not diameter > 0:
        raise ValueError("diameter: the category has no cuboid in dataset.json")
    a_lo, a_hi = cfg.size_range
    return f * diameter / (a_hi * width), f * diameter / (a_lo * width)


def _category_diameters(info: DatasetInfo) -> dict[str, float]:
    return {name: diagonal(c.cuboid_lower, c.cuboid_upper) for name, c in info.categories.items()}


def _map_bbox(
    bbox: list[int], s: float, src: np.ndarray, dst: np.ndarray, W: int, H: int
) -> list[int]:
    """A BOP bbox [x, y, w, h] through u' = dst + (u - src) / s, clipped to the image."""
    if bbox[2] <= 0 or bbox[3] <= 0:
        return [-1, -1, -1, -1]
    out = []
    for axis, n in ((0, W), (1, H)):
        # The box spans pixel edges [x - 0.5, x + w - 0.5]; keep the pixels whose centres
        # fall inside its image.
        e0 = dst[axis] + (bbox[axis] - 0.5 - src[axis]) / s
        e1 = dst[axis] + (bbox[axis] + bbox[axis + 2] - 0.5 - src[axis]) / s
        a, b = max(0, math.ceil(e0)), min(n - 1, math.floor(e1))
        if a > b:
            return [-1, -1, -1, -1]
        out.append((a, b))
    (x0, x1), (y0, y1) = out
    return [x0, y0, x1 - x0 + 1, y1 - y0 + 1]


def _copy_objects(
    src: SourceImage,
    out: LabelledImage,
    info: DatasetInfo,
    s: float,
    src_uv: np.ndarray,
    dst_uv: np.ndarray,
    meta: dict[str, Any],
    level_bins: dict[int, tuple[float, float]],
) -> list[ObjectRecord]:
    """The object records of one copy (labels, per-object figures, provenance)."""
    objs = []
    masks_complete = out.masks is not None and out.masks_visib is not None
    for j, o in enumerate(src.frame.objects):
        T = out.cam_from_obj[j]
        c = copy.deepcopy(c2f_or_default(o, info))
        c.viewpoint = pascal3d.from_cam_from_obj(T, out.K) if T is not None else None
        full, vis = mask_of(out.masks, j), mask_of(out.masks_visib, j)
        gt_info: GTInfo | None = None
        if full is not None and vis is not None:
            gt_info = gt_info_from_masks(full, vis)
            c.occ_ratio = occ_ratio_of(full, vis)
            c.level = None if c.occ_ratio is None else level_of(c.occ_ratio, level_bins)
            c.trunc_ratio = _truncation(src, j, full, s, info)
            if masks_complete:
                assert out.masks is not None and out.masks_visib is not None
                c.occluders = occluder_pixels(j, out.masks, out.masks_visib)
        elif o.info is not None:
            # No masks to measure: move the boxes, scale the pixel counts (estimates).
            area = 1.0 / (s * s)
            gt_info = GTInfo(
                bbox_obj=_map_bbox(o.info.bbox_obj, s, src_uv, dst_uv, out.width, out.height),
                bbox_visib=_map_bbox(o.info.bbox_visib, s, src_uv, dst_uv, out.width, out.height),
                px_count_all=int(round(o.info.px_count_all * area)),
                px_count_valid=int(round(o.info.px_count_valid * area)),
                px_count_visib=int(round(o.info.px_count_visib * area)),
                visib_fract=o.info.visib_fract,
            )
            c.trunc_ratio = None
            c.occluders = {k: int(round(v * area)) for k, v in c.occluders.items()}
        c.extra = dict(c.extra)
        c.extra["augment"] = {**meta, "src_gt_id": j}
        if T is None and o.cam_from_obj is not None:
            c.extra["augment"]["label_dropped"] = True
        objs.append(ObjectRecord(o.obj_id, T, gt_info, c))
    return objs


def zoom_depth(depth: np.ndarray, s: float, src_uv: np.ndarray, dst_uv: np.ndarray) -> np.ndarray:
    """The depth (H, W) metres of a copy made by `posecore.imageops.zoom` with the same s,
    src_uv, dst_uv (the copy's K' = A K, poses kept).

    Planar depth is a camera-frame Z, which a change of intrinsics keeps: a copy pixel u' sees
    the surface its pre-image u = src + s (u' - dst) saw in the source, at the same depth. So
    each copy pixel takes the depth of the source pixel nearest its pre-image (the pixel the
    copy's masks and rgb are sampled around; nearest, never blended, so no depth between a
    foreground and a background surface is made up), and 0 (no depth) where the pre-image is
    outside the source image (the texture fill).
    """
    H, W = depth.shape
    off = np.asarray(src_uv, np.float64) - s * np.asarray(dst_uv, np.float64)
    out = np.zeros_like(depth)
    idx = []
    for n, o in ((H, off[1]), (W, off[0])):
        i = np.floor(s * np.arange(n, dtype=np.float64) + o + 0.5).astype(np.int64)
        idx.append((i, (i >= 0) & (i < n)))
    (ri, rv), (ci, cv) = idx
    out[np.ix_(rv, cv)] = depth[np.ix_(ri[rv], ci[cv])]
    return out


def _drop_failing_labels(
    img: LabelledImage, objects: list[ObjectRecord], info: DatasetInfo, test: ProjectionTest
) -> tuple[LabelledImage, list[int]]:
    """`img` without the labels of objects whose full mask is empty in the copy and that c2f
    check's projection test refuses (datasets.derived_labels: the model still reaches into
    the frame), and their indices; masks kept. A non-empty mask was judged by its fidelity
    (`_drop_coarse_labels`); check's test costs a rasterization per object (0.1 s at
    192 x 144), so it runs where the estimate cannot judge: on empty masks."""
    if img.masks is None:
        return img, []
    poses = list(img.cam_from_obj)
    dropped = []
    for j, (T, m) in enumerate(zip(poses, img.masks, strict=True)):
        o = objects[j]
        if T is not None and m is not None and not m.any():
            if not test.passes(o.obj_id, c2f_or_default(o, info), T, img.K, m):
                poses[j] = None
                dropped.append(j)
    if not dropped:
        return img, []
    return dataclasses.replace(img, cam_from_obj=poses), dropped


def _truncation(
    src: SourceImage, j: int, full: np.ndarray | None, s: float, info: DatasetInfo
) -> float | None:
    """Estimated trunc_ratio of object j in a copy with distance factor s whose full mask is
    `full`: the share of its whole silhouette (the source's in-image pixels over 1 - the
    source's trunc_ratio, scaled by 1 / s^2) outside the copy; None when unknown."""
    src_full = mask_of(src.image.masks, j)
    n_src = int(src_full.sum()) if src_full is not None else 0
    trunc = c2f_or_default(src.frame.objects[j], info).trunc_ratio
    if full is None or trunc is None or not trunc < 1.0 or not n_src:
        return None
    total = n_src / (1.0 - trunc) / (s * s)
    return float(min(1.0, max(0.0, 1.0 - int(full.sum()) / total)))


def _drop_coarse_labels(img: LabelledImage, s: float) -> tuple[LabelledImage, list[int]]:
    """`img` without the labels of objects whose full mask is too coarse after resampling
    with distance factor s (MIN_MASK_FIDELITY), and their indices. Masks are kept: they are
    still the best account of where the object's pixels are."""
    if img.masks is None:
        return img, []
    poses = list(img.cam_from_obj)
    dropped = []
    for j, (T, m) in enumerate(zip(poses, img.masks, strict=True)):
        if T is not None and m is not None and mask_fidelity(m, s) < MIN_MASK_FIDELITY:
            poses[j] = None
            dropped.append(j)
    if not dropped:
        return img, []
    return dataclasses.replace(img, cam_from_obj=poses), dropped


def augment_image(
    src: SourceImage,
    info: DatasetInfo,
    cfg: AugmentConfig,
    textures: TextureSource,
    summary: AugmentSummary,
    test: ProjectionTest,
) -> list[tuple[LabelledImage, list[ObjectRecord], np.ndarray | None]]:
    """All copies of one source image: [(copy, its object records, its depth (H, W) metres or
    None when the source has none)], in (target, bin) order. `cfg` has its range resolved
    (AugmentConfig.resolve_range); `test` is c2f check's projection test on the dataset."""
    img = src.image
    diameters = _category_diameters(info)
    level_bins = source_level_bins(info)
    out = []
    for gt_id, o in enumerate(src.frame.objects):
        if not is_target(o):
            continue
        if o.cam_from_obj is None:
            summary.skipped_objects["unlabelled"] += 1
            continue
        T = o.cam_from_obj
        if T[2, 3] <= 0:
            summary.skipped_objects["origin behind the camera"] += 1
            continue
        category = c2f_or_default(o, info).category
        try:
            lo, hi = distance_bounds(cfg, img.K, img.width, diameters.get(category))
        except ValueError:
            summary.skipped_objects[f"category {category!r} has no cuboid"] += 1
            continue
        summary.targets += 1
        seed = seed_for(cfg.seed, src.split, src.scene_id, src.frame.im_id, gt_id)
        distances = stratified_uniform(np.random.default_rng(seed), lo, hi, cfg.scales)
        d = float(np.linalg.norm(T[:3, 3]))
        src_uv = (img.K @ T[:3, 3])[:2] / T[2, 3]
        dst_uv = np.array([(img.width - 1) / 2.0, (img.height - 1) / 2.0]) if cfg.center else src_uv
        for k, dist in enumerate(distances):
            texture = textures.sample(np.random.default_rng([seed, k]), img.height, img.width)
            try:
                aug = scale_augment(img, gt_id, float(dist), texture, center=cfg.center, exact=True)
            except ValueError as exc:  # not expected: the target was checked above
                summary.skipped_copies[f"failed ({exc})"] += 1
                continue
            s = float(dist) / d
            aug, dropped = _drop_coarse_labels(aug, s)
            if gt_id in dropped:
                summary.skipped_copies[f"the target's {_COARSE}"] += 1
                continue
            trunc = _truncation(src, gt_id, mask_of(aug.masks, gt_id), s, info)
            if trunc is not None and trunc > MAX_TARGET_TRUNCATION:
                summary.skipped_copies[_TRUNCATED] += 1
                continue
            aug, off_mask = _drop_failing_labels(aug, src.frame.objects, info, test)
            if gt_id in off_mask:
                summary.skipped_copies[f"{_OFF_MASK} for the target"] += 1
                continue
            meta = {
                "src_split": src.split,
                "src_scene_id": src.scene_id,
                "src_im_id": src.frame.im_id,
                "target_gt_id": gt_id,
                "bin": k,
                "distance": float(dist),
                "s": s,
                "seed": seed,
                "center": cfg.center,
            }
            objs = _copy_objects(src, aug, info, s, src_uv, dst_uv, meta, level_bins)
            summary.dropped_labels += len(dropped)
            summary.dropped_off_mask += len(off_mask)
            depth = None if src.depth is None else zoom_depth(src.depth, s, src_uv, dst_uv)
            out.append((aug, objs, depth))
    return out


def run(
    src: str | Path,
    out: str | Path,
    cfg: AugmentConfig,
    textures: TextureSource,
    overwrite: bool = False,
    progress: bool = True,
) -> AugmentSummary:
    """Write the augmented dataset of `src` to `out` (checks inputs first: InputError)."""
    t0 = time.perf_counter()
    src, out = Path(src), Path(out)
    cfg.validate()
    info = check_input_dataset(src)
    cfg = cfg.resolve_range(info.length_unit)
    splits = resolve_splits(src, cfg.splits)
    check_output(src, out, overwrite)
    if cfg.size_range is not None:
        for name, c in info.categories.items():
            if not np.all(np.subtract(c.cuboid_upper, c.cuboid_lower) > 0):
                raise InputError(f"--size-range: category {name!r} has an empty cuboid")
    summary = AugmentSummary()
    test = ProjectionTest(src, info)
    out.mkdir(parents=True, exist_ok=True)
    copy_models(src, out)
    for split in splits:
        scenes = records.list_scenes(src, split)
        for scene in tqdm(scenes, desc=f"augment {split}", unit="scene", disable=not progress):
            try:
                n = _augment_scene(scene, out, split, info, cfg, textures, summary, test)
            except (records.RecordError, OSError) as exc:
                warnings.warn(f"skipping scene {scene}: {exc}", stacklevel=1)
                summary.failed_scenes.append(f"{scene}: {exc}")
                continue
            if n:
                summary.scenes_written += 1
                summary.copies += n
    config = {**cfg.to_dict(), "textures": textures.description}
    # Depth too, wherever the source has it (zoom_depth: a change of camera keeps it exact).
    written = records.IMAGE_FILES
    write_header_last(out, src, info, "augment", config, cfg.seed, written)
    summary.seconds = time.perf_counter() - t0
    return summary


def _augment_scene(
    scene: Path,
    out: Path,
    split: str,
    info: DatasetInfo,
    cfg: AugmentConfig,
    textures: TextureSource,
    summary: AugmentSummary,
    test: ProjectionTest,
) -> int:
    """Write the copies of one input scene as one output scene, atomically; returns how many
    images it holds (0: no labelled target, nothing written)."""
    frames = records.read_scene_labels(scene)
    new_frames: list[FrameRecord] = []
    try:
        with records.scene_transaction(records.scene_dir(out, split, int(scene.name))) as tmp:
            for frame in frames:
                source = read_image(split, scene, frame)
                summary.images += 1
                copies = augment_image(source, info, cfg, textures, summary, test)
                for image, objs, depth in copies:
                    im_id = len(new_frames)
                    write_image_files(tmp, im_id, image, source.ext, depth)
                    camera = records.CameraRecord(image.K.copy(), frame.camera.depth_scale)
                    new_frames.append(FrameRecord(im_id, camera, objs))
            if not new_frames:
                raise _NothingToWrite
            finish_infos(new_frames)
            records.write_scene_labels(tmp, new_frames)
    except _NothingToWrite:
        return 0
    return len(new_frames)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="c2f augment",
        description="Scale augmentation with texture padding: K object-centred copies of "
        "every labelled target at distances drawn one per equal bin of a range.",
    )
    p.add_argument("--in", dest="src", metavar="DIR", required=True, help="input dataset folder")
    p.add_argument(
        "--out", metavar="DIR", required=True, help="output dataset folder (new or empty)"
    )
    p.add_argument("--scales", type=int, default=14, help="copies per object (default 14)")
    p.add_argument(
        "--textures",
        help="folder of texture images (e.g. the DTD release); default: the built-in set",
    )
    rng = p.add_mutually_exclusive_group()
    rng.add_argument(
        "--range",
        help="reference distances A,B at focal --ref-focal, in the dataset's length units "
        "(default for datasets in PASCAL3D+ / ObjectNet3D CAD units: 4,32, the reference's "
        "setting)",
    )
    rng.add_argument(
        "--size-range",
        help="apparent sizes A,B instead: category cuboid diameter over image width (default "
        f"for datasets in metres: {DEFAULT_SIZE_RANGE[0]:g},{DEFAULT_SIZE_RANGE[1]:g})",
    )
    p.add_argument(
        "--ref-focal",
        type=float,
        default=None,
        help="focal (px) of --range (default 3000); alone, it selects --range 4,32",
    )
    p.add_argument(
        "--no-center",
        action="store_true",
        help="scale about the object's own pixel instead of centring it",
    )
    p.add_argument("--seed", type=int, default=0, help="base seed (default 0)")
    p.add_argument("--split", action="append", help="split to process (repeatable; default: all)")
    p.add_argument("--overwrite", action="store_true", help="write into a non-empty --out")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


def main(argv: list[str] | None = None) -> int:
    """`c2f augment ...`; returns the exit code (datasets.derive.run_command)."""
    return run_command("augment", _parser(), argv, _augment)


def _augment(args: argparse.Namespace) -> AugmentSummary:
    distance_range = parse_pair(args.range, "--range") if args.range else None
    if distance_range is None and args.ref_focal is not None and not args.size_range:
        distance_range = REFERENCE_RANGE
    cfg = AugmentConfig(
        scales=args.scales,
        distance_range=distance_range,
        size_range=parse_pair(args.size_range, "--size-range") if args.size_range else None,
        ref_focal=PASCAL3D_VIEWPORT if args.ref_focal is None else args.ref_focal,
        center=not args.no_center,
        seed=args.seed,
        splits=args.split,
    )
    cfg.validate()
    check_input_dataset(args.src)
    read = [("--in", args.src), ("--textures", args.textures)]
    refuse_overlaps([("--out", args.out)], datasets=read)
    try:
        if args.textures and Path(args.textures).is_dir():
            # every file decoded before anything is written (issue #27, class 4): a corrupt
            # one is refused by name, never padded in as grey or skipped mid-run
            check_image_files("--textures", image_files(args.textures))
    except ValueError as exc:
        raise InputError(str(exc)) from None
    try:
        textures = (
            TextureSource.from_path(args.textures) if args.textures else TextureSource.builtin()
        )
    except ValueError as exc:
        raise InputError(f"--textures: {exc}") from None
    return run(args.src, args.out, cfg, textures, args.overwrite, progress=not args.quiet)
