import math

import numpy as np
import pytest
from scipy.linalg import logm

from posecore import metrics, se3
from posecore.cuboid import add_keypoints
from posecore.metrics import Detection, GroundTruth


def test_rotation_error_matches_logm_formula(rng):
    R1 = se3.random_rotation(rng, 30)
    R2 = se3.random_rotation(rng, 30)
    err = metrics.rotation_error(R1, R2)
    for i in range(30):
        ref = np.linalg.norm(logm(R1[i].T @ R2[i]), "fro") / math.sqrt(2)
        if err[i] < 3.0:  # logm is ill-conditioned near pi; compare where it is reliable
            assert err[i] == pytest.approx(ref.real, abs=1e-7)


def test_rotation_error_known_values_and_near_pi():
    I = np.eye(3)
    assert metrics.rotation_error(I, se3.rotation_about("x", 0.3)) == pytest.approx(0.3)
    assert metrics.rotation_error(I, se3.rotation_about("z", math.pi)) == pytest.approx(math.pi)
    near = se3.rotation_about("y", math.pi - 1e-7)
    assert metrics.rotation_error(I, near) == pytest.approx(math.pi - 1e-7, abs=1e-9)
    assert metrics.rotation_error(I, I) == pytest.approx(0.0, abs=1e-12)


def test_nan_prediction_is_a_failure_not_a_crash():
    R_pred = np.stack([np.eye(3), np.full((3, 3), np.nan)])
    err = metrics.rotation_error(R_pred, np.eye(3))
    assert err[0] == 0 and np.isnan(err[1])
    assert metrics.accuracy(err, math.pi / 6) == 0.5
    assert metrics.robust_median(np.array([0.1, np.nan, np.nan]), math.pi) == math.pi


def test_add_known_value():
    kp = add_keypoints([-1, -1, -1], [1, 1, 1])
    T = np.eye(4)
    T2 = np.eye(4)
    T2[:3, 3] = [0.3, 0.4, 0.0]  # pure translation: every point moves 0.5
    assert metrics.add_error(T2, T, kp) == pytest.approx(0.5)
    T3 = se3.make_transform(se3.rotation_about("z", math.pi), [0, 0, 0])
    # 180 degrees about z: a point (x, y, z) moves 2 * sqrt(x^2 + y^2)
    expected = np.mean(2 * np.linalg.norm(kp[:, :2], axis=1))
    assert metrics.add_error(T3, T, kp) == pytest.approx(expected)


def test_voc_ap_known_values():
    assert metrics.voc_ap(np.array([0.5, 1.0]), np.array([1.0, 1.0])) == pytest.approx(1.0)
    # one TP then one FP then one TP out of 2 GT: recall 0.5, 0.5, 1; precision 1, .5, 2/3
    ap = metrics.voc_ap(np.array([0.5, 0.5, 1.0]), np.array([1.0, 0.5, 2 / 3]))
    assert ap == pytest.approx(0.5 * 1.0 + 0.5 * 2 / 3)


def test_map_greedy_matching():
    kp = add_keypoints([-1, -1, -1], [1, 1, 1])
    gt_pose = np.eye(4)
    gt_pose[2, 3] = 10.0
    far = gt_pose.copy()
    far[0, 3] += 20.0  # ADD 20 > 5
    flipped = se3.make_transform(se3.rotation_about("x", 2.0), [0, 0, 10])  # rot > pi/3
    gts = [GroundTruth("a", gt_pose), GroundTruth("b", gt_pose)]
    dets = [
        Detection("a", 0.9, gt_pose),  # TP
        Detection("a", 0.8, gt_pose),  # duplicate: FP (gt already used)
        Detection("b", 0.7, far),  # FP (ADD)
        Detection("b", 0.6, gt_pose),  # TP
        Detection("b", 0.5, flipped),  # FP (rotation)
    ]
    # PR: (0.5, 1), (0.5, .5), (0.5, 1/3), (1, .5), (1, .4) -> AP = 0.5 * 1 + 0.5 * 0.5
    ap = metrics.mean_average_precision(dets, gts, kp)
    assert ap == pytest.approx(0.75)
    # A looser ADD threshold makes "far" the TP of image b, and the exact one a duplicate.
    loose = metrics.mean_average_precision(dets, gts, kp, add_threshold=30.0)
    assert loose == pytest.approx(0.5 * 1.0 + 0.5 * 2 / 3)
    assert math.isnan(metrics.mean_average_precision(dets, [], kp))
    nan_det = Detection("a", float("nan"), np.full((4, 4), np.nan))
    assert metrics.mean_average_precision([nan_det], gts, kp) == 0.0


def test_summarize():
    s = metrics.summarize(
        np.array([0.1, 0.4, 1.0, np.nan]), np.array([0.05, 0.2, 3.0, np.nan]), np.full(4, 1.0)
    )
    assert s["acc_pi6"] == 0.5 and s["acc_pi18"] == 0.25 and s["n"] == 4
    assert s["add_01d"] == 0.25
    assert s["median_rot_err_deg"] == pytest.approx(math.degrees(0.7))


def test_pose_defect_names_what_is_wrong():
    R = se3.rotation_about("z", 0.7)
    assert metrics.pose_defect(R, [0.0, 0.0, 5.0]) is None
    # Rounded to 4 decimals (within the 1e-3 tolerance) is still a rotation.
    assert metrics.pose_defect(np.round(R, 4)) is None
    nan = R.copy()
    nan[1, 2] = np.nan
    assert "non-finite rotation entries (1 of 9)" in metrics.pose_defect(nan)
    assert "non-finite translation" in metrics.pose_defect(R, [0.0, np.inf, 1.0])
    assert "|R^T R - I| = 3 > 0.001" in metrics.pose_defect(2 * np.eye(3))
    assert "|R^T R - I|" in metrics.pose_defect(R + 2e-3)
    reflection = np.diag([1.0, 1.0, -1.0])  # orthonormal, det -1
    assert "det R = -1" in metrics.pose_defect(reflection)
    assert "shape" in metrics.pose_defect(np.eye(2))
    assert metrics.ROTATION_TOLERANCE == 1e-3
