"""`c2f synth --occlusion-level L1,L2,... --split NAME{level}`: several splits of one dataset
(the same scenes at other occlusion levels) rendered by one call with one pool of Blender
workers, the same files byte for byte as one call per level in the same order; bad input
(no {level} in --split, repeated or unknown levels, a split that exists with other occlusion
settings) exits 2 with one line and writes nothing."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest

from c2f import demo
from posecore import records
from synth import cli
from synth.config import load_config
from synth.pipeline import check_split_configs, run

ROOT = Path(__file__).resolve().parents[2]
TINY = ROOT / "configs" / "synth" / "tiny.yaml"
#: a tiny render: 1 scene per level at 96 x 72 px, 2 samples, one worker (so that the one
#: worker renders every split in turn: nothing of one split may leak into the next)
ARGS = ["--config", str(TINY), "--scenes", "1", "--seed", "5", "--workers", "1",
        "--resolution", "96x72", "--samples", "2", "--quiet"]  # fmt: skip
#: summary fields that are timings (of the call, the worker): the rest must agree
TIMINGS = {"seconds_per_scene", "stage_seconds_per_scene", "wall_seconds"}


def _digests(root: Path) -> dict[str, str]:
    """sha256 of every file under `root` but the run summaries (which hold timings)."""
    return {
        p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file() and not p.name.startswith("synth_summary")
    }


def _summary(root: Path, split: str) -> dict:
    s = json.loads((root / f"synth_summary_{split}_shard0of1.json").read_text())
    return {k: v for k, v in s.items() if k not in TIMINGS}


@pytest.mark.bpy
@pytest.mark.slow
def test_one_call_of_several_levels_equals_one_call_per_level(tmp_path, capsys):
    apart, together = tmp_path / "apart", tmp_path / "together"
    # level 2 first: the splits' order (their place in dataset.json, which fixes the scaled
    # occluders' obj_ids) is the order given, not a sorted one
    for lv in ("2", "0"):
        assert cli.main([*ARGS, "--out", str(apart), "--occlusion-level", lv,
                         "--split", f"s_L{lv}"]) == 0  # fmt: skip
    capsys.readouterr()
    argv = [*ARGS, "--out", str(together), "--occlusion-level", "2,0", "--split", "s_L{level}"]
    assert cli.main(argv) == 0
    out = capsys.readouterr().out
    assert "c2f synth: s_L2: 1 rendered, 0 already there" in out
    assert "c2f synth: s_L0: 1 rendered, 0 already there" in out
    a, b = _digests(apart), _digests(together)
    assert len([k for k in a if k.endswith("/scene_gt.json")]) == 2
    assert sorted(k.split("/")[0] for k in a if k.endswith("/scene_gt.json")) == ["s_L0", "s_L2"]
    assert a == b
    info = records.read_dataset_info(together)
    assert list(info.generator["splits"]) == ["s_L2", "s_L0"]
    assert {s: v["occlusion"]["level"] for s, v in info.generator["splits"].items()} == {
        "s_L2": "2", "s_L0": "0"
    }  # fmt: skip
    # each split's own level, and the same targets and poses at both (only occluders differ)
    gt = {}
    for split, lv in (("s_L2", 2), ("s_L0", 0)):
        (scene,) = records.list_scenes(together, split)
        frame = records.read_scene_labels(scene)[0]
        targets = [o for o in frame.objects if o.c2f.role == "target"]
        assert targets and all(o.c2f.level == lv for o in targets), split
        gt[split] = [(o.obj_id, o.cam_from_obj.tolist()) for o in targets]
    assert gt["s_L2"] == gt["s_L0"]
    for split in ("s_L2", "s_L0"):
        assert _summary(apart, split) == _summary(together, split), split
    # the same call again resumes: every scene of every split is there, nothing changes
    assert cli.main(argv) == 0
    out = capsys.readouterr().out
    assert out.count("0 rendered, 1 already there") == 2, out
    assert _digests(together) == b


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--occlusion-level", "0,1"], "c2f synth: --split: expected a name holding {level}"),
        (["--occlusion-level", "0,1", "--split", "test"], "with several --occlusion-level "
         "values, got 'test'"),
        (["--occlusion-level", "0,1", "--split", "../t{level}"], "c2f synth: --split"),
    ],
)  # fmt: skip
def test_a_level_list_without_a_split_template_exits_2(argv, message, tmp_path, capsys):
    out = tmp_path / "ds"
    assert cli.main(["--config", str(TINY), "--out", str(out), "--scenes", "0", *argv]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1, err
    assert not out.exists()


@pytest.mark.parametrize(
    ("levels", "message"),
    [("0,0", "expected distinct levels, got '0,0'"),
     ("0,4", "expected one or more of 0|1|2|3|mixed|none|ladder, comma-separated, got '0,4'")],
)  # fmt: skip
def test_repeated_or_unknown_levels_are_usage_errors(levels, message, tmp_path, capsys):
    out = tmp_path / "ds"
    with pytest.raises(SystemExit) as exc:
        cli.main(["--out", str(out), "--occlusion-level", levels, "--split", "t{level}"])
    assert exc.value.code == 2
    assert f"argument --occlusion-level: {message}" in capsys.readouterr().err
    assert not out.exists()


def test_a_split_with_other_occlusion_settings_is_refused_before_any_header(tmp_path, capsys):
    out = tmp_path / "ds"
    run(load_config(TINY, {"occlusion.level": "2"}), out, 0, 5, split="s3", progress=False)
    before = _digests(out)
    # s1 would be new, s3 exists at level 2: refused as a whole, s1's header not added
    argv = ["--config", str(TINY), "--out", str(out), "--scenes", "0", "--seed", "5",
            "--occlusion-level", "1,3", "--split", "s{level}"]  # fmt: skip
    assert cli.main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"c2f synth: --split s3: exists with other occlusion settings in {out}"]
    assert _digests(out) == before
    assert list(records.read_dataset_info(out).generator["splits"]) == ["s3"]
    # levels whose splits are new or match: the headers are added in the order given
    argv[argv.index("1,3")] = "1,2"
    assert cli.main(argv) == 0
    assert list(records.read_dataset_info(out).generator["splits"]) == ["s3", "s1", "s2"]


def test_splits_of_one_run_differ_in_occlusion_only():
    a = load_config(TINY, {"occlusion.level": "0"})
    b = load_config(TINY, {"occlusion.level": "ladder", "occlusion.max_tries": 3})
    check_split_configs([("a", a), ("b", b)])  # occlusion settings only: accepted
    c = load_config(TINY, {"occlusion.level": "1", "samples": 8})
    with pytest.raises(ValueError, match=r"--split c: .* differs from a in \['samples'\]"):
        check_split_configs([("a", a), ("c", c)])
    with pytest.raises(ValueError, match="expected distinct split names"):
        check_split_configs([("a", a), ("a", b)])


def test_the_demo_renders_each_level_set_with_one_call(tmp_path):
    cmds = demo._level_splits(tmp_path / "d", "test", 2, 100, ["--quiet"])
    assert len(cmds) == 1
    args = cli.build_parser().parse_args(cmds[0][4:])
    assert args.occlusion_level == ["0", "1", "2", "3"]
    names = cli.split_names(args.split, args.occlusion_level)
    assert names == [f"test_L{lv}" for lv in demo.LEVELS]
