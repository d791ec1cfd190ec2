"""The files we write against the BOP format (bop_toolkit docs/bop_datasets_format.md and the
readers of bop_toolkit_lib/inout.py, which is not on PyPI; bench/bop_toolkit_check.py runs
the real ones from a checkout): file names, JSON fields and their types, units (mm), image
dtypes (masks uint8 0/255, depth uint16 scaled by depth_scale), PLY headers BOP's load_ply
reads. Checked on a records-written dataset (testing.box_dataset, with depth) and, marked bpy,
on a scene rendered by c2f synth."""

from __future__ import annotations

import dataclasses
import json
import re
import struct
import subprocess
import sys
from pathlib import Path

import imageio.v2 as iio
import numpy as np
import pytest

from posecore import records
from posecore.records import CameraRecord, FrameRecord, ObjectRecord
from testing import box_dataset as fx

ROOT = Path(__file__).resolve().parents[1]
ID6 = r"\d{6}"
#: file names of a BOP scene folder (docs/bop_datasets_format.md, "Directory structure")
SCENE_FILES = {
    "scene_gt.json", "scene_gt_info.json", "scene_camera.json", "scene_gt_c2f.json",
}  # fmt: skip
SCENE_IMAGES = {
    "rgb": re.compile(rf"{ID6}\.(png|jpg)"),
    "depth": re.compile(rf"{ID6}\.(png|exr)"),  # the .png is BOP's, the .exr ours
    "mask": re.compile(rf"{ID6}_{ID6}\.png"),
    "mask_visib": re.compile(rf"{ID6}_{ID6}\.png"),
}
GT_INFO_INTS = ("px_count_all", "px_count_valid", "px_count_visib")
MODEL_INFO_KEYS = {"diameter", "min_x", "min_y", "min_z", "size_x", "size_y", "size_z"}


def _is_num(v) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and np.isfinite(v)


def _nums(v, n: int) -> bool:
    return isinstance(v, list) and len(v) == n and all(_is_num(x) for x in v)


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def ply_like_bop(path: Path) -> np.ndarray:
    """The vertices (mm) of a PLY as bop_toolkit_lib.inout.load_ply reads it: its header
    parsing and struct formats (float, double, int, uint, uchar; faces 'property list
    <n type> <index type> vertex_indices'), asserting along the way that it can."""
    formats = {"float": ("f", 4), "double": ("d", 8), "int": ("i", 4), "uint": ("I", 4),
               "uchar": ("B", 1)}  # fmt: skip
    with open(path, "rb") as f:
        assert f.readline() == b"ply\n"
        n_pts = n_faces = 0
        pt_props: list[tuple[str, str]] = []
        face_props: list[str] = []
        section, binary = None, False
        while True:
            line = f.readline().decode("utf8").rstrip("\n").rstrip("\r")
            if line.startswith("element vertex"):
                n_pts, section = int(line.split()[-1]), "vertex"
            elif line.startswith("element face"):
                n_faces, section = int(line.split()[-1]), "face"
            elif line.startswith("element"):
                section = None
            elif line.startswith("property list") and section == "face":
                elems = line.split()
                assert elems[-1] in ("vertex_indices", "vertex_index"), line
                face_props = [elems[2]] + [elems[3]] * 3
            elif line.startswith("property") and section == "vertex":
                pt_props.append((line.split()[-1], line.split()[-2]))
            elif line.startswith("format"):
                assert line in ("format ascii 1.0", "format binary_little_endian 1.0"), line
                binary = "binary" in line
            elif line.startswith("end_header"):
                break
        assert [p[0] for p in pt_props[:3]] == ["x", "y", "z"] and n_pts > 0 and n_faces > 0
        assert all(t in formats for _, t in pt_props) and all(t in formats for t in face_props)
        assert binary  # trimesh writes binary PLY; BOP's reader takes both
        pts = np.zeros((n_pts, 3))
        for i in range(n_pts):
            vals = {}
            for name, t in pt_props:
                fmt, size = formats[t]
                vals[name] = struct.unpack(fmt, f.read(size))[0]
            pts[i] = vals["x"], vals["y"], vals["z"]
        for _ in range(n_faces):
            fmt, size = formats[face_props[0]]
            assert struct.unpack(fmt, f.read(size))[0] == 3, "BOP reads triangles only"
            for t in face_props[1:]:
                fmt, size = formats[t]
                assert 0 <= struct.unpack(fmt, f.read(size))[0] < n_pts
    return pts


