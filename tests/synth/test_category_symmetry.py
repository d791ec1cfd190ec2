"""Per-category symmetry (issue #28 item 4): the one table (posecore.pascal3d), `c2f synth`
writing it (or the config's `symmetry` override) into dataset.json, a bad override refused,
and `c2f eval` scoring a bottle turned about its axis as right under zinf and wrong under none.

The datasets here are `c2f synth` headers (scenes=0: the pool, models/ and dataset.json, no
Blender) with hand-written labels; the rendered case is tests/synth/test_mixed_meshes.py."""

from __future__ import annotations

import math
import typing

import numpy as np
import pytest

from infer import predictions as preds
from infer.evaluate import evaluate
from posecore import metrics, records, se3
from posecore.config import ConfigError
from posecore.cuboid import add_keypoints
from posecore.pascal3d import CATEGORY_SYMMETRY, PASCAL3D_CATEGORIES, default_symmetry
from posecore.records import C2FInfo, CameraRecord, FrameRecord, ObjectRecord
from synth import cli
from synth.config import SynthConfig, category_symmetry, load_config
from synth.pipeline import run

TURN = 2.5  # radians about the bottle's own z axis: far beyond pi/6 when not a symmetry
K = np.array([[300.0, 0.0, 80.0], [0.0, 300.0, 60.0], [0.0, 0.0, 1.0]])
R_GT = se3.rotation_about("x", -1.9) @ se3.rotation_about("z", 0.4)  # a camera above, looking down
T_GT = se3.make_transform(R_GT, [0.02, -0.01, 1.2])


def test_the_table_covers_the_twelve_categories_with_known_symmetries():
    assert set(CATEGORY_SYMMETRY) == set(PASCAL3D_CATEGORIES)
    assert set(CATEGORY_SYMMETRY.values()) <= set(metrics.SYMMETRIES)
    assert {c for c, s in CATEGORY_SYMMETRY.items() if s != "none"} == {"bottle"}
    assert CATEGORY_SYMMETRY["bottle"] == "zinf"
    assert default_symmetry("bottle") == "zinf" and default_symmetry("car") == "none"
    assert default_symmetry("mug") == "none"  # outside the table: nothing known
    # The config key accepts exactly the metric's symmetries.
    value_type = typing.get_args(typing.get_type_hints(SynthConfig)["symmetry"])[1]
    assert typing.get_args(value_type) == metrics.SYMMETRIES


def test_a_bottle_turned_about_z_is_exact_under_zinf_and_off_under_none():
    kp = add_keypoints([-0.04, -0.04, -0.15], [0.04, 0.04, 0.15])
    turned = T_GT @ se3.make_transform(se3.rotation_about("z", TURN), [0.0, 0.0, 0.0])
    assert metrics.rotation_error(turned[:3, :3], R_GT, "zinf") == pytest.approx(0.0, abs=1e-9)
    assert metrics.add_error(turned, T_GT, kp, "zinf") == pytest.approx(0.0, abs=1e-9)
    assert metrics.rotation_error(turned[:3, :3], R_GT, "none") == pytest.approx(TURN)
    # Each keypoint moves on a circle about z: chord 2 sin(TURN / 2) * its distance from z.
    chord = 2 * math.sin(TURN / 2) * np.hypot(kp[:, 0], kp[:, 1]).mean()
    assert metrics.add_error(turned, T_GT, kp, "none") == pytest.approx(chord)


def _header(out, **overrides):
    """A `c2f synth` dataset with no scenes (dataset.json, models/): tiny bottle pool."""
    cfg = load_config(None, {"categories": ["bottle", "car"], "instances_per_category": 2,
                             "occluder_categories": ["chair"], **overrides})  # fmt: skip
    run(cfg, out, scenes=0, base_seed=5, workers=1, progress=False)
    return records.read_dataset_info(out)


