"""Class 4 of issue #27: corrupt user asset files. Every user asset is decoded before anything
is written and a bad one is refused, naming the key or argument and the file: in `c2f synth`
(synth.assets.check_user_assets) HDRIs (`hdris`), backdrop photos (`backdrops`), textures
(`textures`) and meshes (`meshes`, also empty and degenerate ones), where Blender would have
rendered a magenta placeholder, grey rows or nothing; `c2f augment --textures` and `c2f
occlude --occluders` (datasets.user_assets), exit 2, one line, inputs unchanged."""

from __future__ import annotations

import re

import numpy as np
import pytest
from PIL import Image

from synth.assets import check_user_assets, unreadable_image, unreadable_mesh


def _exr(path, h=8, w=16):
    import OpenEXR

    rgb = np.ones((h, w, 3), np.float32)
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    with OpenEXR.File(header, {"RGB": rgb}) as f:
        f.write(str(path))


def _png(path):
    Image.new("RGB", (64, 48), (10, 200, 30)).save(path)


def _truncate(path):
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


ROWS = [  # (config key, file name, how to spoil it)
    ("hdris", "garbage.exr", lambda p: p.write_bytes(b"not an exr at all" * 10)),
    ("hdris", "cut.exr", lambda p: (_exr(p), _truncate(p))),
    ("hdris", "garbage.hdr", lambda p: p.write_bytes(b"#?RADIANCE\ngarbage")),
    ("backdrops", "cut.png", lambda p: (_png(p), _truncate(p))),
    ("backdrops", "garbage.jpg", lambda p: p.write_bytes(b"\xff\xd8\xff garbage")),
    ("backdrops", "empty.png", lambda p: p.write_bytes(b"")),
    # a truncated JPEG: OpenCV (and so a render) would fill its missing rows with grey
    ("textures", "cut.jpg", lambda p: (_jpg(p), _truncate(p))),
]


@pytest.mark.parametrize(("key", "name", "spoil"), ROWS, ids=[r[1] for r in ROWS])
def test_a_corrupt_user_asset_is_refused_before_anything_is_written(tmp_path, refused, key,
                                                                    name, spoil):  # fmt: skip
    folder = tmp_path / key
    folder.mkdir()
    if key == "hdris":
        _exr(folder / "good.exr")
    else:
        _png(folder / "good.png")
    spoil(folder / name)
    config = tmp_path / "c.yaml"
    config.write_text(f"{key}: {folder}\n")
    argv = ["synth", "--config", config, "--out", tmp_path / "out", "--scenes", "1"]
    refused(argv, 2, rf"{key}: \S+/{name}: cannot decode", tmp_path)


def test_a_degenerate_user_mesh_is_refused_by_c2f_synth(tmp_path, refused):
    """The command passes the config's meshes to the parent's check: a flat mesh (triangles of
    no area) would render nothing."""
    (tmp_path / "m" / "car").mkdir(parents=True)
    (tmp_path / "m" / "car" / "good.obj").write_text(_TETRA)
    (tmp_path / "m" / "car" / "flat.obj").write_text("v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n")
    config = tmp_path / "c.yaml"
    config.write_text(f"meshes: {tmp_path / 'm'}\ncategories: [car]\n")
    argv = ["synth", "--config", config, "--out", tmp_path / "out", "--scenes", "1"]
    refused(argv, 2, r"meshes: \S+/car/flat.obj: ", tmp_path)


def test_good_assets_pass(tmp_path):
    (tmp_path / "h").mkdir()
    (tmp_path / "b").mkdir()
    _exr(tmp_path / "h" / "a.exr")
    _png(tmp_path / "b" / "a.png")
    assert unreadable_image(tmp_path / "h" / "a.exr") is None
    check_user_assets(str(tmp_path / "h"), str(tmp_path / "b"))
    check_user_assets(None, "builtin")


def _jpg(path):
    Image.new("RGB", (64, 48), (200, 30, 10)).save(path, quality=90)


def _rgba(path):
    im = Image.new("RGBA", (40, 30), (0, 0, 0, 0))
    im.paste((250, 250, 0, 255), (5, 5, 35, 25))
    im.save(path)


#: (the command's argument, file name, how to spoil it); each folder also holds a good file.
CLI_ROWS = [
    ("--textures", "cut.jpg", lambda p: (_jpg(p), _truncate(p))),
    ("--textures", "garbage.png", lambda p: p.write_bytes(b"\x89PNG\r\n garbage")),
    ("--textures", "empty.jpeg", lambda p: p.write_bytes(b"")),
    ("--occluders", "cut.png", lambda p: (_rgba(p), _truncate(p))),
    ("--occluders", "garbage.png", lambda p: p.write_bytes(b"not a png")),
]


