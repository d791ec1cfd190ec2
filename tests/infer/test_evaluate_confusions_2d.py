"""`c2f eval`'s confusions by the 2D rule, known values: a car estimate fitted to a bus's pixels
15 m in front of it (beyond the bus's 3D gate) counts car -> bus, by the visible masks when
the dataset declares them and by the painted cuboid silhouettes when it does not; a duplicate on
a car in front of a bus, an estimate on an occluder and one mostly on the background do not."""

import numpy as np

from infer import predictions as preds
from infer.evaluate import evaluate, markdown_table
from infer.matching import cuboid_silhouette
from posecore import metrics, records, se3
from posecore.cuboid import add_keypoints, diagonal
from posecore.records import (
    C2FInfo,
    CameraRecord,
    CategoryInfo,
    DatasetInfo,
    FrameRecord,
    ModelInfo,
    ObjectRecord,
)

K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
SHAPE = (481, 641)  # 2 x the principal point + 1: the size eval takes without an rgb file
CAR = ([-0.9, -2.2, -0.7], [0.9, 2.2, 0.7])
BUS = ([-1.3, -6.0, -1.6], [1.3, 6.0, 1.6])
BOX = ([-0.5, -0.5, -0.5], [0.5, 0.5, 0.5])
IDS = {"car": 1, "bus": 2, "box": 3}
KPS = {"car": add_keypoints(*CAR), "bus": add_keypoints(*BUS), "box": add_keypoints(*BOX)}


def _at(x, y, z):
    return se3.make_transform(np.eye(3), [x, y, z])


def _write(root, objects, masks=None):
    """One image; objects: [(category, pose, role)]; masks: {gt_id: visible mask} written
    with mask_visib declared in dataset.json (None: no masks, `files` undeclared)."""
    cats = {"car": CategoryInfo(*CAR), "bus": CategoryInfo(*BUS), "box": CategoryInfo(*BOX)}
    info = DatasetInfo("t", "m", cats, {i: ModelInfo(c, c) for c, i in IDS.items()},
                       files=None if masks is None else ("rgb", "mask_visib"))  # fmt: skip
    records.write_dataset_info(root, info)
    objs = [ObjectRecord(IDS[c], T, None, C2FInfo(c, "x", role, level=0))
            for c, T, role in objects]  # fmt: skip
    scene = records.scene_dir(root, "test", 0)
    records.write_scene_labels(scene, [FrameRecord(0, CameraRecord(K), objs)])
    for gt_id, m in (masks or {}).items():
        records.write_mask(records.mask_path(scene, 0, gt_id, visible=True), m)
    return root


def _predict(path, objs):
    im = preds.ImagePrediction("test", 0, 0, "", 0.1,
                               [preds.PredictedObject(c, s, T) for c, s, T in objs])  # fmt: skip
    preds.write(path, [im], "ckpt", ["car", "bus"])
    return path


def _sil(cat, T):
    return cuboid_silhouette(T, K, KPS[cat], SHAPE)


def test_the_3d_gate_alone_misses_the_car_on_the_bus():
    """The premise: the car estimate 15 m in front of the bus is 15 m from it by ADD over the
    bus's keypoints, beyond its 12.69 m diagonal."""
    add = float(metrics.add_error(_at(0, 0, 15), _at(0, 0, 30), KPS["bus"]))
    assert add == 15.0 > diagonal(*map(np.array, BUS))


def test_car_on_bus_pixels_painted_silhouettes(tmp_path):
    """No masks: the bus's painted silhouette holds 45 / 63 of the car estimate's (hand-counted in
    tests/infer/test_matching_2d.py): car -> bus. The bus estimate on its own bus is its own."""
    ds = _write(tmp_path / "ds", [("bus", _at(0, 0, 30), "target")])
    pred = _predict(tmp_path / "p.json", [("bus", 0.9, _at(0, 0, 30)), ("car", 0.8, _at(0, 0, 15))])
    con = evaluate(pred, ds)["confusions"]
    assert con["pairs"] == {"car->bus": 1} and con["matched"] == 2 and con["confused"] == 1


