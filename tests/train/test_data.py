"""train.index and train.data: index, samples (labels, augmentation), sampler determinism,
bad input."""

from __future__ import annotations

import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch

from posecore import imageops, records
from posecore.cuboid import mirror_vertex_map
from posecore.diff import transform_points, vertex_visibility
from testing.toydata import write_toy_dataset
from train.config import DataConfig, DataSource
from train.data import ObjectSampleDataset, _side_streams, collate, occluder_cells
from train.index import DataError, SampleKey, StepSampler, build_index, validation_keys
from train.memory import NeuralMeshBank
from train.photometric import color_jitter


def _dataset(cfg, train_mode=True, part="train"):
    index = build_index(cfg.data)
    bank = NeuralMeshBank.create(index.cuboids, cfg.memory.n_vertices, 8, 4, 0)
    geom = {c: (bank[c].vertices.numpy(), bank[c].faces.numpy()) for c in bank.categories}
    ds = ObjectSampleDataset(index, part, cfg.data, cfg.augment, geom, bank.categories, train_mode)
    return ds, bank


def test_index_and_sample_shapes(tiny_config):
    cfg = tiny_config()
    ds, bank = _dataset(cfg)
    assert ds.index.categories == ["car"] and len(ds) > 0
    s = ds[SampleKey(0, 0, 123)]
    H, W = cfg.data.image_size
    V = bank["car"].num_vertices
    assert s["image"].shape == (3, H, W) and s["image"].dtype == torch.uint8
    assert s["uv"].shape == (V, 2) and s["visible"].shape == (V,)
    assert int(s["visible"].sum()) >= cfg.data.min_visible_vertices
    assert s["bg_uv"].shape == (cfg.data.background_samples, 2)
    batch = collate([s, ds[SampleKey(0, 1, 7)]])
    assert batch["uv"].shape == (2, V, 2) and batch["category"].tolist() == [0, 0]


def test_samples_are_reproducible_from_their_seed(tiny_config):
    ds, _ = _dataset(tiny_config())
    a, b = ds[SampleKey(0, 3, 99)], ds[SampleKey(0, 3, 99)]
    for k in a:
        assert torch.equal(torch.as_tensor(a[k]), torch.as_tensor(b[k])), k
    c = ds[SampleKey(0, 3, 100)]
    assert not torch.equal(a["image"], c["image"])


def test_visible_vertices_are_in_the_image_on_the_mask_and_unoccluded(tiny_config):
    cfg = tiny_config(data__mask_margin_px=0, augment__hflip_p=0.0)
    ds, bank = _dataset(cfg, train_mode=False)  # no augmentation: labels vs the files
    s = ds[SampleKey(0, 0, 0)]
    ref = ds.refs(0)[0]
    H, W = cfg.data.image_size
    uv, vis = s["uv"].numpy(), s["visible"].numpy()
    assert np.all((uv[vis] >= -0.5) & (uv[vis] < [W - 0.5, H - 0.5]))
    # Every visible vertex passes the z-buffer test on its own.
    T = s["cam_from_obj"]
    vc = transform_points(T[None, :3, :3], T[None, :3, 3], bank["car"].vertices)
    zvis = vertex_visibility(vc, bank["car"].faces, s["K"], (H, W))[0].numpy()
    assert np.all(zvis[vis])
    # Against the visible mask of the file, resized to the canvas as the dataset does.
    img = records.read_rgb(records.find_rgb(ref.scene, ref.im_id))
    mask = records.read_mask(records.mask_path(ref.scene, ref.im_id, 0, visible=True))
    li = ds._fit_canvas(
        imageops.LabelledImage(img, s["K"].numpy(), [T.numpy()], None, [mask]), None
    )
    pu, pv = np.round(uv[vis]).astype(int).T
    assert li.masks_visib[0][np.clip(pv, 0, H - 1), np.clip(pu, 0, W - 1)].all()
    # Background cells are outside the object's full silhouette.
    full = ds._fit_canvas(
        imageops.LabelledImage(
            img,
            s["K"].numpy(),
            [T.numpy()],
            [records.read_mask(records.mask_path(ref.scene, ref.im_id, 0))],
        ),
        None,
    ).masks[0]
    bu, bv = np.round(s["bg_uv"].numpy()[s["bg_valid"].numpy()]).astype(int).T
    assert not full[bv, bu].any()


