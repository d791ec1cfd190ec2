"""Pose metrics (docs/method.md section 4).

Rotation error: geodesic angle ||logm(R1^T R2)||_F / sqrt(2) in radians, computed through the
rotation vector of R1^T R2 (identical value, and robust near pi where logm is ill-conditioned).
A prediction with non-finite entries is a failure: its error is NaN, accuracies count it as
wrong and medians count it as the worst error (pi for rotation, +inf for ADD). `c2f eval`
(infer.evaluate) never gets that far: it rejects a predictions file holding such a pose, or a
matrix that is not a rotation, as bad input (`pose_defect`, tolerance ROTATION_TOLERANCE).

ADD: mean distance between the 26 cuboid keypoints moved by the two poses, in the dataset's
length unit (not divided by object size). ADD-0.1d: ADD below 10% of the cuboid diameter.

Symmetry (dataset.json's category `symmetry`, SYMMETRIES), about the object frame's z axis (up,
through the origin at the cuboid centre; posecore/conventions.py): "none"; "z2", the object
looks the same turned by pi about z (cam_from_obj and cam_from_obj Rz(pi) are one pose);
"zinf", the same turned by any angle about z (a bottle). Both errors are then taken to the
copy of the ground truth nearest to the prediction, so a pose moved by the symmetry scores 0:
rotation error = min over S in the group of angle(R_pred, R_gt S), which for "zinf" is the
angle between the two poses' z axes; ADD-S = min over S of ADD(T_pred, T_gt S), exact for "z2"
(two copies); for "zinf", the copy Rz(theta) with theta the least-squares alignment of the
keypoints (closed form: maximise sum_i q_i . Rz(theta) x_i, q_i the predicted points in the
ground truth's object frame). This is BOP's "min over symmetries" kind of rule, not the
closest-point ADD-S: on 26 sparse keypoints closest points would reward wrong poses.

mAP: predictions sorted by confidence, each matched greedily to the unused ground truth of the
same image with the lowest ADD; a true positive needs ADD < add_threshold and rotation error <
rot_threshold; VOC all-point interpolated average precision. A ground truth marked `ignore`
(another occlusion level's, for per-level mAP) is matched like any other, but a prediction
that passes on it is dropped (neither TP nor FP) and it is no positive to find; a prediction
that fails the thresholds on its nearest ground truth, ignored or not, is a false positive.
"""

from __future__ import annotations

import math
from collections.abc import Hashable, Sequence
from dataclasses import dataclass

import numpy as np

from posecore.checks import as_array
from posecore.conventions import HALF_TURN_Z

#: How far a predicted rotation may be from one (predictions are written as floats, possibly
#: rounded or in float32): the largest entry of |R^T R - I| and |det R - 1| must not exceed it.
ROTATION_TOLERANCE = 1e-3

#: The symmetries a category may declare (dataset.json `symmetry`; see the module docstring).
SYMMETRIES = ("none", "z2", "zinf")

#: The rotations (S, 3, 3) of the discrete symmetry groups about the object's z axis.
_GROUPS = {
    "none": np.eye(3)[None],
    "z2": np.stack([np.eye(3), HALF_TURN_Z]),
}


def _check_symmetry(symmetry: str) -> None:
    if symmetry not in SYMMETRIES:
        raise ValueError(f"symmetry: expected one of {SYMMETRIES}, got {symmetry!r}")


def pose_defect(R, t=None, tol: float = ROTATION_TOLERANCE) -> str | None:
    """Why (R (3, 3), t (3,) or None) is not a rigid pose, in words; None when it is one.

    Checked in this order: non-finite entries of R, non-finite entries of t, orthonormality
    (max |R^T R - I| <= tol), orientation (|det R - 1| <= tol: a reflection is not a
    rotation). Meant for inputs read from files (`c2f eval`), where a bad pose must be named
    rather than scored.
    """
    R = np.asarray(R, dtype=np.float64)
    if R.shape != (3, 3):
        return f"rotation of shape {R.shape}, expected (3, 3)"
    if not np.all(np.isfinite(R)):
        return f"non-finite rotation entries ({_count_bad(R)} of 9)"
    if t is not None:
        t = np.asarray(t, dtype=np.float64)
        if t.shape != (3,):
            return f"translation of shape {t.shape}, expected (3,)"
        if not np.all(np.isfinite(t)):
            return f"non-finite translation entries ({_count_bad(t)} of 3)"
    ortho = float(np.max(np.abs(R.T @ R - np.eye(3))))
    if ortho > tol:
        return f"not a rotation: max |R^T R - I| = {ortho:.3g} > {tol:g}"
    det = float(np.linalg.det(R))
    if abs(det - 1.0) > tol:
        return f"not a rotation: det R = {det:.6g}, expected 1 (tolerance {tol:g})"
    return None


