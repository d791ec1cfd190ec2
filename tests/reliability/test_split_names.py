"""Class 8 of issue #27: a --split is a plain split name (posecore.records.check_split_name:
letters, digits, '_' and '-', not `models`) in every command that takes one, so none reads or
writes another folder's images through it: `c2f infer --input DS --split ../other/test` would
otherwise predict on the images of the dataset beside DS. Exit 2, one line naming --split,
nothing written."""

from __future__ import annotations

import shutil

import pytest

RULE = r"--split: expected a name of letters, digits, '_' and '-' other than 'models', got "
ROWS = {
    "synth": "synth --out {W}/s --scenes 0 --split {S}",
    "augment": "augment --in {W}/ds --out {W}/a --split {S}",
    "occlude": "occlude --in {W}/ds --out {W}/o --level 1 --split {S}",
    "import-pascal3d": "import pascal3d --root {W}/nowhere --out {W}/i --split {S}",
    "import-bop": "import bop --root {W}/nowhere --out {W}/i --split {S} --category-map 1=car",
    "export": "export coco {W}/ds --out {W}/c.json --split {S}",
    "infer": "infer --checkpoint {W}/ck.pt --input {W}/ds --out {W}/p.json --split {S}",
    "calibrate": "calibrate --checkpoint {W}/ck.pt --data {W}/ds --out {W}/c.json --split {S}",
    "eval": "eval --pred {W}/p0.json --gt {W}/ds --split {S}",
    "viz": "viz landscape --checkpoint {W}/ck.pt --input {W}/ds --out {W}/l.png --split {S}",
}
SPLITS = ["../other/test", "/abs", "models", "a b", "."]


@pytest.mark.parametrize("split", SPLITS)
@pytest.mark.parametrize("command", sorted(ROWS))
def test_a_split_that_is_not_a_name_is_refused(hardening_inputs, workdir, refused, command,
                                               split):  # fmt: skip
    W = workdir
    shutil.copytree(W / "ds", W / "other")  # what ../other/test would reach
    shutil.copy(hardening_inputs["CKPT"], W / "ck.pt")
    shutil.copy(hardening_inputs["PRED"], W / "p0.json")
    argv = [a.format(W=W, S="{S}") for a in ROWS[command].split()]
    argv = [split if a == "{S}" else a for a in argv]
    refused(argv, 2, RULE + repr(split).replace(".", r"\."), W)
