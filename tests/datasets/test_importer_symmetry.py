"""The PASCAL3D+-family importers label each category's symmetry from the one table
(posecore.pascal3d.CATEGORY_SYMMETRY): a release with a bottle imports as bottle zinf, car
none (issue #28 item 4). BOP imports keep "none": BOP's object frames are its own."""

from __future__ import annotations

import shutil

import numpy as np
import trimesh

from datasets.importers.bop import OTHER_CATEGORY, import_bop
from datasets.importers.pascal3d import import_pascal3d
from posecore import records
from testing import source_datasets as F


def _add_a_bottle(root) -> None:
    """One bottle image, record and CAD model added to a copy of the fixture release."""
    cyl = trimesh.creation.cylinder(radius=0.15, height=1.0, sections=24)
    (root / "CAD" / "bottle").mkdir()
    (root / "CAD" / "bottle" / "01.off").write_text(cyl.export(file_type="off"))
    raw = dict(azimuth=40.0, elevation=20.0, theta=0.0, distance=6.0, px=48.0, py=36.0)
    name = "n02876657_one"
    F._jpeg(
        root / "Images" / "bottle_imagenet" / f"{name}.JPEG", np.full((72, 96, 3), 90, np.uint8)
    )
    F._save_record(
        root / "Annotations" / "bottle_imagenet" / f"{name}.mat",
        f"{name}.JPEG",
        (96, 72),
        [("bottle", [30.0, 10.0, 66.0, 62.0], F._mat_viewpoint(raw), 1)],
    )
    (root / "Image_sets" / "bottle_imagenet_train.txt").write_text(f"{name}\n")


def test_pascal3d_import_labels_bottle_zinf_and_car_none(sources, tmp_path):
    release = tmp_path / "release"
    shutil.copytree(sources["pascal3d"], release)
    _add_a_bottle(release)
    out = tmp_path / "p3d"
    summary = import_pascal3d(release, out, split="train", categories=["bottle", "car"])
    assert summary.written >= 2
    info = records.read_dataset_info(out)
    assert {c: ci.symmetry for c, ci in info.categories.items()} == {
        "bottle": "zinf",
        "car": "none",
    }
    bottles = [
        o
        for scene in records.list_scenes(out, "train")
        for fr in records.read_scene_labels(scene)
        for o in fr.objects
        if o.c2f.category == "bottle"
    ]
    assert len(bottles) == 1 and bottles[0].cam_from_obj is not None


def test_other_imports_say_none(sources, imported, tmp_path):
    # The session's imports (tests/datasets/conftest.py): cars and buses.
    for name in ("pascal3d", "occluded"):
        info = records.read_dataset_info(imported[name])
        assert {ci.symmetry for ci in info.categories.values()} == {"none"}, name
    # A BOP object mapped to "bottle" keeps "none": BOP's model frames are the dataset's own,
    # not z-up through the centre, so the table's zinf about z would score the wrong axis.
    out = tmp_path / "bop"
    import_bop(sources["bop"], out, split="test", category_map={1: "bottle"})
    info = records.read_dataset_info(out)
    assert {c: ci.symmetry for c, ci in info.categories.items()} == {
        "bottle": "none",
        OTHER_CATEGORY: "none",
    }