def _count_bad(a: np.ndarray) -> int:
    return int(np.count_nonzero(~np.isfinite(a)))


def rotation_error(R_pred, R_gt, symmetry: str = "none") -> np.ndarray:
    """Geodesic angle (radians, in [0, pi]) between rotations (*, 3, 3), modulo the category's
    symmetry (module docstring; "zinf": the angle between the z axes); NaN where R_pred is not
    finite. Shapes broadcast; returns shape (*).
    """
    _check_symmetry(symmetry)
    R_pred = as_array(R_pred, "R_pred", ("...", 3, 3), finite=False)
    R_gt = as_array(R_gt, "R_gt", ("...", 3, 3))
    R_pred, R_gt = np.broadcast_arrays(R_pred, R_gt)
    batch = R_pred.shape[:-2]
    rel = (np.swapaxes(R_pred, -1, -2) @ R_gt).reshape(-1, 3, 3)
    out = np.full(rel.shape[0], np.nan)
    ok = np.all(np.isfinite(rel), axis=(1, 2))
    if np.any(ok):
        # Project onto SO(3) first (SVD) so slightly non-orthonormal predictions are measured
        # by their nearest rotation rather than rejected.
        U, _, Vt = np.linalg.svd(rel[ok])
        D = np.ones((U.shape[0], 3))
        D[:, 2] = np.sign(np.linalg.det(U @ Vt))
        Rn = (U * D[:, None, :]) @ Vt
        if symmetry == "zinf":  # angle between z and Rn z = between the poses' z axes
            z = Rn[:, :, 2]
            out[ok] = np.arctan2(np.linalg.norm(z[:, :2], axis=1), z[:, 2])
        else:
            # Imported here, not at the top: posecore.records imports this module for
            # SYMMETRIES, and scipy.spatial costs every `c2f` and Blender worker start 0.2 s.
            from scipy.spatial.transform import Rotation

            angles = [Rotation.from_matrix(Rn @ S).magnitude() for S in _GROUPS[symmetry]]
            out[ok] = np.minimum(np.min(angles, axis=0), math.pi)
    return out.reshape(batch)


def add_error(cam_from_obj_pred, cam_from_obj_gt, keypoints, symmetry: str = "none") -> np.ndarray:
    """ADD (*,), dataset length units: mean distance of keypoints (P, 3) moved by the two poses
    (*, 4, 4); for a symmetric category ADD-S, the ADD to the ground truth's symmetric copy
    nearest to the prediction (module docstring). NaN where the prediction is not finite."""
    _check_symmetry(symmetry)
    Tp = as_array(cam_from_obj_pred, "cam_from_obj_pred", ("...", 4, 4), finite=False)
    Tg = as_array(cam_from_obj_gt, "cam_from_obj_gt", ("...", 4, 4))
    kp = as_array(keypoints, "keypoints", (None, 3))
    Tp, Tg = np.broadcast_arrays(Tp, Tg)
    Xp = np.einsum("...ij,pj->...pi", Tp[..., :3, :3], kp) + Tp[..., None, :3, 3]
    if symmetry == "zinf":
        # Predicted points in the ground truth's object frame; theta maximises
        # sum_i q_i . Rz(theta) x_i = A cos(theta) + B sin(theta) + const.
        with np.errstate(invalid="ignore"):
            q = np.einsum("...ji,...pj->...pi", Tg[..., :3, :3], Xp - Tg[..., None, :3, 3])
            a = np.sum(q[..., 0] * kp[:, 0] + q[..., 1] * kp[:, 1], axis=-1)
            b = np.sum(q[..., 1] * kp[:, 0] - q[..., 0] * kp[:, 1], axis=-1)
        th = np.arctan2(b, a)
        c, sn = np.cos(th), np.sin(th)
        S = np.zeros(th.shape + (3, 3))
        S[..., 0, 0], S[..., 0, 1], S[..., 1, 0], S[..., 1, 1] = c, -sn, sn, c
        S[..., 2, 2] = 1.0
        groups = [S]
    else:
        groups = list(_GROUPS[symmetry])
    adds = []
    for S in groups:
        R = Tg[..., :3, :3] @ S
        Xg = np.einsum("...ij,pj->...pi", R, kp) + Tg[..., None, :3, 3]
        with np.errstate(invalid="ignore"):
            adds.append(np.linalg.norm(Xp - Xg, axis=-1).mean(axis=-1))
    return np.min(adds, axis=0)


def accuracy(errors, threshold: float) -> float:
    """Share of errors (N,) below `threshold`; NaN errors count as wrong; NaN when N = 0."""
    e = as_array(errors, "errors", (None,), finite=False)
    if e.size == 0:
        return float("nan")
    with np.errstate(invalid="ignore"):
        return float(np.mean(np.where(np.isnan(e), False, e < threshold)))


