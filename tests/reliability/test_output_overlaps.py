"""Class 1 of issue #27: no output overwrites an input. Every command that reads something and
writes something refuses, with exit 2 and one line naming the flag, an output equal to one of
its inputs, to another of its outputs, or inside (or, a folder, around) a dataset it reads,
before anything is written (posecore.outputs.check_overlaps). `c2f check` writes nothing;
`c2f synth` and `c2f demo` read no dataset (their --out is checked by check_output_dir).

Every row runs in-process and is refused before a model loads, so the checkpoint is a dummy.
"""

from __future__ import annotations

import shutil

import pytest

from testing.presets import TINY_TRAIN

E = r"refused: an output must not overwrite what the command reads"
INFER = "infer --checkpoint {W}/ck.pt --input {W}/ds"
CALIB = "calibrate --checkpoint {W}/ck.pt --data {W}/ds"
VIZ = "viz landscape --checkpoint {W}/ck.pt --input {W}/ds"
EVAL = "eval --pred {W}/p.json --gt {W}/ds"

ROWS = [
    ("export-into-its-dataset", "export coco {W}/ds --out {W}/ds/dataset.json",
     r"--out: \S+ds/dataset\.json is inside the dataset DIR"),
    ("eval-into-its-dataset", EVAL + " --out {W}/ds/dataset.json",
     r"--out: \S+ds/dataset\.json is inside the dataset --gt"),
    ("eval-over-its-predictions", EVAL + " --out {W}/p.json",
     r"--out: \S+p\.json is also an input \(--pred\)"),
    ("eval-table-over-its-trace", EVAL + " --out {W}/m.json --trace {W}/m.md",
     r"--out: \S+m\.md is also an input \(--trace\)"),
    ("infer-into-its-dataset", INFER + " --out {W}/ds/pred.json",
     r"--out: \S+ds/pred\.json is inside the dataset --input"),
    ("infer-trace-over-out", INFER + " --out {W}/o.json --trace {W}/o.json",
     r"--trace: \S+o\.json is also the output of --out"),
    ("infer-csv-over-checkpoint", INFER + " --out {W}/o.json --bop-csv {W}/ck.pt",
     r"--bop-csv: \S+ck\.pt is also an input \(--checkpoint\)"),
    ("infer-over-its-image", "infer --checkpoint {W}/ck.pt --input {W}/ds/test/000000/rgb/"
     "000000.png --out {W}/ds/test/000000/rgb/000000.png", r"--out: \S+\.png is also an input"),
    ("infer-viz-into-its-dataset", INFER + " --out {W}/o.json --viz {W}/ds/viz",
     r"--viz: \S+ds/viz is inside the dataset --input"),
    ("infer-over-its-config", INFER + " --out {W}/c.yaml --config {W}/c.yaml",
     r"--out: \S+c\.yaml is also an input \(--config\)"),
    ("calibrate-over-its-checkpoint", CALIB + " --out {W}/ck.pt",
     r"--out: \S+ck\.pt is also an input \(--checkpoint\)"),
    ("calibrate-into-its-dataset", CALIB + " --out {W}/ds/c.json",
     r"--out: \S+ds/c\.json is inside the dataset --data"),
    ("viz-into-its-dataset", VIZ + " --out {W}/ds/l.png",
     r"--out: \S+ds/l\.png is inside the dataset --input"),
    ("augment-into-its-dataset", "augment --in {W}/ds --out {W}/ds/aug",
     r"--out: \S+ds/aug is inside the dataset --in"),
    ("augment-around-its-dataset", "augment --in {W}/ds --out {W} --overwrite",
     r"--out: \S+ holds the dataset --in"),
    ("augment-around-its-textures", "augment --in {W}/ds --out {W}/a --textures {W}/a/tex",
     r"--out: \S+/a holds the dataset --textures"),
    ("occlude-over-its-dataset", "occlude --in {W}/ds --out {W}/ds --level 1 --overwrite",
     r"--out: \S+ds is the dataset --in"),
    ("occlude-into-its-occluders", "occlude --in {W}/ds --out {W}/o/x --level 1 --occluders "
     "{W}/o", r"--out: \S+o/x is inside the dataset --occluders"),
    ("import-into-its-source", "import pascal3d --root {W}/ds --out {W}/ds/imported",
     r"--out: \S+ds/imported is inside the dataset --root"),
    ("train-into-its-data", "train --config {TINY} --data {W}/ds --out {W}/ds/run",
     r"--out: \S+ds/run is inside the dataset --data"),
    ("merge-over-a-shard", "merge {W}/p.json --out {W}/p.json",
     r"--out: \S+p\.json is also an input \(PRED\)"),
]  # fmt: skip


@pytest.mark.parametrize(("command", "named"), [pytest.param(c, n, id=i) for i, c, n in ROWS])
def test_an_output_over_an_input_is_refused(hardening_inputs, workdir, refused, command, named):
    W = workdir
    shutil.copy(hardening_inputs["CKPT"], W / "ck.pt")
    shutil.copy(hardening_inputs["PRED"], W / "p.json")
    (W / "c.yaml").write_text("{}\n")
    (W / "m.md").write_text("a trace, say\n")
    (W / "o").mkdir()
    argv = [a.format(W=W, TINY=TINY_TRAIN) for a in command.split()]
    err = refused(argv, 2, named, W)
    assert E in err


def test_every_command_that_reads_and_writes_is_in_the_table():
    commands = {c.split()[0] for _, c, _ in ROWS}
    assert commands == {"export", "eval", "infer", "calibrate", "viz", "augment", "occlude",
                        "import", "train", "merge"}  # fmt: skip


def test_check_overlaps_known_answers(tmp_path):
    from posecore.outputs import check_overlaps

    (tmp_path / "ds").mkdir()
    (tmp_path / "a.json").write_text("{}")
    (tmp_path / "link.json").symlink_to(tmp_path / "a.json")
    (tmp_path / "hard.json").hardlink_to(tmp_path / "a.json")
    check_overlaps([("--out", tmp_path / "b.json")], [("--in", tmp_path / "a.json")],
                   [("--gt", tmp_path / "ds")])  # fmt: skip
    check_overlaps([("--out", tmp_path / "dsx" / "b.json")], datasets=[("--gt", tmp_path / "ds")])
    check_overlaps([("--out", None)], [("--in", None)])
    for out in ("link.json", "hard.json", "ds/../a.json"):
        with pytest.raises(ValueError, match=r"also an input \(--in\)"):
            check_overlaps([("--out", tmp_path / out)], [("--in", tmp_path / "a.json")])
    with pytest.raises(ValueError, match="inside the dataset --gt"):
        check_overlaps(
            [("--out", tmp_path / "ds" / "sub" / "x")], datasets=[("--gt", tmp_path / "ds")]
        )
