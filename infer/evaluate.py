"""`c2f eval`: score predictions against a dataset (posecore.metrics), overall, per category
and per occlusion level; JSON, a Markdown table and a plot of accuracy against level.

    c2f eval --pred PRED.json --gt DIR [--out METRICS.json] [--split S]
             [--rot-threshold RAD] [--add-threshold LENGTH|0.1d] [--trace TRACE.json]

--trace (from `c2f infer --trace`) adds, per level, the stage of the estimator where each
target's right answer was lost (infer.trace).

Matching: in each image and category, predictions sorted by confidence are matched greedily to
the unused ground-truth target with the lowest ADD, if that ADD is below the category's
diameter (the cuboid's diagonal); a ground truth left unmatched counts as a failure (NaN
error). The gate is why a confident prediction elsewhere in the image (on an occluder, or a
duplicate) does not use up a target that another prediction got right: without it, on the
40-scenes-per-level set, two L2 targets and one L3 target of the generative run were scored
by a prediction 6-8 m (over a car's length) away while a 14-19 degree one sat on them
(docs/results.md). The mAP rule likewise uses up a ground truth only with a true positive.
ADD over the 26 cuboid points of the category cuboid in dataset.json, in the dataset's length
unit. A category whose dataset.json `symmetry` is "z2" or "zinf" is scored modulo it (rotation
error and ADD-S, posecore.metrics), in the matching, the accuracies and mAP alike.

Confusions (`confusions`, class Confusions): an estimate of category A that claims no target
of A but falls within the matching gate of a target of category B (ADD over B's keypoints
below B's diameter) or, failing that, lies on a target of B's pixels (the 2D rule of
infer.matching: B's visible pixels hold most, and at least half, of the estimate's cuboid
silhouette) is a confusion A -> B; counted per pair, with their share among the estimates that
claimed a target of any category. The 2D rule catches what the 3D gate misses between
categories of different sizes: a car estimate fitted to a bus's pixels sits nearer the camera
than the bus, beyond the bus's gate. The Markdown gives them a line when the predicted images
hold more than one category.

mAP (posecore.metrics.mean_average_precision): a true positive needs rotation error below
--rot-threshold (radians, default pi/3) and ADD below --add-threshold: a plain number = a
length in the dataset's unit (dataset.json `length_unit`; default 5.0, the paper's rule), `0.1d`
= 0.1 x the category's diameter. `map_01d` is always the mAP at ADD < 0.1d (strict). The JSON's
`thresholds` states the rule, its unit and the length it means per category.

mAP per occlusion level L (`per_level[L].map`, mean over the categories with a target at L):
per category, the images holding at least one labelled target of level L, their predictions,
and as positives their targets of level L. The same images' targets of other levels (or of no
level) are *ignored*: still matched like any ground truth, but a prediction that passes the
thresholds on one is dropped (neither TP nor FP), and they are no positives to find; a
prediction whose nearest target fails the thresholds is a false positive, as in the overall
mAP. Every level thus keeps the overall rule on its own images: ignoring nothing gives the
overall mAP of those images, and a correct prediction of a neighbour at another level costs
nothing.

Occlusion ladders (`c2f synth`'s ladder mode): a scene is a ladder when its targets carry, in
scene_gt_c2f.json, `ladder` (an int, the scene id) and `requested_level` (0-3): the same
targets (same gt_id and pose) in every image, at the requested level of each image. A target
(split, scene, gt_id) is *present* at level L when an image of its ladder is predicted, the
target is labelled there, and its measured `level` equals the requested L; its accuracy at L
is 1 if its rotation error is under the threshold (pi/6, pi/18), else 0 (averaged if several
images request L). `ladder.pairs`: for each L -> L + 1, over the targets present at both, the
mean drop acc(L) - acc(L + 1) (positive: worse with more occlusion), the number of pairs and
of ladders, and a 95% interval: percentile bootstrap over ladders (BOOTSTRAP_RESAMPLES
resamples of the ladders with replacement, the drop recomputed as total over pairs; numpy,
seed BOOTSTRAP_SEED, so deterministic), null with fewer than 2 ladders. Ladders, not pairs,
are resampled because a ladder's targets share occluders, background and light, so their
differences are correlated; and the differences take values -1, 0, 1 over few pairs, where a
normal interval is poor and can leave [-1, 1]. `ladder.levels`: the accuracy per level over
the targets present at every level their ladder requests (the paired curve). Absent when no
predicted image holds a ladder target.

Predicted poses must be poses: a predictions file with a non-finite rotation or translation
entry, or a rotation that is not one (largest entry of |R^T R - I| above 1e-3, or |det R - 1|
above 1e-3, posecore.metrics.ROTATION_TOLERANCE: room for rounded or float32 values, none for a
scaled or reflected matrix) is rejected as bad input, naming the file, the image (its index,
path, split, scene_id and im_id), the object index and what is wrong. It is not scored as a
failure: such a pose is a bug of whatever wrote the file, and scoring it would hide that behind
a lower accuracy.

Exit codes: 0 done; 2 bad input (an unreadable or malformed predictions, dataset or trace file,
a predicted pose that is not one, a bad threshold or --out, named in one line; nothing
written); 1 a failed run (no labelled target among the predicted images: nothing to score, or
an output could not be written).
"""