def test_hflip_pose_equals_vertex_reindexing(tiny_config):
    """Projecting with the mirrored pose of imageops.hflip labels the flipped image as
    re-indexing the original labels with the cuboid's mirror vertex map does."""
    cfg = tiny_config()
    ds, bank = _dataset(cfg, train_mode=False)
    s = ds[SampleKey(0, 2, 0)]
    H, W = cfg.data.image_size
    rgb = s["image"].permute(1, 2, 0).numpy()
    flipped = imageops.hflip(
        imageops.LabelledImage(rgb, s["K"].numpy(), [s["cam_from_obj"].numpy()])
    )
    T = torch.as_tensor(flipped.cam_from_obj[0])
    vc = transform_points(T[None, :3, :3], T[None, :3, 3], bank["car"].vertices)
    uv_pose = (vc[0] @ torch.as_tensor(flipped.K).T)[:, :2] / vc[0, :, 2:3]
    vmap = mirror_vertex_map(bank["car"].cuboid(), axis=0)
    uv_map, vis_map = imageops.hflip_vertex_labels(s["uv"].numpy(), s["visible"].numpy(), W, vmap)
    vis_pose = vertex_visibility(vc, bank["car"].faces, torch.as_tensor(flipped.K), (H, W))[0]
    # The mirror map is a nearest-vertex map: positions agree to about a grid spacing.
    err = np.linalg.norm(uv_pose.numpy()[vis_map] - uv_map[vis_map], axis=1)
    assert np.median(err) < 0.5 and (vis_pose.numpy()[vis_map]).mean() > 0.95


def test_step_sampler_depends_only_on_the_step(toy_dataset):
    index = build_index(DataConfig(sources=[DataSource(str(toy_dataset))]))
    full = list(StepSampler(index, 3, 2, 0, 5, seed=1))
    tail = list(StepSampler(index, 3, 2, 2, 5, seed=1))
    assert full[4:] == tail and len(full) == 10
    other_rank = list(StepSampler(index, 3, 2, 0, 5, seed=1, rank=1))
    assert other_rank != full


def test_color_jitter_keeps_shape_and_is_seeded():
    img = np.random.default_rng(0).integers(0, 256, (8, 8, 3), dtype=np.uint8)
    a = color_jitter(img, np.random.default_rng(1), 0.4, 0.4, 0.4, 0.1)
    b = color_jitter(img, np.random.default_rng(1), 0.4, 0.4, 0.4, 0.1)
    assert a.shape == img.shape and a.dtype == np.uint8 and np.array_equal(a, b)
    assert np.array_equal(color_jitter(img, np.random.default_rng(1), 0, 0, 0, 0), img)


# --------------------------------------------------------------------------- bad input


def test_no_dataset_and_empty_dataset_raise(tiny_config, tmp_path):
    cfg = tiny_config()
    cfg.data.sources = []
    with pytest.raises(DataError, match="no dataset"):
        build_index(cfg.data)
    cfg.data.sources = [DataSource(str(tmp_path / "nothing"))]
    with pytest.raises(DataError, match="no dataset.json"):
        build_index(cfg.data)
    empty = tmp_path / "empty"
    records.write_dataset_info(
        empty,
        records.DatasetInfo(
            "empty", categories={"car": records.CategoryInfo([-1, -1, -1], [1, 1, 1])}
        ),
    )
    (empty / "train").mkdir()
    cfg.data.sources = [DataSource(str(empty))]
    with pytest.raises(DataError, match=r"no labelled object .*/empty/train"):
        build_index(cfg.data)


def test_category_without_labelled_objects_is_named(tiny_config, toy_dataset, tmp_path):
    root = tmp_path / "two"
    shutil.copytree(toy_dataset, root)
    info = records.read_dataset_info(root)
    info.categories["bus"] = records.CategoryInfo([-1, -3, -1.5], [1, 3, 1.5])
    records.write_dataset_info(root, info)
    cfg = tiny_config(data__categories=["car", "bus"])
    cfg.data.sources = [DataSource(str(root))]
    with pytest.raises(DataError, match=r"no labelled object of \['bus'\]"):
        build_index(cfg.data)
    cfg.data.categories = ["plane"]
    with pytest.raises(DataError, match="'plane' is not a category"):
        build_index(cfg.data)


