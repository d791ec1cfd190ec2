"""`c2f check` accepts what `c2f augment` and `c2f occlude` write, on multi-object scenes.

The source is a box dataset (testing.box_dataset, rendered with the project's rasterizer, so no
bpy) with a wide-angle crowd scene: five boxes at 5-10 m spread over a 51-degree view, the case
where keeping K and moving each pose through its viewpoint threw the labels of the objects the
copy is not about off their pixels (model IoU 0). Every labelled object of every output must
project onto its mask (check's IoU 0.9), the outputs declare the files they hold, and labels an
output cannot keep are dropped consistently (the object unlabelled, its masks kept). One
bpy-rendered scene (the issue's reproduction) runs under the bpy and slow markers.
"""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import numpy as np
import pytest

from datasets import augment, occlude_2d
from datasets.check import MIN_IOU, run_check
from datasets.check import main as check_main
from datasets.derived_labels import ProjectionTest
from datasets.provenance import parse_level_bins
from posecore import records
from posecore.imageops import mask_fidelity
from posecore.levels import level_of
from testing import box_dataset as fx

#: The derived-set commands (issue #27, class 7), one row each: `c2f augment` at a mild range
#: (s about 0.3-1.2 on the crowd), strong enlargement (s down to 0.08: thin slivers and small
#: boxes lose their labels, neighbours move off the canvas), apparent sizes without centring,
#: its default range (a metric set: --size-range 0.1,0.8), and `c2f occlude` at each level.
ROWS = {
    "augment-range": ["augment", "--range", "3,12"],
    "augment-enlarge": ["augment", "--range", "6,60"],
    "augment-size-no-center": ["augment", "--size-range", "0.15,0.9", "--no-center"],
    "augment-default": ["augment"],
    "occlude-1": ["occlude", "--level", "1"],
    "occlude-2": ["occlude", "--level", "2"],
    "occlude-3": ["occlude", "--level", "3"],
}


@pytest.fixture(scope="module")
def source(tmp_path_factory) -> Path:
    root = fx.make_box_dataset(tmp_path_factory.mktemp("boxes") / "src", crowd=5, with_depth=True)
    assert check_main([str(root)]) == 0
    return root


def _check_ok(root: Path, capsys) -> str:
    rc = check_main([str(root)])
    out = capsys.readouterr().out
    assert rc == 0, out
    assert "Traceback" not in out
    return out


def _objects(root: Path):
    for scene in records.list_scenes(root, "train"):
        for fr in records.read_scene_labels(scene):
            for gt_id, o in enumerate(fr.objects):
                yield scene, fr, gt_id, o


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    """c2f check's IoU: 1.0 when both are empty (nothing to disagree about)."""
    union = int((a | b).sum())
    return float((a & b).sum() / union) if union else 1.0


def _derive(row: str, source: Path, out: Path) -> int:
    command, *extra = ROWS[row]
    args = ["--in", str(source), "--out", str(out), "--seed", "3", "--quiet", *extra]
    if command == "augment":
        return augment.main([*args, "--scales", "4"])
    return occlude_2d.main([*args, "--tries", "6"])


