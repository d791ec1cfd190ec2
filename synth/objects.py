"""Object instances for scenes: the `Instance` record, user meshes from disk, and the vertex
helpers that give a category's cuboid (docs/method.md section 2).

Every instance lives in the canonical object frame of its category (docs/design.md,
"Conventions"): origin at the bounding-box centre, z up, the object's front toward -y (a camera
on the -y axis looking toward +y sees the front), x completing a right-handed frame. Lengths are
metres. The procedural instances come from `synth.shapes.make_instance`; this module reads the
user's meshes and maps their axes onto ours.

bpy-free: numpy and trimesh only.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from posecore.checks import as_array
from posecore.pascal3d import PASCAL3D_CATEGORIES

__all__ = [
    "AXES",
    "CATEGORIES",
    "MATERIAL_KINDS",
    "MESH_SUFFIXES",
    "Instance",
    "MeshSettings",
    "SkippedMesh",
    "UserMeshes",
    "axes_rotation",
    "instance_surface_points",
    "instance_vertices",
    "list_user_meshes",
    "load_user_instance",
    "load_user_mesh",
    "load_user_meshes",
]

CATEGORIES = PASCAL3D_CATEGORIES  # one definition, in posecore.pascal3d

# Material hints per part, for the renderer to pick a shader family (roughness, metalness,
# transmission, emission). "generic" is used where nothing is known (user meshes).
MATERIAL_KINDS: tuple[str, ...] = (
    "paint",  # glossy coloured coat (car body, bicycle frame)
    "plastic",
    "metal",
    "rubber",  # tyres: dark, rough
    "glass",  # windows, bottles: dark or transmissive
    "light",  # lamps: may be emissive
    "screen",  # a display: dark, glossy
    "wood",
    "fabric",
    "leather",
    "paper",  # labels
    "generic",
)

# File suffixes read from a category folder (anything trimesh.load reads; matched case-blind).
MESH_SUFFIXES: tuple[str, ...] = (".obj", ".ply", ".glb", ".gltf", ".off", ".stl")

# Signed axis names accepted by MeshSettings.
AXES: dict[str, tuple[float, float, float]] = {
    "+x": (1.0, 0.0, 0.0),
    "-x": (-1.0, 0.0, 0.0),
    "+y": (0.0, 1.0, 0.0),
    "-y": (0.0, -1.0, 0.0),
    "+z": (0.0, 0.0, 1.0),
    "-z": (0.0, 0.0, -1.0),
}


@dataclass(frozen=True, eq=False)
class Instance:
    """One object model of a category, in the category's object frame (metres).

    Attributes:
        category: one of CATEGORIES (or a user category where allowed).
        name: unique within the category, stable for a given source (procedural: variant and
            seed; user mesh: the file name).
        mesh: the triangle mesh; faces wound counter-clockwise seen from outside wherever the
            source allows (procedural parts are closed primitives and convex hulls).
        part_ids: (F,) int64, for each face of `mesh` an index into `part_names`.
        part_names: one name per part (a material slot for the renderer), e.g. "tyre".
        part_materials: (P,) one of MATERIAL_KINDS per part: a shader hint.
        part_colors: (P, 3) float64 base colour per part, sRGB in [0, 1].
        variant: the sub-type within the category ("sedan", "office", ...; "user" for files).
    """

    category: str
    name: str
    mesh: trimesh.Trimesh
    part_ids: np.ndarray
    part_names: tuple[str, ...]
    part_materials: tuple[str, ...]
    part_colors: np.ndarray
    variant: str = ""

    def __post_init__(self) -> None:
        n_faces = len(self.mesh.faces)
        n_parts = len(self.part_names)
        ids = np.asarray(self.part_ids)
        if ids.shape != (n_faces,):
            raise ValueError(f"part_ids: expected shape ({n_faces},), got {ids.shape}")
        if n_faces and (ids.min() < 0 or ids.max() >= n_parts):
            raise ValueError(
                f"part_ids: expected values in [0, {n_parts}), got [{ids.min()}, {ids.max()}]"
            )
        if len(self.part_materials) != n_parts:
            raise ValueError(
                f"part_materials: expected {n_parts} entries, got {len(self.part_materials)}"
            )
        bad = [m for m in self.part_materials if m not in MATERIAL_KINDS]
        if bad:
            raise ValueError(f"part_materials: unknown kinds {bad}; expected {MATERIAL_KINDS}")
        as_array(self.part_colors, "part_colors", (n_parts, 3))

    @property
    def extents(self) -> np.ndarray:
        """(3,) bounding-box side lengths along x, y, z (metres)."""
        return np.asarray(self.mesh.extents, dtype=np.float64)

    def part_faces(self, part: str) -> np.ndarray:
        """(K,) indices of the faces of part `part` (empty if the part has no faces)."""
        if part not in self.part_names:
            raise ValueError(f"part: expected one of {self.part_names}, got {part!r}")
        return np.flatnonzero(self.part_ids == self.part_names.index(part))

    def part_vertices(self, part: str) -> np.ndarray:
        """(K, 3) the vertices used by the faces of part `part` (metres, object frame)."""
        faces = self.mesh.faces[self.part_faces(part)]
        return np.asarray(self.mesh.vertices)[np.unique(faces)]


# ---------------------------------------------------------------------------------------------
# User meshes


@dataclass(frozen=True)
class MeshSettings:
    """How a category's files map onto the object frame (z up, front -y, metres).

    Attributes:
        up_axis: the file's axis that points up ("+x", "-x", "+y", "-y", "+z", "-z").
        front_axis: the file's axis that points out of the object's front (toward a camera
            that sees the front); must be perpendicular to `up_axis`.
        scale: metres per file unit (0.001 for millimetre files). Must stay 1.0 when
            `target_size` is given.
        target_size: if given, each mesh is scaled uniformly so that its largest bounding-box
            side is `target_size` metres (use it for unit-normalised models).
        recentre: move the bounding-box centre to the origin (the object frame's definition);
            False keeps the file's origin (e.g. to match annotations made against that origin).

    The default is the identity mapping. That fits PASCAL3D+'s CAD folder (`CAD/<category>/
    NN.off`): its models are z up, and the PASCAL3D+ camera at azimuth 0 sits on the -y axis
    and sees the front, so their front is -y already (docs/method.md section 4). Their units are
    normalised (a car is about 0.9 units long), not metres: pass e.g. `target_size=4.5` for
    cars, or the metres-per-unit `scale` you want. glTF files (.glb) are usually y up with
    the front toward +z: `MeshSettings(up_axis="+y", front_axis="+z")`.
    """

    up_axis: str = "+z"
    front_axis: str = "-y"
    scale: float = 1.0
    target_size: float | None = None
    recentre: bool = True

    def __post_init__(self) -> None:
        for field_name in ("up_axis", "front_axis"):
            value = getattr(self, field_name)
            if value not in AXES:
                raise ValueError(f"{field_name}: expected one of {tuple(AXES)}, got {value!r}")
        if self.up_axis[1] == self.front_axis[1]:
            raise ValueError(
                f"front_axis: expected an axis perpendicular to up_axis {self.up_axis!r}, "
                f"got {self.front_axis!r}"
            )
        if not (math.isfinite(self.scale) and self.scale > 0):
            raise ValueError(f"scale: expected a finite value > 0, got {self.scale!r}")
        if self.target_size is not None:
            if not (math.isfinite(self.target_size) and self.target_size > 0):
                raise ValueError(
                    f"target_size: expected a finite value > 0 or None, got {self.target_size!r}"
                )
            if self.scale != 1.0:
                raise ValueError(
                    f"scale: expected 1.0 when target_size is given (target_size sets the "
                    f"scale), got {self.scale!r}"
                )


def axes_rotation(up_axis: str, front_axis: str) -> np.ndarray:
    """(3, 3) the rotation obj_from_file taking the file's `up_axis` to +z and its
    `front_axis` to -y (x = y cross z, so the result is proper: det +1)."""
    settings = MeshSettings(up_axis=up_axis, front_axis=front_axis)  # validates the pair
    up = np.array(AXES[settings.up_axis])
    front = np.array(AXES[settings.front_axis])
    # Rows are our x, y, z axes written in file coordinates: z = up, y = -front, x = y x z.
    y = -front
    return np.stack([np.cross(y, up), y, up], axis=0)


@dataclass(frozen=True)
class SkippedMesh:
    """A file that could not be used: its path and why."""

    path: Path
    reason: str


class UserMeshes(dict[str, list[Instance]]):
    """{category: [Instance, ...]} read by `load_user_meshes`, plus `skipped`: the files left
    out (unreadable or empty), in reading order, and `missing`: {category: the folder looked
    for} of the requested categories without a folder (only with `missing_ok`)."""

    def __init__(
        self,
        instances: Mapping[str, list[Instance]],
        skipped: Sequence[SkippedMesh],
        missing: Mapping[str, Path] | None = None,
    ):
        super().__init__(instances)
        self.skipped: tuple[SkippedMesh, ...] = tuple(skipped)
        self.missing: dict[str, Path] = dict(missing or {})


def _scene_parts(loaded) -> list[tuple[str, trimesh.Trimesh]]:
    """(part name, mesh in the file's frame) for every triangle mesh in a trimesh.load result."""
    if isinstance(loaded, trimesh.Trimesh):
        return [("body", loaded)]
    if isinstance(loaded, trimesh.Scene):
        parts = []
        # One part per geometry (a scene node's transform placed into the file's frame); nodes
        # that instance the same geometry share its part, as they share its material.
        for node in sorted(loaded.graph.nodes_geometry):  # sorted: a stable part order
            transform, geom_name = loaded.graph[node]
            geom = loaded.geometry.get(geom_name)
            if isinstance(geom, trimesh.Trimesh) and len(geom.faces):
                parts.append((str(geom_name), geom.copy().apply_transform(transform)))
        return parts
    return []  # a point cloud or a path: nothing to render


def _read_mesh(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple[str, ...]]:
    """Vertices (V, 3), faces (F, 3), part ids (F,) and part names of a file, in file units and
    axes. Raises ValueError for anything unusable."""
    try:
        loaded = trimesh.load(path)
    except Exception as exc:  # a reader can raise anything on garbage bytes
        raise ValueError(f"trimesh could not read it ({type(exc).__name__}: {exc})") from exc
    parts = _scene_parts(loaded)
    if not parts:
        raise ValueError(f"no triangles in it (trimesh read a {type(loaded).__name__})")
    names: list[str] = []
    verts, faces, ids = [], [], []
    offset = 0
    for name, mesh in parts:
        if name not in names:
            names.append(name)
        v = np.asarray(mesh.vertices, dtype=np.float64)
        f = np.asarray(mesh.faces, dtype=np.int64)
        verts.append(v)
        faces.append(f + offset)
        ids.append(np.full(len(f), names.index(name), dtype=np.int64))
        offset += len(v)
    vertices = np.concatenate(verts, axis=0)
    if not np.all(np.isfinite(vertices)):
        raise ValueError("non-finite vertex coordinates")
    extent = vertices.max(axis=0) - vertices.min(axis=0)
    if not np.any(extent > 0):
        raise ValueError("all vertices coincide")
    return vertices, np.concatenate(faces, axis=0), np.concatenate(ids), tuple(names)


def _to_object_frame(vertices: np.ndarray, settings: MeshSettings) -> np.ndarray:
    """(V, 3) file vertices -> object-frame vertices in metres (rotate, scale, recentre)."""
    out = vertices @ axes_rotation(settings.up_axis, settings.front_axis).T
    if settings.target_size is not None:
        out = out * (settings.target_size / float(np.max(out.max(axis=0) - out.min(axis=0))))
    else:
        out = out * settings.scale
    if settings.recentre:
        out = out - (out.max(axis=0) + out.min(axis=0)) / 2.0
    return out


def _check_category(category: str, allow_unknown: bool, where) -> None:
    if not allow_unknown and category not in CATEGORIES:
        raise ValueError(
            f"category: {category!r} ({where}) is not a PASCAL3D+ category {CATEGORIES} "
            f"(pass allow_unknown=True to read it anyway)"
        )


def list_user_meshes(root, category: str, *, allow_unknown: bool = False) -> list[Path]:
    """The mesh files of one category, `root/<category>/*{MESH_SUFFIXES}`, sorted by name.

    Only lists (reads nothing): use `load_user_meshes` to skip unreadable files.

    Raises:
        ValueError: naming the path, for a category not in CATEGORIES (unless `allow_unknown`),
            a missing folder, or a folder without a single mesh file.
    """
    folder = Path(root) / category
    _check_category(category, allow_unknown, folder)
    if not folder.is_dir():
        raise ValueError(f"category: no folder for {category!r}: missing {folder}")
    files = sorted(p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in MESH_SUFFIXES)
    if not files:
        raise ValueError(f"category: no mesh file ({', '.join(MESH_SUFFIXES)}) in {folder}")
    return files


def load_user_instance(path, category: str, settings: MeshSettings | None = None) -> Instance:
    """Read one mesh file as an Instance in the object frame (metres), mapped by `settings`
    (default MeshSettings(): the identity). A scene's geometries become one mesh with one part
    per geometry; file materials and textures are dropped (the renderer assigns materials per
    part). The instance name is the file name.

    Raises:
        ValueError: naming the file, if trimesh cannot read it or it holds no usable triangles.
    """
    path = Path(path)
    settings = MeshSettings() if settings is None else settings
    if not isinstance(settings, MeshSettings):
        raise ValueError(f"settings: expected MeshSettings, got {type(settings).__name__}")
    try:
        vertices, faces, part_ids, part_names = _read_mesh(path)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from exc
    mesh = trimesh.Trimesh(_to_object_frame(vertices, settings), faces, process=False)
    n = len(part_names)
    return Instance(
        category=category,
        name=path.name,
        mesh=mesh,
        part_ids=part_ids,
        part_names=part_names,
        part_materials=("generic",) * n,
        part_colors=np.full((n, 3), 0.6),
        variant="user",
    )


def load_user_mesh(path, category: str, settings: MeshSettings | None = None) -> trimesh.Trimesh:
    """The mesh of `load_user_instance(path, category, settings)` (object frame, metres)."""
    return load_user_instance(path, category, settings).mesh


def load_user_meshes(
    root,
    settings: MeshSettings | Mapping[str, MeshSettings] | None = None,
    *,
    categories: Iterable[str] | None = None,
    allow_unknown: bool = False,
    missing_ok: bool = False,
) -> UserMeshes:
    """Read the user's meshes, one folder per category: `root/<category>/*.{obj,ply,glb,...}`.

    Every file trimesh reads is one Instance (see `load_user_instance`). Files are read in
    sorted name order, so the result is deterministic; other suffixes (.mtl, images) are
    ignored. A file that cannot be read, or holds no triangles, is skipped with a
    warnings.warn naming it and listed in the result's `skipped`.

    Args:
        root: the folder holding the category folders.
        settings: one MeshSettings for every category, or {category: MeshSettings} (categories
            not named get MeshSettings(), the identity mapping). Default: identity for all.
        categories: the categories to read (each folder must exist); default: every folder
            under `root`.
        allow_unknown: accept category names outside CATEGORIES.
        missing_ok: a requested category without a folder is left out of the result and
            listed in its `missing` (the caller falls back to built-in shapes) instead of
            being an error. A folder that exists is read as ever: without a readable mesh it
            is still an error.

    Returns:
        UserMeshes: {category: [Instance, ...]} with `.skipped` and `.missing`.

    Raises:
        ValueError: naming the path, for a missing `root` or category folder (unless
            `missing_ok`), a category not in CATEGORIES (unless `allow_unknown`), settings for
            a category that is not read (with `missing_ok`, one without a folder too: settings
            for it say a folder was meant), or a category folder without a single readable
            mesh.
    """
    root = Path(root)
    if not root.is_dir():
        raise ValueError(f"root: expected a folder of category folders, got missing {root}")
    if categories is None:
        names = sorted(p.name for p in root.iterdir() if p.is_dir())
        if not names:
            raise ValueError(f"root: expected category folders in {root}, found none")
    else:
        names = list(dict.fromkeys(categories))
        if not names:
            raise ValueError("categories: expected at least one category, got none")
    for category in names:
        _check_category(category, allow_unknown, root / category)
    missing: dict[str, Path] = {}
    if missing_ok:
        missing = {c: root / c for c in names if not (root / c).is_dir()}
        if isinstance(settings, Mapping) and set(settings) & set(missing):
            meant = sorted(set(settings) & set(missing))
            raise ValueError(
                f"settings: given for {meant}, which have no folder "
                f"({', '.join(str(missing[c]) for c in meant)})"
            )
        names = [c for c in names if c not in missing]
    if isinstance(settings, Mapping):
        extra = sorted(set(settings) - set(names))
        if extra:
            raise ValueError(f"settings: given for {extra}, which are not read from {root}")
        per_category = {c: settings.get(c, MeshSettings()) for c in names}
    else:
        per_category = {c: MeshSettings() if settings is None else settings for c in names}
    for c, s in per_category.items():
        if not isinstance(s, MeshSettings):
            raise ValueError(f"settings[{c!r}]: expected MeshSettings, got {type(s).__name__}")

    # List every folder before reading any file: a missing or empty folder fails fast.
    listing = {c: list_user_meshes(root, c, allow_unknown=allow_unknown) for c in names}
    out: dict[str, list[Instance]] = {}
    skipped: list[SkippedMesh] = []
    for category, files in listing.items():
        instances = []
        for path in files:
            try:
                instances.append(load_user_instance(path, category, per_category[category]))
            except ValueError as exc:
                skipped.append(SkippedMesh(path, str(exc)))
                warnings.warn(f"skipping mesh {exc}", stacklevel=2)
        if not instances:
            raise ValueError(
                f"category: no readable mesh in {root / category} ({len(files)} unreadable)"
            )
        out[category] = instances
    return UserMeshes(out, skipped, missing)


# ---------------------------------------------------------------------------------------------
# Vertices for the category cuboid


def instance_vertices(instances: Iterable[Instance]) -> list[np.ndarray]:
    """[(Ni, 3), ...] the object-frame vertices of each instance, for
    `posecore.cuboid.cuboid_bounds(instance_vertices(instances))`.

    Note that the 99% rule then weighs each part by its vertex count: a finely tessellated part
    (a tyre) counts more than a large flat one (a wing, 8 vertices). `instance_surface_points`
    weighs by area instead.
    """
    out = [np.asarray(inst.mesh.vertices, dtype=np.float64) for inst in instances]
    if not out:
        raise ValueError("instances: expected at least one instance, got none")
    return out


def instance_surface_points(
    instances: Iterable[Instance], n_per_instance: int = 2000, seed: int = 0
) -> list[np.ndarray]:
    """[(n_per_instance, 3), ...] points drawn uniformly by area on each instance's surface
    (object frame, metres), deterministic given `seed`; an area-weighted input for
    `posecore.cuboid.cuboid_bounds`, independent of how the meshes are tessellated."""
    if int(n_per_instance) != n_per_instance or n_per_instance < 1:
        raise ValueError(f"n_per_instance: expected an integer >= 1, got {n_per_instance!r}")
    rng = np.random.default_rng(seed)
    out = []
    for inst in instances:
        tri = np.asarray(inst.mesh.triangles, dtype=np.float64)  # (F, 3, 3)
        area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
        if not area.sum() > 0:
            raise ValueError(f"instances: {inst.category}/{inst.name} has zero surface area")
        face = rng.choice(len(tri), size=int(n_per_instance), p=area / area.sum())
        # Uniform barycentric sampling: fold (u, v) outside the triangle back inside.
        u, v = rng.random((2, int(n_per_instance)))
        flip = u + v > 1.0
        u[flip], v[flip] = 1.0 - u[flip], 1.0 - v[flip]
        t = tri[face]
        out.append(t[:, 0] + u[:, None] * (t[:, 1] - t[:, 0]) + v[:, None] * (t[:, 2] - t[:, 0]))
    if not out:
        raise ValueError("instances: expected at least one instance, got none")
    return out
