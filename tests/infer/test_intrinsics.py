"""The camera of a plain photo (infer.intrinsics): --K, --fov, EXIF, the default; known values."""

import math

import numpy as np
import pytest
from PIL import Image

from infer.intrinsics import DEFAULT_FOV_DEG, check_fov, exif_focal_px, photo_intrinsics

W, H = 400, 300  # diagonal 500 px


def _photo(path, exif_tags: dict | None = None, size=(W, H)):
    im = Image.fromarray(np.zeros((size[1], size[0], 3), np.uint8))
    exif = Image.Exif()
    if exif_tags:
        ifd = exif.get_ifd(0x8769)
        ifd.update(exif_tags)
    im.save(path, exif=exif)
    return path


def test_35mm_equivalent_focal_length_on_the_diagonal(tmp_path):
    # 43.27 mm (the full-frame diagonal) equivalent = a focal length of one image diagonal.
    p = _photo(tmp_path / "a.jpg", {0xA405: 43})
    fx, how = exif_focal_px(p, W, H)
    assert fx == pytest.approx(43 * 500 / math.hypot(36, 24))
    assert "35 mm-equivalent focal length 43 mm" in how
    K, note = photo_intrinsics(p, W, H)
    np.testing.assert_allclose(K, [[fx, 0, 199.5], [0, fx, 149.5], [0, 0, 1]])
    assert note.startswith("a.jpg: fx ") and "EXIF" in note


def test_focal_length_with_the_focal_plane_resolution(tmp_path):
    # 4 mm at 250 px per mm (unit 4 = mm) = 1000 px; stored and decoded at the same size.
    p = _photo(tmp_path / "b.jpg", {0x920A: 4.0, 0xA20E: 250.0, 0xA210: 4})
    fx, how = exif_focal_px(p, W, H)
    assert fx == pytest.approx(1000.0)
    # Inches (unit 2): 6350 px per inch is 250 px per mm.
    p2 = _photo(tmp_path / "c.jpg", {0x920A: 4.0, 0xA20E: 6350.0, 0xA210: 2})
    assert exif_focal_px(p2, W, H)[0] == pytest.approx(1000.0)


def test_rules_in_order(tmp_path):
    p = _photo(tmp_path / "d.jpg", {0xA405: 26})
    K, note = photo_intrinsics(p, W, H, K_text="500,510,190,140")
    np.testing.assert_allclose(K, [[500, 0, 190], [0, 510, 140], [0, 0, 1]])
    assert "--K" in note
    K, note = photo_intrinsics(p, W, H, fov_deg=90.0)
    assert K[0, 0] == pytest.approx(W / 2)  # tan(45 deg) = 1
    assert "--fov 90" in note
    plain = _photo(tmp_path / "e.png")
    assert exif_focal_px(plain, W, H) is None
    K, note = photo_intrinsics(plain, W, H)
    assert K[0, 0] == pytest.approx(W / 2 / math.tan(math.radians(DEFAULT_FOV_DEG) / 2))
    assert "default" in note and f"fov {DEFAULT_FOV_DEG:.1f} deg" in note


def test_unreadable_or_zero_exif_falls_back(tmp_path):
    zero = _photo(tmp_path / "z.jpg", {0xA405: 0})
    assert exif_focal_px(zero, W, H) is None
    assert exif_focal_px(tmp_path / "missing.jpg", W, H) is None


@pytest.mark.parametrize("bad", [0.0, 1.0, 170.0, -5.0, float("nan"), float("inf")])
def test_bad_fov_is_refused_naming_the_flag(bad):
    with pytest.raises(ValueError, match=r"--fov: expected degrees in \(1, 170\)"):
        check_fov(bad)
