"""Pinhole intrinsics (OpenCV convention, see posecore.conventions), projection, and the
bookkeeping that keeps K exact when an image is resized, cropped or padded.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from posecore.checks import as_array, check_positive


@dataclass(frozen=True)
class Intrinsics:
    """A pinhole camera with its image size.

    Attributes:
        fx, fy: focal lengths in pixels.
        cx, cy: principal point in pixels (integer = pixel centre).
        width, height: image size in pixels.
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    def __post_init__(self) -> None:
        for name in ("fx", "fy"):
            check_positive(getattr(self, name), name)
        for name in ("cx", "cy"):
            if not np.isfinite(getattr(self, name)):
                raise ValueError(f"{name}: expected a finite value, got {getattr(self, name)!r}")
        for name in ("width", "height"):
            v = getattr(self, name)
            if int(v) != v or v <= 0:
                raise ValueError(f"{name}: expected a positive integer, got {v!r}")

    @property
    def K(self) -> np.ndarray:
        """The 3x3 intrinsic matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) in pixels."""
        return int(self.width), int(self.height)

    @classmethod
    def from_K(cls, K, width: int, height: int) -> Intrinsics:
        """Build from a 3x3 K (zero skew, K[2] = (0, 0, 1)) and the image size."""
        K = as_array(K, "K", (3, 3))
        if abs(K[0, 1]) > 1e-9 or abs(K[1, 0]) > 1e-9 or not np.allclose(K[2], [0, 0, 1]):
            raise ValueError(f"K: expected [[fx, 0, cx], [0, fy, cy], [0, 0, 1]], got {K.tolist()}")
        return cls(float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]), width, height)

    def resized(self, new_width: int, new_height: int) -> Intrinsics:
        """Intrinsics after resizing the whole image to (new_width, new_height).

        Pixel centres map as u' = (u + 0.5) * sx - 0.5 (the convention cv2.resize follows), so
        cx' = (cx + 0.5) * sx - 0.5 and fx' = fx * sx.
        """
        sx = new_width / self.width
        sy = new_height / self.height
        return Intrinsics(
            self.fx * sx,
            self.fy * sy,
            (self.cx + 0.5) * sx - 0.5,
            (self.cy + 0.5) * sy - 0.5,
            int(new_width),
            int(new_height),
        )

    def cropped(self, x0: int, y0: int, width: int, height: int) -> Intrinsics:
        """Intrinsics of the crop whose top-left pixel is (x0, y0) of this image.

        Negative offsets or a crop beyond the image are allowed: they mean padding.
        """
        return Intrinsics(self.fx, self.fy, self.cx - x0, self.cy - y0, int(width), int(height))

    def padded(self, left: int, top: int, right: int, bottom: int) -> Intrinsics:
        """Intrinsics after adding the given pixel borders around the image."""
        return self.cropped(-left, -top, self.width + left + right, self.height + top + bottom)

    def scaled_about(self, s: float, u0: float, v0: float) -> Intrinsics:
        """Intrinsics after scaling image content by s about pixel (u0, v0), size unchanged.

        A pixel u maps to u' = u0 + s (u - u0); used by scale augmentation (resize the image,
        then crop or pad back to the canvas).
        """
        s = check_positive(s, "s")
        return Intrinsics(
            self.fx * s,
            self.fy * s,
            u0 + s * (self.cx - u0),
            v0 + s * (self.cy - v0),
            self.width,
            self.height,
        )


def project(points_cam, K) -> np.ndarray:
    """Project camera-frame points (N, 3), z > 0, to pixels (N, 2) with K (3, 3).

    Points with z <= 0 give non-finite or meaningless pixels; callers mask them by depth.
    """
    points_cam = as_array(points_cam, "points_cam", (None, 3))
    K = as_array(K, "K", (3, 3))
    uvw = points_cam @ K.T
    with np.errstate(divide="ignore", invalid="ignore"):
        return uvw[:, :2] / uvw[:, 2:3]


def unproject(pixels, depth, K) -> np.ndarray:
    """Camera-frame points (N, 3) at planar depth z (N,) (or a scalar) under pixels (N, 2)."""
    pixels = as_array(pixels, "pixels", (None, 2))
    K = as_array(K, "K", (3, 3))
    depth = np.broadcast_to(as_array(depth, "depth"), (pixels.shape[0],))
    rays = np.concatenate([pixels, np.ones((pixels.shape[0], 1))], axis=1) @ np.linalg.inv(K).T
    return rays * depth[:, None]


#: the fields of view (degrees, horizontal and vertical) a camera may have, whatever its source
#: (--K, --fov, EXIF, a dataset's cam_K): wide-angle phone cameras (about 106 degrees) inside
FOV_RANGE_DEG = (1.0, 170.0)
#: the largest image side, in pixels, a command renders or resizes to (synth --resolution,
#: infer image_size)
MAX_IMAGE_SIDE = 16384


def field_of_view_deg(focal_px: float, side_px: float) -> float:
    """The field of view (degrees) across `side_px` pixels of a pinhole of focal `focal_px`."""
    return float(np.degrees(2.0 * np.arctan(side_px / 2.0 / focal_px)))


def check_camera(K, width: int, height: int, source: str) -> np.ndarray:
    """K (3, 3) of a (width, height) image if it is a pinhole with finite entries, fx, fy > 0
    and horizontal and vertical fields of view in FOV_RANGE_DEG; else ValueError in one form
    for every source: "<source>: expected ... got ...". Returns K as float64."""
    lo, hi = FOV_RANGE_DEG
    K = np.asarray(K, dtype=np.float64)
    want = (
        f"expected a pinhole K with horizontal and vertical fields of view in ({lo:g}, {hi:g}) "
        "degrees"
    )
    if K.shape != (3, 3) or not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise ValueError(f"{source}: {want}, got {np.round(K, 3).tolist()}")
    hfov = field_of_view_deg(K[0, 0], width)
    vfov = field_of_view_deg(K[1, 1], height)
    if not (lo < hfov < hi and lo < vfov < hi):
        raise ValueError(
            f"{source}: {want}, got fx {K[0, 0]:g}, fy {K[1, 1]:g} px on a {width}x{height} "
            f"image: {hfov:.1f} x {vfov:.1f} degrees"
        )
    return K
