"""Bad input to every subcommand, one table: the exit code (2 bad input, 1 a failed run), a
message naming the file, field or argument, no traceback, and nothing written before changed.

Each row runs one command line, in-process through `c2f.cli.main(argv)` (stdout and stderr at
the file-descriptor level, Python warnings added as a process would print them, argparse's
SystemExit taken as the exit code) or, for a few, in a fresh `python -m c2f` process. The
inputs live in one read-only workspace (built once); each row writes only below its own case
folder, where it may first create files (a pre-existing --out, a corrupt checkpoint). Around
every row both folders are checksummed: after exit 2 nothing may differ (no file changed,
added or removed); after exit 1 (a failed run) every file that was there must be unchanged,
and new files may appear only in the case folder.

The malicious checkpoints are pickles whose __reduce__ calls os.mkdir(MARKER); the workspace
fixture proves such a payload live (plain pickle.loads runs it), and every row asserts the
marker is never created.
"""

from __future__ import annotations

import hashlib
import json
import os
import pickle
import re
import shlex
import shutil
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from c2f.cli import main as c2f_main
from testing.presets import REPO_ROOT, TINY_TRAIN
from testing.toydata import write_toy_dataset

#: files up to this size are compared by content, larger ones (a checkpoint) by stat
HASH_LIMIT = 4 << 20
MARKER = "PWNED"


class _Payload:
    """Unpickling this calls os.mkdir(path): what a malicious checkpoint could do."""

    def __init__(self, path: Path):
        self.path = str(path)

    def __reduce__(self):
        return (os.mkdir, (self.path,))


def _write(path: Path, data: str | bytes) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    if isinstance(data, bytes):
        path.write_bytes(data)
    else:
        path.write_text(data)
    return path