def test_synth_writes_the_table_and_the_override(tmp_path):
    info = _header(tmp_path / "a")
    sym = {c: info.categories[c].symmetry for c in info.categories}
    assert sym == {"bottle": "zinf", "car": "none", "chair": "none", "generic": "none"}
    info = _header(tmp_path / "b", symmetry={"bottle": "none", "chair": "z2"})
    sym = {c: info.categories[c].symmetry for c in info.categories}
    assert sym == {"bottle": "none", "car": "none", "chair": "z2", "generic": "none"}
    assert info.generator["config"]["symmetry"] == {"bottle": "none", "chair": "z2"}
    cfg = load_config(None, {"categories": ["bottle"], "symmetry": {"bottle": "z2"}})
    assert category_symmetry(cfg, "bottle") == "z2" and category_symmetry(cfg, "sofa") == "none"


def test_a_bad_override_is_refused_naming_key_expected_and_actual(tmp_path, capsys):
    with pytest.raises(ConfigError, match=r"symmetry\['bottle'\]: expected one of \['none', "
                       r"'z2', 'zinf'\], got 'zinf2'"):  # fmt: skip
        load_config(None, {"categories": ["bottle"], "symmetry": {"bottle": "zinf2"}})
    with pytest.raises(ConfigError, match=r"symmetry: expected categories of this dataset .*"
                       r"got \['botle'\]"):  # fmt: skip
        load_config(None, {"categories": ["bottle"], "symmetry": {"botle": "zinf"}})
    with pytest.raises(ConfigError, match=r"config.symmetry: expected a mapping, got 'zinf'"):
        load_config(None, {"symmetry": "zinf"})
    # Through the command: exit 2, one line naming the file and key, nothing written.
    preset = tmp_path / "bad.yaml"
    preset.write_text("categories: [bottle]\nsymmetry: {bottle: cylinder}\n")
    out = tmp_path / "out"
    assert cli.main(["--config", str(preset), "--out", str(out), "--scenes", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bad.yaml.symmetry['bottle']" in err[0] and "'cylinder'" in err[0]
    assert not out.exists()


def _scene_with_a_bottle(root, info):
    bottle = min(i for i, m in info.models.items() if m.category == "bottle")
    obj = ObjectRecord(bottle, T_GT, None, C2FInfo("bottle", info.models[bottle].instance,
                                                   "target", level=0))  # fmt: skip
    records.write_scene_labels(
        records.scene_dir(root, "test", 0), [FrameRecord(0, CameraRecord(K), [obj])]
    )


@pytest.mark.parametrize("override", [None, "none"])
def test_eval_scores_a_bottle_turned_about_its_axis_by_the_written_symmetry(tmp_path, override):
    """The prediction is the target turned by 2.5 rad about its own z: under the written zinf
    it is exact (0 rotation error, 0 ADD); with the override `none` it is 2.5 rad off and its
    ADD is the keypoints' mean chord."""
    root = tmp_path / "ds"
    info = _header(root, **({} if override is None else {"symmetry": {"bottle": override}}))
    assert info.categories["bottle"].symmetry == ("zinf" if override is None else "none")
    _scene_with_a_bottle(root, info)
    turned = T_GT @ se3.make_transform(se3.rotation_about("z", TURN), [0.0, 0.0, 0.0])
    pred = tmp_path / "pred.json"
    obj = preds.PredictedObject("bottle", 1.0, turned)
    preds.write(pred, [preds.ImagePrediction("test", 0, 0, "", 0.1, [obj])], "ckpt", ["bottle"])
    o = evaluate(pred, root)["per_category"]["bottle"]
    assert o["n"] == 1
    if override is None:
        assert o["acc_pi6"] == 1.0 and o["acc_pi18"] == 1.0
        assert o["median_rot_err_deg"] == pytest.approx(0.0, abs=1e-6)
        assert o["median_add"] == pytest.approx(0.0, abs=1e-9)
    else:
        c = info.categories["bottle"]
        kp = add_keypoints(c.cuboid_lower, c.cuboid_upper)
        assert o["acc_pi6"] == 0.0
        assert o["median_rot_err_deg"] == pytest.approx(math.degrees(TURN))
        chord = 2 * math.sin(TURN / 2) * np.hypot(kp[:, 0], kp[:, 1]).mean()
        assert o["median_add"] == pytest.approx(chord) and chord > 0.01
