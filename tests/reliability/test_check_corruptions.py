"""`c2f check` finds planted corruptions: each one, planted alone in a copy of a valid box
dataset (testing.box_dataset, with depth; dataset.json declares rgb, depth and both masks),
makes `c2f check` exit 1 with a report naming the corrupted file and what is wrong, with no
traceback, and without writing anything into the dataset."""

from __future__ import annotations

import hashlib
import json
import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from c2f.cli import main as c2f_main
from posecore import records
from testing import box_dataset as fx

SCENE = "train/000000"


def _edit_json(path: Path, edit: Callable[[dict], None]) -> None:
    data = json.loads(path.read_text())
    edit(data)
    path.write_text(json.dumps(data))  # allow_nan: NaN is written as the token NaN


def _scale_list(key: str, factor: float) -> Callable[[dict], None]:
    def edit(d: dict) -> None:
        d["0"][0][key] = [v * factor for v in d["0"][0][key]]

    return edit


def _set_k(i: int, value: float) -> Callable[[dict], None]:
    def edit(d: dict) -> None:
        d["0"]["cam_K"][i] = value

    return edit


def _add_px(d: dict) -> None:
    d["0"][0]["px_count_all"] += 7


def _unlink(rel: str) -> Callable[[Path], None]:
    return lambda root: (root / rel).unlink()


def _mask_of_wrong_size(root: Path) -> None:
    path = root / SCENE / "mask" / "000000_000000.png"
    m = records.read_mask(path)
    records.write_mask(path, m[4:])  # 4 rows short


def _garbage_exr(root: Path) -> None:
    (root / SCENE / "depth" / "000000.exr").write_bytes(b"\x76\x2f\x31\x01" + b"garbage" * 40)


def _move_mask(root: Path) -> None:
    """Roll the object's full and visible masks 30 px to the right: still consistent with each
    other and with the pixel counts, but no longer where the label projects."""
    for visible in (False, True):
        path = records.mask_path(root / SCENE, 0, 0, visible)
        records.write_mask(path, np.roll(records.read_mask(path), 30, axis=1))


def _json(rel: str, edit: Callable[[dict], None]) -> Callable[[Path], None]:
    return lambda root: _edit_json(root / rel, edit)


#: name: (corruption, the file the report must name, what it must say is wrong)
CASES: dict[str, tuple[Callable[[Path], None], str, str]] = {
    "missing visible mask": (
        _unlink(f"{SCENE}/mask_visib/000000_000000.png"),
        f"{SCENE}/mask_visib/000000_000000.png",
        "file not found (dataset.json declares 'mask_visib' for every object)",
    ),
    "missing amodal mask": (
        _unlink(f"{SCENE}/mask/000000_000000.png"),
        f"{SCENE}/mask/000000_000000.png",
        "file not found (dataset.json declares 'mask' for every object)",
    ),
    "missing depth": (
        _unlink(f"{SCENE}/depth/000000.exr"),
        f"{SCENE}/depth/000000.exr",
        "file not found (dataset.json declares 'depth' for every image)",
    ),
    "mask of the wrong size": (
        _mask_of_wrong_size,
        f"{SCENE}/mask/000000_000000.png",
        f"expected mask of shape ({fx.HEIGHT}, {fx.WIDTH}), got ({fx.HEIGHT - 4}, {fx.WIDTH})",
    ),
    "non-orthonormal rotation": (
        _json(f"{SCENE}/scene_gt.json", _scale_list("cam_R_m2c", 1.1)),
        f"{SCENE}/scene_gt.json",
        "[0][0].cam_R_m2c: expected a rotation matrix",
    ),
    "garbage EXR": (_garbage_exr, f"{SCENE}/depth/000000.exr", "cannot read EXR"),
    "wrong px_count": (
        _json(f"{SCENE}/scene_gt_info.json", _add_px),
        f"{SCENE}/scene_gt_info.json",
        "[0][0].px_count_all:",
    ),
    "missing scene_camera.json": (
        _unlink(f"{SCENE}/scene_camera.json"),
        f"{SCENE}/scene_camera.json",
        "file not found",
    ),
    "mask moved off its label": (
        _move_mask,
        f"{SCENE}/mask/000000_000000.png",
        "the label does not project onto the mask: model IoU",
    ),
    "negative focal": (
        _json(f"{SCENE}/scene_camera.json", _set_k(0, -fx.FOCAL)),
        f"{SCENE}/scene_camera.json",
        "[0].cam_K: expected [[fx,0,cx],[0,fy,cy],[0,0,1]]",
    ),
    "non-finite K": (
        _json(f"{SCENE}/scene_camera.json", _set_k(2, float("nan"))),
        f"{SCENE}/scene_camera.json",
        "[0].cam_K: expected finite numbers",
    ),
}


@pytest.fixture(scope="module")
def valid(tmp_path_factory) -> Path:
    root = fx.make_box_dataset(
        tmp_path_factory.mktemp("valid") / "boxes", n_images=2, with_depth=True
    )
    assert records.read_dataset_info(root).files == records.IMAGE_FILES
    assert c2f_main(["check", str(root)]) == 0
    return root


def _snapshot(root: Path) -> dict[str, str]:
    """Every path under `root` with its content hash (folders: "dir")."""
    out = {}
    for p in sorted(root.rglob("*")):
        rel = p.relative_to(root).as_posix()
        out[rel] = "dir" if p.is_dir() else hashlib.sha256(p.read_bytes()).hexdigest()
    return out


@pytest.mark.parametrize("name", list(CASES))
def test_check_reports_the_planted_corruption(valid, tmp_path, capfd, name):
    corrupt, path, what = CASES[name]
    root = tmp_path / "boxes"
    shutil.copytree(valid, root)
    corrupt(root)
    before = _snapshot(root)
    capfd.readouterr()
    assert c2f_main(["check", str(root)]) == 1
    out, err = capfd.readouterr()
    assert out.startswith(f"c2f check {root}: ") and " defect(s)" in out.splitlines()[0]
    lines = [line.strip() for line in out.splitlines()[1:]]
    assert any(line.startswith(f"{path}: ") and what in line for line in lines), out
    assert "Traceback" not in out + err, out + err
    assert _snapshot(root) == before  # check wrote, moved and deleted nothing