def test_car_on_bus_pixels_visible_masks_and_an_occluder(tmp_path):
    """With mask_visib declared the masks decide. The bus's visible mask is its silhouette:
    car -> bus. The same bus hidden by an occluder (a box, role occluder) over every column left
    of u = 330 keeps 13 columns (330..342) of the car estimate's 63 (289..351): a share of
    13 / 63, under half, so none; the occluder owns the majority but is no target."""
    bus_T = _at(0, 0, 30)
    bus_mask = _sil("bus", bus_T)
    ds = _write(tmp_path / "a", [("bus", bus_T, "target")], {0: bus_mask})
    pred = _predict(tmp_path / "p.json", [("car", 0.8, _at(0, 0, 15))])
    assert evaluate(pred, ds)["confusions"]["pairs"] == {"car->bus": 1}

    occ = np.zeros(SHAPE, bool)
    occ[:, :330] = True  # the occluder's visible pixels, in front of the bus
    hidden = bus_mask & ~occ  # columns 330..342 of the bus: 13 of the car's 63
    assert np.nonzero(hidden)[1].min() == 330 and hidden.any(axis=0).sum() == 13
    ds = _write(tmp_path / "b", [("bus", bus_T, "target"), ("box", _at(0, 0, 10), "occluder")],
                {0: hidden, 1: occ})  # fmt: skip
    con = evaluate(pred, ds)["confusions"]
    assert con["pairs"] == {} and con["matched"] == 0


def test_duplicate_on_a_car_in_front_of_a_bus_is_no_confusion(tmp_path):
    """A car target at 15 m in front of a bus at 30 m, two car estimates on the car: the first
    claims it; the second (a duplicate 0.5 m behind: the car is taken, and it is 14.5 m from the
    bus, beyond the bus's gate) lies on the car's visible pixels, its own category's: no
    confusion, though the bus's silhouette holds all of it. Painted, the nearer car wins the
    shared pixels as the masks do."""
    car_T, bus_T = _at(0, 0, 15), _at(0, 0, 30)
    dup = _at(0, 0, 15.5)
    objects = [("bus", bus_T, "target"), ("car", car_T, "target")]
    car_mask = _sil("car", car_T)
    masks = {0: _sil("bus", bus_T) & ~car_mask, 1: car_mask}
    pred = _predict(tmp_path / "p.json", [("car", 0.9, car_T), ("car", 0.8, dup)])
    for name, m in (("masks", masks), ("painted", None)):
        con = evaluate(pred, _write(tmp_path / name, objects, m))["confusions"]
        assert con["pairs"] == {} and con["matched"] == 1, name


def test_estimate_mostly_on_background_and_markdown_line(tmp_path):
    """A car estimate 3 m right of the bus's centre at 15 m (u 320 + 100 = 420: its columns
    389..451 miss the bus's 298..342): none. Beside it the car on the bus: the one line says
    1 of 2 (the bus estimate on its bus), car->bus 1."""
    ds = _write(tmp_path / "ds", [("bus", _at(0, 0, 30), "target")])
    pred = _predict(tmp_path / "p.json", [("bus", 0.9, _at(0, 0, 30)), ("car", 0.8, _at(3, 0, 15)),
                                          ("car", 0.7, _at(0, 0, 15))])  # fmt: skip
    res = evaluate(pred, ds)
    assert res["confusions"]["pairs"] == {"car->bus": 1} and res["confusions"]["matched"] == 2
    line = [x for x in markdown_table(res).splitlines() if x.startswith("Cross-category")][0]
    assert "or on B's pixels): 1 of 2 matched estimates (50.0%): car->bus 1." in line


def test_image_size_from_the_rgb_file_without_masks(tmp_path):
    """Without masks the painted owners cover the image of the rgb file: a 300-pixel-wide
    image keeps the car estimate's columns 289..299 (11) and the bus's 298..299 (2): a share of
    2 / 11, none; the same labels without an rgb file (641 wide by the principal point) give
    45 / 63: car -> bus."""
    objects = [("bus", _at(0, 0, 30), "target")]
    pred = _predict(tmp_path / "p.json", [("car", 0.8, _at(0, 0, 15))])
    wide = _write(tmp_path / "wide", objects)
    assert evaluate(pred, wide)["confusions"]["pairs"] == {"car->bus": 1}
    narrow = _write(tmp_path / "narrow", objects)
    scene = records.scene_dir(narrow, "test", 0)
    records.write_rgb(records.rgb_path(scene, 0), np.zeros((481, 300, 3), np.uint8))
    assert evaluate(pred, narrow)["confusions"]["pairs"] == {}
