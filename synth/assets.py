"""The image files a scene can draw its lighting and backdrop from: the HDRIs bundled with bpy
(found without importing it) or in a user folder, and the backdrop photos (scikit-image's
built-in ones, or a folder's), with the stable train / test halves of `backdrop_subset`.

bpy-free and light (no numpy at import): `synth.config` checks its `hdris` and `backdrops`
folders with these, `synth.sampler` draws from them; `check_user_assets` decodes every user
asset (HDRIs, backdrops, textures, meshes) before a run writes anything, the images through
`datasets.user_assets` (the one decoder, shared with `c2f augment` and `c2f occlude`).
"""

from __future__ import annotations

import importlib.util
import zlib
from collections.abc import Iterable, Mapping
from functools import lru_cache
from pathlib import Path
from typing import Any

from datasets.user_assets import check_image_files, image_files, unreadable_image

__all__ = [
    "BACKDROP_SUFFIXES",
    "check_user_assets",
    "unreadable_image",
    "unreadable_mesh",
    "user_mesh_files",
    "BUILTIN_BACKDROPS",
    "HDRI_SUFFIXES",
    "backdrop_images",
    "bundled_hdris",
    "user_hdris",
]

#: scikit-image's bundled photographs (skimage.data, no download; none shows a car) used as
#: built-in backdrops, in two disjoint halves for `backdrop_subset`
BUILTIN_BACKDROPS: dict[str, tuple[str, ...]] = {
    "train": ("astronaut", "camera", "chelsea", "coffee", "coins"),
    "test": ("clock", "hubble_deep_field", "moon", "rocket", "stereo_motorcycle"),
}
HDRI_SUFFIXES = (".exr", ".hdr")
BACKDROP_SUFFIXES = (".jpg", ".jpeg", ".png")


def bundled_hdris() -> list[str]:
    """The CC0 HDRIs shipped inside the bpy wheel (found without importing bpy)."""
    spec = importlib.util.find_spec("bpy")
    if spec is None or spec.origin is None:
        return []
    root = Path(spec.origin).parent
    return sorted(str(p) for p in root.glob("*/datafiles/studiolights/world/*.exr"))


@lru_cache(maxsize=16)
def user_hdris(folder: str) -> tuple[str, ...]:
    """The .exr / .hdr files under `folder` (recursive, sorted by relative path)."""
    root = Path(folder)
    files = [p for p in root.rglob("*") if p.suffix.lower() in HDRI_SUFFIXES and p.is_file()]
    return tuple(str(p) for p in sorted(files, key=lambda p: p.relative_to(root).as_posix()))


@lru_cache(maxsize=16)
def backdrop_images(source: str, subset: str = "all") -> tuple[str, ...]:
    """Backdrop images: "builtin" -> "skimage:NAME" of BUILTIN_BACKDROPS, or the .jpg / .png
    files under a folder (recursive, sorted); subset train / test: the built-in halves, or
    for a folder the files whose relative path's CRC-32 is even / odd (stable as files are
    added)."""
    if source == "builtin":
        names = BUILTIN_BACKDROPS.get(subset) or sorted(sum(BUILTIN_BACKDROPS.values(), ()))
        return tuple(f"skimage:{n}" for n in names)
    root = Path(source)
    files = sorted(
        (p for p in root.rglob("*") if p.suffix.lower() in BACKDROP_SUFFIXES and p.is_file()),
        key=lambda p: p.relative_to(root).as_posix(),
    )
    if subset != "all":
        parity = 0 if subset == "train" else 1
        files = [
            p for p in files if zlib.crc32(p.relative_to(root).as_posix().encode()) % 2 == parity
        ]
    return tuple(str(p) for p in files)


def unreadable_mesh(path: str | Path, category: str, settings: Any = None) -> str | None:
    """Why the user mesh file at `path` cannot be used, or None when it can: read as the pool
    reads it (`synth.objects.load_user_instance`, the one loader: trimesh, triangles, finite
    and not all coincident vertices) and not degenerate (its triangles cover some area: a
    mesh of zero-area faces renders as nothing). `settings`: its MeshSettings (None: the
    identity)."""
    from synth.objects import load_user_instance

    try:
        instance = load_user_instance(path, category, settings)
    except ValueError as exc:
        # load_user_instance names the file first; the caller names it once
        return " ".join(str(exc).removeprefix(f"{path}: ").split())[:160]
    if not float(instance.mesh.area) > 0.0:
        return "degenerate: its triangles have no area"
    return None


def user_mesh_files(meshes: str, categories: Iterable[str]) -> list[tuple[str, Path]]:
    """(category, file) of every mesh file the pool reads from a `meshes` folder for
    `categories`: `<meshes>/<category>/*{MESH_SUFFIXES}` (synth.objects.list_user_meshes) of
    each category that has a folder (one without falls back to built-in shapes)."""
    from synth.objects import list_user_meshes

    out = []
    for category in dict.fromkeys(categories):
        if (Path(meshes) / category).is_dir():
            try:
                files = list_user_meshes(meshes, category, allow_unknown=True)
            except ValueError:  # an empty folder: the pool's own error names it
                continue
            out += [(category, f) for f in files]
    return out


def check_user_assets(
    hdris: str | None,
    backdrops: str | None,
    textures: str | None = None,
    meshes: str | None = None,
    categories: Iterable[str] = (),
    mesh_settings: Mapping[str, Mapping[str, Any]] | None = None,
) -> None:
    """Every user asset file decodes, checked once in the parent before anything is written:
    ValueError naming the config key and the first file that does not (the scenes draw from
    fixed lists, so a bad file is refused, not skipped). HDRIs, backdrops and textures
    (`datasets.user_assets.unreadable_image`); the meshes of `categories` in `meshes`
    (`unreadable_mesh`, each with its `mesh_settings` entry)."""
    check_image_files("hdris", user_hdris(hdris) if hdris else ())
    use_backdrops = backdrops and backdrops != "builtin"
    check_image_files("backdrops", backdrop_images(backdrops) if use_backdrops else ())
    check_image_files("textures", image_files(textures) if textures else [])
    if meshes:
        from synth.objects import MeshSettings

        settings = {c: MeshSettings(**d) for c, d in (mesh_settings or {}).items()}
        for category, f in user_mesh_files(meshes, categories):
            why = unreadable_mesh(f, category, settings.get(category))
            if why is not None:
                raise ValueError(f"meshes: {f}: {why}; fix or remove the file")
