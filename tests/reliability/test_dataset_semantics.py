"""Class 6 of issue #27: dataset.json's semantics are checked by its one reader
(posecore.records.read_dataset_info), so every command that reads a dataset refuses the same
files: `c2f check` reports the field (exit 1), eval, infer, augment, occlude, export and train
name it (exit 2). And no file of a dataset makes `c2f check` raise: a value of a type or range
no reader foresaw is a defect of its scene (posecore.records' readers, then check's guard).
"""

from __future__ import annotations

import json
import re
import shutil

import pytest

from testing.presets import TINY_TRAIN


def _cat(key, value):
    def edit(d):
        d["categories"]["car"][key] = value

    return edit


def _set(key, value):
    def edit(d):
        d[key] = value

    return edit


def _model_key(d):
    d["models"] = {"0": d["models"]["1"]}


DJ = r"dataset\.json(: )?"
ROWS = [
    ("cuboid-upper-below-lower", _cat("cuboid_upper", [0.9, -3.0, 0.7]),
     DJ + r"\.categories\.car: expected cuboid_lower < cuboid_upper on every axis"),
    ("cuboid-flat", _cat("cuboid_upper", [0.9, 2.2, -0.7]), r"cuboid_lower < cuboid_upper"),
    ("cuboid-nan", _cat("cuboid_lower", [float("nan"), 0, 0]),
     DJ + r"\.categories\.car\.cuboid_lower: expected finite numbers"),
    ("cuboid-huge", _cat("cuboid_upper", [1e9, 2.2, 0.7]), r"within \+-10000 length units"),
    ("cuboid-strings", _cat("cuboid_lower", ["a", "b", "c"]), r"cuboid_lower: expected 3 numbers"),
    ("axis-unknown", _cat("up_axis", "up"), DJ + r"\.categories\.car\.up_axis: expected one of"),
    ("axes-one-axis", _cat("front_axis", "-z"), r"up_axis \+z and front_axis -z are one axis"),
    ("symmetry-unknown", _cat("symmetry", "z3"), r"car\.symmetry: expected one of"),
    ("unit-unknown", _set("length_unit", "furlong"), DJ + r"\.length_unit: expected one of "
     r"\['m', 'pascal3d_cad_unit', 'objectnet3d_cad_unit'\], got 'furlong'"),
    ("obj-id-zero", _model_key, DJ + r"\.models\.0: expected an integer obj_id >= 1"),
    ("category-a-list", _set("categories", {"car": [1, 2]}), r"categories\.car: expected an "
     r"object, got list"),
    ("models-a-list", _set("models", []), DJ + r"\.models: expected dict, got list"),
    ("generator-a-string", _set("generator", "me"), DJ + r"\.generator: expected an object"),
    ("name-empty", _set("name", " "), DJ + r"\.name: expected a non-empty name"),
    ("top-a-list", lambda d: [d], DJ + r": expected an object, got list"),
]  # fmt: skip
COMMANDS = {
    "check": (["check", "{D}", "--no-projection"], 1, "out"),
    "eval": (["eval", "--pred", "{W}/p.json", "--gt", "{D}"], 2, "err"),
    "infer": (["infer", "--checkpoint", "{W}/ck.pt", "--input", "{D}", "--out", "{W}/o.json"], 2,
              "err"),
    "augment": (["augment", "--in", "{D}", "--out", "{W}/a"], 2, "err"),
    "occlude": (["occlude", "--in", "{D}", "--out", "{W}/a", "--level", "1"], 2, "err"),
    "export": (["export", "coco", "{D}", "--out", "{W}/c.json"], 2, "err"),
    "train": (["train", "--config", "{TINY}", "--data", "{D}", "--out", "{W}/run"], 2, "err"),
}  # fmt: skip


def _edited(hardening_inputs, tmp_path, edit):
    root = tmp_path / "ds"
    shutil.copytree(hardening_inputs["DS"], root)
    path = root / "dataset.json"
    data = json.loads(path.read_text())
    path.write_text(json.dumps(edit(data) or data))
    shutil.copy(hardening_inputs["CKPT"], tmp_path / "ck.pt")
    shutil.copy(hardening_inputs["PRED"], tmp_path / "p.json")
    return root