def bop_problems(root: Path) -> list[str]:
    """Where the dataset at `root` departs from the BOP format; [] when it does not."""
    bad: list[str] = []
    models = root / "models"
    info = json.loads((models / "models_info.json").read_text())
    for key, entry in info.items():
        if not key.isdigit() or set(entry) < MODEL_INFO_KEYS:
            bad.append(f"models_info.json[{key}]: {sorted(entry)}")
            continue
        if not all(_is_num(entry[k]) for k in MODEL_INFO_KEYS):
            bad.append(f"models_info.json[{key}]: non-numbers")
        ply = models / f"obj_{int(key):06d}.ply"
        pts = ply_like_bop(ply)
        lo, size = pts.min(0), pts.max(0) - pts.min(0)
        want = np.array([[entry[f"min_{a}"] for a in "xyz"], [entry[f"size_{a}"] for a in "xyz"]])
        if not np.allclose([lo, size], want, atol=1e-2):  # both in mm
            bad.append(f"{ply.name}: bounds {lo, size} vs models_info {want}")
    for p in models.iterdir():
        # BOP's template obj_{obj_id:06d}.ply: 6 digits, more for obj_ids from 10^6 (c2f
        # synth's scaled instances)
        m = re.fullmatch(r"obj_(\d{6,})\.ply", p.name)
        if not (m and p.name == f"obj_{int(m[1]):06d}.ply" or p.name == "models_info.json"):
            bad.append(f"models/{p.name}: not a BOP model file name")
    scenes = [s for split in root.iterdir() if split.is_dir() and split.name != "models"
              for s in split.iterdir()]  # fmt: skip
    assert scenes
    for scene in scenes:
        bad += _scene_problems(root, scene, info)
    return bad


def _scene_problems(root: Path, scene: Path, models_info: dict) -> list[str]:
    bad: list[str] = []
    rel = scene.relative_to(root).as_posix()
    if not re.fullmatch(ID6, scene.name):
        bad.append(f"{rel}: scene folder not named <scene_id:06d>")
    for p in scene.iterdir():
        if p.is_dir():
            pattern = SCENE_IMAGES.get(p.name)
            if pattern is None:
                bad.append(f"{rel}/{p.name}/: not a BOP image folder")
                continue
            names = [f.name for f in p.iterdir()]
            bad += [f"{rel}/{p.name}/{n}" for n in names if not pattern.fullmatch(n)]
        elif p.name not in SCENE_FILES:
            bad.append(f"{rel}/{p.name}: not a BOP scene file")
    cams = json.loads((scene / "scene_camera.json").read_text())
    gts = json.loads((scene / "scene_gt.json").read_text())
    infos = json.loads((scene / "scene_gt_info.json").read_text())
    if not (set(cams) == set(gts) == set(infos) and all(k.isdigit() for k in cams)):
        bad.append(f"{rel}: im_id keys {sorted(cams)} {sorted(gts)} {sorted(infos)}")
        return bad
    for key, cam in cams.items():
        im = int(key)
        where = f"{rel}/scene_camera.json[{key}]"
        if not (_nums(cam.get("cam_K"), 9) and _is_num(cam.get("depth_scale"))):
            bad.append(f"{where}: cam_K (9 numbers) and depth_scale (a number) expected")
            continue
        K = np.reshape(cam["cam_K"], (3, 3))  # row-major: fx 0 cx / 0 fy cy / 0 0 1
        if not (K[0, 0] > 0 and K[1, 1] > 0 and K[1, 0] == 0 and list(K[2]) == [0, 0, 1]):
            bad.append(f"{where}.cam_K: {cam['cam_K']} is not row-major K")
        if ("cam_R_w2c" in cam) != ("cam_t_w2c" in cam) or (
            "cam_R_w2c" in cam and not (_nums(cam["cam_R_w2c"], 9) and _nums(cam["cam_t_w2c"], 3))
        ):
            bad.append(f"{where}: cam_R_w2c (9) and cam_t_w2c (3) go together")
        rgb_path = next(scene.glob(f"rgb/{im:06d}.*"))
        rgb = iio.imread(rgb_path)  # BOP's inout.load_im
        if rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
            bad.append(f"{rel}/rgb/{rgb_path.name}: {rgb.dtype} {rgb.shape}")
        shape = rgb.shape[:2]
        depth_png = records.depth_png_path(scene, im)
        if depth_png.is_file():
            d = iio.imread(depth_png)  # BOP's inout.load_depth (then .astype(float32))
            exr_mm = records.read_depth(records.depth_path(scene, im)) * 1000.0
            err = np.abs(d.astype(np.float64) * cam["depth_scale"] - exr_mm).max()
            if d.dtype != np.uint16 or d.shape != shape or err > cam["depth_scale"]:
                bad.append(f"{rel}/depth/{depth_png.name}: {d.dtype} {d.shape}, err {err} mm")
        bad += _objects(rel, scene, im, gts[key], infos[key], shape, models_info)
    return bad