from __future__ import annotations

import argparse
import math
import sys
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from infer import predictions as preds
from infer.eval_report import ACC_THRESHOLDS, markdown_table, plot_accuracy_by_level
from infer.matching import (
    cuboid_silhouette,
    frame_labels,
    match_to_targets,
    owner_map,
    pixel_owner_claims,
)
from infer.paths import check_output_file, check_overlaps
from infer.reliability import plot_reliability, reliability
from posecore import metrics, pascal3d, records
from posecore.cuboid import add_keypoints, diagonal

#: The mAP's default ADD threshold: the paper's 5.0 in the dataset's length unit (5 m on our
#: data, about one car length; a loose rule in which the rotation matters most). `map_01d` is
#: the same mAP at the strict ADD < 0.1 x the category diameter, reported beside it.
DEFAULT_ADD_THRESHOLD = "5.0"
STRICT_ADD_THRESHOLD = "0.1d"
BOOTSTRAP_RESAMPLES = 2000
BOOTSTRAP_SEED = 0


@dataclass(frozen=True)
class AddThreshold:
    """The mAP's ADD threshold: `value` x the category diameter when `relative`, else a length
    in the dataset's unit."""

    value: float
    relative: bool

    def length(self, diameter: float) -> float:
        """The threshold in dataset length units for a category of this diameter."""
        return self.value * diameter if self.relative else self.value


def parse_add_threshold(text: str | float | AddThreshold) -> AddThreshold:
    """`0.1d` (a share of the diameter) or a plain number (dataset units); a float is a
    length. ValueError (naming --add-threshold) unless the number is finite and > 0."""
    if isinstance(text, AddThreshold):
        return text
    s = str(text).strip()
    relative = isinstance(text, str) and s.lower().endswith("d")
    try:
        value = float(s[:-1] if relative else s)
    except ValueError:
        value = math.nan
    if not 0 < value < math.inf:
        raise ValueError(
            f"--add-threshold: expected a number > 0, got {text} (a length in dataset units, "
            "or a share of the category diameter as in 0.1d)"
        )
    return AddThreshold(value, relative)


@dataclass
class MatchedObject:
    """One labelled target after matching: errors (radians, dataset units; NaN = missed),
    where it is (split, scene_id, im_id, gt_id) and, for a ladder target, its requested
    level."""

    category: str
    level: int | None
    rot_err: float
    add: float
    diameter: float
    where: tuple[str, int, int, int] = ("", 0, 0, 0)
    requested: int | None = None
    #: the estimate's ray elevation minus the target's (radians, posecore.pascal3d
    #: ray_elevation; NaN = missed): > 0 means seen from higher above than it is
    elev_err: float = math.nan

    def right(self) -> np.ndarray:
        """(K,) bool: the rotation error under each of ACC_THRESHOLDS (pi/6, pi/18), in its
        order; a missed target is wrong at every threshold."""
        found = not math.isnan(self.rot_err)
        return np.array([found and self.rot_err < t for t in ACC_THRESHOLDS.values()])


@dataclass
class Matching:
    """Predictions matched to a dataset's labelled targets (match_predictions): what every
    figure of `evaluate` and the paired comparison of infer.compare is computed from.

    keypoints: {category: (26, 3) ADD points of its cuboid}; symmetry and diameter (the
    cuboid's diagonal, dataset units) per category; matched: one MatchedObject per labelled
    target of a predicted image; detections / ground_truths: per category, for mAP (each
    ground truth with its level); ladder_levels: {(split, scene_id): the levels its images
    request}; calibration: (probability, detection label) per estimate.
    """

    checkpoint: object
    info: records.DatasetInfo
    keypoints: dict[str, np.ndarray]
    symmetry: dict[str, str]
    diameter: dict[str, float]
    matched: list[MatchedObject]
    detections: dict[str, list[metrics.Detection]]
    ground_truths: dict[str, list[tuple[metrics.GroundTruth, int | None]]]
    ladder_levels: dict[tuple[str, int], set[int]]
    calibration: list[tuple[float, int]]
    confusion: Confusions
    #: (split, scene_id, im_id) of every predicted image
    predicted_images: set[tuple[str, int, int]]


