"""Closed loops of the estimator with two categories in one image (issue #28 item 3): every
category's mesh is proposed in the same feature map, and duplicates, the pixel competition and
explaining away work across categories, so that a bus's pixels do not also support a car.

The feature maps are rendered from known vertex features at known poses (testing.features),
so no training is needed: a car and a bus (a longer, taller cuboid) side by side, the car
partly hiding the bus."""

import math

import numpy as np
import pytest

from infer.config import EstimateConfig, GridConfig, InferConfig, RefineConfig
from infer.estimate import CategoryModel, estimate
from posecore import metrics, pascal3d
from posecore.cuboid import add_keypoints, diagonal, make_cuboid
from posecore.pascal3d import Viewpoint
from testing.features import smooth_vertex_features, synthetic_scene_map

H, W = 40, 56
K = np.array([[375.0, 0, 27.5], [0, 375.0, 19.5], [0, 0, 1]])
CAR = ([-1.0, -0.45, -0.35], [1.0, 0.45, 0.35])
BUS = ([-1.6, -0.55, -0.65], [1.6, 0.55, 0.65])
VIEWS = {"car": Viewpoint(0.9, 0.2, 0.0, 24.0, 17.0, 21.0, 375.0),
         "bus": Viewpoint(4.0, 0.3, 0.05, 30.0, 38.0, 18.0, 375.0)}  # fmt: skip
#: a small grid and the fast preset's schedule: seconds per image on 2 cores
CONFIG = InferConfig(
    grid=GridConfig(azimuths=8, elevations=2, thetas=1, distances=5, locations=(9, 9)),
    refine=RefineConfig(steps=150, milestones=(60, 110)),
    estimate=EstimateConfig(second_round_steps=60, flip_steps=30),
)
MESHES = {"car": make_cuboid(*CAR, 600), "bus": make_cuboid(*BUS, 600)}
GTS = {c: pascal3d.to_cam_from_obj(vp, K) for c, vp in VIEWS.items()}


def _scene(bus_features):
    """The feature map of the car and the bus, and the two category models."""
    car_features = smooth_vertex_features(MESHES["car"].vertices, 64, 0)
    feats = {"car": car_features, "bus": bus_features}
    objects = [(MESHES[c], feats[c], GTS[c]) for c in ("car", "bus")]
    fmap, clutter, full, visible = synthetic_scene_map(objects, K, (H, W),
                                                       np.random.default_rng(7), 0.06)  # fmt: skip
    assert 0 < int(visible[1].sum()) < int(full[1].sum())  # the car hides part of the bus
    models = {c: CategoryModel(c, MESHES[c], feats[c], clutter) for c in ("car", "bus")}
    return fmap, models, {"car": visible[0].numpy(), "bus": visible[1].numpy()}


def _on(est, visible: np.ndarray) -> bool:
    """Whether most of an estimate's pixels (its final mask) are pixels of this object."""
    return bool(est.mask.any()) and float((est.mask & visible).sum() / est.mask.sum()) > 0.5


def _near(est, cat) -> bool:
    """Whether an estimate lies within the eval's matching gate of the target of category
    `cat` (ADD over that category's keypoints below its diameter)."""
    kp = add_keypoints(*map(np.array, CAR if cat == "car" else BUS))
    add = float(metrics.add_error(est.cam_from_obj, GTS[cat], kp))
    return add < diagonal(kp.min(0), kp.max(0))


def _errors(est, cat) -> tuple[float, float]:
    """Rotation error (degrees) and relative distance error against the target of `cat`."""
    g = GTS[cat]
    rot = math.degrees(float(metrics.rotation_error(est.cam_from_obj[:3, :3], g[:3, :3])))
    dist = abs(np.linalg.norm(est.cam_from_obj[:3, 3]) / np.linalg.norm(g[:3, 3]) - 1)
    return rot, dist


def _assert_each_recovered_once(ests):
    assert sorted(e.category for e in ests) == ["bus", "car"], [e.category for e in ests]
    for e in ests:
        rot, dist = _errors(e, e.category)
        assert rot < 5.0 and dist < 0.02, (e.category, rot, dist)
        other = "bus" if e.category == "car" else "car"
        assert not _near(e, other), f"a {e.category} estimate on the {other}"


@pytest.mark.slow
def test_two_categories_in_one_image_each_recovered():
    """Independent features per category: one estimate per object, of its own category, at its
    pose; no estimate of one category on the other's object."""
    fmap, models, _ = _scene(smooth_vertex_features(MESHES["bus"].vertices, 64, 1))
    _assert_each_recovered_once(estimate(fmap, K, [models["car"], models["bus"]], CONFIG))


@pytest.mark.slow
def test_a_bus_that_looks_like_a_car_is_not_also_a_car():
    """The bus's vertex features are the car's feature field stretched onto the bus's cuboid,
    so the car's mesh finds support on the bus: estimated alone, the car model puts a car on
    the bus. With both models in one estimate the bus explains those pixels better, and each
    object gets one estimate of its own category."""
    stretch = np.subtract(CAR[1], CAR[0]) / np.subtract(BUS[1], BUS[0])
    bus_features = smooth_vertex_features(MESHES["bus"].vertices * stretch, 64, 0)
    fmap, models, visible = _scene(bus_features)
    alone = estimate(fmap, K, [models["car"]], CONFIG)
    # premise: alone, the car model explains the bus's pixels with a car (nearer the camera,
    # as a car is smaller: outside the bus's 3D gate, on its pixels)
    assert any(_on(e, visible["bus"]) for e in alone), "the car model alone misses the bus"
    ests = estimate(fmap, K, [models["car"], models["bus"]], CONFIG)
    _assert_each_recovered_once(ests)
    assert [e.category for e in ests if _on(e, visible["bus"])] == ["bus"]