def test_corrupt_image_warns_and_is_skipped(tiny_config, tmp_path):
    root = write_toy_dataset(tmp_path / "bad", n_images=4, seed=9, images_per_scene=4)
    rgb = records.find_rgb(records.scene_dir(root, "train", 0), 1)
    rgb.write_bytes(b"not a png")
    cfg = tiny_config(data__val_holdout=0.0)
    cfg.data.sources = [DataSource(str(root))]
    ds, _ = _dataset(cfg)
    bad = next(i for i, r in enumerate(ds.refs(0)) if r.im_id == 1)
    with pytest.warns(UserWarning, match=r"skipping a bad sample: .*000001\.png"):
        s = ds[SampleKey(0, bad, 5)]
    assert s["image"].shape[0] == 3  # replaced by another image
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the bad index is remembered: no second read
        ds[SampleKey(0, bad, 6)]


@pytest.mark.parametrize("size", [30.0, 60.0])
def test_object_size_brings_every_target_to_one_apparent_size(tiny_config, size):
    """augment.object_size with no other geometry: the target's projected cuboid (the uv
    labels, exact for the new pose) spans `size` pixels on its longer side, whatever its
    size in the image (here 40-49 px), within 1 %."""
    geometry_off = {"augment__scale_p": 0.0, "augment__translate": 0.0, "augment__hflip_p": 0.0}
    ds, _ = _dataset(tiny_config(augment__object_size=size, **geometry_off))
    plain, _ = _dataset(tiny_config(**geometry_off))
    before, after = [], []
    for i in range(4):
        key = SampleKey(0, i, 5 + i)
        for sample, out in ((plain[key], before), (ds[key], after)):
            uv = sample["uv"].numpy()
            out.append(max(np.ptp(uv[:, 0]), np.ptp(uv[:, 1])))
    assert np.ptp(before) > 5  # the scenes' own sizes differ
    assert after == pytest.approx([size] * 4, rel=0.01)
    assert np.ptp(after) < np.ptp(before) / 2


def test_object_size_zero_changes_nothing(tiny_config):
    a, _ = _dataset(tiny_config())
    b, _ = _dataset(tiny_config(augment__object_size=0.0))
    sa, sb = a[SampleKey(0, 2, 11)], b[SampleKey(0, 2, 11)]
    for k in sa:
        assert torch.equal(torch.as_tensor(sa[k]), torch.as_tensor(sb[k])), k


# --------------------------------------------------------------------------- fixed validation


def _val_refs(index) -> list[tuple[str, int, int]]:
    return [(Path(r.scene).name, r.im_id, r.gt_id) for s in index.sources for r in s.val]


def test_val_sources_validate_on_their_val_splits_only(toy_dataset, tmp_path):
    """--val DIR: validation comes from DIR's val and val_* splits (not its train split, not
    the training data); the training data loses no image to a hold-out; the val source is
    never drawn for training."""
    val = write_toy_dataset(tmp_path / "val", n_images=4, seed=11, split="val_L0")
    write_toy_dataset(val, n_images=3, seed=12, split="val_L1")
    write_toy_dataset(val, n_images=2, seed=13, split="train")  # not a validation split
    held = build_index(DataConfig(sources=[DataSource(str(toy_dataset))]))
    cfg = DataConfig(sources=[DataSource(str(toy_dataset))], val_sources=[DataSource(str(val))])
    index = build_index(cfg)
    train_src, val_src = index.sources
    assert val_src.path == val and val_src.weight == 0.0 and val_src.train == []
    assert train_src.val == [] and len(train_src.train) == 12  # all 12 toy images train
    assert len(held.sources[0].train) < 12  # without --val a hold-out is taken from them
    assert sorted({Path(r.scene).parent.name for r in val_src.val}) == ["val_L0", "val_L1"]
    assert len(val_src.val) == 7 and val_src.scale == {"car": 1.0}
    keys = validation_keys(index, 64)
    assert {k.source for k in keys} == {1} and len(keys) == 7
    drawn = {k.source for b in StepSampler(index, 4, 1, 0, 20, seed=3) for k in b}
    assert drawn == {0}
    # the training draws are those of the run without a val source
    plain = build_index(DataConfig(sources=[DataSource(str(toy_dataset))], val_holdout=0.0))
    assert list(StepSampler(index, 4, 1, 0, 5, seed=3)) == list(
        StepSampler(plain, 4, 1, 0, 5, seed=3)
    )


def test_val_source_without_val_split_is_named(toy_dataset):
    cfg = DataConfig(
        sources=[DataSource(str(toy_dataset))], val_sources=[DataSource(str(toy_dataset))]
    )
    with pytest.raises(DataError, match=r"--val .*no labelled object.*'val_\*'.*found none"):
        build_index(cfg)