def robust_median(errors, worst: float) -> float:
    """Median of errors (N,) with NaN replaced by `worst` (pi for rotation, inf for ADD)."""
    e = as_array(errors, "errors", (None,), finite=False)
    if e.size == 0:
        return float("nan")
    return float(np.median(np.where(np.isnan(e), worst, e)))


def voc_ap(recall, precision) -> float:
    """VOC all-point interpolated average precision of a PR curve (N,), (N,)."""
    r = np.concatenate([[0.0], as_array(recall, "recall", (None,)), [1.0]])
    p = np.concatenate([[0.0], as_array(precision, "precision", (None,)), [0.0]])
    p = np.maximum.accumulate(p[::-1])[::-1]  # precision envelope
    i = np.flatnonzero(r[1:] != r[:-1])
    return float(np.sum((r[i + 1] - r[i]) * p[i + 1]))


@dataclass(frozen=True)
class Detection:
    """One predicted object: image key, confidence, and pose cam_from_obj (4, 4)."""

    image: Hashable
    score: float
    cam_from_obj: np.ndarray


@dataclass(frozen=True)
class GroundTruth:
    """One ground-truth object: image key and pose cam_from_obj (4, 4); `ignore`: neither a
    positive to find nor a false positive to hit (module docstring)."""

    image: Hashable
    cam_from_obj: np.ndarray
    ignore: bool = False


def mean_average_precision(
    detections: Sequence[Detection],
    ground_truths: Sequence[GroundTruth],
    keypoints,
    rot_threshold: float = math.pi / 3,
    add_threshold: float = 5.0,
    symmetry: str = "none",
) -> float:
    """AP of detections against ground truths of one category (see module docstring).

    rot_threshold in radians, add_threshold in the keypoints' length unit; errors modulo
    `symmetry`. Returns NaN when no ground truth is a positive (none, or all ignored).
    Non-finite or NaN-scored detections rank last and never match.
    """
    kp = as_array(keypoints, "keypoints", (None, 3))
    n_pos = sum(not g.ignore for g in ground_truths)
    if not n_pos:
        return float("nan")
    by_image: dict[Hashable, list[int]] = {}
    for j, g in enumerate(ground_truths):
        by_image.setdefault(g.image, []).append(j)
    used = np.zeros(len(ground_truths), dtype=bool)
    scores = np.array([d.score if math.isfinite(d.score) else -np.inf for d in detections])
    order = np.argsort(-scores, kind="stable")
    tp = np.zeros(len(detections))
    kept = np.ones(len(detections), dtype=bool)  # False: dropped on an ignored ground truth
    for rank, i in enumerate(order):
        det = detections[i]
        cands = [j for j in by_image.get(det.image, []) if not used[j]]
        if not cands:
            continue
        gts = np.stack([ground_truths[j].cam_from_obj for j in cands])
        add = add_error(np.broadcast_to(det.cam_from_obj, gts.shape), gts, kp, symmetry)
        rot = rotation_error(
            np.broadcast_to(det.cam_from_obj[:3, :3], (len(cands), 3, 3)),
            gts[:, :3, :3],
            symmetry,
        )
        add = np.where(np.isnan(add), np.inf, add)
        best = int(np.argmin(add))
        if add[best] < add_threshold and rot[best] < rot_threshold:
            used[cands[best]] = True
            if ground_truths[cands[best]].ignore:
                kept[rank] = False
            else:
                tp[rank] = 1.0
    tp = tp[kept]
    if len(tp) == 0:
        return 0.0
    ctp = np.cumsum(tp)
    n = np.arange(1, len(tp) + 1)
    return voc_ap(ctp / n_pos, ctp / n)


def summarize(rot_errors, add_errors, diameters) -> dict[str, float]:
    """The per-group figures of a metrics JSON: acc_pi6, acc_pi18, median_rot_err_deg,
    median_add, add_01d and n, from matched errors (N,) and object diameters (N,)."""
    re = as_array(rot_errors, "rot_errors", (None,), finite=False)
    ae = as_array(add_errors, "add_errors", (None,), finite=False)
    dia = as_array(diameters, "diameters", (re.shape[0],))
    if ae.shape != re.shape:
        raise ValueError(f"add_errors: expected shape {re.shape}, got {ae.shape}")
    with np.errstate(invalid="ignore"):
        add01 = np.where(np.isnan(ae), False, ae < 0.1 * dia)
    return {
        "acc_pi6": accuracy(re, math.pi / 6),
        "acc_pi18": accuracy(re, math.pi / 18),
        "median_rot_err_deg": math.degrees(robust_median(re, math.pi)),
        "median_add": robust_median(ae, math.inf),
        "add_01d": float(np.mean(add01)) if re.size else float("nan"),
        "n": int(re.size),
    }
