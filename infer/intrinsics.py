"""The camera of a plain photo: `--K`, else `--fov`, else the focal length in its EXIF, else a
documented default field of view.

A dataset image has its own K (scene_camera.json); a photo does not, and the pose's distance
scales with the focal length assumed (the rotation much less). The rules, in order:

1. `--K fx,fy,cx,cy`: used as given.
2. `--fov DEG`: horizontal field of view, fx = fy = W / 2 / tan(fov / 2).
3. EXIF: the 35 mm-equivalent focal length (tag FocalLengthIn35mmFilm), defined on the
   diagonal of a 36 x 24 mm frame (43.27 mm), so fx = f35 x (image diagonal in px) / 43.27;
   else the focal length in mm with the focal-plane resolution (FocalLength,
   FocalPlaneXResolution, FocalPlaneResolutionUnit).
4. DEFAULT_FOV_DEG (55 degrees horizontal): inside the range the built-in training renders
   use (configs/synth: 40-60 degrees) and a little narrower than a phone's main camera (about
   65-70 degrees).

The principal point is the image centre ((W - 1) / 2, (H - 1) / 2) unless --K gives it. Each
rule returns a one-line description of what was assumed, which `c2f infer` prints.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from posecore.camera import FOV_RANGE_DEG, check_camera

__all__ = ["DEFAULT_FOV_DEG", "check_camera", "check_fov", "exif_focal_px", "parse_K",
           "photo_intrinsics"]  # fmt: skip

#: horizontal field of view assumed for a photo without --K, --fov or EXIF focal length
DEFAULT_FOV_DEG = 55.0
#: diagonal of the 36 x 24 mm frame that defines 35 mm-equivalent focal lengths
FULL_FRAME_DIAGONAL_MM = math.hypot(36.0, 24.0)

_EXIF_IFD = 0x8769
_FOCAL_35MM = 0xA405
_FOCAL_MM = 0x920A
_PLANE_X_RES = 0xA20E
_PLANE_RES_UNIT = 0xA210
#: FocalPlaneResolutionUnit -> millimetres per unit (2 = inch, 3 = cm, 4 = mm, 5 = um)
_UNIT_MM = {2: 25.4, 3: 10.0, 4: 1.0, 5: 0.001}


def parse_K(text: str) -> tuple[float, float, float, float]:
    """fx, fy, cx, cy of --K; ValueError naming --K when malformed."""
    try:
        fx, fy, cx, cy = (float(x) for x in text.split(","))
    except ValueError:
        raise ValueError(f"--K: expected fx,fy,cx,cy (four numbers), got {text!r}") from None
    if not all(math.isfinite(x) for x in (fx, fy, cx, cy)) or fx <= 0 or fy <= 0:
        raise ValueError(f"--K: expected finite numbers with fx, fy > 0, got {text!r}")
    return fx, fy, cx, cy


def check_fov(fov_deg: float) -> float:
    """The --fov value if it is a horizontal field of view in FOV_RANGE_DEG (1, 170) degrees,
    else ValueError naming --fov."""
    lo, hi = FOV_RANGE_DEG
    if not (math.isfinite(fov_deg) and lo < fov_deg < hi):
        raise ValueError(f"--fov: expected degrees in ({lo:g}, {hi:g}), got {fov_deg!r}")
    return fov_deg


def _number(value) -> float | None:
    """An EXIF rational / int as a positive float, or None."""
    try:
        x = float(value)
    except (TypeError, ValueError, ZeroDivisionError):
        return None
    return x if math.isfinite(x) and x > 0 else None


def _unit_code(value) -> int | None:
    """FocalPlaneResolutionUnit as its code (absent: 2, inches, the EXIF default); None for a
    value that is no code (a string, a fraction, garbage), so the focal length is unusable and
    the next rule applies."""
    if value is None:
        return 2
    if isinstance(value, int) and not isinstance(value, bool):
        return value
    return None


def exif_focal_px(path: str | Path, width: int, height: int) -> tuple[float, str] | None:
    """The focal length in pixels of a (width, height) decoded image from its EXIF, with the
    tag it came from, or None when the file has no usable focal length (or is not EXIF-able).
    Both rules are independent of EXIF orientation: the diagonal and the x resolution of a
    rotated image refer to the sensor's long side either way (x resolution is applied to the
    long side)."""
    try:
        from PIL import Image

        with Image.open(path) as im:
            exif = im.getexif()
            sensor_w = max(im.size)  # the stored (unrotated) long side
    except (OSError, ValueError):
        return None
    ifd = exif.get_ifd(_EXIF_IFD) if exif else {}
    f35 = _number(ifd.get(_FOCAL_35MM))
    if f35 is not None:
        fx = f35 * math.hypot(width, height) / FULL_FRAME_DIAGONAL_MM
        return fx, f"EXIF 35 mm-equivalent focal length {f35:g} mm"
    f_mm, x_res = _number(ifd.get(_FOCAL_MM)), _number(ifd.get(_PLANE_X_RES))
    unit = _UNIT_MM.get(_unit_code(ifd.get(_PLANE_RES_UNIT)))
    if f_mm is not None and x_res is not None and unit is not None:
        # pixels per mm on the sensor, scaled from the stored size to the decoded one
        fx = f_mm * x_res / unit * max(width, height) / sensor_w
        return fx, f"EXIF focal length {f_mm:g} mm at {x_res:g} px per {unit:g} mm"
    return None


def photo_intrinsics(
    path: str | Path,
    width: int,
    height: int,
    K_text: str | None = None,
    fov_deg: float | None = None,
) -> tuple[np.ndarray, str]:
    """K (3, 3) of a decoded (height, width) photo by the rules of the module docstring, and a
    one-line description of what was assumed (for the user)."""
    cx, cy = (width - 1) / 2, (height - 1) / 2
    if K_text is not None:
        fx, fy, cx, cy = parse_K(K_text)
        how = source = "--K"
    elif fov_deg is not None:
        fx = fy = width / 2 / math.tan(math.radians(check_fov(fov_deg)) / 2)
        how = f"--fov {fov_deg:g} deg"
        source = "--fov"
    else:
        found = exif_focal_px(path, width, height)
        source = "EXIF"
        if found is not None:
            fx, how = found
            try:  # a focal length no camera has is unusable: the default applies
                check_camera(_K(fx, fx, cx, cy), width, height, how)
            except ValueError:
                found = None
        if found is None:
            fx = width / 2 / math.tan(math.radians(DEFAULT_FOV_DEG) / 2)
            how = (
                f"no K, --fov or EXIF focal length: default horizontal fov {DEFAULT_FOV_DEG:g} deg"
            )
            source = "the default field of view"
        fy = fx
    check_camera(_K(fx, fy, cx, cy), width, height, f"{Path(path).name}: camera ({source})")
    fov = math.degrees(2 * math.atan(width / 2 / fx))
    note = (
        f"{Path(path).name}: fx {fx:.1f} fy {fy:.1f} cx {cx:.1f} cy {cy:.1f} px "
        f"(horizontal fov {fov:.1f} deg; {how})"
    )
    return _K(fx, fy, cx, cy), note


def _K(fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