def _objects(rel, scene, im, gts, infos, shape, models_info) -> list[str]:
    bad: list[str] = []
    if not (isinstance(gts, list) and isinstance(infos, list) and len(gts) == len(infos)):
        return [f"{rel}: scene_gt / scene_gt_info [{im}] are not lists of one length"]
    for gt_id, (g, info) in enumerate(zip(gts, infos, strict=True)):
        where = f"{rel}/scene_gt.json[{im}][{gt_id}]"
        if not _is_int(g.get("obj_id")) or str(g["obj_id"]) not in models_info:
            bad.append(f"{where}.obj_id: {g.get('obj_id')!r} not a model of models_info.json")
        if "cam_R_m2c" in g:
            if not (_nums(g["cam_R_m2c"], 9) and _nums(g.get("cam_t_m2c"), 3)):
                bad.append(f"{where}: cam_R_m2c (9 numbers), cam_t_m2c (3) expected")
            else:
                R = np.reshape(g["cam_R_m2c"], (3, 3))
                if np.abs(R @ R.T - np.eye(3)).max() > 1e-6 or np.linalg.det(R) < 0:
                    bad.append(f"{where}.cam_R_m2c: not a rotation")
        iw = f"{rel}/scene_gt_info.json[{im}][{gt_id}]"
        if not (all(_is_int(info.get(k)) for k in GT_INFO_INTS) and _is_num(info["visib_fract"])):
            bad.append(f"{iw}: px_count_* (ints) and visib_fract (a number) expected")
            continue
        kinds = (
            ("mask", "bbox_obj", "px_count_all"),
            ("mask_visib", "bbox_visib", "px_count_visib"),
        )
        for sub, box_key, count_key in kinds:
            box = info.get(box_key)
            if not (isinstance(box, list) and len(box) == 4 and all(_is_int(v) for v in box)):
                bad.append(f"{iw}.{box_key}: {box!r} is not [x, y, w, h] ints")
                continue
            path = scene / sub / f"{im:06d}_{gt_id:06d}.png"
            m = iio.imread(path)  # BOP's inout.load_im; calc_gt_coco divides by 255
            if m.dtype != np.uint8 or m.shape != shape or not set(np.unique(m)) <= {0, 255}:
                bad.append(f"{rel}/{sub}/{path.name}: {m.dtype} {m.shape} {np.unique(m)[:5]}")
                continue
            ys, xs = np.nonzero(m)
            want = (
                [-1, -1, -1, -1]  # BOP's empty box
                if xs.size == 0
                else [int(xs.min()), int(ys.min()), int(np.ptp(xs)) + 1, int(np.ptp(ys)) + 1]
            )
            if box_key == "bbox_visib" and box != want:
                bad.append(f"{iw}.bbox_visib: {box} but the mask's box is {want}")
            if box_key == "bbox_obj" and xs.size == 0 and box != want:
                bad.append(f"{iw}.bbox_obj: {box} for an empty mask")
            if info[count_key] != int(xs.size):
                bad.append(f"{iw}.{count_key}: {info[count_key]} but the mask has {xs.size}")
        if (
            info["px_count_all"]
            and abs(info["visib_fract"] - info["px_count_visib"] / info["px_count_all"]) > 1e-9
        ):
            bad.append(f"{iw}.visib_fract: not px_count_visib / px_count_all")
    return bad


# --------------------------------------------------------------------------- records-written


@pytest.fixture(scope="module")
def boxes(tmp_path_factory) -> Path:
    """The box dataset with depth, plus a scene whose second object is out of sight (empty
    masks: BOP's -1 boxes, visib_fract 0) and whose first one is unlabelled, at 150 m (a
    depth_scale coarser than 1 mm)."""
    root = fx.make_box_dataset(tmp_path_factory.mktemp("bop") / "boxes", 1, with_depth=True)
    scene = records.scene_dir(root, "train", 7)
    src = records.scene_dir(root, "train", 0)
    full = records.read_mask(records.mask_path(src, 0, 0))
    empty = np.zeros_like(full)
    for gt_id, m in enumerate((full, empty)):
        for visible in (False, True):
            records.write_mask(records.mask_path(scene, 0, gt_id, visible), m)
    records.write_rgb(records.rgb_path(scene, 0), records.read_rgb(records.find_rgb(src, 0)))
    assert records.write_depth(records.depth_path(scene, 0), np.where(full, 150.0, 0.0)) == 5.0
    objects = [
        ObjectRecord(1, None, records.gt_info_from_masks(full, full)),
        ObjectRecord(1, None, records.gt_info_from_masks(empty, empty)),
    ]
    records.write_scene_labels(scene, [FrameRecord(0, CameraRecord(fx.camera_K()), objects)])
    return root


