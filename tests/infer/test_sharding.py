"""`c2f infer` at dataset scale: `--shard I/N` + `c2f merge` give the one run's predictions, a
run killed with SIGKILL and re-run gives the uninterrupted run's, and what does not belong
together is refused (exit 2, one line naming the file, nothing written).

The 2-step checkpoint of tests/infer/conftest.py on its 4-image toy dataset, with the FAST
grid, its clutter set apart from the objects (`model`) so that the estimates survive and the
predictions hold poses, scores and viewpoints to compare (the 2-step model's own estimates win
no pixel and are all dropped). Predictions are compared as JSON, ignoring only each image's
`time_s` (the seconds it took, the one field that differs between runs)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import pytest
import torch

from infer import runs
from infer.cli import main as infer_main
from infer.evaluate import main as eval_main
from infer.merge import main as merge_main

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def model(setup, tmp_path_factory) -> tuple[Path, Path, Path]:
    """(checkpoint, toy dataset, fast config): the 2-step checkpoint with every category's
    clutter bank replaced by the unit vector opposite its mean vertex feature, so that object
    hypotheses beat clutter on their pixels and the estimator keeps them (1-2 per image)."""
    ckpt, data, fast = setup
    state = torch.load(ckpt, weights_only=True)
    memory = state["memory"]
    for key in [k for k in memory if k.endswith(".clutter")]:
        away = -memory[key.replace(".clutter", ".vertex_features")].mean(0)
        memory[key] = (away / away.norm()).expand_as(memory[key]).clone()
    path = tmp_path_factory.mktemp("model") / "keen.pt"
    torch.save(state, path)
    return path, data, fast


def _argv(model, out: Path, *args: str, checkpoint: Path | None = None, conf=None) -> list[str]:
    ckpt, data, fast = model
    return ["--checkpoint", str(checkpoint or ckpt), "--input", str(data), "--out", str(out),
            "--config", str(conf or fast), "--quiet", *args]  # fmt: skip


def _infer(model, out: Path, *args: str, **kwargs) -> int:
    return infer_main(_argv(model, out, *args, **kwargs))


def _without_times(path: Path) -> dict:
    """The predictions file as JSON, every image's time_s removed (the only varying field)."""
    doc = json.loads(path.read_text())
    for im in doc["images"]:
        im.pop("time_s")
    return doc


@pytest.fixture(scope="module")
def one_run(model, tmp_path_factory) -> tuple[Path, Path]:
    """(predictions, trace) of one uninterrupted, unsharded run over the 4 images."""
    folder = tmp_path_factory.mktemp("one_run")
    out, trace = folder / "pred.json", folder / "trace.json"
    assert _infer(model, out, "--trace", str(trace)) == 0
    return out, trace


@pytest.fixture(scope="module")
def other_checkpoint(setup) -> Path:
    """Another model: the 2-step checkpoint as trained (other clutter, other bytes)."""
    return setup[0]


@pytest.fixture(scope="module")
def shards(model, tmp_path_factory) -> tuple[tuple[Path, Path], tuple[Path, Path]]:
    """((predictions, trace) of shard 0/2, the same of shard 1/2)."""
    folder = tmp_path_factory.mktemp("shards")
    out = []
    for i in range(2):
        pred, trace = folder / f"s{i}.json", folder / f"t{i}.json"
        assert _infer(model, pred, "--shard", f"{i}/2", "--trace", str(trace)) == 0
        out.append((pred, trace))
    return tuple(out)


def test_two_shards_merged_equal_one_run(model, one_run, shards, tmp_path, capsys):
    pred, trace = one_run
    (s0, _), (s1, _) = shards
    assert sum(len(im["objects"]) for im in json.loads(pred.read_text())["images"]) >= 4
    # each shard holds its share of the images (i % 2 == I of the 4), and says so; its trace
    # is the one run's of those images, hypothesis for hypothesis
    one_trace = {im["im_id"]: im for im in json.loads(trace.read_text())["images"]}
    for i, (s, t) in enumerate(shards):
        doc = json.loads(s.read_text())
        assert [im["im_id"] for im in doc["images"]] == [i, i + 2]
        assert doc["run"]["shard"] == [i, 2] and doc["run"]["in_shard"] == 2
        assert not runs.partial_path(s).exists()  # finished: no partial file left
        assert json.loads(t.read_text())["images"] == [one_trace[i], one_trace[i + 2]]
    merged = tmp_path / "merged.json"
    assert merge_main([str(s1), str(s0), "--out", str(merged)]) == 0  # any order of inputs
    assert _without_times(merged) == _without_times(pred)
    assert json.loads(merged.read_text())["run"]["shard"] == [0, 1]
    # c2f eval reads the merged file, and scores it as the one run
    capsys.readouterr()
    for p, name in ((merged, "a.json"), (pred, "b.json")):
        argv = ["--pred", str(p), "--gt", str(model[1]), "--out", str(tmp_path / name)]
        assert eval_main(argv) == 0
    a, b = (json.loads((tmp_path / n).read_text()) for n in ("a.json", "b.json"))
    assert a["overall"] == b["overall"] and a["per_category"] == b["per_category"]
    assert a["overall"]["n"] == 4


