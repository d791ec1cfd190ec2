"""Class 4 of issue #27: corrupt user asset files in `c2f synth`. Every user HDRI (`hdris`)
and backdrop photo (`backdrops`) is decoded in the parent before anything is written
(synth.assets.check_user_assets); one that does not decode is refused, exit 2, one line
naming the config key and the file, where Blender would have rendered a magenta placeholder.
(Unreadable user meshes are skipped with a warning by the pool; unreadable textures by
posecore.textures.TextureSource.)"""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from synth.assets import check_user_assets, unreadable_image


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


def test_good_assets_pass(tmp_path):
    (tmp_path / "h").mkdir()
    (tmp_path / "b").mkdir()
    _exr(tmp_path / "h" / "a.exr")
    _png(tmp_path / "b" / "a.png")
    assert unreadable_image(tmp_path / "h" / "a.exr") is None
    check_user_assets(str(tmp_path / "h"), str(tmp_path / "b"))
    check_user_assets(None, "builtin")
