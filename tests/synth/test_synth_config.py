"""Bad synth input gives a clear error before any rendering (no bpy needed)."""

from pathlib import Path

import numpy as np
import pytest

from c2f import cli
from synth.config import ConfigError, load_config
from synth.occluder_placement import bisect_offset, measure

TINY = Path(__file__).resolve().parents[2] / "configs" / "synth" / "tiny.yaml"


@pytest.mark.parametrize(
    "overrides, match",
    [
        ({"samples": -1}, "samples"),
        ({"categories": ["spaceship"]}, "categories: unknown"),
        ({"occlusion.bins": {1: [0.2, 1.4]}}, r"occlusion.bins\[1\]"),
        ({"occlusion.level": "7"}, "occlusion.level"),
        ({"resolution": [0, 10]}, "resolution"),
        ({"targets_per_scene": [3, 1]}, "targets_per_scene"),
        ({"meshes": "/nonexistent/meshes"}, "meshes: folder not found"),
        ({"textures": "/nonexistent/textures"}, "textures: folder not found"),
        ({"occlusion.quotas": {0: 0.5, 1: 0.2}}, "quotas"),
    ],
)
def test_impossible_config_rejected(overrides, match):
    with pytest.raises(ConfigError, match=match):
        load_config(None, overrides)


def test_unknown_yaml_key_rejected(tmp_path):
    p = tmp_path / "x.yaml"
    p.write_text("sampels: 4\n")
    with pytest.raises(ConfigError, match=r"unknown key.*sampels"):
        load_config(p)


def test_cli_reports_config_errors_with_exit_2(tmp_path, capsys):
    code = cli.main(["synth", "--out", str(tmp_path / "o"), "--categories", "spaceship"])
    assert code == 2
    assert "categories: unknown" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()  # nothing written


def test_measure_known_values():
    full0 = np.zeros((4, 6), bool)
    full0[:, :4] = True  # 16 px, columns 0-3
    id_map = np.zeros((4, 6), np.int32)
    id_map[:, :4] = 1  # gt 0 front everywhere...
    id_map[:2, :2] = 2  # ...except 4 px covered by gt 1
    stats = measure(id_map, {0: full0}, {0: 20})
    s = stats[0]
    assert s.full_in == 16 and s.visible == 12
    assert s.occ_ratio == pytest.approx(4 / 16)
    assert s.trunc_ratio == pytest.approx(4 / 20)
    assert s.occluders == {1: 4}


def test_bisect_offset_monotone():
    off = bisect_offset(lambda o: max(0.0, 1.0 - o / 2.0), 0.3, hi=3.0)
    assert off == pytest.approx(1.4, abs=1e-3)


# ------------------------------------------------------------------ bad --split and --out


def _tree(root):
    """{relative path: bytes} of every file under root (hidden ones included)."""
    return {
        str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()
    }


@pytest.mark.parametrize("split", ["../x", "models", "a/b", ".", "..", "", "x y", "tr.ain"])
def test_bad_split_names_refused(tmp_path, capsys, split):
    out = tmp_path / "o"
    assert cli.main(["synth", "--out", str(out), "--scenes", "0", "--split", split]) == 2
    err = capsys.readouterr().err
    assert "--split" in err and err.count("\n") == 1, err
    assert list(tmp_path.iterdir()) == []  # nothing written, not even --out


def test_out_that_is_a_file_refused(tmp_path, capsys):
    f = tmp_path / "f.txt"
    f.write_text("mine")
    assert cli.main(["synth", "--out", str(f), "--scenes", "0"]) == 2
    err = capsys.readouterr().err
    assert "--out" in err and "is a file" in err and "Traceback" not in err
    assert f.read_text() == "mine" and len(list(tmp_path.iterdir())) == 1


def test_non_dataset_folder_refused(tmp_path, capsys):
    """The user's folder is never written into: models/obj_000001.ply would be overwritten."""
    out = tmp_path / "mine"
    (out / "models").mkdir(parents=True)
    (out / "models" / "obj_000001.ply").write_bytes(b"the user's model")
    (out / "notes.txt").write_text("keep")
    before = _tree(out)
    assert cli.main(["synth", "--out", str(out), "--scenes", "0"]) == 2
    err = capsys.readouterr().err
    assert "--out" in err and "no dataset.json" in err
    assert _tree(out) == before


def test_dataset_of_another_generator_refused(tmp_path, capsys):
    from posecore import records

    out = tmp_path / "imported"
    out.mkdir()
    records.write_dataset_info(out, records.DatasetInfo("p3d", generator={"name": "c2f import"}))
    before = _tree(out)
    assert cli.main(["synth", "--out", str(out), "--scenes", "0"]) == 2
    err = capsys.readouterr().err
    assert "--out" in err and "not made by c2f synth" in err and "'c2f import'" in err
    assert _tree(out) == before


