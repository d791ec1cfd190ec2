import json
import math

import cv2
import numpy as np
import pytest

from datasets import augment
from datasets.derive import read_image
from posecore import records
from posecore.imageops import mask_fidelity, scale_augment
from posecore.textures import TextureSource
from testing import box_dataset as fx

SCALES = 3
# Source objects sit at 40 m under f = 4800 px: 25 m at the reference focal 3000 px. This range
# gives s in about [0.5, 2.5].
RANGE = (12.5, 62.5)


@pytest.fixture(scope="module")
def source(tmp_path_factory):
    return fx.make_box_dataset(tmp_path_factory.mktemp("src"))


@pytest.fixture(scope="module")
def augmented(source, tmp_path_factory):
    out = tmp_path_factory.mktemp("aug") / "out"
    rc = augment.main(
        ["--in", str(source), "--out", str(out), "--scales", str(SCALES), "--range",
         f"{RANGE[0]},{RANGE[1]}", "--seed", "5", "--quiet"]
    )  # fmt: skip
    assert rc == 0
    return out


def _frames(root):
    out = {}
    for scene in records.list_scenes(root, "train"):
        for fr in records.read_scene_labels(scene):
            out[(int(scene.name), fr.im_id)] = (scene, fr)
    return out


def test_copies_labels_project_onto_masks(source, augmented):
    src = _frames(source)
    out = _frames(augmented)
    n_targets = sum(len(fr.objects) for _, fr in src.values())
    assert len(out) == n_targets * SCALES
    info = records.read_dataset_info(augmented)
    assert info.generator["name"] == "c2f augment"
    assert info.generator["config"]["scales"] == SCALES
    assert info.generator["source"]["name"] == "boxes"
    assert records.model_path(augmented, 1).is_file()
    assert (augmented / "models" / "models_info.json").is_file()
    assert info.files == records.RGB_AND_MASKS  # the source's, less depth (none there)
    bins = np.linspace(*RANGE, SCALES + 1) * fx.FOCAL / 3000.0
    for (scene_id, _), (scene, fr) in out.items():
        rgb = records.read_rgb(records.find_rgb(scene, fr.im_id))
        assert rgb.shape == (fx.HEIGHT, fx.WIDTH, 3)
        _, src_fr = src[(scene_id, fr.objects[0].c2f.extra["augment"]["src_im_id"])]
        K0, K1 = src_fr.camera.K, fr.camera.K
        meta0 = fr.objects[0].c2f.extra["augment"]
        # The copy's camera is the source's zoomed by 1/s; the poses are the source's.
        np.testing.assert_allclose(K1[[0, 1], [0, 1]], K0[[0, 1], [0, 1]] / meta0["s"])
        for j, o in enumerate(fr.objects):
            meta = o.c2f.extra["augment"]
            assert meta["src_scene_id"] == scene_id and meta["src_gt_id"] == j
            assert "label_dropped" not in meta  # the boxes are large and compact
            T0 = src_fr.objects[j].cam_from_obj
            np.testing.assert_array_equal(o.cam_from_obj, T0)
            d0 = np.linalg.norm(T0[:3, 3])
            full = records.read_mask(records.mask_path(scene, fr.im_id, j), rgb.shape[:2])
            vis = records.read_mask(records.mask_path(scene, fr.im_id, j, True), rgb.shape[:2])
            assert (vis <= full).all()
            rendered, _ = fx.render_box(o.cam_from_obj, K1, *rgb.shape[:2])
            assert fx.iou(rendered, full) >= 0.98, (scene_id, fr.im_id, j, meta["s"])
            assert o.info.px_count_all == full.sum() and o.info.px_count_visib == vis.sum()
            assert math.isclose(o.c2f.viewpoint.distance, d0, rel_tol=1e-12)
            assert math.isclose(o.c2f.viewpoint.focal, K1[0, 0], rel_tol=1e-12)
            if j == meta["target_gt_id"]:
                k = meta["bin"]
                assert bins[k] <= meta["distance"] < bins[k + 1]
                # At the drawn distance under the source's focal: d f0 / f1 = d s.
                assert math.isclose(d0 * K0[0, 0] / K1[0, 0], meta["distance"], rel_tol=1e-12)
                uv = K1 @ o.cam_from_obj[:3, 3]
                np.testing.assert_allclose(
                    uv[:2] / uv[2], [(fx.WIDTH - 1) / 2, (fx.HEIGHT - 1) / 2], atol=1e-9
                )
    # The occluded box of the two-object image keeps its occlusion in its copies.
    two = [fr for (sid, _), (_, fr) in out.items() if sid == 1]
    assert all(fr.objects[1].c2f.occ_ratio > 0.5 for fr in two)
    assert all(fr.objects[1].c2f.occluders.get(0, 0) > 0 for fr in two)


def test_a_copy_regenerates_alone_from_its_seed(source, augmented):
    scene, fr = _frames(augmented)[(0, 4)]
    meta = fr.objects[0].c2f.extra["augment"]
    src_scene = records.scene_dir(source, "train", 0)
    src_frame = records.read_scene_labels(src_scene)[meta["src_im_id"]]
    src_img = read_image("train", src_scene, src_frame).image
    tex = TextureSource.builtin().sample(
        np.random.default_rng([meta["seed"], meta["bin"]]), fx.HEIGHT, fx.WIDTH
    )
    again = scale_augment(src_img, meta["target_gt_id"], meta["distance"], tex, exact=True)
    np.testing.assert_array_equal(again.rgb, records.read_rgb(records.find_rgb(scene, 4)))
    np.testing.assert_allclose(again.K, fr.camera.K, rtol=1e-12)