@pytest.mark.parametrize("row", sorted(ROWS))
def test_derived_set_passes_check_and_keeps_labels(source, tmp_path, capsys, row):
    """Each row: exit 0; `c2f check` passes; the output declares the source's files, depth
    included, and its depth is exact; a label is dropped only where check's projection test
    (recomputed here by rendering the box afresh) or the mask's fidelity refuses it, and kept
    everywhere else, neighbours moved wholly off the canvas included."""
    out = tmp_path / "out"
    assert _derive(row, source, out) == 0
    summary = capsys.readouterr().out
    checked = run_check(out)  # c2f check's verdict and figures, one run
    assert checked.ok, checked.format()
    assert "no depth" not in checked.format()
    assert records.read_dataset_info(out).files == records.IMAGE_FILES
    src_frames = {
        (int(sc.name), fr.im_id): fr
        for sc in records.list_scenes(source, "train")
        for fr in records.read_scene_labels(sc)
    }
    is_augment = row.startswith("augment")
    kept_off_canvas = dropped = labelled_crowd = 0
    for scene in records.list_scenes(out, "train"):
        for fr in records.read_scene_labels(scene):
            H, W = fx.HEIGHT, fx.WIDTH
            depth = records.read_depth(records.depth_path(scene, fr.im_id))
            if is_augment:
                src_im = fr.objects[0].c2f.extra["augment"]["src_im_id"]
                src_fr = src_frames[(int(scene.name), src_im)]
                src_scene = records.scene_dir(source, "train", int(scene.name))
                src_depth = records.read_depth(records.depth_path(src_scene, src_im))
                # Exact: each pixel's depth is the source's at the nearest pixel of its
                # pre-image through the two written cameras, u = K K'^-1 u' (0 off the source).
                uv1 = np.stack([*np.meshgrid(np.arange(W), np.arange(H)), np.ones((H, W))], -1)
                pre = uv1 @ (src_fr.camera.K @ np.linalg.inv(fr.camera.K)).T
                cols, rows = (np.floor(pre[..., i] + 0.5).astype(int) for i in (0, 1))
                inside = (cols >= 0) & (cols < W) & (rows >= 0) & (rows < H)
                want = np.where(inside, src_depth[rows.clip(0, H - 1), cols.clip(0, W - 1)], 0)
                assert (depth == want).mean() > 0.999, row  # ties at .5 may round either way
                # And against the boxes rendered afresh under the copy's K: equal but within
                # half a source pixel of a surface's slope or edge.
                K1 = fr.camera.K
                renders = [fx.render_box(o.cam_from_obj, K1, H, W) for o in src_fr.objects]
                zs = np.stack([np.where(m, z, np.inf) for m, z in renders]).min(0)
                ref = np.where(np.isfinite(zs), zs, 0.0)
                both = (depth > 0) & (ref > 0)
                rel = np.abs(depth[both] - ref[both]) / ref[both]
                assert both.any() and np.median(rel) < 5e-3, (row, np.median(rel))
            else:
                src_scene = records.scene_dir(source, "train", int(scene.name))
                src_depth = records.read_depth(records.depth_path(src_scene, fr.im_id))
                pasted = records.read_mask(occlude_2d.occluder_mask_path(scene, fr.im_id))
                np.testing.assert_array_equal(depth, np.where(pasted, 0, src_depth))
            for gt_id, o in enumerate(fr.objects):
                full = records.read_mask(records.mask_path(scene, fr.im_id, gt_id), (H, W))
                assert records.mask_path(scene, fr.im_id, gt_id, visible=True).is_file()
                if not is_augment:
                    assert o.cam_from_obj is not None  # occlude keeps every label
                    continue
                meta = o.c2f.extra["augment"]
                src_o = src_frames[(int(scene.name), meta["src_im_id"])].objects[gt_id]
                proj, _ = fx.render_box(src_o.cam_from_obj, fr.camera.K, H, W)
                keepable = _iou(proj, full) >= MIN_IOU and mask_fidelity(full, meta["s"]) >= MIN_IOU
                if o.cam_from_obj is None:
                    assert not keepable, (row, scene.name, fr.im_id, gt_id)
                    assert meta["label_dropped"] is True and o.c2f.viewpoint is None
                    assert gt_id != meta["target_gt_id"]  # a copy is made only with its target
                    dropped += 1
                    continue
                np.testing.assert_array_equal(o.cam_from_obj, src_o.cam_from_obj)
                kept_off_canvas += int(not full.any() and not proj.any())
                labelled_crowd += int(gt_id != meta["target_gt_id"] and int(scene.name) == 2)
                assert keepable, (row, scene.name, fr.im_id, gt_id)  # kept exactly where keepable
    if row == "augment-enlarge":
        # The neighbours keep exact labels (the wrong fix of session 12 fell to 8 here),
        # those moved wholly off the canvas included.
        assert labelled_crowd >= 20 and kept_off_canvas > 0, (labelled_crowd, kept_off_canvas)
    if dropped:
        assert "label(s) of other objects dropped" in summary
    if row == "augment-default":
        config = records.read_dataset_info(out).generator["config"]
        assert config["size_range"] == list(augment.DEFAULT_SIZE_RANGE)
        assert config["distance_range"] is None
        assert "out of frame" not in summary  # the default fits a metric set's targets
    figures = checked.projections
    assert figures and min(score for _, score in figures) >= MIN_IOU


def test_a_label_is_dropped_only_where_its_projection_meets_an_empty_mask(source):
    """Check's own test (datasets.derived_labels.ProjectionTest), known answers: a box whose
    mask is empty while its pose projects into the frame is refused (the issue's model IoU
    0.000); the same empty mask with the box moved wholly out of frame is accepted (both
    empty), as is the box's own rendered mask."""
    test = ProjectionTest(source, records.read_dataset_info(source))
    scene = records.scene_dir(source, "train", 0)
    fr = records.read_scene_labels(scene)[0]
    o = fr.objects[0]
    K = fr.camera.K
    own = records.read_mask(records.mask_path(scene, 0, 0))
    empty = np.zeros_like(own)
    assert test.passes(o.obj_id, o.c2f, o.cam_from_obj, K, own)
    assert not test.passes(o.obj_id, o.c2f, o.cam_from_obj, K, empty)
    off = o.cam_from_obj.copy()
    off[0, 3] += 10.0 * off[2, 3]  # far to the right of the frame, same depth
    assert not fx.render_box(off, K, *own.shape)[0].any()
    assert test.passes(o.obj_id, o.c2f, off, K, empty)
    shifted = np.roll(own, 8, axis=1)  # a mask off by 8 pixels: IoU well below 0.9
    assert not test.passes(o.obj_id, o.c2f, o.cam_from_obj, K, shifted)