#: the python entry of `c2f infer`, blocking forever in its third image: by then two images are
#: on disk, and the test kills it there with SIGKILL (a real kill -9 mid-way, at a known point)
_BLOCKING_INFER = """
import sys, time
import infer.predictor as predictor
calls, predict = [0], predictor.Predictor.predict
def blocking(self, *args, **kwargs):
    calls[0] += 1
    if calls[0] == 3:
        time.sleep(600)
    return predict(self, *args, **kwargs)
predictor.Predictor.predict = blocking
from infer.cli import main
sys.exit(main(sys.argv[1:]))
"""


def test_a_run_killed_with_sigkill_resumes_to_the_uninterrupted_predictions(
    model, one_run, tmp_path
):
    pred, trace = one_run
    out, out_trace = tmp_path / "pred.json", tmp_path / "trace.json"
    argv = _argv(model, out, "--trace", str(out_trace))
    partial = runs.partial_path(out)
    env = {**os.environ, "OMP_WAIT_POLICY": "PASSIVE"}
    proc = subprocess.Popen([sys.executable, "-c", _BLOCKING_INFER, *argv], cwd=ROOT, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)  # fmt: skip
    try:
        deadline = time.monotonic() + 180
        # header + 2 image lines, each ended by its newline
        while not (partial.is_file() and partial.read_bytes().count(b"\n") >= 3):
            assert proc.poll() is None, proc.stderr.read().decode()
            assert time.monotonic() < deadline, "no image recorded in time"
            time.sleep(0.1)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stderr.close()
    assert proc.returncode == -signal.SIGKILL and not out.exists()
    # what a kill in the middle of a write could leave: a torn last line (no newline)
    with open(partial, "ab") as f:
        f.write(b'{"index": 2, "image": {"split": "tra')
    assert runs.read_partial(partial, json.loads(partial.read_bytes().split(b"\n")[0]),
                             [("train", 0, i) for i in range(4)]).done.keys() == {0, 1}  # fmt: skip

    assert infer_main(argv) == 0  # the same command: 2 images left to estimate
    assert not partial.exists()
    assert _without_times(out) == _without_times(pred)
    assert json.loads(out_trace.read_text()) == json.loads(trace.read_text())


def _one_line_refusal(capsys, *names: str) -> str:
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    for name in names:
        assert name in err, err
    return err


def test_merge_refuses_overlap_missing_shards_other_checkpoint_and_out_as_input(
    model, shards, other_checkpoint, tmp_path, capsys
):
    (s0, _), (s1, _) = shards
    out = tmp_path / "merged.json"
    capsys.readouterr()
    assert merge_main([str(s0), str(s1), str(s0), "--out", str(out)]) == 2
    _one_line_refusal(capsys, str(s0), "overlaps", "0/2")
    assert merge_main([str(s0), "--out", str(out)]) == 2
    _one_line_refusal(capsys, str(s0), "missing shard(s) 1/2")
    # an unsharded run and a shard: another number of shards
    whole = tmp_path / "whole.json"
    assert _infer(model, whole) == 0
    capsys.readouterr()
    assert merge_main([str(s0), str(whole), "--out", str(out)]) == 2
    _one_line_refusal(capsys, str(whole), "2 shards")
    # shard 1 made with another checkpoint: not the same run
    other1 = tmp_path / "other1.json"
    assert _infer(model, other1, "--shard", "1/2", checkpoint=other_checkpoint) == 0
    capsys.readouterr()
    assert merge_main([str(s0), str(other1), "--out", str(out)]) == 2
    _one_line_refusal(capsys, str(other1), "another run", "checkpoint_sha256")
    # a shard file that lost an image (edited): short of its share
    short = json.loads(s1.read_text())
    short["images"] = short["images"][:1]
    (tmp_path / "short.json").write_text(json.dumps(short))
    assert merge_main([str(s0), str(tmp_path / "short.json"), "--out", str(out)]) == 2
    _one_line_refusal(capsys, "short.json", "should hold 2")
    assert not out.exists()
    # --out one of the inputs: refused before anything is read or written
    before = s0.read_bytes()
    assert merge_main([str(s0), str(s1), "--out", str(s0)]) == 2
    _one_line_refusal(capsys, "--out", "also an input")
    assert s0.read_bytes() == before


