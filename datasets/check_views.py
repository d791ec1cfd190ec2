"""`c2f check` of multi-view scenes: the camera views of one scene agree on world poses.

A scene whose images carry world-to-camera poses (scene_camera.json `cam_R_w2c` / `cam_t_w2c`,
BOP's optional keys) shows one arranged world from several cameras. For every object labelled
in two or more of its images, its world pose

    world_from_obj = inverse(cam_from_world of the image) @ cam_from_obj of the image

(cam_from_obj from scene_gt.json, millimetres read as metres by posecore.records) must be the
same in every image: rotations within ROT_TOL radians of the first labelled image's, positions
within T_TOL times (1 + the object's distance from that image's camera) length units.

Which objects are the same: gt_id k in every image. So the check applies to

* a scene of a `c2f synth` dataset made with `views_per_scene` > 1 (generator.config): its
  images must list the same objects (obj_ids, in order), a scene that does not is a defect;
* any other scene whose images all carry cam_R_w2c and list the same obj_ids in the same
  order (BOP-PBR scenes, for instance); one whose lists differ is not checked;

and never to an occlusion ladder (objects carrying `ladder` in scene_gt_c2f.json), whose images
share one camera and each hold occluders of their own under the same gt_ids.

`check_scene` is called by datasets.check once per scene, with the checker whose report it
adds defects to; a defect names scene_gt.json, the image, the gt_id and the disagreement.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from posecore.records import FrameRecord

__all__ = ["ROT_TOL", "T_TOL", "check_scene", "is_multi_view_synth", "world_pose_errors"]

#: Largest allowed rotation (radians) between an object's world poses in two views. The poses
#: are written with full float precision (posecore.records: json repr), so the views of c2f
#: synth scenes agree to about 1e-15 (tests/datasets/test_check_views.py measures it).
ROT_TOL = 1e-6
#: Largest allowed distance between an object's world positions in two views, as a share of
#: (1 + the object's distance from the camera) in length units: 1e-6 is 10 um at 9 m.
T_TOL = 1e-6


def is_multi_view_synth(generator: Any) -> bool:
    """Whether dataset.json's generator is `c2f synth` with views_per_scene > 1."""
    if not isinstance(generator, dict) or generator.get("name") != "c2f synth":
        return False
    config = generator.get("config")
    views = config.get("views_per_scene", 1) if isinstance(config, dict) else 1
    return isinstance(views, int) and not isinstance(views, bool) and views > 1


def world_pose_errors(frames: list[FrameRecord]) -> dict[tuple[int, int], tuple[float, float]]:
    """{(im_id, gt_id): (rotation error radians, position error / (1 + distance))} of every
    object labelled in an image after the first image that labels it, against that first
    image's world pose (gt_id k taken as the same object in every frame). Frames without a
    world_from_cam are skipped."""
    first: dict[int, tuple[np.ndarray, float]] = {}
    errors: dict[tuple[int, int], tuple[float, float]] = {}
    for fr in frames:
        if fr.camera.world_from_cam is None:
            continue
        for gt_id, obj in enumerate(fr.objects):
            if obj.cam_from_obj is None:
                continue
            world = fr.camera.world_from_cam @ obj.cam_from_obj
            dist = float(np.linalg.norm(obj.cam_from_obj[:3, 3]))
            if gt_id not in first:
                first[gt_id] = (world, dist)
                continue
            ref, ref_dist = first[gt_id]
            # |R1 - R2|_F = 2 sqrt(2) sin(angle / 2): precise for small angles, unlike the
            # arccos of the trace (about 1e-8 rad of rounding at 0)
            chord = float(np.linalg.norm(ref[:3, :3] - world[:3, :3])) / (2.0 * np.sqrt(2.0))
            rot = 2.0 * float(np.arcsin(min(1.0, chord)))
            dt = float(np.linalg.norm(world[:3, 3] - ref[:3, 3]))
            errors[(fr.im_id, gt_id)] = (rot, dt / (1.0 + max(dist, ref_dist)))
    return errors


def check_scene(checker: Any, scene: Path, frames: list[FrameRecord]) -> None:
    """Add a defect to `checker` (datasets.check._Checker) for every object of a multi-view
    scene whose world pose differs between its views (see the module's docstring)."""
    info = checker.info
    synth_views = info is not None and is_multi_view_synth(info.generator)
    if len(frames) < 2 or any(
        o.c2f is not None and "ladder" in o.c2f.extra for fr in frames for o in fr.objects
    ):
        return
    gt_file = scene / "scene_gt.json"
    cam_file = scene / "scene_camera.json"
    ids = [[o.obj_id for o in fr.objects] for fr in frames]
    if synth_views:
        for fr, listed in zip(frames, ids, strict=True):
            if fr.camera.world_from_cam is None:
                checker.defect(
                    cam_file, f"[{fr.im_id}]: no cam_R_w2c / cam_t_w2c in a multi-view scene"
                )
            elif listed != ids[0]:
                checker.defect(
                    gt_file,
                    f"[{fr.im_id}]: obj_ids {listed} differ from image {frames[0].im_id}'s "
                    f"{ids[0]} (the views of a multi-view scene hold the same objects)",
                )
                return
    elif any(fr.camera.world_from_cam is None for fr in frames) or any(x != ids[0] for x in ids):
        return  # not known to be one arranged world
    for (im_id, gt_id), (rot, dt) in sorted(world_pose_errors(frames).items()):
        if rot > ROT_TOL or dt > T_TOL:
            checker.defect(
                gt_file,
                f"[{im_id}][{gt_id}]: world pose (cam_R_w2c / cam_t_w2c of the image composed "
                f"with cam_R_m2c / cam_t_m2c) differs from the first view's by {rot:.3g} rad and "
                f"{dt:.3g} x (1 + distance) length units (tolerances {ROT_TOL:g}, {T_TOL:g})",
            )
