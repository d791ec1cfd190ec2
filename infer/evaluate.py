"""`c2f eval`: score predictions against a dataset (posecore.metrics), overall, per category
and per occlusion level; JSON, a Markdown table and a plot of accuracy against level.

    c2f eval --pred PRED.json --gt DIR [--out METRICS.json] [--split S]
             [--rot-threshold RAD] [--add-threshold UNITS] [--trace TRACE.json]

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
unit.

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
from infer.paths import check_output_file
from posecore import metrics, records
from posecore.cuboid import add_keypoints, diagonal


@dataclass
class MatchedObject:
    category: str
    level: int | None
    rot_err: float
    add: float
    diameter: float


def evaluate(
    pred_path: str | Path,
    gt_root: str | Path,
    split: str | None = None,
    rot_threshold: float = math.pi / 3,
    add_threshold: float = 5.0,
) -> dict:
    """The metrics dict of docs/design.md ("Predictions and metrics"): overall,
    per_category, per_level."""
    images, checkpoint, model_categories = preds.read(pred_path)
    check_poses(images, pred_path)
    info = records.read_dataset_info(gt_root)
    # Score the model's categories (all the dataset's when the predictions do not say).
    wanted = set(info.categories) if model_categories is None else set(model_categories)
    kps = {
        c: add_keypoints(ci.cuboid_lower, ci.cuboid_upper)
        for c, ci in info.categories.items()
        if c in wanted
    }
    by_image = {(im.split, im.scene_id, im.im_id): im for im in images}
    splits = sorted({im.split for im in images}) if split is None else [split]
    matched: list[MatchedObject] = []
    dets: dict[str, list[metrics.Detection]] = defaultdict(list)
    gts: dict[str, list[metrics.GroundTruth]] = defaultdict(list)
    for sp in splits:
        for scene in records.list_scenes(gt_root, sp):
            for frame in records.read_scene_labels(scene):
                key = (sp, int(scene.name), frame.im_id)
                if key in by_image:
                    matched += _evaluate_frame(key, frame, by_image[key], info, kps, dets, gts)

    def group(objs: list[MatchedObject], cats: set[str]) -> dict:
        s = metrics.summarize(
            [m.rot_err for m in objs], [m.add for m in objs], [m.diameter for m in objs]
        )
        aps = [metrics.mean_average_precision(dets[c], gts[c], kps[c], rot_threshold, add_threshold)
               for c in sorted(cats) if gts[c]]  # fmt: skip
        s["map"] = float(np.mean(aps)) if aps else float("nan")
        return s

    cats = {m.category for m in matched}
    result = {
        "checkpoint": checkpoint,
        "gt": str(gt_root),
        "thresholds": {"map_rot": rot_threshold, "map_add": add_threshold},
        "overall": group(matched, cats),
        "per_category": {
            c: group([m for m in matched if m.category == c], {c}) for c in sorted(cats)
        },
        "per_level": {},
    }
    for lvl in sorted({m.level for m in matched if m.level is not None}):
        sub = [m for m in matched if m.level == lvl]
        s = metrics.summarize(
            [m.rot_err for m in sub], [m.add for m in sub], [m.diameter for m in sub]
        )
        result["per_level"][str(lvl)] = s
    return records.finite_or_none(result)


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


def _evaluate_frame(key, frame, im, info, kps, dets, gts) -> list[MatchedObject]:
    """Match one image's predictions to its labelled targets, per category; collect the
    detections and ground truths for mAP."""
    targets = [
        o for o in frame.objects
        if o.cam_from_obj is not None and (o.c2f is None or o.c2f.role == "target")
    ]  # fmt: skip
    cats = {info.category_of(o.obj_id) for o in targets} | {o.category for o in im.objects}
    out = []
    for cat in sorted(cats & set(kps)):
        cat_gts = [o for o in targets if info.category_of(o.obj_id) == cat]
        cat_preds = sorted((o for o in im.objects if o.category == cat), key=lambda o: -o.score)
        dets[cat] += [metrics.Detection(key, o.score, o.cam_from_obj) for o in cat_preds]
        gts[cat] += [metrics.GroundTruth(key, g.cam_from_obj) for g in cat_gts]
        diameter = diagonal(kps[cat].min(0), kps[cat].max(0))  # the cuboid's bounds
        matches = _match(cat_preds, cat_gts, kps[cat], max_add=diameter)
        for g, (rot, add) in zip(cat_gts, matches, strict=True):
            level = g.c2f.level if g.c2f is not None else None
            out.append(MatchedObject(cat, level, rot, add, diameter))
    return out


def _match(cat_preds, cat_gts, keypoints, max_add: float) -> list[tuple[float, float]]:
    """(rotation error, ADD) of each ground truth after greedy matching of the predictions
    (best confidence first) to the nearest unused ground truth by ADD, when that ADD is below
    max_add (dataset units); (NaN, NaN) for a ground truth no prediction claimed."""
    errors = [(math.nan, math.nan)] * len(cat_gts)
    free = list(range(len(cat_gts)))
    for o in cat_preds:
        if not free:
            break
        gt_poses = np.stack([cat_gts[j].cam_from_obj for j in free])
        adds = metrics.add_error(
            np.broadcast_to(o.cam_from_obj, gt_poses.shape), gt_poses, keypoints
        )
        if not (np.isfinite(adds) & (adds < max_add)).any():
            continue  # nowhere near any remaining target: a false positive, not a match
        k = int(np.nanargmin(adds))
        j = free.pop(k)
        R_gt = cat_gts[j].cam_from_obj[:3, :3]
        rot = float(metrics.rotation_error(o.cam_from_obj[:3, :3], R_gt))
        errors[j] = (rot, float(adds[k]))
    return errors


def markdown_table(result: dict) -> str:
    cols = ["n", "acc_pi6", "acc_pi18", "median_rot_err_deg", "median_add", "add_01d", "map"]
    lines = ["| group | " + " | ".join(cols) + " |", "| --- " * (len(cols) + 1) + "|"]

    def row(name, s):
        cells = []
        for c in cols:
            v = s.get(c)
            cells.append("-" if v is None else (str(v) if c == "n" else f"{v:.3f}"))
        lines.append(f"| {name} | " + " | ".join(cells) + " |")

    row("overall", result["overall"])
    for c, s in result["per_category"].items():
        row(c, s)
    for lvl, s in result["per_level"].items():
        row(f"L{lvl}", s)
    return "\n".join(lines) + "\n"


def plot_accuracy_by_level(result: dict, path: str | Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    levels = sorted(result["per_level"], key=int)
    fig, ax = plt.subplots(figsize=(4.5, 3.2))
    for key, label in (("acc_pi6", "acc @ pi/6"), ("acc_pi18", "acc @ pi/18")):
        ys = [result["per_level"][lv][key] for lv in levels]
        ax.plot(
            [int(lv) for lv in levels], [np.nan if y is None else y for y in ys], "o-", label=label
        )
    ax.set_xlabel("occlusion level")
    ax.set_ylabel("accuracy")
    ax.set_ylim(0, 1)
    ax.set_xticks([int(lv) for lv in levels])
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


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
    ap.add_argument("--add-threshold", type=float, default=5.0, help="mAP, dataset units")
    ap.add_argument("--trace", help="trace from c2f infer --trace: where answers were lost")
    args = ap.parse_args(argv)
    try:
        if not 0 < args.rot_threshold <= math.pi:
            raise ValueError(
                f"--rot-threshold: expected radians in (0, pi], got {args.rot_threshold}"
            )
        if not 0 < args.add_threshold < math.inf:
            raise ValueError(f"--add-threshold: expected a number > 0, got {args.add_threshold}")
        if args.out:
            out = Path(args.out)
            for path in (out, out.with_suffix(".md"), out.with_suffix(".png")):
                check_output_file(path, "--out")
        result = evaluate(args.pred, args.gt, args.split, args.rot_threshold, args.add_threshold)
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
        except OSError as exc:
            print(f"c2f eval: cannot write the outputs: {exc}", file=sys.stderr)
            return 1
    return 0