def test_same_seed_same_output(source, augmented, tmp_path):
    out = tmp_path / "again"
    args = ["--in", str(source), "--out", str(out), "--scales", str(SCALES), "--seed", "5",
            "--range", f"{RANGE[0]},{RANGE[1]}", "--split", "train", "--quiet"]  # fmt: skip
    assert augment.main(args) == 0
    for name in ("scene_gt.json", "scene_gt_c2f.json"):
        a = json.loads((augmented / "train" / "000001" / name).read_text())
        b = json.loads((out / "train" / "000001" / name).read_text())
        assert a == b
    np.testing.assert_array_equal(
        records.read_rgb(out / "train" / "000000" / "rgb" / "000002.png"),
        records.read_rgb(augmented / "train" / "000000" / "rgb" / "000002.png"),
    )


def test_size_range_and_texture_folder(source, tmp_path):
    tex = tmp_path / "dtd" / "images" / "striped"
    tex.mkdir(parents=True)
    rng = np.random.default_rng(0)
    for i in range(2):
        cv2.imwrite(str(tex / f"striped_{i}.jpg"), rng.integers(0, 256, (50, 70, 3), np.uint8))
    out = tmp_path / "out"
    rc = augment.main(
        ["--in", str(source), "--out", str(out), "--scales", "2", "--size-range", "0.3,0.9",
         "--textures", str(tmp_path / "dtd"), "--no-center", "--quiet"]
    )  # fmt: skip
    assert rc == 0
    diameter = float(np.linalg.norm(fx.UPPER - fx.LOWER))
    for scene, fr in _frames(out).values():
        for j, o in enumerate(fr.objects):
            meta = o.c2f.extra["augment"]
            assert meta["center"] is False
            if j != meta["target_gt_id"]:
                continue
            focal = fr.camera.K[0, 0]  # the copy's: apparent sizes are exact under it
            size = focal * diameter / (np.linalg.norm(o.cam_from_obj[:3, 3]) * fx.WIDTH)
            assert 0.3 - 1e-9 <= size <= 0.9 + 1e-9
            full = records.read_mask(records.mask_path(scene, fr.im_id, j))
            assert fx.iou(fx.render_box(o.cam_from_obj, fr.camera.K, *full.shape)[0], full) >= 0.98
    assert json.loads((out / "dataset.json").read_text())["generator"]["config"]["size_range"] == [
        0.3,
        0.9,
    ]


def test_bad_input_is_refused_before_writing(source, tmp_path, capsys):
    out = tmp_path / "out"
    assert augment.main(["--in", str(tmp_path / "nope"), "--out", str(out)]) == 2
    assert "--in" in capsys.readouterr().err
    empty = tmp_path / "empty"
    empty.mkdir()
    assert augment.main(["--in", str(source), "--out", str(out), "--textures", str(empty)]) == 2
    err = capsys.readouterr().err
    assert "--textures" in err and str(empty) in err
    assert augment.main(["--in", str(source), "--out", str(out), "--range", "8,4"]) == 2
    # one line naming the argument, expected vs actual; no traceback
    assert capsys.readouterr().err == "c2f augment: error: --range: expected 0 < A < B, got '8,4'\n"
    assert augment.main(["--in", str(source), "--out", str(out), "--scales", "0"]) == 2
    assert "--scales" in capsys.readouterr().err
    assert augment.main(["--in", str(source), "--out", str(out), "--split", "val"]) == 2
    assert "--split" in capsys.readouterr().err
    assert not out.exists()
    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "x").write_text("")
    assert augment.main(["--in", str(source), "--out", str(busy)]) == 2
    assert "--out" in capsys.readouterr().err
    assert augment.main(["--in", str(source), "--out", str(source / "train" / "x")]) == 2
    assert augment.main(["--help"]) == 0


def test_labels_too_coarse_to_keep_are_dropped_consistently(tmp_path, capsys):
    """Strong enlargement of a wide-angle crowd of boxes (s down to about 0.08): objects whose
    resampled mask is too coarse for their label (slivers at the border, small boxes) become
    unlabelled in that copy, masks and figures kept; copies whose target would lose its label
    are not made; both are counted in the summary."""
    src = fx.make_box_dataset(tmp_path / "src", n_images=1, two_object_image=False, crowd=5)
    out = tmp_path / "out"
    args = ["--in", str(src), "--out", str(out), "--scales", "4", "--range", "6,60", "--quiet"]
    assert augment.main(args) == 0
    text = capsys.readouterr().out
    dropped = 0
    for scene, fr in _frames(out).values():
        for j, o in enumerate(fr.objects):
            meta = o.c2f.extra["augment"]
            full = records.read_mask(records.mask_path(scene, fr.im_id, j))
            assert o.info.px_count_all == full.sum()  # figures still from the masks
            if o.cam_from_obj is None:
                dropped += 1
                assert j != meta["target_gt_id"] and meta["label_dropped"] is True
                assert o.c2f.viewpoint is None
                assert mask_fidelity(full, meta["s"]) < augment.MIN_MASK_FIDELITY
    assert dropped > 0 and f"{dropped} label(s) of other objects dropped in copies" in text
    assert "copies not made: the target's full mask too coarse after resampling" in text