def match_predictions(
    pred_path: str | Path, gt_root: str | Path, split: str | None = None
) -> Matching:
    """Read a predictions file (its poses checked, check_poses) and match it, image by image
    and category by category, to the labelled targets of gt_root (module docstring,
    "Matching"). Only the model's categories are scored (all the dataset's when the
    predictions do not say); split: only that split."""
    images, checkpoint, model_categories = preds.read(pred_path)
    check_poses(images, pred_path)
    info = records.read_dataset_info(gt_root)
    wanted = set(info.categories) if model_categories is None else set(model_categories)
    kps = {
        c: add_keypoints(ci.cuboid_lower, ci.cuboid_upper)
        for c, ci in info.categories.items()
        if c in wanted
    }
    sym = {c: info.categories[c].symmetry for c in kps}
    diam = {c: diagonal(kp.min(0), kp.max(0)) for c, kp in kps.items()}  # the cuboid's bounds
    by_image = {(im.split, im.scene_id, im.im_id): im for im in images}
    splits = sorted({im.split for im in images}) if split is None else [split]
    matched: list[MatchedObject] = []
    dets: dict[str, list[metrics.Detection]] = defaultdict(list)
    gts: dict[str, list[tuple[metrics.GroundTruth, int | None]]] = defaultdict(list)
    ladder_levels: dict[tuple[str, int], set[int]] = defaultdict(set)
    calibration: list[tuple[float, int]] = []
    confusion = Confusions(info)
    for sp in splits:
        for scene in records.list_scenes(gt_root, sp):
            for frame in records.read_scene_labels(scene):
                key = (sp, int(scene.name), frame.im_id)
                requested = _requested_levels(scene, frame)
                ladder_levels[(sp, int(scene.name))].update(requested.values())
                if key in by_image:
                    matched += _evaluate_frame(
                        key, frame, requested, by_image[key], info, kps, sym, dets, gts
                    )
                    calibration += _probability_labels(by_image[key], frame, info, kps)
                    confusion.add(frame, by_image[key], scene)
    return Matching(checkpoint, info, kps, sym, diam, matched, dets, gts, ladder_levels,
                    calibration, confusion, set(by_image))  # fmt: skip


def evaluate(
    pred_path: str | Path,
    gt_root: str | Path,
    split: str | None = None,
    rot_threshold: float = math.pi / 3,
    add_threshold: float | str | AddThreshold = DEFAULT_ADD_THRESHOLD,
) -> dict:
    """The metrics dict of docs/design.md ("Predictions and metrics"): thresholds, overall,
    per_category, per_level, and ladder when the dataset has occlusion ladders.

    rot_threshold: radians. add_threshold: "0.1d" (share of the diameter) or a length in
    dataset units (a number, or its string) (parse_add_threshold).
    """
    add_thr = parse_add_threshold(add_threshold)
    scan = match_predictions(pred_path, gt_root, split)
    info, kps, sym, diam = scan.info, scan.keypoints, scan.symmetry, scan.diameter
    matched, dets, gts = scan.matched, scan.detections, scan.ground_truths
    checkpoint, calibration, confusion = scan.checkpoint, scan.calibration, scan.confusion
    ladder_levels = scan.ladder_levels

    def ap(cat: str, level: int | None = None, add: AddThreshold = add_thr) -> float:
        """The category's AP; with a level, on the images holding a target of that level,
        the targets of other levels ignored (module docstring)."""
        g, d = [g for g, _ in gts[cat]], dets[cat]
        if level is not None:
            ims = {gt.image for gt, lv in gts[cat] if lv == level}
            g = [metrics.GroundTruth(gt.image, gt.cam_from_obj, lv != level)
                 for gt, lv in gts[cat] if gt.image in ims]  # fmt: skip
            d = [x for x in d if x.image in ims]
        thr = add.length(diam[cat])
        return metrics.mean_average_precision(d, g, kps[cat], rot_threshold, thr, sym[cat])

    def group(objs: list[MatchedObject], cats: set[str], level: int | None = None) -> dict:
        s = metrics.summarize(
            [m.rot_err for m in objs], [m.add for m in objs], [m.diameter for m in objs]
        )
        for key, add in (("map", add_thr), ("map_01d", parse_add_threshold(STRICT_ADD_THRESHOLD))):
            aps = [ap(c, level, add) for c in sorted(cats) if gts[c]]
            aps = [a for a in aps if not math.isnan(a)]
            s[key] = float(np.mean(aps)) if aps else float("nan")
        s.update(elevation_figures([m.elev_err for m in objs]))
        return s

    cats = {m.category for m in matched}
    result: dict = {
        "checkpoint": checkpoint,
        "gt": str(gt_root),
        "thresholds": {
            "map_rot": rot_threshold,
            "map_rot_unit": "rad",
            "map_add": add_thr.value,
            "map_add_unit": "diameter" if add_thr.relative else info.length_unit,
            "map_add_by_category": {c: add_thr.length(diam[c]) for c in sorted(cats)},
            "length_unit": info.length_unit,
        },
        "overall": group(matched, cats),
        "per_category": {
            c: group([m for m in matched if m.category == c], {c}) for c in sorted(cats)
        },
        "per_level": {},
    }
    for lvl in sorted({m.level for m in matched if m.level is not None}):
        sub = [m for m in matched if m.level == lvl]
        at_level = {m.category for m in sub}
        s = group(sub, at_level, lvl)
        if len(cats) > 1:  # several categories: each one's figures at this level too
            s["per_category"] = {
                c: group([m for m in sub if m.category == c], {c}, lvl) for c in sorted(at_level)
            }
        result["per_level"][str(lvl)] = s
    ladder = ladder_curve(matched, ladder_levels)
    if ladder is not None:
        result["ladder"] = ladder
    result["confusions"] = confusion.section()
    if calibration:
        p, y = np.array(calibration, float).reshape(-1, 2).T
        result["calibration"] = reliability(p, y)
    return records.finite_or_none(result)