def test_resume_refuses_another_checkpoint_config_shard_or_a_running_twin(
    model, other_checkpoint, tmp_path, monkeypatch, capsys
):
    """An interrupted run (Ctrl-C in its second image: exit 130, one image on disk), then the
    same --out with other arguments: exit 2 naming the partial file and what differs, the
    partial file untouched; the same arguments then finish it."""
    import infer.predictor

    out = tmp_path / "pred.json"
    partial = runs.partial_path(out)
    calls, predict = [0], infer.predictor.Predictor.predict

    def interrupted(self, *args, **kwargs):
        calls[0] += 1
        if calls[0] == 2:
            raise KeyboardInterrupt
        return predict(self, *args, **kwargs)

    with monkeypatch.context() as m:
        m.setattr(infer.predictor.Predictor, "predict", interrupted)
        assert _infer(model, out) == 130
    assert partial.read_bytes().count(b"\n") == 2 and not out.exists()
    kept = partial.read_bytes()
    capsys.readouterr()

    assert _infer(model, out, checkpoint=other_checkpoint) == 2
    _one_line_refusal(capsys, str(partial), "checkpoint_sha256")
    steps = json.loads(model[2].read_text())
    steps["refine"] = {**steps["refine"], "steps": 2}
    (tmp_path / "other.yaml").write_text(json.dumps(steps))
    assert _infer(model, out, conf=tmp_path / "other.yaml") == 2
    _one_line_refusal(capsys, str(partial), "config.refine.steps: 3 vs 2")
    assert _infer(model, out, "--shard", "0/2") == 2
    _one_line_refusal(capsys, str(partial), "shard")
    assert _infer(model, out, "--max-images", "3") == 2
    _one_line_refusal(capsys, str(partial), "max_images")
    # the same arguments while another process holds the file (its flock)
    holder = runs.PartialWriter(partial, {}, len(kept))
    try:
        assert _infer(model, out) == 2
        _one_line_refusal(capsys, str(partial), "another c2f infer")
    finally:
        holder.close()
    assert partial.read_bytes() == kept and not out.exists()

    assert _infer(model, out) == 0
    assert not partial.exists() and len(json.loads(out.read_text())["images"]) == 4


def test_a_partial_file_damaged_before_its_last_line_is_bad_input(model, tmp_path, capsys):
    out = tmp_path / "pred.json"
    header = {"schema": runs.PARTIAL_SCHEMA, "run": {}, "trace": False}
    partial = runs.partial_path(out)
    partial.write_text(json.dumps(header) + "\n")
    assert _infer(model, out) == 2  # another run's (here: an empty identity)
    _one_line_refusal(capsys, str(partial), "other arguments")
    # this run's header (the identity a finished run of it records), then a line that is not
    # JSON and a whole line after it: damage, not a torn tail
    assert _infer(model, tmp_path / "all.json") == 0
    run = json.loads((tmp_path / "all.json").read_text())["run"]
    run = {k: v for k, v in run.items() if k not in runs.SHARD_KEYS or k == "shard"}
    lines = [json.dumps({**header, "run": run}), "not json", json.dumps({"index": 0})]
    partial.write_text("\n".join(lines) + "\n")
    capsys.readouterr()
    assert _infer(model, out) == 2
    _one_line_refusal(capsys, str(partial), "line 2")
    assert not out.exists()


def test_shard_and_device_arguments_are_checked(model, tmp_path, capsys):
    for bad in ("2/2", "1", "a/b", "-1/2"):
        with pytest.raises(SystemExit) as exc:
            _infer(model, tmp_path / "p.json", "--shard", bad)
        assert exc.value.code == 2
        assert "--shard" in capsys.readouterr().err
    if not torch.cuda.is_available():
        assert _infer(model, tmp_path / "p.json", "--device", "cuda:1") == 2
        _one_line_refusal(capsys, "--device", "cuda:1")
    assert _infer(model, tmp_path / "p.json", "--device", "tpu:0") == 2
    _one_line_refusal(capsys, "--device", "cuda:K")
    assert not any(tmp_path.iterdir())


def test_the_identity_of_a_keep_all_config_is_strict_json():
    """estimate.min_confidence -inf (keep every object, the reference) is a config the run
    identity must tell apart, in files that refuse infinities: written as the string "-inf"."""
    from infer.config import EstimateConfig, InferConfig

    cfg = InferConfig(estimate=EstimateConfig(min_confidence=float("-inf")), cache_dir="/x")
    ident = runs.config_identity(cfg)
    assert ident["estimate"]["min_confidence"] == "-inf"
    assert "cache_dir" not in ident and "calibration" not in ident
    json.dumps(ident, allow_nan=False)
    assert runs.differences(ident, runs.config_identity(InferConfig())) == [
        "estimate.min_confidence: -inf vs 0.0"
    ]