def test_validation_list_is_the_same_for_every_seed(tiny_config, tmp_path):
    """Two runs of one recipe with other seeds validate on the same images: the same hold-out
    (a hash of the image alone), the same drawn list, the same visible vertices counted."""
    from train.loop import train

    runs = [
        train(tiny_config(seed=s, optim__max_steps=1, checkpoint_every=0), tmp_path / f"r{s}",
              progress=False)
        for s in (0, 2)
    ]  # fmt: skip
    a, b = (r.val for r in runs)
    assert a["n_vertices"] == b["n_vertices"] > 0 and a["n_images"] == b["n_images"] > 0
    index = build_index(tiny_config().data)
    assert _val_refs(index)  # the hold-out is not empty on the toy set
    # The hold-out is drawn from each image's scene folder name and id alone: the same images
    # wherever the dataset lies (a copy elsewhere, another machine's path).
    moved = tmp_path / "elsewhere" / "cars_copy"
    shutil.copytree(tiny_config().data.sources[0].path, moved)
    cfg = tiny_config()
    cfg.data.sources = [DataSource(str(moved))]
    assert _val_refs(build_index(cfg.data)) == _val_refs(index)


# --------------------------------------------------------------------------- occluder cells


def test_occluder_cells_known_values():
    """4 x 6 cells of 2 x 2 pixels: the target's full mask is the left 4 columns of cells, its
    visible mask the top row of them; another car (with a pose) covers cell column 3, and an
    unlabelled entry (no pose: background replacement's foreground) covers everything."""
    H, W, s = 8, 12, 2
    full = np.zeros((H, W), bool)
    full[:, :8] = True
    visib = np.zeros((H, W), bool)
    visib[:2, :8] = True
    visib[2, 0] = True  # one pixel of cell (1, 0) is visible: that cell is not wholly covered
    other = np.zeros((H, W), bool)
    other[:, 6:] = True
    T = np.eye(4)
    img = imageops.LabelledImage(
        np.zeros((H, W, 3), np.uint8), np.eye(3), [T, T, None],
        [full, other, np.ones((H, W), bool)], [visib, None, None],
    )  # fmt: skip
    expected = np.zeros((4, 6), bool)
    expected[1:, :3] = True  # rows 1-3 of cell columns 0-2 ...
    expected[1, 0] = False  # ... but cell (1, 0) has a visible pixel
    assert np.array_equal(occluder_cells(img, s), expected)
    # No visible mask of the target, or no full mask: nothing is known to cover it.
    no_vis = imageops.LabelledImage(img.rgb, img.K, [T], [full], [None])
    assert not occluder_cells(no_vis, s).any()
    assert not occluder_cells(imageops.LabelledImage(img.rgb, img.K, [T]), s).any()


def test_occluder_samples_lie_on_what_covers_the_target_and_change_nothing_else(tiny_config):
    """With erasing over the object (the toy set has no occluders), occluder_samples adds rows
    on erased cells of the full mask; every other label and the first background rows are
    those of occluder_samples 0 (drawn last, from the same generator)."""
    aug = {"augment__erase_p": 1.0, "augment__erase_area": [0.3, 0.5], "augment__erase_count": 2}
    off, _ = _dataset(tiny_config(**aug))
    on, _ = _dataset(tiny_config(**aug, data__occluder_samples=4))
    n_bg = off.data.background_samples
    found = 0
    for i in range(6):
        key = SampleKey(0, i, 71 + i)
        a, b = off[key], on[key]
        for k in ("image", "K", "cam_from_obj", "uv", "visible"):
            assert torch.equal(a[k], b[k]), k
        assert torch.equal(a["bg_uv"], b["bg_uv"][:n_bg])
        assert torch.equal(a["bg_valid"], b["bg_valid"][:n_bg])
        assert b["bg_uv"].shape == (n_bg + 4, 2)
        rows = b["bg_valid"][n_bg:].numpy()
        uv = b["bg_uv"][n_bg:].numpy()[rows]
        found += len(uv)
        # Recompute the cells from the sample's own augmented image: same draw, same masks.
        rng = np.random.default_rng(key.seed)
        ref = on.refs(0)[i]
        side = _side_streams(rng)
        img = on._augment(on._fit_canvas(on._load(0, ref), rng), rng, side, False, ref.category)
        cells = occluder_cells(img, 8)
        cu, cv = (uv // 8).astype(int).T
        assert cells[cv, cu].all()
        assert len(np.unique(cv * cells.shape[1] + cu)) == len(uv)  # no cell twice
    assert found > 0
