"""`c2f eval`'s elevation figures (median signed ray-elevation error, shares too high / too
low) and posecore.pascal3d.ray_elevation, with known values."""

import math

import numpy as np
import pytest

from infer import predictions as preds
from infer.evaluate import elevation_figures, evaluate
from posecore import pascal3d, records, se3
from posecore.records import (
    C2FInfo,
    CameraRecord,
    CategoryInfo,
    DatasetInfo,
    FrameRecord,
    ModelInfo,
    ObjectRecord,
)

K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
LOWER, UPPER = [-2.0, -1.0, -0.7], [2.0, 1.0, 0.7]


def _view(azimuth_deg, elevation_deg, t=(0.0, 0.0, 12.0)):
    T = np.eye(4)
    T[:3, :3] = pascal3d.rotation_from_angles(
        math.radians(azimuth_deg), math.radians(elevation_deg), 0.0
    )
    T[:3, 3] = t
    return T


def test_ray_elevation_is_the_viewpoint_elevation_on_the_axis_and_ignores_camera_pitch():
    for e in (-20.0, 0.0, 12.5, 40.0, 75.0):
        T = _view(70.0, e)
        assert math.isclose(math.degrees(pascal3d.ray_elevation(T)), e, abs_tol=1e-9)
    # pitching the camera (a turn of the camera frame about its x axis) moves the object in
    # the image and changes the optical-axis elevation, not the line of sight's elevation
    T = _view(70.0, 25.0)
    P = se3.make_transform(se3.rotation_about("x", math.radians(14.0)), [0.0, 0.0, 0.0])
    pitched = P @ T
    assert math.isclose(math.degrees(pascal3d.ray_elevation(pitched)), 25.0, abs_tol=1e-9)
    assert abs(math.degrees(pascal3d.angles_from_rotation(pitched[:3, :3])[1]) - 25.0) > 10
    with pytest.raises(ValueError, match="cam_from_obj"):
        pascal3d.ray_elevation(_view(0.0, 10.0, t=(0.0, 0.0, 0.0)))


def test_elevation_figures_known_values():
    f = elevation_figures(np.radians([15.0, 12.0, -11.0, 2.0, math.nan]))
    assert math.isclose(f["median_elev_err_deg"], 7.0)
    assert f["elev_high_10"] == 0.5 and f["elev_low_10"] == 0.25
    assert all(math.isnan(v) for v in elevation_figures([math.nan]).values())


def test_eval_reports_an_estimate_seen_from_too_high(tmp_path):
    """Two targets at 20 degrees: one estimated at 35 (+15, still matched and within pi/6),
    one exactly; a third target missed (no estimate) is left out of the elevation figures."""
    gts = [_view(30.0, 20.0, (-4.0, 0.0, 14.0)), _view(200.0, 20.0, (4.0, 0.0, 14.0)),
           _view(90.0, 10.0, (0.0, 2.0, 20.0))]  # fmt: skip
    info = DatasetInfo("t", "m", {"car": CategoryInfo(LOWER, UPPER)}, {1: ModelInfo("car", "a")})
    records.write_dataset_info(tmp_path / "gt", info)
    objs = [ObjectRecord(1, T, None, C2FInfo("car", "a", "target", level=0)) for T in gts]
    records.write_scene_labels(records.scene_dir(tmp_path / "gt", "test", 0),
                               [FrameRecord(0, CameraRecord(K), objs)])  # fmt: skip
    high = gts[0].copy()
    high[:3, :3] = _view(30.0, 35.0)[:3, :3]
    est = [preds.PredictedObject("car", 0.9, high), preds.PredictedObject("car", 0.8, gts[1])]
    preds.write(tmp_path / "p.json", [preds.ImagePrediction("test", 0, 0, "", 0.1, est)], "c",
                ["car"])  # fmt: skip
    m = evaluate(tmp_path / "p.json", tmp_path / "gt")
    lv = m["per_level"]["0"]
    assert lv["n"] == 3 and math.isclose(lv["acc_pi6"], 2 / 3)
    # off the axis by 4 m at 14 m the line of sight is turned sideways: sin(elevation) scales
    # by cos of that turn, 14 / |t|, so +15 on the axis is a little less here
    c = 14.0 / math.hypot(4.0, 14.0)
    high_err = math.degrees(math.asin(c * math.sin(math.radians(35.0)))
                            - math.asin(c * math.sin(math.radians(20.0))))  # fmt: skip
    assert 13.0 < high_err < 15.0
    assert math.isclose(lv["median_elev_err_deg"], high_err / 2, abs_tol=1e-6)  # of it and 0
    assert lv["elev_high_10"] == 0.5 and lv["elev_low_10"] == 0.0
    assert m["overall"]["elev_high_10"] == 0.5