def test_the_reference_range_on_a_metric_set_makes_no_copy_out_of_frame(source, tmp_path, capsys):
    """`--range 4,32` (PASCAL3D+'s, at focal 3000) on the metric crowd puts its boxes at 0.3-2
    m under a 200 px focal: copies more than half out of frame, which are not made (counted)."""
    out = tmp_path / "out"
    args = ["--in", str(source), "--out", str(out), "--scales", "4", "--range", "4,32", "--quiet"]
    assert augment.main(args) == 0
    summary = capsys.readouterr().out
    assert re.search(r"\d+ copies not made: the target more than 50% out of frame", summary)
    for *_, gt_id, o in _objects(out):
        if gt_id == o.c2f.extra["augment"]["target_gt_id"]:
            assert o.c2f.trunc_ratio <= augment.MAX_TARGET_TRUNCATION


def test_occlude_of_augment_passes_check(source, tmp_path, capsys):
    """Derived from derived: the levels stay in the bins the chain recorded."""
    aug, occ = tmp_path / "aug", tmp_path / "occ"
    assert augment.main(["--in", str(source), "--out", str(aug), "--scales", "2",
                         "--quiet"]) == 0  # fmt: skip
    args = ["--in", str(aug), "--out", str(occ), "--level", "2", "--tries", "4", "--quiet"]
    assert occlude_2d.main(args) == 0
    capsys.readouterr()
    _check_ok(occ, capsys)


def test_derived_levels_use_the_source_bins(source, tmp_path, capsys):
    """A source recording its own level bins: the derived levels are in those bins, recorded in
    the derived dataset.json, and check reads them from there."""
    src = tmp_path / "src"
    fx.make_box_dataset(src, crowd=5)
    info = records.read_dataset_info(src)
    bins = {"0": [0.0, 0.1], "1": [0.1, 0.5], "2": [0.5, 0.7], "3": [0.7, 0.9]}
    records.write_dataset_info(
        src, dataclasses.replace(info, generator={**info.generator, "level_bins": bins})
    )
    for scene in records.list_scenes(src, "train"):  # relabel the source in its bins
        frames = records.read_scene_labels(scene)
        for fr in frames:
            for o in fr.objects:
                o.c2f.level = level_of(o.c2f.occ_ratio, parse_level_bins(bins))
        records.write_scene_labels(scene, frames)
    _check_ok(src, capsys)
    aug, occ = tmp_path / "aug", tmp_path / "occ"
    assert augment.main(["--in", str(src), "--out", str(aug), "--scales", "2",
                         "--quiet"]) == 0  # fmt: skip
    assert occlude_2d.main(["--in", str(src), "--out", str(occ), "--level", "3", "--quiet"]) == 0
    capsys.readouterr()
    for out in (aug, occ):
        _check_ok(out, capsys)
        assert records.read_dataset_info(out).generator["level_bins"] == bins


@pytest.mark.bpy
@pytest.mark.slow
def test_augment_and_occlude_of_a_rendered_scene_pass_check(tmp_path, capsys):
    """The issue's reproduction: one tiny synthetic scene (cars and chair occluders, 320x240,
    seed 5), `c2f augment --scales 3` and `c2f occlude` of that, all accepted by check."""
    from synth.config import load_config
    from synth.pipeline import run

    root = Path(__file__).resolve().parents[2]
    cfg = dataclasses.replace(load_config(root / "configs/synth/tiny.yaml"), resolution=(320, 240))
    src, aug, occ = tmp_path / "D", tmp_path / "D2", tmp_path / "D3"
    run(cfg, src, scenes=1, base_seed=5, workers=1, progress=False)
    assert records.read_dataset_info(src).files == records.IMAGE_FILES
    _check_ok(src, capsys)
    assert augment.main(["--in", str(src), "--out", str(aug), "--scales", "3", "--quiet"]) == 0
    capsys.readouterr()
    _check_ok(aug, capsys)
    assert occlude_2d.main(["--in", str(aug), "--out", str(occ), "--level", "1", "--quiet"]) == 0
    capsys.readouterr()
    _check_ok(occ, capsys)
