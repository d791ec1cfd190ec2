"""BOP exactness of scaled instances (issue #17): an occluder rendered as a scaled copy of its
pool model is a model of its own (obj_id, PLY, models_info.json and dataset.json entries), so
the BOP files alone (scene_gt.json, scene_camera.json, models/*.ply; no scene_gt_c2f.json)
reproduce every mask and the depth. Also: the locked registration of such models by several
processes at once (no bpy)."""

from __future__ import annotations

import json
import multiprocessing as mp
from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh

from posecore import records
from posecore.diff import rasterize
from posecore.records import CategoryInfo, DatasetInfo, ModelInfo

ROOT = Path(__file__).resolve().parents[2]
TINY = ROOT / "configs" / "synth" / "tiny.yaml"
POOL_MAX = 1_000_000  # synth.pipeline.SCALED_OBJ_ID_BASE: pool obj_ids stay below


def _bop_model(root: Path, obj_id: int) -> tuple[np.ndarray, np.ndarray]:
    """A model as BOP reads it: models/obj_<id:06d>.ply in millimetres -> metres."""
    mesh = trimesh.load(root / "models" / f"obj_{obj_id:06d}.ply", process=False)
    return np.asarray(mesh.vertices, float) / 1000.0, np.asarray(mesh.faces)


def _images(root: Path, split: str):
    """(scene folder, im_id, cam_K, [(gt_id, obj_id, R, t metres)]) from the BOP files only."""
    for scene in sorted(p for p in (root / split).iterdir() if p.name.isdigit()):
        gt = json.loads((scene / "scene_gt.json").read_text())
        cam = json.loads((scene / "scene_camera.json").read_text())
        for im, objs in gt.items():
            K = np.asarray(cam[im]["cam_K"], float).reshape(3, 3)
            poses = [
                (k, o["obj_id"], np.asarray(o["cam_R_m2c"], float).reshape(3, 3),
                 np.asarray(o["cam_t_m2c"], float) / 1000.0)
                for k, o in enumerate(objs)
            ]  # fmt: skip
            yield scene, int(im), K, poses


@pytest.fixture(scope="module")
def two_splits(tmp_path_factory):
    """Level-2 scenes rendered by two workers at once, then a ladder split of the same seed
    (the same scene ids) in the same folder, which must get obj_ids of its own."""
    from synth.config import load_config
    from synth.pipeline import run

    out = tmp_path_factory.mktemp("bop_scaled") / "ds"
    for level, split, scenes, workers in (("2", "l2", 3, 2), ("ladder", "ladder", 1, 1)):
        cfg = load_config(TINY, {"occlusion.level": level})
        run(cfg, out, scenes=scenes, base_seed=7, workers=workers, split=split, progress=False)
    return out


@pytest.mark.bpy
@pytest.mark.slow
def test_bop_files_alone_reproduce_masks_and_depth(two_splits):
    root = two_splits
    checked = scaled = 0
    for split in ("l2", "ladder"):
        for scene, im, K, poses in _images(root, split):
            depth = records.read_depth(scene / "depth" / f"{im:06d}.exr")
            H, W = depth.shape
            for gt_id, obj_id, R, t in poses:
                full = records.read_mask(scene / "mask" / f"{im:06d}_{gt_id:06d}.png", (H, W))
                visib = records.read_mask(
                    scene / "mask_visib" / f"{im:06d}_{gt_id:06d}.png", (H, W)
                )
                v, f = _bop_model(root, obj_id)
                frag = rasterize(
                    torch.tensor(v @ R.T + t)[None], torch.tensor(f), torch.tensor(K), (H, W)
                )
                proj = frag.mask[0].numpy()
                iou = (proj & full).sum() / max(1, (proj | full).sum())
                assert iou >= 0.99, (split, scene.name, im, gt_id, obj_id, iou)
                on = visib & proj
                if on.any():
                    err = np.abs(frag.zbuf[0].numpy()[on] - depth[on])
                    assert np.median(err) < 1e-3, (split, scene.name, im, gt_id, np.median(err))
                checked += 1
                scaled += obj_id >= POOL_MAX
    assert checked >= 10 and scaled >= 3, (checked, scaled)


@pytest.mark.bpy
@pytest.mark.slow
def test_scaled_instances_are_registered_models(two_splits):
    root = two_splits
    info = records.read_dataset_info(root)
    models_info = json.loads((root / "models" / "models_info.json").read_text())
    plys = {int(p.stem[4:]) for p in (root / "models").glob("obj_*.ply")}
    assert set(map(int, models_info)) == plys == set(info.models)
    # written sorted by obj_id (independent of the order the workers registered in)
    assert list(map(int, models_info)) == sorted(plys) == list(info.models)
    used: dict[int, tuple] = {}
    for split in ("l2", "ladder"):
        for scene in sorted(p for p in (root / split).iterdir() if p.name.isdigit()):
            gt = json.loads((scene / "scene_gt.json").read_text())
            c2f = json.loads((scene / "scene_gt_c2f.json").read_text())
            for im, objs in gt.items():
                for k, o in enumerate(objs):
                    e = c2f[im][k]
                    obj_id = o["obj_id"]
                    assert obj_id in info.models
                    if obj_id < POOL_MAX:
                        assert "source_obj_id" not in e and e["scale"] == 1.0
                        continue
                    # a scaled instance: unit scale in the labels, the source kept
                    assert e["scale"] == 1.0 and e["source_scale"] != 1.0
                    src = e["source_obj_id"]
                    assert src < POOL_MAX and info.models[src].category == e["category"]
                    assert info.models[obj_id].category == e["category"]
                    assert info.models[obj_id].instance == (
                        f"{info.models[src].instance}@x{e['source_scale']:.4f}"
                    )
                    v, f = _bop_model(root, obj_id)
                    v0, f0 = _bop_model(root, src)
                    np.testing.assert_allclose(v, v0 * e["source_scale"], rtol=1e-6, atol=1e-9)
                    assert np.array_equal(f, f0)
                    key = (split, scene.name, obj_id)
                    # one obj_id per object: a ladder's images never share an occluder id
                    assert used.setdefault(obj_id, key) == key, (obj_id, used[obj_id], key)
    splits = {key[0] for key in used.values()}
    assert splits == {"l2", "ladder"}, splits


