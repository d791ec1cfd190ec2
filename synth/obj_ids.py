"""The obj_ids of scaled instances (docs/design.md "Dataset format"): an object rendered as a
scaled copy of its pool model gets a model of its own under an id derived from its split,
scene and spec gt_id. bpy-free; used by `synth.pipeline` (the pool must stay below the base)
and by the worker that registers those models (`synth.blender.worker`).
"""

from __future__ import annotations

from posecore.records import DatasetInfo

__all__ = [
    "SCALED_OBJ_ID_BASE",
    "SCALED_PER_SCENE",
    "SCALED_SPLIT_STRIDE",
    "scaled_obj_id",
    "split_index",
]

#: obj_ids of scaled instances: an object rendered as a scaled copy of its pool model (a
#: resized occluder) gets a model of its own, that scaled mesh, under the obj_id
#: SCALED_OBJ_ID_BASE + split index * SCALED_SPLIT_STRIDE + scene_id * SCALED_PER_SCENE + the
#: object's gt_id in the scene spec (unique within a scene, a ladder's several images
#: included); the split index is the split's place in dataset.json generator.splits (the order
#: the splits were added in). Deterministic, and unique across workers, shards and splits; pool
#: obj_ids (1, 2, ...) stay below the base.
SCALED_OBJ_ID_BASE = 1_000_000
SCALED_SPLIT_STRIDE = 1_000_000_000
SCALED_PER_SCENE = 1000


def scaled_obj_id(split_index: int, scene_id: int, gt_id: int) -> int:
    """The obj_id of the scaled instance `gt_id` (spec gt_id) of a scene (see
    SCALED_OBJ_ID_BASE); ValueError beyond 1000 objects per scene or 10^6 scenes per split."""
    if not 0 <= gt_id < SCALED_PER_SCENE:
        raise ValueError(f"gt_id {gt_id}: scaled instances need < {SCALED_PER_SCENE} per scene")
    if not 0 <= scene_id < SCALED_SPLIT_STRIDE // SCALED_PER_SCENE:
        raise ValueError(f"scene_id {scene_id}: scaled instances need < 10^6 scenes per split")
    return (
        SCALED_OBJ_ID_BASE + split_index * SCALED_SPLIT_STRIDE + scene_id * SCALED_PER_SCENE + gt_id
    )


def split_index(info: DatasetInfo, split: str) -> int:
    """The place of `split` in dataset.json generator.splits (see scaled_obj_id)."""
    splits = list(info.generator.get("splits", {}))
    if split not in splits:
        raise ValueError(f"dataset.json: generator.splits has no split {split!r}")
    return splits.index(split)
