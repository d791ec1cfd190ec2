"""The 2D rule of infer.matching with known values: a cuboid's silhouette (hand-counted pixels of
a box seen face on, and a turned box against scipy's convex hull), the pixels' owners, and the
claims of estimates lying on another object's pixels."""

import math

import numpy as np
import pytest
from scipy.spatial import Delaunay

from infer.matching import cuboid_silhouette, owner_map, pixel_owner_claims
from posecore import se3
from posecore.camera import project
from posecore.cuboid import add_keypoints

K = np.array([[100.0, 0, 50], [0, 100.0, 50], [0, 0, 1]])
CUBE = add_keypoints([-1.0, -1.0, -1.0], [1.0, 1.0, 1.0])
# a car's and a bus's cuboids (metres), as tests/infer/test_confusions.py
CAR = add_keypoints([-0.9, -2.2, -0.7], [0.9, 2.2, 0.7])
BUS = add_keypoints([-1.3, -6.0, -1.6], [1.3, 6.0, 1.6])
K_VGA = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])


def _at(x, y, z, R=None):
    return se3.make_transform(np.eye(3) if R is None else R, [x, y, z])


def test_face_on_cube_is_its_front_face():
    """A 2 m cube 10 m ahead, face on: its silhouette is the front face (z = 9 m), u and v in
    50 +- 100/9 = [38.89, 61.11], so the pixel centres 39..61: 23 x 23 = 529 pixels."""
    sil = cuboid_silhouette(_at(0, 0, 10), K, CUBE, (101, 101))
    assert sil.sum() == 529
    vs, us = np.nonzero(sil)
    assert (us.min(), us.max(), vs.min(), vs.max()) == (39, 61, 39, 61)


def test_silhouette_is_clipped_to_the_image_and_empty_behind_the_camera():
    """Moved 1 m right, its front face spans u in [50, 50 + 200 / 9 = 72.2]; in a 60-pixel-wide
    image that is columns 50..59 of its 23 rows. A cube through the camera plane, or wholly
    outside the image, has none."""
    sil = cuboid_silhouette(_at(1, 0, 10), K, CUBE, (101, 60))
    assert sil.sum() == 10 * 23 and np.nonzero(sil)[1].min() == 50
    assert not cuboid_silhouette(_at(0, 0, 0.5), K, CUBE, (101, 101)).any()
    assert not cuboid_silhouette(_at(50, 0, 10), K, CUBE, (101, 101)).any()


def test_turned_cube_matches_scipy_hull():
    """A cube turned about two axes: its silhouette equals the pixel centres scipy's Delaunay
    triangulation of the projected keypoints holds (an independent hull), away from the hull's
    boundary where rounding may decide."""
    R = se3.rotation_about("x", 0.7) @ se3.rotation_about("y", -0.4)
    T = _at(0.3, -0.2, 8, R)
    sil = cuboid_silhouette(T, K, CUBE, (101, 101))
    uv = project(CUBE @ R.T + T[:3, 3], K)
    tri = Delaunay(uv)
    vv, uu = np.mgrid[0:101, 0:101]
    pix = np.stack([uu.ravel(), vv.ravel()], 1).astype(float)
    ref = (tri.find_simplex(pix) >= 0).reshape(101, 101)
    # pixels within 1e-6 of the boundary: where the two may differ by rounding
    near = np.zeros_like(ref)
    for d in ((1e-6, 0), (-1e-6, 0), (0, 1e-6), (0, -1e-6)):
        near |= (tri.find_simplex(pix + d) >= 0).reshape(101, 101) != ref
    assert sil.sum() > 300
    assert np.array_equal(sil[~near], ref[~near])


def test_owner_map_later_wins_and_background_is_minus_one():
    a, b = np.zeros((4, 4), bool), np.zeros((4, 4), bool)
    a[:2, :3], b[1:, 2:] = True, True
    own = owner_map({7: a, 3: b}, (4, 4))
    assert own.tolist() == [[7, 7, 7, -1], [7, 7, 3, 3], [-1, -1, 3, 3], [-1, -1, 3, 3]]


def test_claims_majority_share_claimable_and_once():
    """Owners 1 (6 pixels) and 2 (3 pixels) over a 3 x 4 image, background 3 pixels."""
    own = np.array([[1, 1, 1, 2], [1, 1, 1, 2], [-1, -1, -1, 2]])
    whole = np.ones((3, 4), bool)
    left = np.zeros((3, 4), bool)
    left[:2, :3] = True  # all on 1
    col = np.zeros((3, 4), bool)
    col[:, 3] = True  # all on 2
    half = np.zeros((3, 4), bool)
    half[1:, :2] = True  # 2 pixels on 1, 2 on the background: a share of exactly 0.5
    assert pixel_owner_claims([whole], own, {1, 2}) == [(1, 0.5)]
    assert pixel_owner_claims([half], own, {1}) == [(1, 0.5)]
    assert pixel_owner_claims([half], own, {1}, min_share=0.51) == [None]
    # each object once; the second silhouette on 1 finds it taken
    assert pixel_owner_claims([left, left, col], own, {1, 2}) == [(1, 1.0), None, (2, 1.0)]
    # an owner that is not claimable (the estimate's own category, an occluder) stops it
    assert pixel_owner_claims([left], own, {2}) == [None]
    bg = np.zeros((3, 4), bool)
    bg[2, :3] = True
    assert pixel_owner_claims([bg, np.zeros((3, 4), bool)], own, {1, 2}) == [None, None]


def test_car_on_a_bus_pixels_hand_counted_share():
    """Session 13's miss: a car estimate at 15 m in front of a bus target at 30 m, both face on
    at the image centre (500 px focal, centre (320, 240), 641 x 481). The car's front face
    (z = 14.3 m): u 320 +- 450 / 14.3 -> columns 289..351 (63), v 240 +- 1100 / 14.3 -> rows
    164..316 (153). The bus's (z = 28.4 m): u 320 +- 650 / 28.4 -> 298..342 (45), v 240 +-
    3000 / 28.4 -> 135..345 (211). So the bus holds 45 of the car's 63 columns over all its
    rows: a share of 45 / 63; its 3D distance, 15 m over the bus's keypoints, is beyond the
    bus's 12.7 m diagonal."""
    shape = (481, 641)
    car = cuboid_silhouette(_at(0, 0, 15), K_VGA, CAR, shape)
    bus = cuboid_silhouette(_at(0, 0, 30), K_VGA, BUS, shape)
    assert car.sum() == 63 * 153 and bus.sum() == 45 * 211
    own = owner_map({4: bus}, shape)
    [(gt, share)] = pixel_owner_claims([car], own, {4})
    assert gt == 4 and share == pytest.approx(45 / 63)
    assert math.hypot(2.6, 12.0, 3.2) < 15.0  # the bus's diagonal: the 3D gate misses it