def test_records_written_dataset_is_bop(boxes):
    assert bop_problems(boxes) == []


def test_bop_units_and_empty_objects(boxes):
    scene = records.scene_dir(boxes, "train", 0)
    (frame,) = records.read_scene_labels(scene)
    g = json.loads((scene / "scene_gt.json").read_text())["0"][0]
    T = frame.objects[0].cam_from_obj
    assert g["cam_R_m2c"] == pytest.approx(T[:3, :3].ravel().tolist())  # row-major
    assert g["cam_t_m2c"] == pytest.approx((T[:3, 3] * 1000.0).tolist())  # mm
    assert T[2, 3] == pytest.approx(40.0)  # box_dataset's distance, in metres
    info = json.loads((records.scene_dir(boxes, "train", 7) / "scene_gt_info.json").read_text())
    assert info["0"][1] == {"bbox_obj": [-1, -1, -1, -1], "bbox_visib": [-1, -1, -1, -1],
                            "px_count_all": 0, "px_count_valid": 0, "px_count_visib": 0,
                            "visib_fract": 0.0}  # fmt: skip
    cams = json.loads((records.scene_dir(boxes, "train", 7) / "scene_camera.json").read_text())
    assert cams["0"]["depth_scale"] == 5.0
    gts = json.loads((records.scene_dir(boxes, "train", 7) / "scene_gt.json").read_text())
    assert gts["0"][0] == {"obj_id": 1}  # unlabelled: no pose keys


def test_the_checker_finds_departures(boxes, tmp_path):
    """bop_problems itself: an 8-bit depth PNG, a mask of 1s, a float px count are caught."""
    import shutil

    root = tmp_path / "b"
    shutil.copytree(boxes, root)
    scene = records.scene_dir(root, "train", 0)
    iio.imwrite(records.depth_png_path(scene, 0), np.zeros((fx.HEIGHT, fx.WIDTH), np.uint8))
    other = records.scene_dir(root, "train", 1)
    m = records.read_mask(records.mask_path(other, 0, 0)).astype(np.uint8)
    iio.imwrite(records.mask_path(other, 0, 0, visible=True), m)
    path = scene / "scene_gt_info.json"
    info = json.loads(path.read_text())
    info["0"][0]["px_count_valid"] = 3.5
    path.write_text(json.dumps(info))
    found = bop_problems(root)
    assert any("depth/000000.png: uint8" in p for p in found), found
    assert any("000001/mask_visib/000000_000000.png: uint8" in p for p in found), found
    assert any("px_count_* (ints)" in p for p in found), found


def test_bop_toolkit_check_needs_a_checkout(boxes, tmp_path):
    script = ROOT / "bench" / "bop_toolkit_check.py"
    for checkout, said in ((tmp_path / "nowhere", "is not a folder (clone "),
                           (tmp_path, "has no bop_toolkit_lib/inout.py")):  # fmt: skip
        res = subprocess.run([sys.executable, str(script), str(checkout), str(boxes)],
                             capture_output=True, text=True, cwd=ROOT)  # fmt: skip
        assert res.returncode == 2 and res.stdout == "", res
        assert res.stderr.startswith("bop_toolkit_check: error: BOP_TOOLKIT_CHECKOUT: ")
        assert said in res.stderr and len(res.stderr.splitlines()) == 1


# --------------------------------------------------------------------------- c2f synth


@pytest.mark.bpy
@pytest.mark.slow
def test_synth_dataset_is_bop(tmp_path):
    """One tiny scene rendered by c2f synth (cars and occluders) is BOP in every file."""
    from synth.config import load_config
    from synth.pipeline import run

    cfg = load_config(ROOT / "configs" / "synth" / "tiny.yaml")
    cfg = dataclasses.replace(cfg, resolution=(96, 72))
    out = tmp_path / "synth"
    run(cfg, out, scenes=1, base_seed=5, workers=1, progress=False)
    assert "depth_png" in records.read_dataset_info(out).files
    assert bop_problems(out) == []
    assert list(out.glob("train/*/depth/*.png"))
