import math

import numpy as np
import pytest

from posecore import camera, pascal3d, se3
from posecore.pascal3d import Viewpoint


def independent_pascal3d_projection(X, a, e, theta, d, px, py, f):
    """docs/method.md section 4 written out a second time, as a 3x4 matrix like the MATLAB code."""
    C = np.array([d * np.cos(e) * np.sin(a), -d * np.cos(e) * np.cos(a), d * np.sin(e)])
    a2, e2 = -a, -(np.pi / 2 - e)
    Rz = np.array([[np.cos(a2), -np.sin(a2), 0], [np.sin(a2), np.cos(a2), 0], [0, 0, 1]])
    Rx = np.array([[1, 0, 0], [0, np.cos(e2), -np.sin(e2)], [0, np.sin(e2), np.cos(e2)]])
    R = Rx @ Rz
    P = np.array([[f, 0, 0], [0, f, 0], [0, 0, -1]]) @ np.hstack([R, -R @ C[:, None]])
    x = P @ np.vstack([X.T, np.ones(len(X))])
    x = x[:2] / x[2]
    R2 = np.array([[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]])
    x = R2 @ x
    x[1] = -x[1]
    return (x + np.array([[px], [py]])).T


def random_viewpoint(rng, focal=3000.0):
    return Viewpoint(
        azimuth=rng.uniform(0, 2 * np.pi),
        elevation=rng.uniform(-1.4, 1.4),
        theta=rng.uniform(-np.pi, np.pi),
        distance=rng.uniform(3, 30),
        px=rng.uniform(0, 500),
        py=rng.uniform(0, 400),
        focal=focal,
    )


def test_virtual_camera_equals_pascal3d_projection(rng):
    for _ in range(50):
        vp = random_viewpoint(rng)
        X = rng.uniform(-1, 1, size=(40, 3))
        ref = independent_pascal3d_projection(
            X, vp.azimuth, vp.elevation, vp.theta, vp.distance, vp.px, vp.py, vp.focal
        )
        np.testing.assert_allclose(pascal3d.project_pascal3d(X, vp), ref, atol=1e-8)
        T, K = pascal3d.to_virtual_camera(vp)
        uv = camera.project(se3.transform_points(T, X), K)
        np.testing.assert_allclose(uv, ref, atol=1e-8)
        back = pascal3d.from_virtual_camera(T, K)
        np.testing.assert_allclose(
            [back.azimuth, back.elevation, back.theta, back.distance, back.px, back.py],
            [vp.azimuth, vp.elevation, vp.theta, vp.distance, vp.px, vp.py],
            atol=1e-9,
        )


def test_known_view_front_at_azimuth_zero():
    # Azimuth 0, elevation 0: the camera sits on -y and sees the front; object +x is image right
    # and object +z is image up.
    vp = Viewpoint(0.0, 0.0, 0.0, 10.0, 200.0, 150.0, 1000.0)
    T, K = pascal3d.to_virtual_camera(vp)
    C = se3.invert(T)[:3, 3]
    np.testing.assert_allclose(C, [0, -10, 0], atol=1e-12)
    uv = camera.project(se3.transform_points(T, [[1, 0, 0], [0, 0, 1]]), K)
    assert uv[0, 0] > 200 and abs(uv[0, 1] - 150) < 1e-9
    assert uv[1, 1] < 150 and abs(uv[1, 0] - 200) < 1e-9


def test_ray_corrected_round_trip_exact(rng):
    K = np.array([[3000.0, 0, 250.0], [0, 3000.0, 187.5], [0, 0, 1]])
    for _ in range(200):
        vp = random_viewpoint(rng)
        T = pascal3d.to_cam_from_obj(vp, K)
        back = pascal3d.from_cam_from_obj(T, K)
        np.testing.assert_allclose(
            [back.azimuth, back.elevation, back.theta, back.distance, back.px, back.py],
            [vp.azimuth, vp.elevation, vp.theta, vp.distance, vp.px, vp.py],
            atol=1e-9,
        )
        np.testing.assert_allclose(pascal3d.to_cam_from_obj(back, K), T, atol=1e-9)
        # The origin lies on the ray through (px, py) at distance d.
        np.testing.assert_allclose(camera.project(T[None, :3, 3], K)[0], [vp.px, vp.py], atol=1e-9)
        assert np.linalg.norm(T[:3, 3]) == pytest.approx(vp.distance, abs=1e-12)