@pytest.mark.bpy
@pytest.mark.slow
def test_c2f_check_passes_with_scaled_models(two_splits):
    from datasets.check import check_dataset

    defects = check_dataset(two_splits)
    assert defects == [], defects[:5]


@pytest.mark.bpy
@pytest.mark.slow
def test_c2f_check_finds_unregistered_scaled_models(two_splits, tmp_path):
    import shutil

    from datasets.check import check_dataset

    root = tmp_path / "ds"
    shutil.copytree(two_splits, root)
    ids = sorted(i for i in records.read_dataset_info(root).models if i >= POOL_MAX)
    info_path = root / "models" / "models_info.json"
    table = json.loads(info_path.read_text())
    # a PLY without its models_info.json entry; a labelled obj_id without any model; an
    # obj_id that dataset.json does not list
    del table[str(ids[0])], table[str(ids[1])]
    info_path.write_text(json.dumps(table))
    records.model_path(root, ids[1]).unlink()
    data = json.loads((root / "dataset.json").read_text())
    del data["models"][str(ids[2])]
    (root / "dataset.json").write_text(json.dumps(data))
    found = [f"{d.path}: {d.message}" for d in check_dataset(root)]
    assert any(f"obj_{ids[0]:06d}.ply: model file without a models_info.json" in d for d in found)
    assert any(f"obj_id: {ids[1]} has no model" in d for d in found), found
    assert any(f"obj_id {ids[2]} is not in dataset.json models" in d for d in found), found
    assert any(f"obj_id: {ids[2]} is not in dataset.json models" in d for d in found), found


# ------------------------------------------------------------------ registration (no bpy)


def _tiny_dataset(root: Path) -> None:
    cats = {"box": CategoryInfo([-1.0, -1.0, -1.0], [1.0, 1.0, 1.0])}
    records.write_dataset_info(root, DatasetInfo("t", "m", cats, {1: ModelInfo("box", "b")}))
    records.write_model(root, 1, *_box(1.0))
    records.write_models_info(root, {1: records.model_info_from_vertices(_box(1.0)[0])})


def _box(scale: float) -> tuple[np.ndarray, np.ndarray]:
    box = trimesh.creation.box((0.2, 0.3, 0.4))
    return np.asarray(box.vertices) * scale, np.asarray(box.faces)


def _register(root: str, ids: list[int]) -> None:
    for obj_id in ids:
        v, f = _box(1.0 + obj_id % 97 / 10)
        records.register_models(root, {obj_id: (ModelInfo("box", f"b@{obj_id}"), v, f)})


def test_concurrent_registrations_lose_nothing_and_do_not_depend_on_order(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    for root in (a, b):
        _tiny_dataset(root)
    ids = [1_000_000 + 1000 * s + g for s in range(6) for g in range(1, 6)]
    # a killed writer's temporaries are removed under the lock
    (a / ".dataset.json.x.tmp").write_text("{")
    (a / "models" / ".obj_1000001.ply.y.tmp").write_text("half")
    ctx = mp.get_context("fork")  # Linux, as c2f synth
    procs = [ctx.Process(target=_register, args=(str(a), ids[k::6])) for k in range(6)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(120)
        assert p.exitcode == 0
    _register(str(b), ids[::-1])
    info = records.read_dataset_info(a)
    assert sorted(info.models) == [1, *ids]
    assert info.models[ids[3]] == ModelInfo("box", f"b@{ids[3]}")
    for name in ("dataset.json", "models/models_info.json"):
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    for obj_id in ids:
        ply = f"models/obj_{obj_id:06d}.ply"
        assert (a / ply).read_bytes() == (b / ply).read_bytes()
    hidden = [p.name for p in [*a.glob(".*.tmp"), *(a / "models").glob(".*")]]
    assert hidden == [], hidden
    # registering again (a re-rendered scene) changes nothing
    before = (a / "dataset.json").read_bytes(), (a / "models/models_info.json").read_bytes()
    _register(str(a), ids[:3])
    assert ((a / "dataset.json").read_bytes(), (a / "models/models_info.json").read_bytes()) == (
        before
    )


def test_scaled_obj_ids_are_unique_and_above_the_pool():
    from synth.obj_ids import SCALED_OBJ_ID_BASE, scaled_obj_id

    seen = {
        scaled_obj_id(split, scene, gt)
        for split in (0, 1, 2)
        for scene in (0, 1, 999, 999_999)
        for gt in (0, 1, 999)
    }
    assert len(seen) == 3 * 4 * 3 and min(seen) >= SCALED_OBJ_ID_BASE
    assert scaled_obj_id(0, 3, 2) == 1_000_000 + 3 * 1000 + 2
    with pytest.raises(ValueError, match="gt_id"):
        scaled_obj_id(0, 0, 1000)
    with pytest.raises(ValueError, match="scene_id"):
        scaled_obj_id(0, 1_000_000, 0)