class Confusions:
    """Cross-category confusions of `c2f eval` (the `confusions` section): an estimate of
    category A that claims no target of A under the matching gate (match_to_targets, in the
    image, best first) but would claim a target of another category B under B's gate (ADD
    over B's keypoints below B's diameter, modulo B's symmetry) is a confusion A -> B. The
    left-over estimates of A try the other categories in name order, each claiming at most
    one target of one category; B ranges over every category of the dataset, so a car
    model's estimate on a bus counts even when the model knows no bus.

    The estimates of A still left then go through the 2D rule (infer.matching
    pixel_owner_claims): an estimate whose cuboid silhouette (A's keypoints) lies mostly, and
    at least half, on the visible pixels of a target of B not yet claimed by an estimate of A
    is a confusion A -> B. An estimate lying on a target of its own category (a duplicate),
    on an occluder or on the background is none. The pixels' owners are the visible masks
    (mask_visib/, when dataset.json's `files` declares them), else the labelled objects'
    cuboid silhouettes painted far to near (by the depth of their origins) over the image's
    size, read from its rgb file (or, without one, taken as 2 x the principal point + 1)."""

    def __init__(self, info: records.DatasetInfo) -> None:
        self.info = info
        self.kps = {c: add_keypoints(ci.cuboid_lower, ci.cuboid_upper)
                    for c, ci in info.categories.items()}  # fmt: skip
        self.pairs: dict[str, int] = defaultdict(int)
        self.own = 0  # estimates that claimed a target of their own category
        self.categories: set[str] = set()

    def _claims(self, estimates, targets: list[np.ndarray], cat: str) -> list:
        kp = self.kps[cat]
        return match_to_targets([o.cam_from_obj for o in estimates], targets, kp,
                                diagonal(kp.min(0), kp.max(0)),
                                self.info.categories[cat].symmetry)  # fmt: skip

    def add(
        self, frame: records.FrameRecord, im: preds.ImagePrediction, scene: Path | None = None
    ) -> None:
        """Count one labelled image's estimates (im) against its targets (frame); scene: its
        scene folder (for the visible masks or the image's size of the 2D rule)."""
        targets: dict[str, list[tuple[int, np.ndarray]]] = defaultdict(list)  # (gt_id, pose)
        for gt_id, o in enumerate(frame.objects):
            if _is_target(o) and o.cam_from_obj is not None:
                targets[self.info.category_of(o.obj_id)].append((gt_id, o.cam_from_obj))
        ests = sorted(im.objects, key=lambda o: -o.score)
        self.categories |= set(targets) | {o.category for o in ests}
        owner: np.ndarray | None = None  # the pixels' owners, made once for the image
        for a in sorted({o.category for o in ests}):
            left = [o for o in ests if o.category == a]
            if a in self.kps:
                claims = self._claims(left, [T for _, T in targets.get(a, [])], a)
                self.own += sum(c is not None for c in claims)
                left = [o for o, c in zip(left, claims, strict=True) if c is None]
            taken: set[int] = set()  # the gt_ids of other categories claimed by an estimate of A
            for b in sorted(targets):
                if b == a or not left:
                    continue
                claims = self._claims(left, [T for _, T in targets[b]], b)
                self.pairs[f"{a}->{b}"] += sum(c is not None for c in claims)
                taken |= {targets[b][c[0]][0] for c in claims if c is not None}
                left = [o for o, c in zip(left, claims, strict=True) if c is None]
            others = {g: b for b, ts in targets.items() if b != a for g, _ in ts if g not in taken}
            if not left or not others or a not in self.kps:
                continue  # no estimate, no target or no cuboid for the 2D rule
            if owner is None:
                owner = self._owner(frame, scene)
            hw = (int(owner.shape[0]), int(owner.shape[1]))
            sils = [cuboid_silhouette(o.cam_from_obj, frame.camera.K, self.kps[a], hw)
                    for o in left]  # fmt: skip
            for c in pixel_owner_claims(sils, owner, set(others)):
                if c is not None:
                    self.pairs[f"{a}->{others[c[0]]}"] += 1

    def _owner(self, frame: records.FrameRecord, scene: Path | None) -> np.ndarray:
        """The image's owner_map over gt_ids: its visible masks when the dataset declares them,
        else its labelled objects' silhouettes painted far to near (class docstring)."""
        files = self.info.files or ()
        if scene is not None and "mask_visib" in files:
            masks = {g: records.read_mask(records.mask_path(scene, frame.im_id, g, visible=True))
                     for g in range(len(frame.objects))}  # fmt: skip
            shapes = {m.shape for m in masks.values()}
            if len(shapes) > 1:
                raise records.RecordError(
                    f"{scene / 'mask_visib'}: image {frame.im_id}'s visible masks differ in "
                    f"shape: {sorted(shapes)}"
                )
            if masks:
                h, w = shapes.pop()
                return owner_map(masks, (h, w))
        shape = self._image_shape(frame, scene)
        cat = self.info.category_of
        posed = [(g, o.cam_from_obj, cat(o.obj_id)) for g, o in enumerate(frame.objects)
                 if o.cam_from_obj is not None and cat(o.obj_id) in self.kps]  # fmt: skip
        posed.sort(key=lambda p: -float(p[1][2, 3]))  # far first: the nearer is painted last
        return owner_map({g: cuboid_silhouette(T, frame.camera.K, self.kps[c], shape)
                          for g, T, c in posed}, shape)  # fmt: skip

    @staticmethod
    def _image_shape(frame: records.FrameRecord, scene: Path | None) -> tuple[int, int]:
        """(H, W) of the image: its rgb file's header, else 2 x the principal point + 1."""
        if scene is not None:
            try:
                from PIL import Image

                with Image.open(records.find_rgb(scene, frame.im_id)) as img:
                    return img.height, img.width
            except (records.RecordError, OSError):
                pass  # labels without images (hand-written test sets): the principal point
        K = frame.camera.K
        return int(round(2 * K[1, 2])) + 1, int(round(2 * K[0, 2])) + 1

    def section(self) -> dict:
        """{categories, pairs {"A->B": count}, confused, matched (estimates that claimed a
        target of any category), share = confused / matched (NaN without a match)}."""
        confused = sum(self.pairs.values())
        matched = self.own + confused
        return {
            "categories": sorted(self.categories),
            "pairs": {k: v for k, v in sorted(self.pairs.items()) if v},
            "confused": confused,
            "matched": matched,
            "share": confused / matched if matched else math.nan,
        }


