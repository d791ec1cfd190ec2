"""Class 3 of issue #27: numeric ranges. Every camera source (--K, --fov, EXIF, a dataset's
cam_K) is checked by one rule with one message (posecore.camera.check_camera: fields of view
in (1, 170) degrees); the coarse stage's memory is bounded by the map for any accepted field
of view (infer.coarse.GridScorer clips the offsets that land off the map from everywhere);
image sizes are bounded (posecore.camera.MAX_IMAGE_SIDE: synth --resolution, infer
image_size). The command-line rows of a trained model (a --K out of range skips the image; a
110-degree --fov is estimated) are in test_bad_inputs.py's table."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from PIL import Image

from infer.coarse import GridScorer
from infer.config import GridConfig, InferConfig
from infer.grid import build_cache
from infer.intrinsics import DEFAULT_FOV_DEG, check_fov, photo_intrinsics
from posecore.camera import FOV_RANGE_DEG, check_camera
from posecore.config import ConfigError
from posecore.cuboid import make_cuboid

RULE = r"expected a pinhole K with horizontal and vertical fields of view in \(1, 170\) degrees"
W, H = 160, 120


def _photo(tmp_path, f35=None):
    path = tmp_path / "photo.jpg"
    exif = Image.Exif()
    if f35 is not None:
        exif.get_ifd(0x8769)[0xA405] = f35
    Image.new("RGB", (W, H), (90, 120, 150)).save(path, exif=exif)
    return path


ROWS = [  # (source, a call that gives the camera) -> refused with the one message
    ("--K", lambda p: photo_intrinsics(p, W, H, K_text="1,1,80,60"), r"camera \(--K\): " + RULE),
    ("--K-tall", lambda p: photo_intrinsics(p, W, H, K_text="2000,3,80,60"),
     r"camera \(--K\): " + RULE + r", got fx 2000, fy 3 px on a 160x120 image"),
    ("cam_K", lambda p: check_camera(np.diag([0.5, 0.5, 1.0]), W, H, "scene_camera.json cam_K"),
     r"scene_camera\.json cam_K: " + RULE),
    ("cam_K-nan", lambda p: check_camera(np.full((3, 3), np.nan), W, H, "cam_K"),
     r"cam_K: " + RULE),
]  # fmt: skip


@pytest.mark.parametrize(("source", "call", "named"), [pytest.param(*r, id=r[0]) for r in ROWS])
def test_every_camera_source_has_one_range_and_message(tmp_path, source, call, named):
    with pytest.raises(ValueError, match=named):
        call(_photo(tmp_path))


def test_fov_flag_range_and_a_phone_camera(tmp_path):
    lo, hi = FOV_RANGE_DEG
    for bad in (lo, hi, 0.0, math.nan, 200.0):
        with pytest.raises(ValueError, match=r"--fov: expected degrees in \(1, 170\)"):
            check_fov(bad)
    K, note = photo_intrinsics(_photo(tmp_path), W, H, fov_deg=106.0)  # a wide phone camera
    assert "horizontal fov 106.0 deg" in note and K[0, 0] == pytest.approx(W / 2 / math.tan(
        math.radians(53)))  # fmt: skip


def test_an_exif_focal_length_out_of_range_falls_back_to_the_default(tmp_path):
    K, note = photo_intrinsics(_photo(tmp_path, f35=0.01), W, H)  # a 179.9-degree "camera"
    assert f"default horizontal fov {DEFAULT_FOV_DEG:g} deg" in note
    K, note = photo_intrinsics(_photo(tmp_path, f35=28), W, H)  # a sane one is used
    assert "EXIF 35 mm-equivalent focal length 28 mm" in note


def test_the_coarse_padding_is_bounded_and_the_scores_exact_at_a_wide_field_of_view():
    """At 110 degrees near vertices project far off a 20 x 15 map; the scorer's padding stays
    within the map's size, and its scores equal a direct sum over the unclipped offsets."""
    h, w = 15, 20
    fx = w / 2 / math.tan(math.radians(55))
    K = np.array([[fx, 0, (w - 1) / 2], [0, fx, (h - 1) / 2], [0, 0, 1]])
    mesh = make_cuboid([-1.0, -0.45, -0.35], [1.0, 0.45, 0.35], 200)
    grid = GridConfig(azimuths=4, elevations=2, thetas=1, distances=4, locations=(3, 3))
    cache = build_cache(mesh, grid, K, w)
    locs = grid.location_pixels(h, w)
    scorer = GridScorer(cache, (h, w), locs)
    assert scorer.pad <= w + h + 1
    raw = np.abs(np.rint(cache.offsets * w)).max()
    assert raw > scorer.pad  # the case the clip is for
    rng = np.random.default_rng(0)
    C, V = 8, len(mesh.vertices)
    fmap = torch.tensor(rng.normal(size=(C, h, w)), dtype=torch.float32)
    vfeat = torch.tensor(rng.normal(size=(V, C)), dtype=torch.float32)
    clutter = torch.tensor(rng.normal(size=C), dtype=torch.float32)
    got = scorer(fmap, vfeat, clutter, "margin").numpy()
    margins = (vfeat @ fmap.reshape(C, -1) - clutter @ fmap.reshape(C, -1)).reshape(V, h, w)
    offs = np.rint(cache.offsets * w).astype(np.int64)
    for r in range(cache.offsets.shape[0]):
        for k in range(cache.offsets.shape[1]):
            vis = cache.visible[r, k]
            for li, (u, v) in enumerate(scorer.locations):
                x, y = u + offs[r, k, :, 0], v + offs[r, k, :, 1]
                on = vis & (x >= 0) & (x < w) & (y >= 0) & (y < h)
                total = margins[np.flatnonzero(on), y[on], x[on]].sum().item()
                want = total / max(int(vis.sum()), 1)
                assert got[r, k, li] == pytest.approx(want, abs=1e-4)


def test_image_sizes_are_bounded():
    from synth.config import load_config

    with pytest.raises(ConfigError, match=r"resolution: expected integers >= 8 and <= 16384, "
                       r"got \[100000, 100000\]"):  # fmt: skip
        load_config(None, {"resolution": (100000, 100000)})
    with pytest.raises(ValueError, match=r"image_size: .*up to 16384"):
        InferConfig(image_size=(32768, 32))
