"""The PASCAL3D+ viewpoint as a view of (cam_from_obj, K).

PASCAL3D+ annotates an object with azimuth a, elevation e, in-plane rotation theta, distance
d, (px, py) = the image of the object origin, and focal * viewport = f (1 * 3000 px). Its
projection (docs/method.md section 4):

    C = d (cos e sin a, -cos e cos a, sin e)      camera centre, CAD frame (z up)
    R = Rx(-(pi/2 - e)) Rz(-a);  x = R (X - C)    camera looks along -z, y up
    u' = f x / (-z),  v' = f y / (-z);  (u'', v'') = R2(theta) (u', v')
    u = u'' + px,  v = -v'' + py

In OpenCV axes this is exactly a pinhole camera with principal point (px, py):
R_virtual = diag(1, -1, -1) Rz(theta) Rx(e - pi/2) Rz(-a), t_virtual = (0, 0, d). Three
conversions are offered:

* `to_virtual_camera` / `from_virtual_camera`: exact; each object has its own camera.
* `to_cam_from_obj` / `from_cam_from_obj`: one real K per image. The object origin lies on the
  ray through (px, py) at distance d, and the rotation is the virtual one composed with the
  minimal rotation from the optical axis to that ray. Round trip exact to 1e-9.
* `reference_approx_to_cam_from_obj` / `reference_approx_from_cam_from_obj`: the reference
  code's approximation (translation shifted in 2D, rotation left as on the axis), only for
  metrics comparable with the paper's numbers.

All angles in radians; azimuth in [0, 2 pi), elevation in [-pi/2, pi/2], theta in (-pi, pi].
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from posecore import se3
from posecore.checks import as_array, check_rotation

#: The 12 PASCAL3D+ categories, in PASCAL VOC order (the release's CAD folders).
PASCAL3D_CATEGORIES: tuple[str, ...] = (
    "aeroplane", "bicycle", "boat", "bottle", "bus", "car",
    "chair", "diningtable", "motorbike", "sofa", "train", "tvmonitor",
)  # fmt: skip

#: Each category's symmetry about its object frame's z axis (up, through the bounding-box
#: centre), one of posecore.metrics.SYMMETRIES: what the renderer (synth) and the PASCAL3D+ /
#: ObjectNet3D importers write into dataset.json, and so what `c2f eval` scores modulo. A
#: category is symmetric only if every shape of its family is, as measured on the procedural
#: shapes (synth/shapes/, 12 instances of each variant: 99th percentile of the distance from a
#: turned copy's surface samples to the shape's own surface, per bounding-box diagonal, against
#: 0.003-0.010 for no turn):
#: - bottle "zinf": the wine, beer and water bottles are surfaces of revolution (any turn:
#:   0.005-0.008); the square spirits bottle (a quarter of them) is not (0.033-0.049), but a
#:   bottle is the textbook axis-symmetric category (PASCAL3D+'s CAD bottles too), so its
#:   turn about z is not scored.
#: - diningtable "none": rectangular, square, oval and trestle tables are z2 (0.005-0.008), but
#:   a round table on three splayed legs is not (up to 0.22).
#: - train "none": a metro is z2 (front and back alike, 0.006-0.011), the diesel, high-speed
#:   and steam trains are not (0.04-0.09).
#: - every other family: no shape is z2 (aeroplane 0.08-0.24, bicycle 0.08-0.21, boat
#:   0.07-0.23, bus 0.02-0.14, car 0.04-0.13, chair 0.17-0.42, motorbike 0.05-0.16, sofa
#:   0.10-0.28, tvmonitor 0.007-0.21).
#: A dataset may say otherwise per category (synth config `symmetry`); categories outside this
#: table are "none" (`default_symmetry`).
CATEGORY_SYMMETRY: dict[str, str] = {
    "aeroplane": "none", "bicycle": "none", "boat": "none", "bottle": "zinf",
    "bus": "none", "car": "none", "chair": "none", "diningtable": "none",
    "motorbike": "none", "sofa": "none", "train": "none", "tvmonitor": "none",
}  # fmt: skip


def default_symmetry(category: str) -> str:
    """The symmetry dataset.json gets for `category` unless told otherwise:
    CATEGORY_SYMMETRY's entry, "none" for a category outside the 12 (a user's or ObjectNet3D's
    other categories: nothing known about them)."""
    return CATEGORY_SYMMETRY.get(category, "none")


#: PASCAL3D+'s viewport (pixels per focal unit); f = focal * viewport = 3000 px.
PASCAL3D_VIEWPORT = 3000.0

_FLIP_YZ = np.diag([1.0, -1.0, -1.0])
_TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class Viewpoint:
    """A PASCAL3D+ viewpoint.

    Attributes:
        azimuth, elevation, theta: radians.
        distance: camera centre to object origin, in length units (metres or CAD units).
        px, py: pixel of the object origin.
        focal: focal length in pixels (PASCAL3D+: focal * viewport = 3000).
    """

    azimuth: float
    elevation: float
    theta: float
    distance: float
    px: float
    py: float
    focal: float = PASCAL3D_VIEWPORT

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            if not math.isfinite(value):
                raise ValueError(f"Viewpoint.{name}: expected a finite value, got {value!r}")
        if self.distance <= 0:
            raise ValueError(f"Viewpoint.distance: expected > 0, got {self.distance!r}")
        if self.focal <= 0:
            raise ValueError(f"Viewpoint.focal: expected > 0, got {self.focal!r}")

    def to_dict(self) -> dict[str, float]:
        return {k: float(v) for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, data: dict) -> Viewpoint:
        missing = [
            k for k in ("azimuth", "elevation", "theta", "distance", "px", "py") if k not in data
        ]
        if missing:
            raise ValueError(f"viewpoint: missing field(s) {missing}, got keys {sorted(data)}")
        return cls(**{k: float(data[k]) for k in cls.__dataclass_fields__ if k in data})


def _rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _rx(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rotation_from_angles(azimuth: float, elevation: float, theta: float) -> np.ndarray:
    """cam_R_obj (3, 3) of the virtual camera (OpenCV axes) for the three angles (radians)."""
    return _FLIP_YZ @ _rz(theta) @ _rx(elevation - math.pi / 2) @ _rz(-azimuth)


def angles_from_rotation(R) -> tuple[float, float, float]:
    """Inverse of `rotation_from_angles`: (azimuth, elevation, theta) of a rotation (3, 3).

    With M = diag(1, -1, -1) R = Rz(theta) Rx(e - pi/2) Rz(-a) the last row of M is
    (cos e sin a, -cos e cos a, sin e) and its last column (-sin theta cos e, cos theta cos e,
    sin e). At elevation +-pi/2 azimuth and theta are not separable (M is Rz(theta -+ a) up to
    an axis flip); azimuth 0 is chosen then.
    """
    R = check_rotation(R, "R")
    M = _FLIP_YZ @ R
    cos_e = math.hypot(M[2, 0], M[2, 1])
    elevation = math.atan2(M[2, 2], cos_e)
    if cos_e < 1e-12:
        # Looking straight down or up: fold the azimuth into theta.
        azimuth = 0.0
        theta = math.atan2(M[1, 0], M[0, 0])
    else:
        azimuth = math.atan2(M[2, 0], -M[2, 1])
        theta = math.atan2(-M[0, 2], M[1, 2])
    return azimuth % _TWO_PI, elevation, theta


def ray_elevation(cam_from_obj) -> float:
    """The camera's elevation above the object's horizon, radians: asin(-up . t / |t|), with up
    the object's z axis in the camera frame and t its origin (cam_from_obj (4, 4)). It is the
    angle between the line of sight and the object's ground plane, so it does not depend on
    where in the image the object lies (`angles_from_rotation`'s elevation is measured from the
    optical axis instead, and moves with the image position)."""
    T = np.asarray(cam_from_obj, dtype=float)
    t = T[:3, 3]
    n = float(np.linalg.norm(t))
    if not n > 0:
        raise ValueError("cam_from_obj: expected the object origin away from the camera")
    return math.asin(float(np.clip(-(T[:3, 2] @ t) / n, -1.0, 1.0)))


def _angles_vp(vp: Viewpoint) -> np.ndarray:
    return rotation_from_angles(vp.azimuth, vp.elevation, vp.theta)


def project_pascal3d(points_obj, vp: Viewpoint) -> np.ndarray:
    """The PASCAL3D+ projection formula as published (docs/method.md section 4): (N, 3) -> (N, 2).

    Kept literally (camera centre, -z viewing axis, in-plane rotation, v flip) as the
    independent reference that the conversions are tested against.
    """
    X = as_array(points_obj, "points_obj", (None, 3))
    a, e, d = vp.azimuth, vp.elevation, vp.distance
    C = d * np.array([math.cos(e) * math.sin(a), -math.cos(e) * math.cos(a), math.sin(e)])
    R = _rx(-(math.pi / 2 - e)) @ _rz(-a)
    x = (X - C) @ R.T
    up = vp.focal * x[:, 0] / (-x[:, 2])
    vp_ = vp.focal * x[:, 1] / (-x[:, 2])
    c, s = math.cos(vp.theta), math.sin(vp.theta)
    u2 = c * up - s * vp_
    v2 = s * up + c * vp_
    return np.stack([u2 + vp.px, -v2 + vp.py], axis=1)


def to_virtual_camera(vp: Viewpoint) -> tuple[np.ndarray, np.ndarray]:
    """Exact view: (cam_from_obj (4, 4), K (3, 3)) of the object's own virtual camera.

    K has focal `vp.focal` and principal point (px, py); the object origin is on its axis.
    """
    R = _angles_vp(vp)
    K = np.array([[vp.focal, 0.0, vp.px], [0.0, vp.focal, vp.py], [0.0, 0.0, 1.0]])
    return se3.make_transform(R, [0.0, 0.0, vp.distance]), K


def from_virtual_camera(cam_from_obj, K) -> Viewpoint:
    """Inverse of `to_virtual_camera`; requires the object origin on the optical axis."""
    R, t = se3.split_transform(cam_from_obj)
    K = as_array(K, "K", (3, 3))
    d = float(np.linalg.norm(t))
    if d <= 0 or np.hypot(t[0], t[1]) > 1e-9 * max(d, 1.0):
        raise ValueError(
            f"cam_from_obj: expected the object origin on the optical axis, got t = {t}"
        )
    if abs(K[0, 0] - K[1, 1]) > 1e-9 * K[0, 0]:
        raise ValueError(f"K: expected fx == fy for a PASCAL3D+ camera, got {K[0, 0]}, {K[1, 1]}")
    a, e, th = angles_from_rotation(R)
    return Viewpoint(a, e, th, d, float(K[0, 2]), float(K[1, 2]), float(K[0, 0]))


def _ray_rotation(px: float, py: float, K: np.ndarray) -> np.ndarray:
    """Minimal rotation from the optical axis (0, 0, 1) to the ray through pixel (px, py)."""
    ray = np.linalg.solve(K, np.array([px, py, 1.0]))
    return se3.rotation_between(np.array([0.0, 0.0, 1.0]), ray)


def to_cam_from_obj(vp: Viewpoint, K) -> np.ndarray:
    """Ray-corrected conversion for one real camera K (3, 3) per image: cam_from_obj (4, 4).

    t = d * (unit ray through (px, py)); R = R_ray @ R_virtual, so the object looks as the
    virtual camera saw it, turned about the camera centre onto the ray.
    """
    K = as_array(K, "K", (3, 3))
    R_ray = _ray_rotation(vp.px, vp.py, K)
    return se3.make_transform(R_ray @ _angles_vp(vp), R_ray @ np.array([0.0, 0.0, vp.distance]))


def from_cam_from_obj(cam_from_obj, K) -> Viewpoint:
    """Inverse of `to_cam_from_obj`: the viewpoint of a pose under one real K (3, 3).

    `focal` is set to fx of K (the viewpoint's focal is informative only here).
    """
    R, t = se3.split_transform(cam_from_obj)
    R = check_rotation(R, "cam_from_obj[:3, :3]")
    K = as_array(K, "K", (3, 3))
    d = float(np.linalg.norm(t))
    if t[2] <= 0:
        raise ValueError(f"cam_from_obj: expected the object in front of the camera, got t = {t}")
    uvw = K @ t
    px, py = uvw[0] / uvw[2], uvw[1] / uvw[2]
    R_ray = _ray_rotation(px, py, K)
    a, e, th = angles_from_rotation(R_ray.T @ R)
    return Viewpoint(a, e, th, d, float(px), float(py), float(K[0, 0]))


def reference_approx_to_cam_from_obj(vp: Viewpoint, K) -> np.ndarray:
    """The reference code's approximate conversion (for paper-comparable metrics only).

    Rotation as if the object were on the optical axis; translation shifted in 2D so that the
    origin projects to (px, py) at depth d. Ignores the rotation of the viewing ray.
    """
    K = as_array(K, "K", (3, 3))
    t = vp.distance * np.linalg.solve(K, np.array([vp.px, vp.py, 1.0]))
    return se3.make_transform(_angles_vp(vp), t)


def reference_approx_from_cam_from_obj(cam_from_obj, K) -> Viewpoint:
    """Inverse of `reference_approx_to_cam_from_obj` (angles read off R directly, d = t_z)."""
    R, t = se3.split_transform(cam_from_obj)
    K = as_array(K, "K", (3, 3))
    if t[2] <= 0:
        raise ValueError(f"cam_from_obj: expected the object in front of the camera, got t = {t}")
    uvw = K @ t
    a, e, th = angles_from_rotation(R)
    return Viewpoint(a, e, th, float(t[2]), uvw[0] / uvw[2], uvw[1] / uvw[2], float(K[0, 0]))