def _probability_labels(im, frame, info, kps) -> list[tuple[float, int]]:
    """(probability, detection label) of each estimate of one image that has a probability
    (infer.reliability; labels as c2f calibrate's, estimates in order of score)."""
    objs = sorted((o for o in im.objects if o.probability is not None), key=lambda o: -o.score)
    out = []
    for _cat, mine, labels in frame_labels(objs, frame, info, kps):
        out += [(float(o.probability), lab) for o, lab in zip(mine, labels, strict=True)]
    return out


def check_poses(images: list[preds.ImagePrediction], pred_path: str | Path) -> None:
    """Every predicted pose is finite and its rotation one (posecore.metrics.pose_defect).

    Raises:
        records.RecordError: naming the file, the first bad object (image index, path, split,
            scene_id, im_id, object index, category) and its defect, and how many others are bad.
    """
    bad = []
    for i, im in enumerate(images):
        for j, o in enumerate(im.objects):
            why = metrics.pose_defect(o.cam_from_obj[:3, :3], o.cam_from_obj[:3, 3])
            if why is not None:
                bad.append((i, im, j, o, why))
    if bad:
        i, im, j, o, why = bad[0]
        more = f" (and {len(bad) - 1} more bad objects)" if len(bad) > 1 else ""
        raise records.RecordError(
            f"{pred_path}.images[{i}].objects[{j}] (image {im.path or '-'}, split {im.split}, "
            f"scene_id {im.scene_id}, im_id {im.im_id}, category {o.category}): {why}{more}"
        )


def _is_target(o: records.ObjectRecord) -> bool:
    return o.cam_from_obj is not None and (o.c2f is None or o.c2f.role == "target")


def _requested_levels(scene: Path, frame: records.FrameRecord) -> dict[int, int]:
    """{gt_id: requested level} of the frame's labelled ladder targets (extra `ladder` and
    `requested_level`). RecordError names a malformed pair."""
    out = {}
    for gt_id, o in enumerate(frame.objects):
        if not _is_target(o) or o.c2f is None or "ladder" not in o.c2f.extra:
            continue
        where = f"{scene / 'scene_gt_c2f.json'}[{frame.im_id}][{gt_id}]"
        ladder, lvl = o.c2f.extra["ladder"], o.c2f.extra.get("requested_level")
        if not isinstance(ladder, int) or isinstance(ladder, bool):
            raise records.RecordError(f"{where}.ladder: expected an int, got {ladder!r:.40}")
        if isinstance(lvl, bool) or lvl not in (0, 1, 2, 3):
            raise records.RecordError(
                f"{where}.requested_level: expected 0-3 for a ladder target, got {lvl!r:.40}"
            )
        out[gt_id] = lvl
    return out