def _truncate_pngs(root: Path, count: int | None = None) -> None:
    for p in sorted(root.rglob("rgb/*.png"))[:count]:
        data = p.read_bytes()
        p.write_bytes(data[: len(data) // 3])


def _predictions(R, t=(0.0, 0.0, 10000.0)) -> str:
    obj = {"category": "car", "score": 1.0, "cam_R_m2c": [float(x) for x in np.ravel(R)],
           "cam_t_m2c": [float(x) for x in t], "viewpoint": None}  # fmt: skip
    image = {"split": "test", "scene_id": 0, "im_id": 0, "path": "test/000000/rgb/000000.png",
             "time_s": 0.1, "objects": [obj]}  # fmt: skip
    data = {"schema_version": 1, "checkpoint": "x", "categories": ["car"], "images": [image]}
    return json.dumps(data)  # NaN and Infinity as JSON literals, as Python reads them


@pytest.fixture(scope="module")
def workspace(tmp_path_factory) -> dict[str, str]:
    """Every input of the table (read only), built once: {placeholder: path}."""
    import torch

    W = tmp_path_factory.mktemp("inputs")
    ds = write_toy_dataset(W / "ds", n_images=2, seed=1, split="test", images_per_scene=2)
    shutil.copytree(ds, W / "ds_trunc")
    _truncate_pngs(W / "ds_trunc")
    shutil.copytree(ds, W / "ds_bus")  # the same images, labelled as another category
    info = json.loads((W / "ds_bus" / "dataset.json").read_text())
    info["categories"] = {"bus": info["categories"]["car"]}
    for m in info["models"].values():
        m["category"] = "bus"
    (W / "ds_bus" / "dataset.json").write_text(json.dumps(info))
    shutil.copytree(ds, W / "ds_wide_K")  # a camera of a 179.6-degree field of view
    cams = json.loads((W / "ds_wide_K/test/000000/scene_camera.json").read_text())
    for cam in cams.values():
        cam["cam_K"][0] = cam["cam_K"][4] = 0.2
    (W / "ds_wide_K/test/000000/scene_camera.json").write_text(json.dumps(cams))
    dt = write_toy_dataset(W / "dt", n_images=4, seed=2, images_per_scene=4)  # train split
    shutil.copytree(dt, W / "dt_trunc")
    _truncate_pngs(W / "dt_trunc")
    run = W / "run"  # a finished 1-step run: a valid checkpoint
    argv = ["train", "--config", str(TINY_TRAIN), "--data", f"toy={dt}", "--out", str(run),
            "--max-steps", "1", "--device", "cpu", "--no-progress"]  # fmt: skip
    assert c2f_main(argv) == 0

    cfg = W / "cfg"
    _write(cfg / "unknown.yaml", "optim:\n  lr: 0.001\n  frobnicate: 1\n")
    _write(cfg / "lr.yaml", "optim:\n  lr: fast\n")
    _write(cfg / "batch.yaml", "optim:\n  batch_size: 2.5\n")
    _write(cfg / "scalar.yaml", "42\n")
    _write(cfg / "list.yaml", "- optim\n- lr\n")
    _write(cfg / "binary.yaml", b"\x89PNG\r\n\x1a\n\x00\x00\xff\xfe\x00")
    _write(cfg / "syntax.yaml", "optim: [\n")
    _write(cfg / "synth_unknown.yaml", "resolution: [64, 48]\nfrobnicate: 1\n")
    _write(cfg / "synth_samples.yaml", "samples: many\n")
    _write(cfg / "synth_res.yaml", "resolution: [4, 4]\n")
    _write(cfg / "infer_unknown.yaml", "coarse:\n  frobnicate: 1\n")
    _write(cfg / "infer_type.yaml", "refine:\n  steps: lots\n")
    _write(cfg / "calib_schema.json", '{"schema": "something-else/3"}')
    _write(
        cfg / "calib_std.json",
        json.dumps(
            {
                "schema": "c2f-calibration/1",
                "features": ["evidence_cells", "mean_margin", "log_cells"],
                "mean": [0, 0, 0],
                "std": [1, -1, 1],
                "weights": [0, 0, 0],
                "intercept": 0,
            }
        ),
    )
    _write(cfg / "infer_calib_schema.yaml", f"calibration: {cfg / 'calib_schema.json'}\n")
    _write(cfg / "infer_calib_std.yaml", f"calibration: {cfg / 'calib_std.json'}\n")
    _write(cfg / "infer_calib_missing.yaml", f"calibration: {cfg / 'nope.json'}\n")
    _write(cfg / "infer_min_probability.yaml", "estimate:\n  min_probability: 1.5\n")

    ck = W / "ckpt"
    ck.mkdir()
    torch.save({"weights": torch.zeros(20000)}, ck / "foreign.pt")
    data = (ck / "foreign.pt").read_bytes()
    _write(ck / "trunc.pt", data[: len(data) * 3 // 5])
    torch.save(_Payload(W / MARKER), ck / "evil.pt")  # torch's zip format
    _write(ck / "evil_legacy.pt", pickle.dumps(_Payload(W / MARKER)))  # a bare pickle
    live = tmp_path_factory.mktemp("live") / "marker"
    pickle.loads(pickle.dumps(_Payload(live)))  # the payload works: unpickling runs it
    assert live.is_dir()

    pred = W / "pred"
    _write(pred / "nan_R.json", _predictions(np.full((3, 3), np.nan)))
    _write(pred / "scaled_R.json", _predictions(2 * np.eye(3)))
    _write(pred / "reflection.json", _predictions(np.diag([1.0, -1.0, 1.0])))
    _write(pred / "inf_t.json", _predictions(np.eye(3), (0.0, float("inf"), 1.0)))
    _write(pred / "ok.json", _predictions(np.eye(3)))
    _write(pred / "cut.json", _predictions(np.eye(3))[:60])
    _write(pred / "no_objects.json", '{"schema_version": 1, "images": [{"split": "test"}]}')
    _write(pred / "schema.json", '{"schema_version": 7, "images": []}')

    p3d = W / "p3d"  # a PASCAL3D+ layout whose every annotation is garbage
    import cv2

    (p3d / "Images/car_imagenet").mkdir(parents=True)
    for name in ("n01", "n02"):
        image = np.full((16, 24, 3), 128, np.uint8)
        assert cv2.imwrite(str(p3d / "Images/car_imagenet" / f"{name}.JPEG"), image)
        _write(p3d / "Annotations/car_imagenet" / f"{name}.mat",
               b"MATLAB 5.0 MAT-file, garbage" + bytes(range(256)))  # fmt: skip
    _write(p3d / "CAD/car/01.off", "OFF\n4 1 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 1 2\n")

    _write(W / "img.png", (ds / "test/000000/rgb/000000.png").read_bytes())
    _write(W / "noimages/notes.txt", "no images here")
    _write(W / "afile", "a file, not a folder")
    _write(W / "boxes.json", '{"test/0/0": {"car": [[1, 2, -3, 4]]}}')
    return {"W": str(W), "DS": str(ds), "DT": str(dt), "RUN": str(run), "TINY": str(TINY_TRAIN)}


# Placeholders: {W} the workspace, {DS} a 2-image test-split dataset, {DT} a 4-image train
# split, {RUN} a finished 1-step run, {TINY} the tiny train preset, {C} the case's own folder.
# Command lines are split like a shell's (shlex).
TRAIN = "train --config {TINY} --data toy={DT} --device cpu --no-progress"
INFER = "infer --checkpoint {W}/ckpt/trunc.pt --out {C}/p.json"
EVAL = "eval --gt {DS} --out {C}/m.json"
VIZ = "viz landscape --split test --out {C}/l.png"
CALIB = "calibrate --data {DS} --out {C}/c.json"
INFER_RUN = "infer --checkpoint {RUN}/checkpoints/last.pt --input {DS} --out {C}/p.json"
C_JSON = {"c.json": b'{"earlier": "calibration"}'}
P_JSON = {"p.json": b'{"earlier": "predictions"}'}  # a pre-existing --out
M_JSON = {"m.json": b'{"earlier": "metrics"}', "m.md": b"earlier table"}
L_PNG = {"l.png": b"earlier plot"}
FULL = {"out/keep.txt": b"written before"}  # a non-empty --out folder
A_FILE = {"out": b"a file where a folder is expected"}
EVIL = r"refused to unpickle.*(GLOBAL posix\.mkdir|Unsupported operand)"
TRUNC = r"trunc\.pt: not a readable checkpoint \((RuntimeError|OSError).*truncated"
CKPT = "not a readable checkpoint"


def case(id, command, code, named, pre=None, stream="err", proc=False):
    """One row: the command line (placeholders), exit code, a regex the message must match,
    files to create in the case folder first ({name: bytes, or a workspace path to copy}), the
    stream of the message, whether to run it in a fresh process."""
    return pytest.param(command, code, named, pre or {}, stream, proc, id=id)


CASES = [
    # ---- c2f synth: argument and config errors (found before anything renders)
    case("synth-unknown-key", "synth --config {W}/cfg/synth_unknown.yaml --out {C}/s", 2,
         r"synth_unknown\.yaml: unknown key\(s\) \['frobnicate'\]"),
    case("synth-samples-string", "synth --config {W}/cfg/synth_samples.yaml --out {C}/s", 2,
         r"synth_samples\.yaml\.samples: expected an integer, got 'many'"),
    case("synth-resolution-in-config", "synth --config {W}/cfg/synth_res.yaml --out {C}/s", 2,
         r"resolution: expected integers >= 8 and <= 16384, got \[4, 4\]"),
    case("synth-scalar-yaml", "synth --config {W}/cfg/scalar.yaml --out {C}/s", 2,
         r"scalar\.yaml: expected a mapping of keys at the top, got int"),
    case("synth-list-yaml", "synth --config {W}/cfg/list.yaml --out {C}/s", 2,
         r"list\.yaml: expected a mapping of keys at the top, got list"),
    case("synth-binary-yaml", "synth --config {W}/cfg/binary.yaml --out {C}/s", 2,
         r"binary\.yaml: expected a YAML text file, got binary data"),
    case("synth-missing-config", "synth --config {W}/cfg/nope.yaml --out {C}/s", 2,
         r"nope\.yaml: config file not found"),
    case("synth-resolution-zero", "synth --out {C}/s --resolution 640x0", 2,
         r"resolution: expected integers >= 8 and <= 16384, got \[640, 0\]"),
    case("synth-resolution-garbage", "synth --out {C}/s --resolution abc", 2,
         r"argument --resolution: expected WxH such as 640x480, got 'abc'", proc=True),
    case("synth-samples-flag", "synth --out {C}/s --samples many", 2,
         r"argument --samples: invalid int value: 'many'"),
    case("synth-unknown-category", "synth --out {C}/s --categories car,unicorn", 2,
         r"categories: unknown \['unicorn'\]"),
    case("synth-bad-shard", "synth --out {C}/s --shard 3/2", 2,
         r"argument --shard: expected 0 <= I < N, got '3/2'"),
    case("synth-no-workers", "synth --out {C}/s --workers 0", 2, r"--workers: expected >= 1"),
    case("synth-split-escape", "synth --out {C}/s --scenes 0 --split ../x", 2, r"--split"),
    case("synth-split-models", "synth --out {C}/s --scenes 0 --split models", 2, r"--split"),
    case("synth-out-is-a-file", "synth --out {C}/out --scenes 0", 2, r"--out", pre=A_FILE),
    case("synth-out-not-a-dataset", "synth --out {C}/out --scenes 0", 2, r"--out", pre=FULL),
    # ---- c2f check
    case("check-missing", "check {W}/nope", 2, r"nope: dataset folder not found"),
    case("check-a-file", "check {W}/afile", 2, r"afile: expected a dataset folder, got a file"),
    case("check-not-a-dataset", "check {W}/noimages", 2, r"noimages: not a dataset"),
    case("check-min-iou", "check {DS} --min-iou 1.5", 2,
         r"--min-iou: expected a number in \(0, 1\], got 1\.5"),
    case("check-truncated-png", "check {W}/ds_trunc --no-projection", 1,
         r"test/000000/rgb/000000\.png: cannot decode image", stream="out"),
    # ---- c2f augment
    case("augment-missing-in", "augment --in {W}/nope --out {C}/out", 2,
         r"--in: \S*nope is not a folder"),
    case("augment-out-is-a-file", "augment --in {DS} --out {C}/out", 2,
         r"--out: \S*out exists and is not a folder", A_FILE),
    case("augment-out-not-empty", "augment --in {DS} --out {C}/out", 2,
         r"--out: \S*out is not empty", FULL),
    case("augment-scales-zero", "augment --in {DS} --out {C}/out --scales 0", 2,
         r"--scales: expected an integer >= 1, got 0"),
    case("augment-range-garbage", "augment --in {DS} --out {C}/out --range a,b", 2,
         r"--range: expected two numbers A,B, got 'a,b'"),
    case("augment-missing-textures", "augment --in {DS} --out {C}/out --textures {W}/nope", 2,
         r"--textures: texture folder \S*nope"),
    case("augment-truncated-png", "augment --in {W}/ds_trunc --out {C}/out --scales 1 --quiet",
         1, r"ds_trunc/test/000000/rgb/000000\.png: cannot decode image"),
    # ---- c2f occlude
    case("occlude-bad-level", "occlude --in {DS} --out {C}/out --level 5", 2,
         r"argument --level: invalid choice: 5"),
    case("occlude-out-is-a-file", "occlude --in {DS} --out {C}/out --level 1", 2,
         r"--out: \S*out exists and is not a folder", A_FILE),
    case("occlude-tries-zero", "occlude --in {DS} --out {C}/out --level 1 --tries 0", 2,
         r"--tries: expected an integer >= 1, got 0"),
    case("occlude-missing-occluders",
         "occlude --in {DS} --out {C}/out --level 1 --occluders {W}/nope", 2,
         r"--occluders: occluder folder \S*nope"),
    case("occlude-truncated-png", "occlude --in {W}/ds_trunc --out {C}/out --level 1 --quiet",
         1, r"ds_trunc/test/000000/rgb/000000\.png: cannot decode image"),
    # ---- c2f import
    case("import-not-a-release", "import pascal3d --root {W}/noimages --out {C}/out", 2,
         r"noimages: not a PASCAL3D\+ release"),
    case("import-garbage-mat", "import pascal3d --root {W}/p3d --out {C}/out --split all", 1,
         r"n01\.mat: bad annotation: cannot read \.mat"),
    case("import-out-is-a-file", "import pascal3d --root {W}/p3d --out {C}/out --split all", 2,
         r"(?=.*--out)(?=.*/out\b).*not a folder", A_FILE),
    case("import-bad-subset", "import pascal3d --root {W}/p3d --out {C}/out --subset coco", 2,
         r"argument --subset: invalid choice: 'coco'"),
    case("import-unknown-source", "import frob --root {W}/p3d --out {C}/out", 2,
         r"argument SOURCE: invalid choice: 'frob'"),
    case("import-bad-levels", "import occluded-pascal3d --root {W}/noimages --pascal3d-root "
         "{W}/p3d --out {C}/out --levels 9", 2, r"argument --levels: expected levels in 0-3"),
    # ---- c2f train
    case("train-unknown-key", "train --config {W}/cfg/unknown.yaml --data {DT} --out {C}/run",
         2, r"unknown\.yaml\.optim: unknown key\(s\) \['frobnicate'\]"),
    case("train-lr-string", "train --config {W}/cfg/lr.yaml --data {DT} --out {C}/run", 2,
         r"lr\.yaml\.optim\.lr: expected a number, got 'fast'"),
    case("train-batch-size-float", "train --config {W}/cfg/batch.yaml --data {DT} --out {C}/run",
         2, r"batch\.yaml\.optim\.batch_size: expected an integer, got 2\.5"),
    case("train-scalar-yaml", "train --config {W}/cfg/scalar.yaml --data {DT} --out {C}/run", 2,
         r"scalar\.yaml: expected a mapping of keys at the top, got int"),
    case("train-list-yaml", "train --config {W}/cfg/list.yaml --data {DT} --out {C}/run", 2,
         r"list\.yaml: expected a mapping of keys at the top, got list"),
    case("train-binary-yaml", "train --config {W}/cfg/binary.yaml --data {DT} --out {C}/run", 2,
         r"binary\.yaml: expected a YAML text file, got binary data"),
    case("train-yaml-syntax", "train --config {W}/cfg/syntax.yaml --data {DT} --out {C}/run", 2,
         r"syntax\.yaml: invalid YAML"),
    case("train-lr-flag", TRAIN + " --out {C}/run --optim.lr fast", 2,
         r"--optim\.lr: expected a number, got 'fast'"),
    case("train-batch-size-flag", TRAIN + " --out {C}/run --optim.batch_size 2.5", 2,
         r"--optim\.batch_size: expected an integer, got 2\.5"),
    case("train-image-size", TRAIN + " --out {C}/run --data.image_size '[63, 96]'", 2,
         r"data\.image_size: expected \[H, W\] multiples of 32, got \[63, 96\]"),
    case("train-device-gpu7", TRAIN + " --out {C}/run --device gpu7", 2,
         r"--device\): expected auto \| cpu \| cuda \| cuda:N, got 'gpu7'"),
    case("train-device-cuda7", TRAIN + " --out {C}/run --device cuda:7", 2,
         r"--device\): 'cuda:7', but (CUDA is not available|this machine has)"),
    case("train-missing-data", "train --config {TINY} --data {W}/nope --out {C}/run", 2,
         r"--data \S*nope: no dataset\.json"),
    case("train-out-is-a-file", TRAIN + " --out {C}/out", 2,
         r"--out: expected a run folder, got the file \S*out", A_FILE),
    case("train-max-steps-string", TRAIN + " --out {C}/run --max-steps x", 2,
         r"argument --max-steps: invalid int value: 'x'"),
    case("train-unknown-field", TRAIN + " --out {C}/run --optim.nope 1", 2,
         r"unrecognized arguments: --optim\.nope"),
    case("train-pretrained-truncated", TRAIN + " --out {C}/run --pretrained {W}/ckpt/trunc.pt",
         2, r"--pretrained \(model\.pretrained\): \S*trunc\.pt is not a PyTorch state-dict"),
    case("train-pretrained-malicious", TRAIN + " --out {C}/run --pretrained {W}/ckpt/evil.pt", 2,
         r"--pretrained \(model\.pretrained\): \S*evil\.pt .*" + EVIL),
    case("train-pretrained-a-checkpoint",
         TRAIN + " --out {C}/run --pretrained {RUN}/checkpoints/last.pt", 2,
         r"--pretrained .*last\.pt: expected a state dict"),
    case("train-resume-nothing", TRAIN + " --out {C}/run --resume", 2,
         r"run/checkpoints/last\.pt: checkpoint not found", {"run/config.yaml": b"x: 1\n"}),
    case("train-resume-truncated", "train --out {C}/run --resume", 2,
         rf"run/checkpoints/last\.pt: {CKPT} .*truncated",
         {"run/checkpoints/last.pt": b"PK\x03\x04" + bytes(300),
          "run/checkpoints/.last.pt.ab12cd34.tmp": b"half a checkpoint"}),
    case("train-resume-malicious", TRAIN + " --out {C}/run --resume", 2,
         rf"run/checkpoints/last\.pt: {CKPT} \({EVIL}",
         {"run/checkpoints/last.pt": "{W}/ckpt/evil.pt"}),
    case("train-resume-legacy-pickle", "train --out {C}/run --resume", 2,
         rf"run/checkpoints/last\.pt: {CKPT} \({EVIL}",
         {"run/checkpoints/last.pt": "{W}/ckpt/evil_legacy.pt"}, proc=True),
    case("train-resume-other-config", TRAIN + " --out {RUN} --resume --optim.lr 0.5", 2,
         r"--resume: the config differs .* in optim\.lr: 0\.001 -> 0\.5"),
    case("train-fresh-over-a-run", TRAIN + " --out {RUN}", 2,
         r"run/checkpoints/last\.pt exists: pass --resume"),
    case("train-truncated-pngs",
         "train --config {TINY} --data {W}/dt_trunc --out {C}/run --device cpu --no-progress", 1,
         r"failed \(run \S*run\): DataError: no usable sample .* from \S*dt_trunc"),
    # ---- c2f infer (every argument is checked before the model loads)
    case("infer-fov-zero", INFER + " --input {W}/img.png --fov 0", 2,
         r"--fov: expected degrees in \(1, 170\)", pre=P_JSON),
    case("infer-fov-and-K", INFER + " --input {W}/img.png --fov 50 --K 100,100,1,1", 2,
         r"--fov: give --K or --fov, not both", pre=P_JSON),
    case("infer-fov-on-a-dataset", INFER + " --input {DS} --fov 50", 2,
         r"--fov: \S+ is a dataset", pre=P_JSON),
    case("infer-K-garbage", INFER + " --input {W}/img.png --K abc", 2,
         r"--K: expected fx,fy,cx,cy \(four numbers\), got 'abc'", P_JSON),
    case("infer-K-negative", INFER + " --input {W}/img.png --K=-5,5,1,1", 2,
         r"--K: expected finite numbers with fx, fy > 0, got '-5,5,1,1'", P_JSON),
    case("infer-K-out-of-range", "infer --checkpoint {RUN} --input {W}/img.png --out {C}/p.json "
         "--K 1,1,64,48 --quiet", 1, r"img\.png: camera \(--K\): expected a pinhole K with "
         r"horizontal and vertical fields of view in \(1, 170\) degrees"),
    case("infer-fov-110-is-estimated", "infer --checkpoint {RUN} --input {W}/img.png --out "
         "{C}/p.json --fov 110 --quiet", 0, r"c2f infer: 1 images", stream="out"),
    case("infer-K-on-a-dataset", INFER + " --input {DS} --K 100,100,1,1", 2,
         r"--K: \S*ds is a dataset, whose images have their own camera"),
    case("infer-out-is-a-folder", "infer --checkpoint {W}/ckpt/trunc.pt --input {DS} "
         "--out {C}/out", 2, r"--out: \S*out is a directory; expected a file name", FULL),
    case("infer-out-under-a-file", "infer --checkpoint {W}/ckpt/trunc.pt --input {DS} "
         "--out {C}/out/p.json", 2, r"--out: \S*out is not a directory", A_FILE),
    case("infer-missing-input", INFER + " --input {W}/nope", 2,
         r"--input: not found: \S*nope", P_JSON),
    case("infer-input-without-images", INFER + " --input {W}/noimages", 2,
         r"--input: no images .* in \S*noimages"),
    case("infer-device-gpu7", INFER + " --input {DS} --device gpu7", 2,
         r"--device: expected cpu, cuda or cuda:[NK], got 'gpu7'", P_JSON),
    case("infer-truncated-checkpoint", INFER + " --input {DS}", 2, TRUNC, P_JSON),
    case("infer-malicious-checkpoint", INFER.replace("trunc.pt", "evil.pt") + " --input {DS}",
         2, rf"evil\.pt: {CKPT} \({EVIL}", P_JSON),
    case("infer-missing-checkpoint", INFER.replace("trunc.pt", "nope.pt") + " --input {DS}", 2,
         r"nope\.pt: checkpoint not found", P_JSON),
    case("infer-foreign-checkpoint", INFER.replace("trunc", "foreign") + " --input {DS}", 2,
         r"foreign\.pt: not a c2f-pose training checkpoint", P_JSON),
    case("infer-config-unknown-key",
         INFER + " --input {DS} --config {W}/cfg/infer_unknown.yaml", 2,
         r"infer_unknown\.yaml\.coarse: unknown key\(s\) \['frobnicate'\]", P_JSON),
    case("infer-config-wrong-type", INFER + " --input {DS} --config {W}/cfg/infer_type.yaml", 2,
         r"infer_type\.yaml\.refine\.steps: expected an integer, got 'lots'", P_JSON),
    case("infer-config-binary", INFER + " --input {DS} --config {W}/cfg/binary.yaml", 2,
         r"binary\.yaml: expected a YAML text file, got binary data"),
    case("infer-max-images-zero", INFER + " --input {DS} --max-images 0", 2,
         r"--max-images: expected an integer >= 1, got 0"),
    case("infer-missing-split", INFER + " --input {DS} --split val", 2,
         r"ds/val: split folder not found", P_JSON),
    case("infer-bad-box", INFER + " --input {DS} --init boxes --boxes {W}/boxes.json", 2,
         r"--boxes: \S*boxes\.json\['test/0/0'\]\['car'\]\[0\]: expected \[x, y, w, h\]"),
    case("infer-viz-is-a-file", INFER + " --input {DS} --viz {W}/afile", 2,
         r"--viz: \S*afile exists and is not a directory"),
    case("infer-trace-is-a-folder", INFER + " --input {DS} --trace {W}/noimages", 2,
         r"--trace: \S*noimages is a directory"),
    case("infer-truncated-pngs", "infer --checkpoint {RUN} --input {W}/ds_trunc --out {C}/p.json",
         1, r"none of the 2 images could be estimated", P_JSON),
    case("infer-other-category", "infer --checkpoint {RUN} --input {W}/ds_bus --out {C}/p.json",
         2, r"--checkpoint: \S*run is a model of \['car'\], but the dataset \S*ds_bus has only "
         r"\['bus'\]", P_JSON),
    # ---- c2f eval
    case("eval-nan-rotation", EVAL + " --pred {W}/pred/nan_R.json", 2,
         r"nan_R\.json\.images\[0\]\.objects\[0\] \(image test/000000/rgb/000000\.png, split "
         r"test, scene_id 0, im_id 0, category car\): non-finite rotation entries", M_JSON),
    case("eval-scaled-rotation", EVAL + " --pred {W}/pred/scaled_R.json", 2,
         r"scaled_R\.json\.images\[0\]\.objects\[0\] .*max \|R\^T R - I\| = 3 > 0\.001", M_JSON),
    case("eval-reflection", EVAL + " --pred {W}/pred/reflection.json", 2,
         r"reflection\.json\.images\[0\]\.objects\[0\] .*det R = -1", M_JSON),
    case("eval-inf-translation", EVAL + " --pred {W}/pred/inf_t.json", 2,
         r"inf_t\.json\.images\[0\]\.objects\[0\] .*non-finite translation", M_JSON),
    case("eval-truncated-json", EVAL + " --pred {W}/pred/cut.json", 2,
         r"cut\.json: invalid JSON at line 1", M_JSON),
    case("eval-no-objects", EVAL + " --pred {W}/pred/no_objects.json", 2,
         r"no_objects\.json\.images\[0\]\.scene_id: missing field"),
    case("eval-schema", EVAL + " --pred {W}/pred/schema.json", 2,
         r"schema\.json\.schema_version: expected 1, got 7", M_JSON),
    case("eval-missing-pred", EVAL + " --pred {W}/pred/nope.json", 2,
         r"nope\.json: file not found", M_JSON),
    case("eval-gt-not-a-dataset", "eval --gt {W}/noimages --out {C}/m.json --pred "
         "{W}/pred/ok.json", 2, r"noimages/dataset\.json: file not found", M_JSON),
    case("eval-out-is-a-folder", "eval --gt {DS} --out {C}/out --pred {W}/pred/ok.json", 2,
         r"--out: \S*out is a directory", FULL),
    case("eval-rot-threshold", EVAL + " --pred {W}/pred/ok.json --rot-threshold 7", 2,
         r"--rot-threshold: expected radians in \(0, pi\], got 7\.0", M_JSON),
    case("eval-add-threshold-nan", EVAL + " --pred {W}/pred/ok.json --add-threshold nan", 2,
         r"--add-threshold: expected a number > 0, got nan", M_JSON),
    case("eval-not-a-trace", EVAL + " --pred {W}/pred/ok.json --trace {W}/pred/ok.json", 2,
         r"ok\.json: not a trace", M_JSON),
    case("eval-nan-rotation-fresh-process", EVAL + " --pred {W}/pred/nan_R.json", 2,
         r"nan_R\.json\.images\[0\]\.objects\[0\] .*non-finite rotation", M_JSON, proc=True),
    # ---- c2f calibrate, and a calibration given to c2f infer
    case("calibrate-truncated-checkpoint", CALIB + " --checkpoint {W}/ckpt/trunc.pt", 2, TRUNC,
         C_JSON),
    case("calibrate-malicious-checkpoint", CALIB + " --checkpoint {W}/ckpt/evil.pt", 2,
         rf"evil\.pt: {CKPT} \({EVIL}", C_JSON),
    case("calibrate-not-a-dataset", "calibrate --checkpoint {RUN}/checkpoints/last.pt --data "
         "{W}/noimages --out {C}/c.json", 2, r"noimages/dataset\.json: file not found", C_JSON),
    case("calibrate-device-gpu7", CALIB + " --checkpoint {RUN}/checkpoints/last.pt --device gpu7",
         2, r"--device: expected cpu, cuda or cuda:[NK], got 'gpu7'", C_JSON),
    case("calibrate-max-images-zero", CALIB + " --checkpoint {RUN}/checkpoints/last.pt "
         "--max-images 0", 2, r"--max-images: expected an integer >= 1, got 0", C_JSON),
    case("calibrate-out-is-a-folder", "calibrate --checkpoint {RUN}/checkpoints/last.pt --data "
         "{DS} --out {C}/out", 2, r"--out: \S*out is a directory", FULL),
    case("calibrate-truncated-png", "calibrate --checkpoint {RUN} --data {W}/ds_trunc --out "
         "{C}/c.json", 2, r"ds_trunc/test/000000/rgb/000000\.png: cannot decode image", C_JSON),
    case("calibrate-camera-out-of-range", "calibrate --checkpoint {RUN} --data {W}/ds_wide_K "
         "--out {C}/c.json", 2, r"000000\.png: cam_K: expected a pinhole K with horizontal and "
         r"vertical fields of view in \(1, 170\) degrees", C_JSON),
    case("infer-camera-out-of-range", "infer --checkpoint {RUN} --input {W}/ds_wide_K --out "
         "{C}/p.json --quiet", 1, r"000000\.png: skipped \(cam_K: expected a pinhole K"),
    case("calibrate-too-few-estimates", CALIB + " --checkpoint {RUN}/checkpoints/last.pt "
         "--quiet", 1, r"need at least 5 estimates of each label to fit, got \d+ detections",
         C_JSON),
    case("infer-calibration-schema", INFER_RUN + " --config {W}/cfg/infer_calib_schema.yaml", 2,
         r"calib_schema\.json\.schema: expected 'c2f-calibration/1', got 'something-else/3'",
         P_JSON),
    case("infer-calibration-std", INFER_RUN + " --config {W}/cfg/infer_calib_std.yaml", 2,
         r"calib_std\.json\.std: expected 3 finite numbers > 0, got \[1, -1, 1\]", P_JSON),
    case("infer-calibration-missing", INFER_RUN + " --config {W}/cfg/infer_calib_missing.yaml",
         2, r"calibration: \S*nope\.json not found \(c2f calibrate writes one\)", P_JSON),
    case("infer-min-probability", INFER_RUN + " --config {W}/cfg/infer_min_probability.yaml", 2,
         r"estimate\.min_probability: expected a number in \[0, 1\], got 1\.5", P_JSON),
    # ---- c2f viz landscape
    case("viz-truncated-checkpoint", VIZ + " --checkpoint {W}/ckpt/trunc.pt --input {DS}", 2,
         TRUNC, L_PNG),
    case("viz-malicious-checkpoint", VIZ + " --checkpoint {W}/ckpt/evil.pt --input {DS}", 2,
         rf"evil\.pt: {CKPT} \({EVIL}", L_PNG),
    case("viz-out-not-an-image", "viz landscape --checkpoint {W}/ckpt/trunc.pt --input {DS} "
         "--out {C}/l.txt", 2, r"--out: expected a \.png / \.pdf / \.svg file name, got \S*l\.txt"),
    case("viz-missing-image", VIZ + " --checkpoint {W}/ckpt/trunc.pt --input {DS} --im 5", 2,
         r"--im: scene test/0 has no image 5", L_PNG),
    case("viz-truncated-png", VIZ + " --checkpoint {W}/ckpt/trunc.pt --input {W}/ds_trunc", 2,
         r"ds_trunc/test/000000/rgb/000000\.png: cannot decode image", L_PNG),
    case("viz-camera-out-of-range", VIZ + " --checkpoint {RUN} --input {W}/ds_wide_K", 2,
         r"000000: cam_K of 0: expected a pinhole K with horizontal", L_PNG),
    case("viz-other-category", VIZ + " --checkpoint {RUN} --input {W}/ds_bus", 2,
         r"--checkpoint: a model of \['car'\], but the object is a bus", L_PNG),
    case("viz-unknown-kind", "viz frob", 2, r"unknown kind 'frob'"),
    # ---- c2f demo (the checks before any stage runs)
    case("demo-minutes-zero", "demo --out {C}/demo --minutes 0", 2,
         r"--minutes: expected a number > 0, got 0\.0"),
    case("demo-minutes-nan", "demo --out {C}/demo --minutes nan", 2,
         r"--minutes: expected a number > 0, got nan"),
    case("demo-workers-zero", "demo --out {C}/demo --workers 0", 2,
         r"--workers: expected an integer >= 1, got 0"),
    case("demo-empty-category", "demo --out {C}/demo --categories car,,bus", 2,
         r"--categories: expected comma-separated names"),
    case("demo-out-is-a-file", "demo --out {C}/out", 2,
         r"--out: expected a folder, got the file \S*out", A_FILE),
    case("demo-corrupt-stage-record", "demo --out {C}/demo --tiny", 2,
         r"demo/stages\.json: not a readable stage record", {"demo/stages.json": b"{not json"}),
]  # fmt: skip


def _snapshot(*roots: Path) -> dict[str, tuple]:
    """path -> ("dir",) | (sha256,) | (size, mtime_ns, inode) for files over HASH_LIMIT."""
    out: dict[str, tuple] = {}
    for root in roots:
        for p in [root, *sorted(root.rglob("*"))] if root.exists() else []:
            st = p.lstat()
            if p.is_dir():
                out[str(p)] = ("dir",)
            elif st.st_size > HASH_LIMIT:
                out[str(p)] = (st.st_size, st.st_mtime_ns, st.st_ino)
            else:
                out[str(p)] = (hashlib.sha256(p.read_bytes()).hexdigest(),)
    return out


def _run_in_process(argv: list[str], capfd) -> tuple[int, str, str]:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            code = c2f_main(argv)
        except SystemExit as exc:  # argparse in a subcommand that lets it through
            code = exc.code if isinstance(exc.code, int) else int(exc.code is not None)
    out, err = capfd.readouterr()
    err += "".join(
        warnings.formatwarning(w.message, w.category, w.filename, w.lineno) for w in caught
    )
    return code, out, err


def _run_in_a_process(argv: list[str]) -> tuple[int, str, str]:
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT), "OMP_WAIT_POLICY": "PASSIVE"}
    proc = subprocess.run(
        [sys.executable, "-m", "c2f", *argv],
        cwd=REPO_ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    return proc.returncode, proc.stdout, proc.stderr


@pytest.mark.parametrize(("command", "code", "named", "pre", "stream", "proc"), CASES)
def test_bad_input(workspace, tmp_path, capfd, command, code, named, pre, stream, proc):
    where = {**workspace, "C": str(tmp_path)}
    for rel, content in pre.items():  # what the case folder held before the command
        if isinstance(content, str):  # a copy of a workspace file
            content = Path(content.format(**where)).read_bytes()
        _write(tmp_path / rel, content)
    argv = [a.format(**where) for a in shlex.split(command)]
    W = Path(workspace["W"])
    before = _snapshot(W, tmp_path)
    capfd.readouterr()
    got, out, err = _run_in_a_process(argv) if proc else _run_in_process(argv, capfd)
    text = out + err
    assert "Traceback" not in text, text
    assert got == code, (got, text)
    message = out if stream == "out" else err
    assert re.search(named, message), f"{named!r} not in:\n{message}"
    assert not (W / MARKER).exists(), "a checkpoint's pickle ran code"
    after = _snapshot(W, tmp_path)
    changed = sorted(p for p in before if after.get(p) != before[p])
    assert not changed, f"changed or removed: {changed}"
    added = sorted(set(after) - set(before))
    if code == 2:
        assert not added, f"bad input, yet written: {added}"
    else:  # a failed run may have written, but only where it was told to
        assert all(Path(p).is_relative_to(tmp_path) for p in added), added


def test_the_table_is_big_enough():
    assert len(CASES) >= 40
    commands = {p.values[0].split()[0] for p in CASES}
    assert commands == {"synth", "check", "augment", "occlude", "import", "train", "infer",
                        "eval", "calibrate", "viz", "demo"}  # fmt: skip
