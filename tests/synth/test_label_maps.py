"""NOCS and normal maps (config `label_maps`, posecore.records.label_maps, c2f check): known
values on a rendered box (a ray-box intersection computed here is the reference for NOCS, the
box's and the ground's plane normals for the normal map), c2f check accepting the maps and
naming the file of a corrupted one, and the other files unchanged by turning the maps on."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
import trimesh

from datasets.check import run_check
from posecore import records, se3
from posecore.records import RecordError
from synth.config import load_config

BOX = np.array([0.5, 0.4, 0.3])  # extents (m) of the one target, a box in its object frame
HALF = BOX / 2


def _config(root: Path, maps: list[str]):
    (root / "meshes" / "box").mkdir(parents=True, exist_ok=True)
    trimesh.creation.box(extents=BOX).export(root / "meshes" / "box" / "box.ply")
    return load_config(
        None,
        {
            "resolution": [96, 72],
            "samples": 2,
            "categories": ["box"],
            "meshes": str(root / "meshes"),
            "instances_per_category": 1,
            "targets_per_scene": [1, 1],
            "occlusion.level": "0",
            "occluder_categories": ["chair"],
            "apparent_size": [0.4, 0.5],
            "label_maps": maps,
        },
    )


@pytest.fixture(scope="module")
def box_datasets(tmp_path_factory):
    """The same box scene rendered with both maps and without any."""
    from synth.pipeline import run

    root = tmp_path_factory.mktemp("label_maps")
    out = {}
    for name, maps in (("maps", ["nocs", "normal"]), ("plain", [])):
        out[name] = root / name
        run(_config(root, maps), out[name], scenes=1, base_seed=1, workers=1, progress=False)
    return out


def _frame(ds: Path):
    scene = records.list_scenes(ds, "train")[0]
    (frame,) = records.read_scene_labels(scene)
    return scene, frame


# ------------------------------------------------------------------ without Blender


def test_nocs_normalisation_known_values():
    lower, upper = np.array([-1.0, -2.0, -3.0]), np.array([1.0, 2.0, 5.0])
    centre = (lower + upper) / 2
    corners = records.nocs_from_points(np.stack([lower, upper, centre]), lower, upper)
    assert np.allclose(corners[2], 0.5)  # the cuboid's centre is the NOCS cube's
    assert np.isclose(np.linalg.norm(corners[1] - corners[0]), 1.0)  # unit diagonal
    diag = np.sqrt(2.0**2 + 4.0**2 + 8.0**2)
    assert np.allclose(corners[1], 0.5 + np.array([1.0, 2.0, 4.0]) / diag)  # one scale
    p = np.random.default_rng(0).normal(size=(50, 3))
    assert np.allclose(records.points_from_nocs(records.nocs_from_points(p, lower, upper),
                                                lower, upper), p)  # fmt: skip


def test_label_map_files_round_trip_and_errors(tmp_path):
    values = np.random.default_rng(1).random((5, 7, 3)).astype(np.float32)
    values[0, :] = np.nan
    records.write_label_map(records.nocs_path(tmp_path, 3), "nocs", values)
    assert (tmp_path / "nocs" / "000003.exr").is_file()
    assert np.array_equal(records.read_nocs(tmp_path, 3), values, equal_nan=True)
    with pytest.raises(RecordError, match=r"normal/000003.exr: file not found"):
        records.read_normals(tmp_path, 3)
    # a NOCS file read as a normal map lacks the X, Y, Z channels: named
    shutil.copy(tmp_path / "nocs" / "000003.exr", tmp_path / "n.exr")
    with pytest.raises(RecordError, match=r"n.exr: expected normal channels"):
        records.read_label_map(tmp_path / "n.exr", "normal")
    assert load_config(None).label_maps == []  # off by default
    assert records.check_files(["normal", "rgb", "nocs"], "files") == ("rgb", "nocs", "normal")


# ------------------------------------------------------------------ rendered


def _box_hits(frame, H: int, W: int) -> tuple[np.ndarray, np.ndarray]:
    """The first hit (object frame, m) of the ray through every pixel centre with the box
    [-HALF, HALF] (slab method; NaN where it misses) and the axis of the face hit."""
    T = frame.objects[0].cam_from_obj
    R, t = T[:3, :3], T[:3, 3]
    v, u = np.mgrid[0:H, 0:W].astype(float)
    d_cam = np.stack([u, v, np.ones_like(u)], -1) @ np.linalg.inv(frame.camera.K).T
    d = d_cam @ R  # R^T d_cam, row-wise
    o = -R.T @ t
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (-HALF - o) / d, (HALF - o) / d
    t_near = np.minimum(t1, t2).max(-1)
    t_far = np.maximum(t1, t2).min(-1)
    hit = o + t_near[..., None] * d
    hit[~(t_near <= t_far)] = np.nan
    return hit, np.minimum(t1, t2).argmax(-1)


@pytest.mark.bpy
@pytest.mark.slow(seconds=20)
def test_nocs_reprojects_onto_the_mesh(box_datasets):
    ds = box_datasets["maps"]
    scene, frame = _frame(ds)
    info = records.read_dataset_info(ds)
    assert info.files == records.IMAGE_FILES + ("nocs", "normal")
    nocs = records.read_nocs(scene, 0)
    H, W, _ = nocs.shape
    finite = np.isfinite(nocs).all(-1)
    visible = records.read_mask(records.mask_path(scene, 0, 0, visible=True))
    assert np.array_equal(finite, visible) and finite.sum() > 200  # NaN off the target
    cub = info.categories["box"]
    p = records.points_from_nocs(nocs[finite], cub.cuboid_lower, cub.cuboid_upper)
    # on the box's surface ...
    assert np.abs((np.abs(p) - HALF).max(-1)).max() < 1e-5
    # ... at the ray's first hit through that pixel centre, not any other (the box is 0.3 m
    # thick or more; the pass's ray is within 0.005 px of the centre, which moves the hit on
    # a face seen at a grazing angle by a fraction of a millimetre here) ...
    hits, _ = _box_hits(frame, H, W)
    assert np.isfinite(hits[finite]).all()
    assert np.abs(hits[finite] - p).max() < 5e-3
    # ... which projects back onto that pixel
    T = frame.objects[0].cam_from_obj
    pc = p @ T[:3, :3].T + T[:3, 3]
    K = frame.camera.K
    proj = pc[:, :2] / pc[:, 2:] * K[[0, 1], [0, 1]] + K[:2, 2]
    rows, cols = np.nonzero(finite)
    assert np.abs(proj - np.stack([cols, rows], -1)).max() < 0.01


@pytest.mark.bpy
def test_flat_faces_have_their_normals_in_the_camera_frame(box_datasets):
    scene, frame = _frame(box_datasets["maps"])
    normals = records.read_normals(scene, 0)
    H, W, _ = normals.shape
    depth = records.read_depth(records.depth_path(scene, 0))
    assert np.array_equal(np.isfinite(normals).all(-1), depth > 0)
    hits, axis = _box_hits(frame, H, W)
    box = records.read_mask(records.mask_path(scene, 0, 0, visible=True))
    R = frame.objects[0].cam_from_obj[:3, :3]
    rows, cols = np.nonzero(box)
    a = axis[rows, cols]
    n_obj = np.zeros((len(a), 3))
    n_obj[np.arange(len(a)), a] = np.sign(hits[rows, cols, a])  # the face's outward normal
    assert len(np.unique(a)) >= 2  # two faces or more seen
    # away from the box's edges, where the pass's ray (within 0.005 px of the pixel centre)
    # could hit the neighbouring face: the second largest |coordinate| / half extent < 0.97
    keep = np.sort(np.abs(hits[rows, cols]) / HALF, axis=-1)[:, 1] < 0.97
    assert keep.sum() > 100
    assert np.abs(normals[rows, cols][keep] - n_obj[keep] @ R.T).max() < 1e-5
    # the ground (z = 0 in the world) everywhere else
    cam_from_world = se3.invert(np.asarray(frame.camera.world_from_cam))
    ground = ~box & (depth > 0)
    assert ground.sum() > 1000
    assert np.abs(normals[ground] - cam_from_world[:3, 2]).max() < 1e-5


@pytest.mark.bpy
def test_check_verifies_the_maps_and_names_a_corrupted_file(box_datasets, tmp_path):
    ds = box_datasets["maps"]
    report = run_check(ds)
    assert report.ok, report.format()
    assert "NOCS" not in report.format() and "normal" not in report.format()
    bad = tmp_path / "bad"
    shutil.copytree(ds, bad)
    scene, _ = _frame(bad)
    nocs = records.read_nocs(scene, 0)
    rows, cols = np.nonzero(np.isfinite(nocs).all(-1))
    nocs[rows[0], cols[0], 1] += 0.01  # one pixel off by 1% of the cuboid's diagonal
    records.write_label_map(records.nocs_path(scene, 0), "nocs", nocs)
    defects = run_check(bad).defects
    assert [d.path for d in defects] == ["train/000000/nocs/000000.exr"], defects
    assert "re-projected through depth and pose" in defects[0].message
    assert "at 1 of" in defects[0].message
    # NOCS on a ground pixel; normals turned away from the camera; a missing declared file
    nocs[rows[0], cols[0], 1] -= 0.01
    nocs[0, 0] = 0.5
    records.write_label_map(records.nocs_path(scene, 0), "nocs", nocs)
    normals = records.read_normals(scene, 0)
    records.write_label_map(records.normal_path(scene, 0), "normal", -normals)
    text = "\n".join(str(d) for d in run_check(bad).defects)
    assert "nocs/000000.exr: NOCS at 1 pixel(s) outside the targets' visible masks" in text
    assert "normal/000000.exr:" in text and "facing away from the camera" in text
    records.nocs_path(scene, 0).unlink()
    defects = run_check(bad).defects
    assert any(
        d.path == "train/000000/nocs/000000.exr" and "declares 'nocs'" in d.message for d in defects
    ), defects


@pytest.mark.bpy
def test_maps_leave_every_other_file_as_it_was(box_datasets):
    """The maps' extra pass changes no byte of the rgb, depth, masks and labels (BOP files
    and what c2f export coco reads stay as they are)."""
    with_maps, plain = box_datasets["maps"], box_datasets["plain"]
    s1, s0 = records.list_scenes(with_maps, "train")[0], records.list_scenes(plain, "train")[0]
    files0 = sorted(p.relative_to(s0) for p in s0.rglob("*") if p.is_file())
    files1 = sorted(p.relative_to(s1) for p in s1.rglob("*") if p.is_file())
    assert [f for f in files1 if f not in files0] == [
        Path("nocs/000000.exr"),
        Path("normal/000000.exr"),
    ]
    assert files0 == [f for f in files1 if f.parts[0] not in ("nocs", "normal")]
    for f in files0:
        assert (s0 / f).read_bytes() == (s1 / f).read_bytes(), f
    assert not (plain / "train" / "000000" / "nocs").exists()
    assert records.read_dataset_info(plain).files == records.IMAGE_FILES