@pytest.mark.parametrize("command", sorted(COMMANDS))
@pytest.mark.parametrize(("edit", "named"), [pytest.param(e, n, id=i) for i, e, n in ROWS])
def test_a_senseless_dataset_json_is_named(hardening_inputs, tmp_path, refused, command, edit,
                                           named):  # fmt: skip
    root = _edited(hardening_inputs, tmp_path, edit)
    argv, code, stream = COMMANDS[command]
    argv = [a.format(D=root, W=tmp_path, TINY=TINY_TRAIN) for a in argv]
    refused(argv, code, named, tmp_path, stream=stream)


S = "test/000000"
#: (file of the scene, its content): JSON of every wrong shape, type and range
GARBAGE = [
    ("scene_camera.json", "[]"),
    ("scene_camera.json", '{"0": 5}'),
    ("scene_camera.json", '{"0": {"cam_K": ["a", 0, 0, 0, 1, 0, 0, 0, 1]}}'),
    ("scene_camera.json", '{"0": {"cam_K": [1e308, 0, 1e308, 0, 1e308, 1e308, 0, 0, 1]}}'),
    ("scene_camera.json", '{"x": {"cam_K": [100, 0, 50, 0, 100, 50, 0, 0, 1]}}'),
    ("scene_gt.json", '{"0": [{"obj_id": "1"}], "1": null}'),
    (
        "scene_gt.json",
        '{"0": [{"obj_id": -5, "cam_R_m2c": [1, 0, 0, 0, 1, 0, 0, 0, 1], '
        '"cam_t_m2c": [0, 0, 1000]}]}',
    ),
    (
        "scene_gt.json",
        '{"0": [{"obj_id": 1, "cam_R_m2c": [1, 0, 0, 0, 1, 0, 0, 0, 1], '
        '"cam_t_m2c": [0, 0, -1e308]}]}',
    ),
    ("scene_gt.json", "[" * 100000),
    ("scene_gt_info.json", '{"0": [{"bbox_obj": [1e300, 0, 1, 1]}]}'),
    ("scene_gt_info.json", '{"0": "x", "1": [[]]}'),
    ("scene_gt_c2f.json", '{"0": [{"category": 5, "role": [], "level": "high"}]}'),
    ("scene_gt_c2f.json", '{"0": [{"occluders": {"a": "b"}, "occ_ratio": 1e400}]}'),
    ("scene_gt_c2f.json", b"\xff\xfe\x00garbage"),
    ("../../dataset.json", "[" * 100000),
]


@pytest.mark.parametrize(("name", "content"), GARBAGE)
def test_no_file_makes_check_raise(hardening_inputs, tmp_path, refused, name, content):
    root = tmp_path / "ds"
    shutil.copytree(hardening_inputs["DS"], root)
    path = root / S / name
    path.write_bytes(content if isinstance(content, bytes) else content.encode())
    shown = path.resolve().relative_to(root).as_posix()  # the file, or one of its scene
    named = re.escape(shown) if "/" not in shown else re.escape(S + "/")
    refused(["check", root], 1, named, tmp_path, stream="out")


def test_an_error_no_reader_foresaw_is_a_defect_of_its_scene(hardening_inputs, monkeypatch):
    """check's guard: whatever a check of one scene raises is reported against that scene."""
    from datasets import check

    def boom(self, scene, fr):
        raise OverflowError("cannot convert float infinity to integer")

    monkeypatch.setattr(check._Checker, "_check_frame", boom)
    report = check.run_check(hardening_inputs["DS"], project=False)
    assert any(
        d.path == "test/000000" and "unreadable (OverflowError: cannot convert" in d.message
        for d in report.defects
    ), report.defects


def test_an_error_outside_the_scenes_is_a_defect_of_the_dataset(hardening_inputs, monkeypatch):
    from datasets import check

    def boom(generator):
        raise TypeError("unhashable type: 'list'")

    monkeypatch.setattr(check, "generator_chain", boom)
    report = check.run_check(hardening_inputs["DS"], project=False)
    assert [d.message for d in report.defects] == [
        "unreadable (TypeError: unhashable type: 'list')"
    ]
