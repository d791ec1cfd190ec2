"""Class 9 of issue #27: messages that name the thing.

- A checkpoint entry of the wrong type is named with its file and key by the one reader
  (train.checkpoint.read_checkpoint), in every command that loads one: infer, calibrate, viz
  and train --resume.
- An EXIF tag of the wrong type (a string FocalPlaneResolutionUnit) makes the focal length
  unusable, so the documented 55-degree default applies (infer.intrinsics).
- A read-only --out is one line and exit 2 in every command that writes
  (posecore.outputs.check_output_file / check_output_dir). Tests run as root here, where
  permission bits do not stop writes, so the row denies access to one folder through
  os.access, the call those checks make.
"""

from __future__ import annotations

import os
import shutil

import pytest
import torch
from PIL import Image

from infer.intrinsics import DEFAULT_FOV_DEG, photo_intrinsics
from testing.presets import TINY_TRAIN
from train.checkpoint import CHECKPOINT_KIND, CHECKPOINT_SCHEMA_VERSION

INFO = {"backbone": "resnet18", "feature_dim": 8, "decoder_channels": 8}
GOOD = {"kind": CHECKPOINT_KIND, "schema_version": CHECKPOINT_SCHEMA_VERSION, "step": 3,
        "model": {}, "memory": {}, "config": {}, "model_info": INFO}  # fmt: skip
CKPT_ROWS = [  # (entry, value, what the message says of it)
    ("step", "abc", r"checkpoint key 'step': expected an integer >= 0, got 'abc'"),
    ("step", -1, r"checkpoint key 'step': expected an integer >= 0, got -1"),
    ("model", [1], r"checkpoint key 'model': expected a mapping, got 'list'"),
    ("config", "x", r"checkpoint key 'config': expected a mapping, got 'str'"),
    ("model_info", {"backbone": 5}, r"checkpoint key 'model_info\.backbone': expected a backbone"),
    ("model_info", {"backbone": "resnet18", "feature_dim": "8", "decoder_channels": 8},
     r"checkpoint key 'model_info\.feature_dim': expected an integer >= 1, got '8'"),
    ("categories", {"car": 1}, r"checkpoint key 'categories': expected a mapping of category"),
]  # fmt: skip
CKPT_COMMANDS = {
    "infer": "infer --checkpoint {CK} --input {DS} --out {W}/p.json",
    "calibrate": "calibrate --checkpoint {CK} --data {DS} --out {W}/c.json",
    "viz": "viz landscape --checkpoint {CK} --input {DS} --split test --out {W}/l.png",
    "train-resume": "train --out {W}/run --resume",
}


@pytest.mark.parametrize("command", sorted(CKPT_COMMANDS))
@pytest.mark.parametrize(
    ("key", "value", "named"), [pytest.param(*r, id=f"{r[0]}-{i}") for i, r in enumerate(CKPT_ROWS)]
)
def test_a_checkpoint_entry_is_named_with_file_and_key(hardening_inputs, tmp_path, refused,
                                                        command, key, value, named):  # fmt: skip
    ck = tmp_path / "run" / "checkpoints" / "last.pt"
    ck.parent.mkdir(parents=True)
    torch.save({**GOOD, key: value}, ck)
    where = {"CK": ck, "DS": hardening_inputs["DS"], "W": tmp_path}
    argv = CKPT_COMMANDS[command].format(**where).split()
    refused(argv, 2, r"run/checkpoints/last\.pt: " + named, tmp_path)


@pytest.mark.parametrize("unit", ["inch", b"\x02", 2.5, -1, None])
def test_an_exif_unit_of_the_wrong_type_gives_the_default_camera(tmp_path, unit):
    path = tmp_path / "photo.jpg"
    exif = Image.Exif()
    ifd = exif.get_ifd(0x8769)
    ifd[0x920A] = 4.2  # FocalLength mm
    ifd[0xA20E] = 1000.0  # FocalPlaneXResolution
    if unit is not None:
        ifd[0xA210] = unit  # FocalPlaneResolutionUnit
    Image.new("RGB", (160, 120)).save(path, exif=exif)
    K, note = photo_intrinsics(path, 160, 120)
    if unit is None:  # absent: inches, the EXIF default
        assert "EXIF focal length 4.2 mm at 1000 px per 25.4 mm" in note
    else:
        assert f"default horizontal fov {DEFAULT_FOV_DEG:g} deg" in note, note


RO_COMMANDS = {  # every command that writes, its output inside the read-only folder {RO}
    "synth": "synth --out {RO}/s --scenes 0",
    "augment": "augment --in {DS} --out {RO}/a",
    "occlude": "occlude --in {DS} --out {RO}/o --level 1",
    "import": "import pascal3d --root {W}/nowhere --out {RO}/i",
    "export": "export coco {DS} --out {RO}/c.json",
    "train": "train --config {TINY} --data {DS} --out {RO}/run",
    "infer": "infer --checkpoint {CK} --input {DS} --out {RO}/p.json",
    "merge": "merge {PRED} --out {RO}/m.json",
    "eval": "eval --pred {PRED} --gt {DS} --out {RO}/m.json",
    "calibrate": "calibrate --checkpoint {CK} --data {DS} --out {RO}/c.json",
    "viz": "viz landscape --checkpoint {CK} --input {DS} --out {RO}/l.png",
    "demo": "demo --out {RO}/d --tiny",
}


@pytest.mark.parametrize("command", sorted(RO_COMMANDS))
def test_a_read_only_out_is_one_line_and_exit_2(hardening_inputs, tmp_path, refused,
                                                monkeypatch, command):  # fmt: skip
    ro = tmp_path / "ro"
    ro.mkdir()
    real_access = os.access

    def access(path, mode, *args, **kwargs):
        if os.path.abspath(path) == str(ro) and mode & os.W_OK:
            return False
        return real_access(path, mode, *args, **kwargs)

    monkeypatch.setattr(os, "access", access)
    shutil.copy(hardening_inputs["PRED"], tmp_path / "pred.json")
    where = {**hardening_inputs, "CK": hardening_inputs["CKPT"], "RO": ro, "W": tmp_path,
             "TINY": TINY_TRAIN, "PRED": tmp_path / "pred.json"}  # fmt: skip
    argv = RO_COMMANDS[command].format(**where).split()
    refused(argv, 2, rf"--out: cannot write in {ro} \(permission denied\)", tmp_path)
