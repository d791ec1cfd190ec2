"""The frame conventions of c2f-pose, written once.

Camera frame (OpenCV pinhole)
    x to the right of the image, y down, z forward (out of the lens, into the scene).
    A point X_cam = (x, y, z) with z > 0 projects to pixel
        u = fx * x / z + cx,   v = fy * y / z + cy.
    K = [[fx, s, cx], [0, fy, cy], [0, 0, 1]] with skew s = 0 in everything we write.

Pixels
    Integer pixel coordinates (u, v) = (column, row) name the CENTRE of that pixel: pixel (0, 0)
    covers [-0.5, 0.5] x [-0.5, 0.5]. An image of width W spans u in [-0.5, W - 0.5].
    Rasterisers sample at integer (u, v); resizing by s maps u -> (u + 0.5) * s - 0.5.

Transforms
    4x4 homogeneous matrices named `dst_from_src` (`cam_from_obj`, `world_from_cam`), acting on
    column vectors and composing right to left: cam_from_world @ world_from_obj = cam_from_obj.
    Rotations are 3x3 column-vector matrices; quaternions are (w, x, y, z).

Units
    Lengths in code are metres (for PASCAL3D+ data: one CAD unit, see dataset.json
    `length_unit`). BOP files keep BOP's millimetres (cam_t_m2c, cam_t_w2c, model PLYs).
    Angles are radians in code and in our JSON; PASCAL3D+ annotation files use degrees and are
    converted on import.

Object frame of a category
    Origin at the bounding-box centre, z up, the object's front toward -y (a camera at
    PASCAL3D+ azimuth 0, elevation 0 sits on the -y axis looking at the front), x completing a
    right-handed frame. Consistent with the PASCAL3D+ CAD frame.

Blender
    A Blender camera looks along its local -z with y up. `blender_cam_from_opencv_cam` is the one
    place that axis flip is written.
"""

from __future__ import annotations

import numpy as np

#: Metres per BOP length unit (BOP files store millimetres).
METRES_PER_BOP_UNIT = 1e-3

#: A half turn about the object frame's up (z) axis: front and back swap (x, y -> -x, -y), i.e.
#: PASCAL3D+ azimuth + pi. obj_from_obj, so cam_from_obj[:3, :3] @ HALF_TURN_Z is the flipped
#: pose. The "z2" symmetry group's second element, and the estimator's flip check.
HALF_TURN_Z = np.diag([-1.0, -1.0, 1.0])
HALF_TURN_Z.flags.writeable = False

#: Rotation taking OpenCV camera axes to Blender camera axes (y and z flipped); its own inverse.
_OPENCV_TO_BLENDER_AXES = np.diag([1.0, -1.0, -1.0])


def blender_cam_from_opencv_cam() -> np.ndarray:
    """Return the 4x4 transform from the OpenCV camera frame to Blender's camera frame.

    world_from_blender_cam = world_from_opencv_cam @ inv(blender_cam_from_opencv_cam()), which
    equals world_from_opencv_cam @ blender_cam_from_opencv_cam() (the flip is its own inverse).
    """
    out = np.eye(4)
    out[:3, :3] = _OPENCV_TO_BLENDER_AXES
    return out