def _evaluate_frame(key, frame, requested, im, info, kps, sym, dets, gts) -> list[MatchedObject]:
    """Match one image's predictions to its labelled targets, per category; collect the
    detections and ground truths (with their levels) for mAP. requested: {gt_id: requested
    level} of its ladder targets."""
    targets = [(j, o) for j, o in enumerate(frame.objects) if _is_target(o)]
    cats = {info.category_of(o.obj_id) for _, o in targets} | {o.category for o in im.objects}
    out = []
    for cat in sorted(cats & set(kps)):
        cat_gts = [(j, o) for j, o in targets if info.category_of(o.obj_id) == cat]
        cat_preds = sorted((o for o in im.objects if o.category == cat), key=lambda o: -o.score)
        dets[cat] += [metrics.Detection(key, o.score, o.cam_from_obj) for o in cat_preds]
        gts[cat] += [(metrics.GroundTruth(key, g.cam_from_obj), _level(g)) for _, g in cat_gts]
        diameter = diagonal(kps[cat].min(0), kps[cat].max(0))  # the cuboid's bounds
        poses = [g for _, g in cat_gts]
        matches = _match(cat_preds, poses, kps[cat], max_add=diameter, symmetry=sym[cat])
        for (j, g), (rot, add, elev) in zip(cat_gts, matches, strict=True):
            out.append(MatchedObject(cat, _level(g), rot, add, diameter, (*key, j),
                                     requested.get(j), elev))  # fmt: skip
    return out


#: degrees beyond which an estimate's elevation counts as too high or too low
ELEVATION_MISS_DEG = 10.0


def elevation_figures(elev_errs) -> dict[str, float]:
    """Where the matched estimates see their targets from (signed errors, radians; NaN =
    missed, left out): `median_elev_err_deg`, the median of the estimate's ray elevation minus
    the target's (> 0: seen from higher above), and `elev_high_10` / `elev_low_10`, the
    shares of matched targets whose elevation is more than ELEVATION_MISS_DEG too high / too
    low (NaN without a matched target). A bias here separates a viewpoint the stage cannot
    tell (elevation under occlusion, docs/results.md) from a wrong azimuth."""
    e = np.degrees(np.asarray(elev_errs, dtype=float))
    e = e[~np.isnan(e)]
    if e.size == 0:
        return {"median_elev_err_deg": math.nan, "elev_high_10": math.nan,
                "elev_low_10": math.nan}  # fmt: skip
    return {
        "median_elev_err_deg": float(np.median(e)),
        "elev_high_10": float((e > ELEVATION_MISS_DEG).mean()),
        "elev_low_10": float((e < -ELEVATION_MISS_DEG).mean()),
    }


def _level(o: records.ObjectRecord) -> int | None:
    return o.c2f.level if o.c2f is not None else None


def _match(
    cat_preds, cat_gts, keypoints, max_add: float, symmetry: str = "none"
) -> list[tuple[float, float, float]]:
    """(rotation error, ADD, signed ray-elevation error) of each ground truth after
    `match_to_targets`; NaNs for a ground truth no prediction claimed. Rotation errors and ADD
    modulo the category's symmetry (a turn about z leaves the elevation as it is)."""
    errors = [(math.nan, math.nan, math.nan)] * len(cat_gts)
    gt_poses = [g.cam_from_obj for g in cat_gts]
    claims = match_to_targets([o.cam_from_obj for o in cat_preds], gt_poses, keypoints, max_add,
                              symmetry)  # fmt: skip
    for o, claim in zip(cat_preds, claims, strict=True):
        if claim is None:
            continue
        j, add = claim
        R_gt = gt_poses[j][:3, :3]
        elev = pascal3d.ray_elevation(o.cam_from_obj) - pascal3d.ray_elevation(gt_poses[j])
        errors[j] = (float(metrics.rotation_error(o.cam_from_obj[:3, :3], R_gt, symmetry)), add,
                     elev)  # fmt: skip
    return errors