def test_ray_corrected_equals_virtual_at_principal_point(rng):
    K = np.array([[3000.0, 0, 250.0], [0, 3000.0, 187.5], [0, 0, 1]])
    vp = random_viewpoint(rng)
    vp = Viewpoint(vp.azimuth, vp.elevation, vp.theta, vp.distance, 250.0, 187.5)
    Tv, Kv = pascal3d.to_virtual_camera(vp)
    np.testing.assert_allclose(pascal3d.to_cam_from_obj(vp, K), Tv, atol=1e-12)
    np.testing.assert_allclose(Kv, K)


def test_ray_corrected_beats_reference_approximation_off_centre(rng):
    """Off-centre objects: the ray-corrected pose reproduces the annotated image better."""
    K = np.array([[3000.0, 0, 250.0], [0, 3000.0, 187.5], [0, 0, 1]])
    X = rng.uniform(-1, 1, size=(100, 3))
    errs_exact, errs_ref = [], []
    for _ in range(30):
        vp = Viewpoint(
            rng.uniform(0, 6.2),
            rng.uniform(-0.5, 0.5),
            rng.uniform(-0.3, 0.3),
            5.0,
            rng.uniform(0, 500),
            rng.uniform(0, 375),
        )
        target = pascal3d.project_pascal3d(X, vp)
        for T, errs in (
            (pascal3d.to_cam_from_obj(vp, K), errs_exact),
            (pascal3d.reference_approx_to_cam_from_obj(vp, K), errs_ref),
        ):
            errs.append(np.abs(camera.project(se3.transform_points(T, X), K) - target).max())
        # the approximation keeps the rotation, so its angles read back unchanged
        back = pascal3d.reference_approx_from_cam_from_obj(
            pascal3d.reference_approx_to_cam_from_obj(vp, K), K
        )
        assert back.azimuth == pytest.approx(vp.azimuth % (2 * math.pi), abs=1e-9)
        assert back.distance == pytest.approx(vp.distance, abs=1e-9)
    assert np.median(errs_exact) < np.median(errs_ref)


def test_angles_round_trip_including_poles():
    for e in (math.pi / 2, -math.pi / 2):
        R = pascal3d.rotation_from_angles(0.3, e, 0.4)
        a, e2, th = pascal3d.angles_from_rotation(R)
        np.testing.assert_allclose(pascal3d.rotation_from_angles(a, e2, th), R, atol=1e-9)


def test_viewpoint_validation():
    with pytest.raises(ValueError, match="distance"):
        Viewpoint(0, 0, 0, -1.0, 0, 0)
    with pytest.raises(ValueError, match="azimuth"):
        Viewpoint(float("nan"), 0, 0, 1.0, 0, 0)
    with pytest.raises(ValueError, match="missing field"):
        Viewpoint.from_dict({"azimuth": 0.0})
    vp = Viewpoint(0.1, 0.2, 0.3, 4.0, 5.0, 6.0, 700.0)
    assert Viewpoint.from_dict(vp.to_dict()) == vp


def test_the_half_turn_about_z_is_azimuth_plus_pi(rng):
    """conventions.HALF_TURN_Z (the flip check's and the z2 group's) applied on the object side
    is the PASCAL3D+ viewpoint with azimuth + pi: the same camera sees the object's back."""
    from posecore.conventions import HALF_TURN_Z

    for _ in range(5):
        a, e, th = rng.uniform(0, 2 * math.pi), rng.uniform(-1.2, 1.2), rng.uniform(-0.5, 0.5)
        R = pascal3d.rotation_from_angles(a, e, th)
        turned = pascal3d.rotation_from_angles(a + math.pi, e, th)
        np.testing.assert_allclose(R @ HALF_TURN_Z, turned, atol=1e-12)
    front = np.array([0.0, -1.0, 0.0])  # the object's front, -y (posecore.conventions)
    np.testing.assert_allclose(HALF_TURN_Z @ front, -front)
    np.testing.assert_allclose(HALF_TURN_Z @ [0.0, 0.0, 1.0], [0.0, 0.0, 1.0])  # up stays up
