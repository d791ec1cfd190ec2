"""No file outside the input is read: every path a source file names (a record's image file
name, an image list's entry, an occlusion .npz's annotation) and every file found in a source
folder (possibly a symlink) must resolve inside the folder it is relative to, in each importer.

Each case plants a "secret" PNG outside the source root and points the source at it with a
`../` escape, an absolute path or a symlink inside the root; the import must skip that item
with a warning naming the annotation file and the path, import the rest, and write the
secret's bytes nowhere in the output."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np
import pytest
import trimesh

from datasets.importers import cli
from datasets.importers.bop import import_bop
from datasets.importers.common import DatasetImportError, OutsideRoot, inside
from datasets.importers.occluded_pascal3d import import_occluded_pascal3d
from datasets.importers.pascal3d import import_pascal3d
from posecore import records
from testing import source_datasets as F

KINDS = ("relative", "absolute", "symlink")


@pytest.fixture
def secret(tmp_path) -> tuple[Path, bytes]:
    """(path, bytes) of a valid PNG outside every source root (tmp_path/private/)."""
    path = tmp_path / "private" / "secret.png"
    return path, F.write_secret_image(path)


def _assert_nowhere(out: Path, data: bytes) -> None:
    """No file under `out` holds `data` (nor is a link to anything outside `out`)."""
    files = [p for p in out.rglob("*") if p.is_file() or p.is_symlink()]
    assert files, f"{out} is empty"
    for p in files:
        assert not p.is_symlink(), p
        assert data not in p.read_bytes(), f"{p} holds the secret file's bytes"


def _crafted_name(kind: str, secret: Path, folder: Path) -> str:
    """A record file name pointing at `secret` from `folder`: `../` escape or absolute."""
    if kind == "relative":
        return os.path.relpath(secret, folder)
    return str(secret)


def _symlink(link: Path, target: Path) -> None:
    link.unlink(missing_ok=True)
    link.symlink_to(target)


def _warned(capsys, *parts: str) -> str:
    """The stderr line of the import that names every one of `parts`."""
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if all(p in ln for p in parts)]
    assert len(lines) == 1, (parts, err)
    return lines[0]


def test_inside_accepts_the_folder_and_refuses_escapes(tmp_path, secret):
    root = tmp_path / "root"
    (root / "sub").mkdir(parents=True)
    (root / "a.png").write_bytes(b"x")
    (root / "link.png").symlink_to(secret[0])
    (root / "loop").symlink_to(root / "loop")
    assert inside(root, "a.png") == root / "a.png"
    assert inside(root, "sub/../a.png") == root / "sub/../a.png"
    assert inside(root, "missing/b.png") == root / "missing/b.png"  # need not exist
    for bad in ("../private/secret.png", str(secret[0]), "link.png", "sub/../../x", "loop/x"):
        with pytest.raises(OutsideRoot, match="resolves outside|cannot be resolved"):
            inside(root, bad)
    with pytest.raises(OutsideRoot):
        inside(root, "a\x00.png")
    # The folder itself may be a symlink: its target is the folder.
    (tmp_path / "alias").symlink_to(root)
    assert inside(tmp_path / "alias", "a.png") == tmp_path / "alias" / "a.png"
    assert issubclass(OutsideRoot, DatasetImportError)  # e.g. models_info.json: bad input


# --------------------------------------------------------------------------- PASCAL3D+


@pytest.mark.parametrize("kind", KINDS)
def test_pascal3d_record_filename_outside_the_images(kind, tmp_path, secret, capsys):
    root, out = tmp_path / "PASCAL3D+", tmp_path / "ds"
    images = root / "Images" / "car_imagenet"
    name = "n02958343_centre"
    crafted = {} if kind == "symlink" else {name: _crafted_name(kind, secret[0], images)}
    F.build_pascal3d(root, filenames=crafted)
    if kind == "symlink":
        _symlink(images / f"{name}.JPEG", secret[0])
    argv = ["pascal3d", "--root", str(root), "--out", str(out), "--split", "train"]
    assert cli.main(argv) == 0
    shown = crafted.get(name, f"{name}.JPEG")
    line = _warned(capsys, f"{name}.mat", "unsafe path", repr(shown))
    assert "resolves outside" in line and str(images) in line
    # The other good images of the list (corner, nopx, bus1) are imported.
    scenes = records.list_scenes(out, "train")
    sources = {
        o.c2f.extra["source"]["image"]
        for s in scenes
        for fr in records.read_scene_labels(s)
        for o in fr.objects
    }
    assert len(scenes) == 3 and not any(name in s for s in sources)
    _assert_nowhere(out, secret[1])


def test_pascal3d_list_entry_and_cad_model_outside_the_release(tmp_path, secret, capsys):
    """An image list naming an annotation out of Annotations/<cls>_<subset>/ skips that image
    (the warning names the list); a CAD model symlinked out of CAD/<cls>/ is ignored."""
    root, out = tmp_path / "PASCAL3D+", tmp_path / "ds"
    F.build_pascal3d(root)
    # An annotation outside the release naming an image inside it (its labels must not come in).
    good = root / "Annotations" / "car_imagenet" / "n02958343_centre.mat"
    evil = tmp_path / "private" / "evil.mat"
    shutil.copyfile(good, evil)
    lst = root / "Image_sets" / "car_imagenet_train.txt"
    lst.write_text(lst.read_text() + "../../../private/evil\n")
    v, f = F.box_vertices("car", 1)
    outside_off = tmp_path / "private" / "03.off"
    outside_off.write_text(trimesh.Trimesh(v * 7.0, f, process=False).export(file_type="off"))
    (root / "CAD" / "car" / "03.off").symlink_to(outside_off)
    s = import_pascal3d(root, out, split="train")
    (bad,) = [p for p in s.skipped if "unsafe path" in p.reason]
    assert bad.path == str(lst) and "'../../../private/evil.mat'" in bad.reason
    (cad,) = [p for p in s.warnings if "unsafe path" in p.reason]
    assert cad.path.endswith("CAD/car/03.off") and "'03.off' resolves outside" in cad.reason
    assert s.written == 4
    info = records.read_dataset_info(out)
    assert 3003 not in info.models and not records.model_path(out, 3003).exists()
    annotations = [
        o.c2f.extra["source"]["annotation"]
        for sc in records.list_scenes(out, "train")
        for fr in records.read_scene_labels(sc)
        for o in fr.objects
    ]
    assert not any("evil" in a for a in annotations)
    capsys.readouterr()


def test_a_symlinked_release_folder_is_still_read(tmp_path, secret):
    """Symlinks of the layout's folders themselves (the root, Images/) are followed: only what
    a source file names, or a file in a folder, must stay inside its folder."""
    real = tmp_path / "disk" / "PASCAL3D+"
    F.build_pascal3d(real)
    shutil.move(real / "Images", tmp_path / "disk" / "Images")
    (real / "Images").symlink_to(tmp_path / "disk" / "Images")
    (tmp_path / "link").symlink_to(real)
    s = import_pascal3d(tmp_path / "link", tmp_path / "ds", split="val")
    assert (s.written, s.skipped) == (2, [])


# --------------------------------------------------------------------------- ObjectNet3D


@pytest.mark.parametrize("kind", KINDS)
def test_objectnet3d_record_filename_outside_the_images(kind, tmp_path, secret, capsys):
    root, out = tmp_path / "ObjectNet3D", tmp_path / "ds"
    name = "n00000001_2"
    crafted = {} if kind == "symlink" else {name: _crafted_name(kind, secret[0], root / "Images")}
    F.build_objectnet3d(root, filenames=crafted)
    if kind == "symlink":
        _symlink(root / "Images" / f"{name}.JPEG", secret[0])
    argv = ["objectnet3d", "--root", str(root), "--out", str(out), "--categories", "car,chair"]
    assert cli.main(argv) == 0
    _warned(capsys, f"{name}.mat", "unsafe path", repr(crafted.get(name, f"{name}.JPEG")))
    (scene,) = records.list_scenes(out, "train")  # the other image
    assert scene.name == "000000"
    _assert_nowhere(out, secret[1])


# --------------------------------------------------------------------------- OccludedPASCAL3D+


@pytest.mark.parametrize("kind", KINDS)
def test_occluded_pascal3d_image_outside_its_level_folder(kind, tmp_path, secret, capsys):
    """The occluded image is the PASCAL3D+ record's file name in images/<folder>/: crafted in
    the record (all three level folders of val1) or symlinked (one folder)."""
    p3d, occ, out = tmp_path / "PASCAL3D+", tmp_path / "Occluded", tmp_path / "ds"
    name = "n02958343_val1"
    level_dir = occ / "images" / "carFGL1_BGL1"
    crafted = {} if kind == "symlink" else {name: _crafted_name(kind, secret[0], level_dir)}
    masks = F.build_pascal3d(p3d, filenames=crafted)
    F.build_occluded(occ, p3d, masks)
    if kind == "symlink":
        _symlink(level_dir / f"{name}.JPEG", secret[0])
    s = import_occluded_pascal3d(occ, p3d, out)
    bad = [p for p in s.skipped if "unsafe path" in p.reason]
    assert len(bad) == (1 if kind == "symlink" else 3)
    assert all(p.path.endswith(f"{name}.mat") for p in bad)
    assert all(repr(crafted.get(name, f"{name}.JPEG")) in p.reason for p in bad)
    assert s.written == 4 - len(bad)  # val2 (and val1's other levels when symlinked)
    _assert_nowhere(out, secret[1])
    capsys.readouterr()


def test_occluded_pascal3d_annotation_symlinked_out_of_its_folder(tmp_path, secret):
    p3d, occ, out = tmp_path / "PASCAL3D+", tmp_path / "Occluded", tmp_path / "ds"
    F.build_occluded(occ, p3d, F.build_pascal3d(p3d))
    npz = occ / "annotations" / "carFGL2_BGL2" / "n02958343_val1.npz"
    outside = tmp_path / "private" / "ann.npz"
    np.savez(
        outside,
        source="n02958343_val1.JPEG",
        mask=np.ones((72, 96), np.uint8),
        occluder_mask=np.zeros((72, 96), bool),
    )
    _symlink(npz, outside)
    s = import_occluded_pascal3d(occ, p3d, out)
    (bad,) = s.skipped
    assert bad.path == str(npz) and "'n02958343_val1.npz' resolves outside" in bad.reason
    assert s.written == 3


# --------------------------------------------------------------------------- BOP


def _bop(tmp_path: Path) -> Path:
    """A BOP source with scene 3 (both boxes) and scene 4 (box 1 only)."""
    root = tmp_path / "bop"
    F.build_bop(root, scenes={3: (1, 2), 4: (1,)})
    return root


@pytest.mark.parametrize(
    "planted",
    [
        "test/000003/rgb/000000.png",
        "test/000003/mask_visib/000000_000001.png",
        "test/000003/scene_gt_info.json",
        "test/000003",
    ],
)
def test_bop_scene_file_outside_its_scene(planted, tmp_path, secret, capsys):
    """BOP files name no paths (ids are integers), so only links can lead out: a scene file
    or a scene folder resolving outside skips the scene, naming it and the path."""
    root, out = _bop(tmp_path), tmp_path / "ds"
    link = root / planted
    if planted == "test/000003":  # a whole scene folder: the secret as its image
        elsewhere = tmp_path / "private" / "000003"
        shutil.copytree(link, elsewhere)
        shutil.copyfile(secret[0], elsewhere / "rgb" / "000000.png")
        shutil.rmtree(link)
    else:
        elsewhere = secret[0]
        if planted.endswith(".json"):  # the secret must parse to be read as labels
            elsewhere = tmp_path / "private" / "info.json"
            shutil.copyfile(link, elsewhere)
    _symlink(link, elsewhere)
    argv = ["bop", "--root", str(root), "--out", str(out), "--split", "test",
            "--category-map", "1=box", "--with-depth"]  # fmt: skip
    assert cli.main(argv) == 0
    scene = root / "test" / "000003"
    rel = Path(planted).relative_to("test/000003") if planted != "test/000003" else "000003"
    _warned(capsys, f"skipped {scene}: unsafe path", f"{str(rel)!r} resolves outside")
    assert [p.name for p in records.list_scenes(out, "test")] == ["000004"]
    _assert_nowhere(out, secret[1])


def test_bop_model_files_outside_the_models_folder(tmp_path, secret, capsys):
    """A model symlinked out of models/ is not imported (scenes showing it are skipped); a
    texture beside a model symlinked out is not copied; models_info.json out is bad input."""
    root, out = _bop(tmp_path), tmp_path / "ds"
    mesh = trimesh.creation.box(extents=(11.0, 22.0, 33.0))
    outside_ply = tmp_path / "private" / "secret.ply"
    outside_ply.write_bytes(mesh.export(file_type="ply"))
    _symlink(root / "models" / "obj_000002.ply", outside_ply)
    _symlink(root / "models" / "obj_000001.png", secret[0])
    s = import_bop(root, out, split="test", category_map={1: "box"})
    (model,) = [p for p in s.skipped if "model of obj_id 2" in p.reason]
    assert model.path.endswith("models_info.json") and "'obj_000002.ply'" in model.reason
    (texture,) = s.warnings
    assert texture.path.endswith("obj_000001.png") and "not copied" in texture.reason
    (scene,) = [p for p in s.skipped if p.path.endswith("000003")]  # shows box 2
    assert s.written == 1  # scene 4: box 1 only
    info = records.read_dataset_info(out)
    assert set(info.models) == {1} and sorted(p.name for p in (out / "models").iterdir()) == [
        "models_info.json",
        "obj_000001.ply",
    ]
    _assert_nowhere(out, secret[1])
    _assert_nowhere(out, outside_ply.read_bytes())
    info_json = root / "models" / "models_info.json"
    elsewhere = tmp_path / "private" / "models_info.json"
    shutil.copyfile(info_json, elsewhere)
    _symlink(info_json, elsewhere)
    argv = ["bop", "--root", str(root), "--out", str(tmp_path / "o2"), "--split", "test",
            "--category-map", "1=box"]  # fmt: skip
    capsys.readouterr()
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert "'models_info.json' resolves outside" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "o2").exists()