def ladder_curve(
    matched: list[MatchedObject], ladder_levels: dict[tuple[str, int], set[int]]
) -> dict | None:
    """The paired occlusion curve of the ladder targets (module docstring): {"pairs": [...],
    "levels": {...}} with accuracies as shares in [0, 1]; None without a ladder target.

    ladder_levels: {(split, scene_id): the levels its images request}, over all its images.
    """
    if not any(m.requested is not None for m in matched):
        return None
    names = list(ACC_THRESHOLDS)
    hits: dict[tuple, dict[int, list[np.ndarray]]] = defaultdict(lambda: defaultdict(list))
    for m in matched:
        if m.requested is not None and m.level == m.requested:
            split, scene, _, gt_id = m.where
            hits[(split, scene, gt_id)][m.level].append(m.right().astype(float))
    acc = {t: {lv: np.mean(v, axis=0) for lv, v in per.items()} for t, per in hits.items()}
    pairs = []
    for lo in range(3):
        by_ladder: dict[tuple[str, int], list[np.ndarray]] = defaultdict(list)
        for t, a in acc.items():
            if lo in a and lo + 1 in a:
                by_ladder[t[:2]].append(a[lo] - a[lo + 1])
        if not by_ladder:
            continue
        mean, ci = cluster_bootstrap([np.stack(v) for v in by_ladder.values()])
        entry: dict = {"from": lo, "to": lo + 1,
                       "n_pairs": sum(len(v) for v in by_ladder.values()),
                       "n_ladders": len(by_ladder)}  # fmt: skip
        for i, k in enumerate(names):
            entry[f"drop_{k}"] = float(mean[i])
            entry[f"ci95_{k}"] = None if ci is None else [float(ci[0][i]), float(ci[1][i])]
        pairs.append(entry)
    complete = {t: a for t, a in acc.items() if ladder_levels[t[:2]] <= set(a)}
    levels, ratios = {}, {}
    for lv in sorted({lv for t in complete for lv in ladder_levels[t[:2]]}):
        by_ladder = defaultdict(list)
        for t, a in complete.items():
            if lv in ladder_levels[t[:2]]:
                by_ladder[t[:2]].append(a[lv])
        mean_acc, ci = cluster_bootstrap([np.stack(v) for v in by_ladder.values()])
        levels[str(lv)] = {"n": sum(len(v) for v in by_ladder.values()),
                           "n_ladders": len(by_ladder),
                           **{k: float(mean_acc[i]) for i, k in enumerate(names)},
                           **_intervals(names, ci)}  # fmt: skip
        if lv == 0:
            continue
        # acc(L) / acc(L0) over the complete targets whose ladder requests both levels
        both = defaultdict(list)
        for t, a in complete.items():
            if {0, lv} <= ladder_levels[t[:2]]:
                both[t[:2]].append(np.concatenate([a[lv], a[0]]))
        if both:
            ratio, ci = _cluster_bootstrap_ratio([np.stack(v) for v in both.values()], len(names))
            ratios[str(lv)] = {"n": sum(len(v) for v in both.values()),
                               **{k: _finite(ratio[i]) for i, k in enumerate(names)},
                               **_intervals(names, ci)}  # fmt: skip
    return {
        "interval": "95% percentile bootstrap over ladders",
        "resamples": BOOTSTRAP_RESAMPLES,
        "seed": BOOTSTRAP_SEED,
        "pairs": pairs,
        "levels": levels,
        "ratios": ratios,
    }


def _finite(x: float) -> float | None:
    """x as a float, None where it is not finite (a ratio over a zero L0 accuracy)."""
    return float(x) if math.isfinite(x) else None


def _intervals(names: list[str], ci: tuple | None) -> dict:
    """{ci95_NAME: [lo, hi] or None} of a bootstrap's (lo (K,), hi (K,))."""
    return {
        f"ci95_{k}": None if ci is None else [_finite(ci[0][i]), _finite(ci[1][i])]
        for i, k in enumerate(names)
    }


def _cluster_bootstrap_ratio(clusters: list[np.ndarray], k: int) -> tuple[np.ndarray, tuple | None]:
    """The ratio sum(numerators) / sum(denominators) over all rows of clusters [(n_i, 2K)]
    (numerators in columns :K, denominators in K:), and its 95% percentile interval from
    resamples of whole clusters, as cluster_bootstrap (NaN where a denominator sums to 0;
    resamples with a zero denominator are left out of the interval)."""
    sums = np.stack([c.sum(axis=0) for c in clusters])  # (C, 2K)

    def divide(tot: np.ndarray) -> np.ndarray:  # (..., 2K) -> (..., K), NaN over 0
        den = tot[..., k:]
        return np.where(den > 0, tot[..., :k] / np.where(den > 0, den, 1.0), np.nan)

    ratio = divide(sums.sum(axis=0))
    if len(clusters) < 2:
        return ratio, None
    rng = np.random.default_rng(BOOTSTRAP_SEED)
    idx = rng.integers(0, len(clusters), size=(BOOTSTRAP_RESAMPLES, len(clusters)))
    boot = divide(sums[idx].sum(axis=1))  # (B, K)
    lo, hi = np.full(k, np.nan), np.full(k, np.nan)
    for i in range(k):
        ok = boot[:, i][np.isfinite(boot[:, i])]
        if len(ok):
            lo[i], hi[i] = np.quantile(ok, [0.025, 0.975])
    return ratio, (lo, hi)


