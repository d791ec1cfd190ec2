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
from pathlib import Path

import pytest

from datasets import augment, occlude_2d
from datasets.check import MIN_IOU, run_check
from datasets.check import main as check_main
from datasets.provenance import parse_level_bins
from posecore import records
from posecore.levels import level_of
from testing import box_dataset as fx

#: Ranges of `c2f augment`: mild (s about 0.3-1.2 on the crowd), strong enlargement (s down to
#: 0.08: thin slivers and small boxes lose their labels), and apparent sizes without centring.
AUGMENTS = {
    "range": ["--range", "3,12"],
    "enlarge": ["--range", "6,60"],
    "size-no-center": ["--size-range", "0.15,0.9", "--no-center"],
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


@pytest.mark.parametrize("name", sorted(AUGMENTS))
def test_augment_output_passes_check(source, tmp_path, capsys, name):
    out = tmp_path / "aug"
    args = ["--in", str(source), "--out", str(out), "--scales", "4", "--seed", "3", "--quiet"]
    assert augment.main(args + AUGMENTS[name]) == 0
    summary = capsys.readouterr().out
    report = _check_ok(out, capsys)
    assert "no depth in this dataset" in report  # a 2D edit writes none, and says so
    assert records.read_dataset_info(out).files == records.RGB_AND_MASKS
    crowd_scene = records.scene_dir(out, "train", 2)
    labelled_others = dropped = 0
    for scene, fr, gt_id, o in _objects(out):
        meta = o.c2f.extra["augment"]
        assert records.mask_path(scene, fr.im_id, gt_id).is_file()  # masks for every object
        assert records.mask_path(scene, fr.im_id, gt_id, visible=True).is_file()
        if gt_id == meta["target_gt_id"]:
            assert o.cam_from_obj is not None  # a copy is made only with its target's label
        elif o.cam_from_obj is None:
            assert meta["label_dropped"] is True and o.c2f.viewpoint is None
            dropped += 1
        elif scene == crowd_scene:
            labelled_others += 1
    # The neighbours keep exact labels: most of them are still labelled (and passed check).
    assert labelled_others >= 20, labelled_others
    if dropped:
        assert f"{dropped} label(s) of other objects dropped" in summary
    figures = run_check(out).projections
    assert figures and min(score for _, score in figures) >= MIN_IOU


@pytest.mark.parametrize("level", [1, 2, 3])
def test_occlude_output_passes_check(source, tmp_path, capsys, level):
    out = tmp_path / f"occ{level}"
    assert occlude_2d.main(["--in", str(source), "--out", str(out), "--level", str(level),
                            "--seed", "4", "--quiet"]) == 0  # fmt: skip
    capsys.readouterr()
    _check_ok(out, capsys)
    assert records.read_dataset_info(out).files == records.RGB_AND_MASKS
    n_labelled = sum(o.cam_from_obj is not None for *_, o in _objects(out))
    assert n_labelled == sum(o.cam_from_obj is not None for *_, o in _objects(source))


def test_occlude_of_augment_passes_check(source, tmp_path, capsys):
    """Derived from derived: the levels stay in the bins the chain recorded."""
    aug, occ = tmp_path / "aug", tmp_path / "occ"
    assert augment.main(["--in", str(source), "--out", str(aug), "--scales", "2",
                         "--range", "3,12", "--quiet"]) == 0  # fmt: skip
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
                         "--range", "3,12", "--quiet"]) == 0  # fmt: skip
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
