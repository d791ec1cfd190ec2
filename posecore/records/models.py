"""DATASET/models/: model PLYs (BOP millimetres), models_info.json, and registering models
into an existing dataset under the lock of its shared files (`dataset_lock`)."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from posecore.conventions import METRES_PER_BOP_UNIT
from posecore.records.dataset_info import ModelInfo, read_dataset_info, write_dataset_info
from posecore.records.files import RecordError, atomic_write_bytes, atomic_write_json, read_json
from posecore.records.layout import model_path

__all__ = [
    "DATASET_LOCK",
    "dataset_lock",
    "model_info_from_vertices",
    "register_models",
    "write_model",
    "write_models_info",
]


def write_models_info(root: str | os.PathLike, models: dict[int, dict[str, float]]) -> None:
    """Write models/models_info.json (BOP: diameter, min_x.., size_x.. in millimetres)."""
    atomic_write_json(
        Path(root) / "models" / "models_info.json",
        {str(k): {kk: float(vv) for kk, vv in v.items()} for k, v in models.items()},
    )


def model_info_from_vertices(vertices: np.ndarray) -> dict[str, float]:
    """BOP models_info entry (millimetres) of a model's vertices (N, 3) in metres."""
    # trimesh and scipy are imported here, not at the top: `import posecore.records` (every
    # `c2f` process and Blender worker) would pay 0.3 s for them, and only model writing needs them.
    import trimesh
    from scipy.spatial.distance import pdist

    v = np.asarray(vertices, float) / METRES_PER_BOP_UNIT
    lo, hi = v.min(0), v.max(0)
    # The diameter (largest pairwise distance) is attained between convex-hull vertices.
    hull = trimesh.convex.hull_points(v) if len(v) > 4 else v
    d = float(pdist(hull).max()) if len(hull) > 1 else 0.0
    info = {"diameter": float(d)}
    for i, ax in enumerate("xyz"):
        info[f"min_{ax}"] = float(lo[i])
        info[f"size_{ax}"] = float(hi[i] - lo[i])
    return info


def write_model(
    root: str | os.PathLike, obj_id: int, vertices: np.ndarray, faces: np.ndarray
) -> None:
    """Write a model PLY in BOP millimetres, atomically. vertices (N, 3) metres, faces (F, 3)."""
    import trimesh  # here, not at the top: see model_info_from_vertices

    mesh = trimesh.Trimesh(np.asarray(vertices, float) / METRES_PER_BOP_UNIT, faces, process=False)
    data = mesh.export(file_type="ply")  # binary PLY: bytes
    assert isinstance(data, bytes)
    atomic_write_bytes(model_path(root, obj_id), data)


#: DATASET/<this>: the lock file of a dataset's shared header files (see dataset_lock)
DATASET_LOCK = ".c2f-dataset.lock"


@contextlib.contextmanager
def dataset_lock(root: str | os.PathLike) -> Iterator[None]:
    """Hold the exclusive lock of a dataset's shared files (dataset.json, models/): flock on
    DATASET/.c2f-dataset.lock, taken by every process that read-modify-writes them (c2f
    synth's header and its workers, on every shard and host of a job array; on a network file
    system it needs working flock, as NFS v4 has). Blocks until free; released at the end of
    the block or when the process dies. The writers of those files hold it, so a temporary of
    their atomic writes found while it is held was left by a killed writer: it is removed."""
    import fcntl  # POSIX only, as is c2f synth

    root = Path(root)
    fd = os.open(root / DATASET_LOCK, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        for p in [*root.glob(".dataset.json.*.tmp"), *(root / "models").glob(".*.tmp")]:
            with contextlib.suppress(OSError):
                p.unlink()
        yield
    finally:
        os.close(fd)  # releases the lock


def register_models(
    root: str | os.PathLike, models: dict[int, tuple[ModelInfo, np.ndarray, np.ndarray]]
) -> None:
    """Add models to an existing dataset: {obj_id: (ModelInfo, vertices (N, 3) metres, faces
    (F, 3))} become models/obj_<id>.ply, models_info.json entries and dataset.json `models`
    entries, written in that order (atomically each) in one read-modify-write under
    dataset_lock, so processes registering into one dataset at once lose nothing. An obj_id
    already there is written again (a deterministic writer gives the same content). Both JSON
    files are written sorted by obj_id: the result does not depend on the order of calls."""
    if not models:
        return
    root = Path(root)
    with dataset_lock(root):
        info = read_dataset_info(root)
        path = root / "models" / "models_info.json"
        table = read_json(path) if path.is_file() else {}
        if not isinstance(table, dict) or not all(str(k).isdigit() for k in table):
            raise RecordError(f"{path}: expected an object keyed by obj_id")
        for obj_id, (model, vertices, faces) in sorted(models.items()):
            if model.category not in info.categories:
                raise ValueError(f"models[{obj_id}].category: {model.category!r} not in dataset")
            write_model(root, obj_id, vertices, faces)
            table[str(int(obj_id))] = model_info_from_vertices(vertices)
            info.models[int(obj_id)] = model
        write_models_info(root, {int(k): table[k] for k in sorted(table, key=int)})
        info.models = dict(sorted(info.models.items()))
        write_dataset_info(root, info)