def cluster_bootstrap(clusters: list[np.ndarray]) -> tuple[np.ndarray, tuple | None]:
    """Mean over all rows of clusters [(n_i, K)], and its 95% percentile interval (lo (K,),
    hi (K,)) from BOOTSTRAP_RESAMPLES resamples of whole clusters with replacement (seed
    BOOTSTRAP_SEED); None with fewer than 2 clusters."""
    sums = np.stack([c.sum(axis=0) for c in clusters])  # (C, K)
    counts = np.array([len(c) for c in clusters], dtype=float)  # (C,)
    mean = sums.sum(axis=0) / counts.sum()
    if len(clusters) < 2:
        return mean, None
    rng = np.random.default_rng(BOOTSTRAP_SEED)
    idx = rng.integers(0, len(clusters), size=(BOOTSTRAP_RESAMPLES, len(clusters)))
    boot = sums[idx].sum(axis=1) / counts[idx].sum(axis=1)[:, None]  # (B, K)
    lo, hi = np.quantile(boot, [0.025, 0.975], axis=0)
    return mean, (lo, hi)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="c2f eval",
        description=__doc__.splitlines()[0],
        epilog="A predicted pose with a non-finite entry, or a rotation off orthonormal by more "
        "than 1e-3 (max |R^T R - I|, |det R - 1|), is bad input: named, exit 2, nothing scored. "
        "Exit codes: 0 done, 2 bad input, 1 nothing to score or an output not written.",
    )
    ap.add_argument("--pred", required=True, help="predictions JSON from c2f infer")
    ap.add_argument("--gt", required=True, help="dataset folder")
    ap.add_argument("--out", help="metrics JSON (a .md table and a .png plot are written beside)")
    ap.add_argument("--split", help="only this split")
    ap.add_argument("--rot-threshold", type=float, default=math.pi / 3, help="mAP, radians")
    ap.add_argument(
        "--add-threshold",
        default=DEFAULT_ADD_THRESHOLD,
        metavar="LENGTH|0.1d",
        help="mAP's ADD threshold: a length in the dataset's unit (default 5.0, the paper's "
        "rule), or 0.1d = 0.1 x the category diameter (cuboid diagonal); map_01d is always "
        "reported beside it",
    )
    ap.add_argument("--trace", help="trace from c2f infer --trace: where answers were lost")
    args = ap.parse_args(argv)
    try:
        if not 0 < args.rot_threshold <= math.pi:
            raise ValueError(
                f"--rot-threshold: expected radians in (0, pi], got {args.rot_threshold}"
            )
        add_threshold = parse_add_threshold(args.add_threshold)
        if args.split is not None:
            records.check_split_name(args.split)
        if args.out:
            out = Path(args.out)
            written = [out, out.with_suffix(".md"), out.with_suffix(".png"),
                       out.with_suffix(".reliability.png")]  # fmt: skip
            for path in written:
                check_output_file(path, "--out")
            check_overlaps([("--out", p) for p in written],
                           [("--pred", args.pred), ("--trace", args.trace)],
                           [("--gt", args.gt)])  # fmt: skip
        result = evaluate(args.pred, args.gt, args.split, args.rot_threshold, add_threshold)
        if args.trace:
            from infer import trace

            result["trace"] = trace.analyse(args.trace, args.gt)
    except ValueError as exc:  # RecordError included: the message names the file and field
        print(f"c2f eval: {exc}", file=sys.stderr)
        return 2
    if not result["overall"]["n"]:
        print(f"c2f eval: nothing to score: no labelled target of {args.gt} is in an image of "
              f"{args.pred}; nothing written", file=sys.stderr)  # fmt: skip
        return 1
    table = markdown_table(result)
    if args.trace:
        table += "\nWhere each target's right answer was lost (c2f infer --trace):\n\n"
        table += trace.markdown_table(result["trace"])
    print(table)
    if args.out:
        out = Path(args.out)
        try:
            records.atomic_write_json(out, result)
            records.atomic_write_bytes(out.with_suffix(".md"), table.encode("utf-8"))
            if result["per_level"]:
                plot_accuracy_by_level(result, out.with_suffix(".png"))
            if result.get("calibration"):
                plot_reliability(result["calibration"], out.with_suffix(".reliability.png"))
        except OSError as exc:
            print(f"c2f eval: cannot write the outputs: {exc}", file=sys.stderr)
            return 1
    return 0


def evaluate_to(pred: str | Path, gt: str | Path, out: str | Path) -> dict:
    """`c2f eval --pred PRED --gt GT --out OUT` run in this process (main: the same files,
    without a process's Python start and imports, about 1.5 CPU-s a call; the benches score
    through it), its table not printed; the metrics dict.

    Raises:
        RuntimeError: the command's exit status was not 0 (bad input, nothing to score, an
            output not written), with the end of what it printed to stderr.
    """
    import contextlib
    import io
    import json

    printed, errors = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(printed), contextlib.redirect_stderr(errors):
        code = main(["--pred", str(pred), "--gt", str(gt), "--out", str(out)])
    if code != 0:
        raise RuntimeError(f"c2f eval failed ({code}):\n{errors.getvalue()[-4000:]}")
    return json.loads(Path(out).read_text())