@pytest.mark.parametrize(
    ("arg", "name", "spoil"), CLI_ROWS, ids=[f"{r[0]}-{r[1]}" for r in CLI_ROWS]
)
def test_a_corrupt_user_image_is_refused_by_augment_and_occlude(
    hardening_inputs, tmp_path, refused, arg, name, spoil
):
    folder = tmp_path / "assets"
    folder.mkdir()
    (_jpg if arg == "--textures" else _rgba)(folder / "good.png")
    spoil(folder / name)
    ds = hardening_inputs["DS"]
    command = ["augment", "--scales", "1"] if arg == "--textures" else ["occlude", "--level", "1"]
    argv = [*command, "--in", ds, "--out", tmp_path / "out", arg, folder, "--quiet"]
    refused(argv, 2, rf"{arg}: \S+/{name}: cannot decode", ds, folder)
    assert not (tmp_path / "out").exists()


_TETRA = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n"

#: (synth config key, file, content, what the refusal says); the folder also holds a good mesh.
SYNTH_ROWS = [
    ("textures", "cut.jpg", lambda p: (_jpg(p), _truncate(p)), "cannot decode"),
    ("textures", "garbage.png", lambda p: p.write_bytes(b"garbage"), "cannot decode"),
    ("meshes", "garbage.ply", lambda p: p.write_bytes(b"ply\n\x00\xff garbage"), "trimesh"),
    ("meshes", "points.obj", lambda p: p.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n"), "triangles"),
    (
        "meshes",
        "flat.obj",
        lambda p: p.write_text("v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n"),
        "no area",
    ),  # fmt: skip
    (
        "meshes",
        "dot.obj",
        lambda p: p.write_text("v 1 1 1\nv 1 1 1\nv 1 1 1\nf 1 2 3\n"),
        "coincide",
    ),  # fmt: skip
    ("meshes", "empty.stl", lambda p: p.write_bytes(b""), "trimesh|triangles"),
]


@pytest.mark.parametrize(("key", "name", "spoil", "why"), SYNTH_ROWS,
                         ids=[f"{r[0]}-{r[1]}" for r in SYNTH_ROWS])  # fmt: skip
def test_a_corrupt_synth_texture_or_mesh_is_refused_naming_key_and_file(tmp_path, key, name,
                                                                        spoil, why):  # fmt: skip
    """synth.assets.check_user_assets, the parent's check before anything is written (called
    with the config's textures, meshes, categories and mesh_settings)."""
    if key == "textures":
        folder = tmp_path / "tex"
        folder.mkdir()
        _jpg(folder / "good.jpg")
        spoil(folder / name)
        kwargs = {"textures": str(folder)}
        path = folder / name
    else:
        folder = tmp_path / "meshes"
        (folder / "car").mkdir(parents=True)
        (folder / "car" / "good.obj").write_text(_TETRA)
        path = folder / "car" / name
        spoil(path)
        kwargs = {"meshes": str(folder), "categories": ["car", "chair"]}  # chair: no folder
    with pytest.raises(ValueError, match=rf"^{key}: {re.escape(str(path))}: .*({why})") as exc:
        check_user_assets(None, "builtin", **kwargs)
    assert "\n" not in str(exc.value)


def test_good_textures_and_meshes_pass(tmp_path):
    (tmp_path / "tex" / "a").mkdir(parents=True)
    _jpg(tmp_path / "tex" / "a" / "x.jpg")
    _png(tmp_path / "tex" / "y.png")
    for c in ("car", "chair"):
        (tmp_path / "m" / c).mkdir(parents=True)
    (tmp_path / "m" / "car" / "t.obj").write_text(_TETRA)
    (tmp_path / "m" / "chair" / "junk.obj").write_text("garbage")
    assert unreadable_mesh(tmp_path / "m" / "car" / "t.obj", "car") is None
    # only the categories the pool reads are checked (chair is not one here)
    check_user_assets(None, None, str(tmp_path / "tex"), str(tmp_path / "m"), ["car", "bus"],
                      {"car": {"up_axis": "+y", "front_axis": "+z"}})  # fmt: skip
    with pytest.raises(ValueError, match=r"^meshes: \S+/chair/junk.obj: "):
        check_user_assets(None, None, None, str(tmp_path / "m"), ["car", "chair"])
