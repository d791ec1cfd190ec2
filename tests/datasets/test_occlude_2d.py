import shutil

import cv2
import numpy as np
import pytest

from datasets import occlude_2d as occlude
from datasets.occlude_2d import BACKGROUND_BINS, OBJECT_BINS, OccludeConfig, occluder_mask_path
from posecore import records
from testing import box_dataset as fx


@pytest.fixture(scope="module")
def source(tmp_path_factory):
    return fx.make_box_dataset(tmp_path_factory.mktemp("src"), n_images=4, distance=48.0)


@pytest.fixture(scope="module")
def levels(source, tmp_path_factory):
    base = tmp_path_factory.mktemp("occ")
    out = {}
    for level in (1, 2, 3):
        summary = occlude.run(
            source, base / f"l{level}", OccludeConfig(level=level, seed=3), progress=False
        )
        out[level] = (base / f"l{level}", summary)
    return out


def _images(root):
    return {
        (int(scene.name), fr.im_id): (scene, fr)
        for scene in records.list_scenes(root, "train")
        for fr in records.read_scene_labels(scene)
    }


@pytest.mark.parametrize("level", [1, 2, 3])
def test_ratios_in_bins_and_masks_shrink_exactly(source, levels, level):
    root, summary = levels[level]
    src = _images(source)
    out = _images(root)
    assert sorted(out) == sorted(src)  # the same images at every level
    lo, hi = OBJECT_BINS[level]
    blo, bhi = BACKGROUND_BINS[level]
    failed = 0
    for key, (scene, fr) in out.items():
        src_scene, src_fr = src[key]
        shape = (fx.HEIGHT, fx.WIDTH)
        occ = records.read_mask(occluder_mask_path(scene, fr.im_id), shape)
        assert occ.any()
        objects = np.zeros(shape, bool)
        for j, o in enumerate(fr.objects):
            full = records.read_mask(records.mask_path(scene, fr.im_id, j), shape)
            vis = records.read_mask(records.mask_path(scene, fr.im_id, j, True), shape)
            old_full = records.read_mask(records.mask_path(src_scene, fr.im_id, j), shape)
            old_vis = records.read_mask(records.mask_path(src_scene, fr.im_id, j, True), shape)
            np.testing.assert_array_equal(full, old_full)
            np.testing.assert_array_equal(vis, old_vis & ~occ)
            objects |= full
            r = (full.sum() - (vis & full).sum()) / full.sum()
            assert o.c2f.occ_ratio == pytest.approx(r, abs=1e-12)
            assert o.info.px_count_visib == vis.sum()
            meta = o.c2f.extra["occlude"]
            assert meta["level"] == level
            assert meta["in_bin"] == (lo <= r < hi)
            if meta["in_bin"]:
                assert o.c2f.level == level
            else:
                failed += 1
            np.testing.assert_array_equal(o.cam_from_obj, src_fr.objects[j].cam_from_obj)
        bg = ~objects
        bg_ratio = (occ & bg).sum() / bg.sum()
        assert fr.objects[0].c2f.extra["occlude"]["bg_occ_ratio"] == pytest.approx(bg_ratio)
        if key[0] == 0:  # one-box images: always reachable
            assert blo <= bg_ratio < bhi
            assert fr.objects[0].c2f.extra["occlude"]["in_bin"]
    assert len(summary.failed) == failed
    assert summary.targets == sum(len(fr.objects) for _, fr in src.values())
    assert summary.targets_in_bin == summary.targets - failed
    # The partly hidden box of the two-box image starts above 60%: only level 3 can hold it.
    assert failed == (0 if level == 3 else 1)
    info = records.read_dataset_info(root)
    assert info.generator["name"] == f"c2f occlude-l{level}"
    assert info.generator["config"]["level"] == level
    assert "level 3" in summary.format() or level != 3


