"""An import that fails leaves --out as it was: absent, or the earlier dataset byte for byte
(with or without --overwrite), with no staging folder left beside it; bad input exits 2 with
nothing written, a failed run exits 1 (`datasets.importers.cli.main`). What a killed run left
beside --out is cleared by the next one."""

from __future__ import annotations

import errno
import hashlib
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from datasets.importers import cli, pascal3d
from datasets.importers.pascal3d import import_pascal3d
from posecore import records
from testing import source_datasets as F


@pytest.fixture(scope="module")
def p3d(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("src") / "PASCAL3D+"
    F.build_pascal3d(root)
    return root


@pytest.fixture(scope="module")
def bop(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("src") / "bop"
    F.build_bop(root)
    return root


def _tree(folder: Path) -> dict[str, str]:
    """{relative path: sha256 of the file | "dir" | "link -> target"} of everything under
    `folder` (and the folder's own entry)."""
    out = {".": "dir"}
    for p in sorted(folder.rglob("*")):
        rel = p.relative_to(folder).as_posix()
        if p.is_symlink():
            out[rel] = f"link -> {os.readlink(p)}"
        elif p.is_dir():
            out[rel] = "dir"
        else:
            out[rel] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def _siblings(out: Path) -> list[str]:
    """Hidden entries of ours beside `out` (staging or moved-aside folders)."""
    return sorted(p.name for p in out.parent.iterdir() if p.name.startswith(f".{out.name}."))


def _p3d_argv(root: Path, out: Path, *extra: str) -> list[str]:
    return ["pascal3d", "--root", str(root), "--out", str(out), *extra]


def _fail_on_second_image(monkeypatch) -> None:
    """Make the PASCAL3D+ conversion raise a write error (a full disk) on its second image."""
    real, calls = pascal3d.convert_item, []

    def convert(item, ctx):
        calls.append(item.name)
        if len(calls) == 2:
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(item, ctx)

    monkeypatch.setattr(pascal3d, "convert_item", convert)


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_bop_missing_model_is_bad_input_and_writes_nothing(bop, tmp_path, capsys):
    src = tmp_path / "bop"
    shutil.copytree(bop, src)
    (src / "models" / "obj_000002.ply").unlink()  # models are copied in obj_id order: 1 first
    out = tmp_path / "new" / "ds"
    argv = ["bop", "--root", str(src), "--out", str(out), "--split", "test",
            "--category-map", "1=box"]  # fmt: skip
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert "obj_000002.ply: model file of obj_id 2 not found" in err
    assert len(err.splitlines()) == 1
    assert not (tmp_path / "new").exists()  # not even its parent folder
    # With --overwrite over an earlier import: that one is left byte for byte.
    good = tmp_path / "good"
    assert cli.main([argv[0], "--root", str(bop), "--out", str(good), *argv[5:]]) == 0
    before = _tree(good)
    assert cli.main([*argv[:4], str(good), *argv[5:], "--overwrite"]) == 2
    (src / "models" / "obj_000002.ply").write_bytes(b"ply\nnot a model\n")
    assert cli.main([*argv[:4], str(good), *argv[5:], "--overwrite"]) == 2
    assert "cannot read the model" in capsys.readouterr().err
    assert _tree(good) == before and _siblings(good) == []


def test_failed_run_leaves_no_out(p3d, tmp_path, monkeypatch, capsys):
    _fail_on_second_image(monkeypatch)
    out = tmp_path / "sub" / "ds"
    assert cli.main(_p3d_argv(p3d, out, "--split", "train")) == 1
    assert "failed: [Errno 28] No space left on device" in capsys.readouterr().err
    assert not out.exists() and not out.parent.exists()


@pytest.mark.parametrize("mode", ["overwrite", "resume"])
def test_failed_run_leaves_the_earlier_dataset_unchanged(mode, p3d, tmp_path, monkeypatch):
    """--overwrite replaces only after success; a resumed import (here: adding a split) that
    fails adds nothing."""
    out = tmp_path / "ds"
    assert cli.main(_p3d_argv(p3d, out, "--split", "val")) == 0
    (out / "notes.txt").write_text("mine")
    before = _tree(out)
    _fail_on_second_image(monkeypatch)
    extra = ["--overwrite"] if mode == "overwrite" else []
    assert cli.main(_p3d_argv(p3d, out, "--split", "train", *extra)) == 1
    assert _tree(out) == before and _siblings(out) == []


def test_interrupt_leaves_the_earlier_dataset_unchanged(p3d, tmp_path, monkeypatch):
    """Any exception, Ctrl-C included, removes the staging folder."""
    out = tmp_path / "ds"
    import_pascal3d(p3d, out, split="val")
    before = _tree(out)

    def interrupted(items, ctx, folder, split):
        raise KeyboardInterrupt

    monkeypatch.setattr(pascal3d, "run_items", interrupted)
    with pytest.raises(KeyboardInterrupt):
        import_pascal3d(p3d, out, split="val", overwrite=True)
    assert _tree(out) == before and _siblings(out) == []


def test_nothing_imported_is_a_failed_run_and_writes_nothing(bop, tmp_path, capsys):
    src = tmp_path / "bop"
    shutil.copytree(bop, src)
    (src / "test" / "000003" / "rgb" / "000000.png").write_bytes(b"garbage")
    out = tmp_path / "ds"
    argv = ["bop", "--root", str(src), "--out", str(out), "--split", "test",
            "--category-map", "1=box"]  # fmt: skip
    assert cli.main(argv) == 1
    assert "nothing was imported (--out left as it was)" in capsys.readouterr().err
    assert not out.exists() and _siblings(out) == []


def test_success_replaces_and_resumes_in_place(p3d, tmp_path):
    """After success --out holds the new import (--overwrite: the earlier splits gone, other
    files kept; resume: finished scenes kept), an ordinary folder, nothing left beside it."""
    out = tmp_path / "ds"
    s = import_pascal3d(p3d, out, split="val")
    assert (s.written, s.kept) == (2, 0)
    (out / "notes.txt").write_text("mine")
    kept = records.scene_dir(out, "val", 0) / "scene_gt.json"
    inode = kept.stat().st_ino
    s = import_pascal3d(p3d, out, split="val")
    assert (s.written, s.kept) == (0, 2) and kept.stat().st_ino == inode  # linked, not copied
    s = import_pascal3d(p3d, out, split="train", categories=["car"], overwrite=True)
    assert s.written == 3 and not (out / "val").exists()
    assert (out / "notes.txt").read_text() == "mine" and _siblings(out) == []
    umask = os.umask(0)
    os.umask(umask)
    assert out.stat().st_mode & 0o777 == 0o777 & ~umask  # not a private temporary folder


def test_the_staging_folder_of_a_killed_run_is_removed(p3d, tmp_path):
    out = tmp_path / "ds"
    pid = _dead_pid()
    stale = tmp_path / f".ds.importing-{pid}"
    (stale / "val").mkdir(parents=True)
    (stale / "dataset.json").write_text("{half")
    alive = tmp_path / f".ds.importing-{os.getppid()}"  # a live process's: not ours to touch
    alive.mkdir()
    other = tmp_path / ".other.importing-1"
    other.mkdir()
    s = import_pascal3d(p3d, out, split="val")
    assert s.written == 2 and not stale.exists() and alive.is_dir() and other.is_dir()


def test_a_dataset_moved_aside_by_a_killed_run_is_put_back(p3d, tmp_path, caplog):
    """Killed between its two final renames, a run leaves --out missing, the earlier dataset
    moved aside and its complete staging folder: the next run puts the earlier one back (and
    then resumes it)."""
    out = tmp_path / "ds"
    import_pascal3d(p3d, out, split="val")
    before = _tree(out)
    pid = _dead_pid()
    os.rename(out, tmp_path / f".ds.replaced-{pid}")
    shutil.copytree(tmp_path / f".ds.replaced-{pid}", tmp_path / f".ds.importing-{pid}")
    s = import_pascal3d(p3d, out, split="val")
    assert (s.written, s.kept) == (0, 2) and _siblings(out) == []
    assert "put back from .ds.replaced-" in caplog.text
    after = _tree(out)
    assert after.keys() == before.keys()
    assert all(after[k] == v for k, v in before.items() if k != "dataset.json")


def test_overwrite_never_removes_outside_out(p3d, tmp_path):
    """A dataset.json whose splits name ".." (crafted or corrupt) does not make --overwrite
    remove --out's parent: only child folders of --out named as splits are replaced."""
    out = tmp_path / "ds"
    import_pascal3d(p3d, out, split="val")
    (tmp_path / "precious.txt").write_text("keep")
    info = json.loads((out / "dataset.json").read_text())
    info["generator"]["splits"][".."] = {"images": 1}
    (out / "dataset.json").write_text(json.dumps(info))
    s = import_pascal3d(p3d, out, split="val", overwrite=True)
    assert s.written == 2 and (tmp_path / "precious.txt").read_text() == "keep"