def test_other_config_refused_naming_the_keys(tmp_path, capsys):
    out = tmp_path / "ds"
    args = ["synth", "--config", str(TINY), "--out", str(out), "--scenes", "0", "--quiet"]
    assert cli.main(args) == 0  # header only: no scene, no worker, no bpy
    capsys.readouterr()
    before = _tree(out)
    for extra, keys in [
        (["--samples", "5"], "'samples'"),
        (["--resolution", "64x48", "--split", "val"], "'resolution'"),
        (["--seed", "9"], "base_seed"),
    ]:
        assert cli.main(args + extra) == 2
        err = capsys.readouterr().err
        assert "--out" in err and "another config" in err and keys in err, err
        assert _tree(out) == before


def test_empty_folder_and_interrupted_header_accepted(tmp_path):
    from posecore import records
    from synth.pipeline import HEADER_MARKER

    empty = tmp_path / "empty"
    empty.mkdir()
    assert cli.main(["synth", "--config", str(TINY), "--out", str(empty), "--scenes", "0",
                     "--quiet"]) == 0  # fmt: skip
    ref = _tree(empty)
    # A kill while the header was written: the marker, some models, no dataset.json.
    out = tmp_path / "killed"
    (out / "models").mkdir(parents=True)
    (out / HEADER_MARKER).touch()
    (out / "models" / "obj_000099.ply").write_bytes(b"half")
    (out / ".dataset.json.abc.tmp").write_bytes(b"{")
    assert cli.main(["synth", "--config", str(TINY), "--out", str(out), "--scenes", "0",
                     "--quiet"]) == 0  # fmt: skip
    assert _tree(out).keys() == ref.keys()  # the stale model, marker and temp file are gone
    assert records.read_dataset_info(out).generator["name"] == "c2f synth"


def test_a_shard_starting_beside_one_writing_the_header_waits_for_it(tmp_path, monkeypatch):
    """Two shards started together on an empty folder: the second used to take the first's
    half-written header (marker, models/) for a killed one and remove its models."""
    import threading

    from posecore import records
    from synth import pipeline

    out = tmp_path / "ds"
    (out / "models").mkdir(parents=True)
    (out / pipeline.HEADER_MARKER).touch()
    partial = out / "models" / "obj_000099.ply"
    partial.write_bytes(b"being written")
    cfg = load_config(TINY)
    pool = pipeline.build_pool(cfg, 0)
    waiting, real_lock = threading.Event(), records.dataset_lock

    def lock_and_tell(root):
        waiting.set()  # the second shard has come to the lock
        return real_lock(root)

    monkeypatch.setattr(records, "dataset_lock", lock_and_tell)
    errors = []

    def second_shard():
        try:
            pipeline.prepare_out(out, cfg, pool, 0, "train")
        except BaseException as exc:  # reported by the main thread
            errors.append(exc)

    with real_lock(out):  # the first shard, mid-header
        worker = threading.Thread(target=second_shard)
        worker.start()
        assert waiting.wait(60)
        worker.join(0.5)
        assert worker.is_alive()  # blocked on the lock
        assert partial.read_bytes() == b"being written"
    worker.join(60)
    assert not worker.is_alive() and not errors, errors
    # the first shard stopped without finishing (as if killed): the second wrote it anew
    info = records.read_dataset_info(out)
    assert info.generator["name"] == "c2f synth" and not partial.exists()
    assert not (out / pipeline.HEADER_MARKER).exists()


def test_yaml_field_of_wrong_type_names_field_and_file(tmp_path, capsys):
    p = tmp_path / "bad.yaml"
    p.write_text('samples: "many"\n')
    with pytest.raises(ConfigError, match=r"bad\.yaml.*samples.*'many'"):
        load_config(p)
    out = tmp_path / "o"
    assert cli.main(["synth", "--config", str(p), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert str(p) in err and "samples" in err and not out.exists()


def test_stale_worker_temp_folders_removed(tmp_path):
    """`c2f-synth-<pid>` folders of runs that are gone are removed; live ones are kept."""
    import os
    import subprocess

    from synth.pipeline import TMP_PREFIX, clean_stale_tmp

    dead = subprocess.Popen(["true"])
    dead.wait()
    gone = tmp_path / f"{TMP_PREFIX}{dead.pid}"
    (gone / "4242" / "blender_x1y2").mkdir(parents=True)
    alive = [tmp_path / f"{TMP_PREFIX}{pid}" for pid in (os.getpid(), os.getppid())]
    other = tmp_path / "blender_notours"
    for p in [*alive, other]:
        p.mkdir()
    assert clean_stale_tmp(tmp_path) == [gone]
    assert not gone.exists() and all(p.exists() for p in [*alive, other])


def test_stale_scene_folders_removed_for_this_shard_only(tmp_path):
    """A killed run's half-written scene folders are removed, but only those of this shard's
    scenes: another shard may be writing its own into the same split folder right now."""
    from synth.pipeline import _clean_stale

    names = [".000001.ab_c1.tmp", ".000002.xyz9.tmp", ".000003.old-77", ".000004.q.tmp"]
    for n in [*names, "000001", ".keep"]:
        (tmp_path / n).mkdir()
    _clean_stale(tmp_path, (1, 2))  # scenes 1 and 3
    left = sorted(p.name for p in tmp_path.iterdir())
    assert left == [".000002.xyz9.tmp", ".000004.q.tmp", ".keep", "000001"]