def test_rgba_folder_occluders_and_seeding_by_image(source, tmp_path):
    folder = tmp_path / "occluders"
    folder.mkdir()
    rng = np.random.default_rng(0)
    for i in range(3):
        rgba = np.zeros((40, 50, 4), np.uint8)
        rgba[..., :3] = rng.integers(0, 256, 3)
        cv2.ellipse(rgba, (25, 20), (22, 15), 10.0 * i, 0, 360, (255, 255, 255, 255), -1)
        rgba[..., :3] = np.where(rgba[..., 3:] > 0, rng.integers(0, 256, 3), 0)
        cv2.imwrite(str(folder / f"occ_{i}.png"), rgba)
    cv2.imwrite(str(folder / "no_alpha.png"), np.zeros((10, 10, 3), np.uint8))
    # A second dataset holding only scene 1 of the first: scene 1 must come out the same.
    alone = tmp_path / "alone"
    shutil.copytree(source, alone)
    shutil.rmtree(alone / "train" / "000000")
    cfg = OccludeConfig(level=2, seed=11)
    with pytest.warns(UserWarning, match="no alpha"):
        a = occlude.run(source, tmp_path / "a", cfg, occluders=folder, progress=False)
        occlude.run(alone, tmp_path / "b", cfg, occluders=folder, progress=False)
    assert a.targets_in_bin >= a.targets - 1
    for name in ("rgb/000000.png", "occluder/000000.png", "mask_visib/000000_000001.png"):
        pa = tmp_path / "a" / "train" / "000001" / name
        pb = tmp_path / "b" / "train" / "000001" / name
        assert pa.read_bytes() == pb.read_bytes()


def test_bad_input_is_refused_before_writing(source, tmp_path, capsys):
    out = tmp_path / "out"
    assert occlude.main(["--in", str(source), "--out", str(out), "--level", "4"]) == 2
    assert "--level" in capsys.readouterr().err
    assert occlude.main(["--in", str(source), "--out", str(out)]) == 2
    assert "--level" in capsys.readouterr().err
    assert occlude.main(["--in", str(tmp_path / "nope"), "--out", str(out), "--level", "1"]) == 2
    assert "--in" in capsys.readouterr().err
    empty = tmp_path / "empty"
    empty.mkdir()
    args = ["--in", str(source), "--out", str(out), "--level", "1", "--occluders", str(empty)]
    assert occlude.main(args) == 2
    err = capsys.readouterr().err
    assert "--occluders" in err and str(empty) in err
    assert (
        occlude.main(["--in", str(source), "--out", str(out), "--level", "1", "--tries", "0"]) == 2
    )
    # one line naming the argument, expected vs actual; no traceback
    assert (
        capsys.readouterr().err == "c2f occlude: error: --tries: expected an integer >= 1, got 0\n"
    )
    assert not out.exists()
    # One image: no other image to cut occluders from (was a traceback mid-run).
    one = fx.make_box_dataset(tmp_path / "one", n_images=1, two_object_image=False)
    assert occlude.main(["--in", str(one), "--out", str(out), "--level", "1"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("c2f occlude: error: --occluders: ") and "one image only" in err
    assert err.count("\n") == 1 and not out.exists()


def test_output_declares_its_files(source, levels):
    root, _ = levels[2]
    assert records.read_dataset_info(source).files == records.RGB_AND_MASKS
    assert records.read_dataset_info(root).files == records.RGB_AND_MASKS


def test_main_prints_a_summary(source, tmp_path, capsys):
    rc = occlude.main(
        ["--in", str(source), "--out", str(tmp_path / "o"), "--level", "3", "--quiet"]
    )
    assert rc == 0
    text = capsys.readouterr().out
    assert "c2f occlude --level 3" in text and "target(s) with occ_ratio in [0.6, 0.8)" in text


def test_dataset_cutouts_prefer_other_categories(source, tmp_path):
    # Relabel the two-box image's objects as another category: box images then take their
    # occluders from it, and it (no other category left) from the box images.
    mixed = tmp_path / "mixed"
    shutil.copytree(source, mixed)
    info = records.read_dataset_info(mixed)
    info.categories["crate"] = info.categories["box"]
    info.models[2] = records.ModelInfo("crate", "crate_0")
    records.write_dataset_info(mixed, info)
    scene = records.scene_dir(mixed, "train", 1)
    frames = records.read_scene_labels(scene)
    for o in frames[0].objects:
        o.obj_id, o.c2f.category = 2, "crate"
    records.write_scene_labels(scene, frames)
    occlude.run(mixed, tmp_path / "out", OccludeConfig(level=1, seed=2), progress=False)
    for key, (_, fr) in _images(tmp_path / "out").items():
        names = fr.objects[0].c2f.extra["occlude"]["cutouts"]
        assert names
        if key[0] == 0:
            assert all(n.startswith("train/000001/") for n in names)
        else:
            assert all(n.startswith("train/000000/") for n in names)
