"""datasets.check_views without Blender: known pose errors between hand-made views, and which
scenes the check applies to (a multi-view c2f synth scene, another scene listing the same
objects in every view, never a ladder)."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np

from datasets import check_views
from posecore import se3
from posecore.records import C2FInfo, CameraRecord, FrameRecord, ObjectRecord

K = np.array([[100.0, 0, 50], [0, 100.0, 40], [0, 0, 1]])
WORLD_FROM_OBJ = [
    se3.make_transform(se3.rotation_about("z", 0.3), [0.2, -0.1, 0.4]),
    se3.make_transform(se3.rotation_about("x", 1.1), [-0.5, 0.3, 0.2]),
]


def _frames(n_views: int, extra: dict | None = None) -> list[FrameRecord]:
    frames = []
    for v in range(n_views):
        eye = [4.0 * np.cos(v), 4.0 * np.sin(v), 2.0]
        world_from_cam = se3.look_at(np.array(eye), np.zeros(3), up=(0.0, 0.0, 1.0))
        cam_from_world = se3.invert(world_from_cam)
        objs = [
            ObjectRecord(k + 1, cam_from_world @ T, c2f=C2FInfo("car", extra=dict(extra or {})))
            for k, T in enumerate(WORLD_FROM_OBJ)
        ]
        frames.append(FrameRecord(v, CameraRecord(K, 1.0, world_from_cam), objs))
    return frames


def _check(frames, generator) -> list:
    found: list = []
    checker = SimpleNamespace(
        info=SimpleNamespace(generator=generator),
        defect=lambda path, msg: found.append((Path(path).name, msg)),
    )
    check_views.check_scene(checker, Path("train/000000"), frames)
    return found


SYNTH = {"name": "c2f synth", "config": {"views_per_scene": 3}}


def test_known_errors():
    frames = _frames(3)
    errors = check_views.world_pose_errors(frames)
    assert sorted(errors) == [(1, 0), (1, 1), (2, 0), (2, 1)]
    assert max(max(e) for e in errors.values()) < 1e-14
    # turn object 1 of view 2 by 1e-4 rad about its own origin, move object 0 of view 1 by 2 mm
    fr = frames[2].objects[1]
    fr.cam_from_obj = fr.cam_from_obj @ se3.make_transform(se3.rotation_about("y", 1e-4), [0, 0, 0])
    o = frames[1].objects[0]
    o.cam_from_obj = o.cam_from_obj.copy()
    o.cam_from_obj[:3, 3] += o.cam_from_obj[:3, :3] @ [0.002, 0, 0]
    distance = float(np.linalg.norm(o.cam_from_obj[:3, 3]))
    errors = check_views.world_pose_errors(frames)
    np.testing.assert_allclose(errors[(2, 1)][0], 1e-4, rtol=1e-9)
    assert errors[(2, 1)][1] < 1e-14
    ref_dist = float(np.linalg.norm(_frames(1)[0].objects[0].cam_from_obj[:3, 3]))
    np.testing.assert_allclose(errors[(1, 0)][1], 0.002 / (1 + max(distance, ref_dist)), rtol=1e-6)
    found = _check(frames, SYNTH)
    assert [m.split(":")[0] for _, m in found] == ["[1][0]", "[2][1]"]
    assert all(name == "scene_gt.json" for name, _ in found)


def test_which_scenes_are_checked():
    moved = _frames(2)
    moved[1].objects[0].cam_from_obj = moved[1].objects[0].cam_from_obj @ se3.make_transform(
        np.eye(3), [0.01, 0, 0]
    )
    assert len(_check(moved, SYNTH)) == 1
    assert len(_check(moved, {"name": "bop"})) == 1  # same objects in every view: checked
    ladder = _frames(2, {"ladder": 0})
    ladder[1].objects[0].cam_from_obj = moved[1].objects[0].cam_from_obj
    assert _check(ladder, SYNTH) == []  # a ladder's images hold their own occluders
    other = _frames(2)
    other[1].objects[0].obj_id = 7
    other[1].objects[1].cam_from_obj = moved[1].objects[0].cam_from_obj
    assert _check(other, {"name": "bop"}) == []  # not known to be one world
    found = _check(other, SYNTH)  # a multi-view synth scene must list the same objects
    assert len(found) == 1 and "obj_ids [7, 2] differ" in found[0][1]
    assert _check(_frames(1), SYNTH) == []
