"""`c2f calibrate`: turn the estimator's evidence into a probability that an estimate is a real
object, fitted on labelled images the model was not trained on.

    c2f calibrate --checkpoint RUN/checkpoints/last.pt --data VAL_DIR [--split S]
                  [--config configs/infer/X.yaml] [--out CALIB.json] [--max-images N]

Why: the evidence (infer.estimate: the sum over an object's silhouette of object - clutter
score, the pixels other objects won left out) ranks well within a set, but its scale depends on
the model, the image size and the object's size, so no fixed threshold says "confident".
Calibrated, an estimate's probability is comparable across images and models; `c2f infer`
writes it with every estimate, drops those below `estimate.min_probability` (default 0: none),
and `--viz` draws those under 0.5 thin and grey. The probability is only as good as the fitting
set is like the images: fitted on in-domain renders, it rates real cars in unfamiliar renders
low (docs/results.md), which is why nothing is dropped by default.

Model: logistic regression on three features of each final estimate (`FEATURES`):
    evidence_cells = evidence_explained / 100 (feature-map cells' worth of net support),
    mean_margin    = evidence_explained / silhouette_cells (support per silhouette cell),
    log_cells      = log(silhouette_cells) (apparent size),
standardised with the fitting set's mean and standard deviation, fitted by scipy's L-BFGS on the
summed log loss plus L2_PENALTY x |w|^2 (the intercept free). Labels: an estimate is positive when
it is a detection of a labelled target, the eval's matching gate (infer.evaluate): taken in
order of score, the first estimate whose ADD to an unclaimed target of its category is below
the category's diameter; a second estimate on the same target (a duplicate) and one far from
every target are negative. The rotation is not part of the label: the probability says
"there is a car here", not "its pose is right".

The fit is written as JSON (default: beside the checkpoint, `<stem>.calibration.json`, where
`c2f infer` finds it): features, mean, std, weights, intercept, and what it was fitted on (the
checkpoint, the data, counts, the log loss and the accuracy at 0.5 on the fitting set).

Exit codes: 0 done; 2 bad input (a bad argument, config, checkpoint or dataset, named in one
line; nothing written); 1 a failed run (too few estimates of either label to fit, or the file
could not be written).
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from infer.args import add_device_argument, check_device, iter_inputs

# the file's model lives in infer.calibration (the predictor reads it there); re-exported here
# because a calibration is this command's product
from infer.calibration import FEATURES, SCHEMA, Calibration, default_path, features
from infer.matching import detection_labels, frame_labels
from posecore import records
from posecore.cuboid import add_keypoints

__all__ = ["FEATURES", "SCHEMA", "Calibration", "default_path", "detection_labels", "features",
           "fit", "frame_labels", "main"]  # fmt: skip

#: the L2 penalty's weight on the summed log loss (scikit-learn's default, C = 1)
L2_PENALTY = 0.5
#: fewer estimates of either label than this, and there is nothing to fit
MIN_PER_LABEL = 5


def fit(X: np.ndarray, y: np.ndarray, fitted_on: dict | None = None) -> Calibration:
    """Logistic regression of labels y (N,) in {0, 1} on features X (N, 3); ValueError when
    either label has fewer than MIN_PER_LABEL rows."""
    from scipy.optimize import minimize

    X, y = np.asarray(X, float), np.asarray(y, float)
    n_pos, n_neg = int(y.sum()), int(len(y) - y.sum())
    if min(n_pos, n_neg) < MIN_PER_LABEL:
        raise ValueError(
            f"need at least {MIN_PER_LABEL} estimates of each label to fit, got {n_pos} "
            f"detections and {n_neg} false ones"
        )
    mean, std = X.mean(0), X.std(0)
    std[std < 1e-9] = 1.0
    Z = (X - mean) / std

    def loss(p: np.ndarray) -> tuple[float, np.ndarray]:
        w, b = p[:-1], p[-1]
        s = Z @ w + b
        # mean log loss, stable: log(1 + e^s) - y s
        # the summed loss over N, so that the optimiser sees numbers of order 1
        n = len(y)
        value = np.mean(np.logaddexp(0.0, s) - y * s) + L2_PENALTY * float(w @ w) / n
        r = 1.0 / (1.0 + np.exp(-s)) - y
        grad = np.concatenate([Z.T @ r / n + 2 * L2_PENALTY * w / n, [r.mean()]])
        return float(value), grad

    res = minimize(loss, np.zeros(X.shape[1] + 1), jac=True, method="L-BFGS-B")
    w, b = res.x[:-1], float(res.x[-1])
    p = 1.0 / (1.0 + np.exp(-(Z @ w + b)))
    eps = 1e-12
    summary = {
        "estimates": len(y),
        "detections": n_pos,
        "log_loss": float(-np.mean(y * np.log(p + eps) + (1 - y) * np.log(1 - p + eps))),
        "accuracy_at_0.5": float(np.mean((p >= 0.5) == (y > 0.5))),
    }
    return Calibration(mean.tolist(), std.tolist(), w.tolist(), b, {**(fitted_on or {}), **summary})


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="c2f calibrate", description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", required=True)
    ap.add_argument("--data", required=True, help="labelled dataset folder (not the test set)")
    ap.add_argument("--split", help="its split (default: all)")
    ap.add_argument("--config", help="infer YAML preset (the one inference will use)")
    ap.add_argument("--out", help="calibration JSON (default: beside the checkpoint)")
    ap.add_argument("--max-images", type=int, help="use at most N images")
    ap.add_argument("--quiet", action="store_true")
    add_device_argument(ap)
    args = ap.parse_args(argv)
    try:
        from infer.config import load_infer_config
        from infer.paths import check_output_file, check_overlaps

        if args.max_images is not None and args.max_images < 1:
            raise ValueError(f"--max-images: expected an integer >= 1, got {args.max_images}")
        check_device(args.device)
        out = Path(args.out) if args.out else default_path(args.checkpoint)
        check_output_file(out, "--out")
        ins = [("--checkpoint", args.checkpoint), ("--config", args.config)]
        check_overlaps([("--out", out)], ins, [("--data", args.data)])
        info = records.read_dataset_info(args.data)
        items = list(iter_inputs(Path(args.data), args.split))
        if args.max_images:
            items = items[: args.max_images]
        if not items:
            raise ValueError(f"--data: no images in {args.data} (split {args.split or 'all'})")
        # calibrate what inference will produce: every estimate, none dropped by probability
        cfg = replace(load_infer_config(args.config), calibration=None)
        from infer.predictor import Predictor

        predictor = Predictor(args.checkpoint, args.device, cfg)
    except (ValueError, OSError) as exc:  # ConfigError, RecordError, CheckpointError too
        print(f"c2f calibrate: {exc}", file=sys.stderr)
        return 2
    kps = {c: add_keypoints(ci.cuboid_lower, ci.cuboid_upper) for c, ci in info.categories.items()}
    X, y = [], []
    for i, (_key, path, K, *_rest, frame) in enumerate(items):
        try:  # a labelled image that cannot be read, or of a camera out of range: bad input
            rgb = records.read_rgb(path)
            ests, _ = predictor.predict(rgb, K)
        except ValueError as exc:  # RecordError too
            print(f"c2f calibrate: {path}: {exc}; nothing written", file=sys.stderr)
            return 2
        for _cat, mine, labels in frame_labels(ests, frame, info, kps):
            y += labels
            X += [features(e.extra) for e in mine]
        if not args.quiet:
            print(f"[calibrate] {i + 1}/{len(items)} images, {len(y)} estimates", file=sys.stderr)
    try:
        calib = fit(np.array(X).reshape(-1, len(FEATURES)), np.array(y),
                    {"checkpoint": str(args.checkpoint), "data": str(args.data),
                     "split": args.split, "images": len(items)})  # fmt: skip
    except ValueError as exc:
        print(f"c2f calibrate: {args.data}: {exc}", file=sys.stderr)
        return 1
    try:
        records.atomic_write_json(out, calib.to_json())
    except OSError as exc:
        print(f"c2f calibrate: cannot write {out}: {exc}", file=sys.stderr)
        return 1
    f = calib.fitted_on
    print(f"c2f calibrate: {f['estimates']} estimates ({f['detections']} detections) of "
          f"{len(items)} images, log loss {f['log_loss']:.3f}, accuracy at 0.5 "
          f"{f['accuracy_at_0.5']:.3f} -> {out}")  # fmt: skip
    return 0
