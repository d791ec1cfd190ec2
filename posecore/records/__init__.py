"""Read and write the dataset format (docs/design.md, "Dataset format").

    DATASET/dataset.json                         DatasetInfo
    DATASET/models/obj_XXXXXX.ply, models_info.json   (BOP, millimetres)
    DATASET/<split>/<scene_id:06d>/
        rgb/<im_id:06d>.png|jpg, depth/<im_id:06d>.exr (float32 metres, planar Z, 0 = none)
        depth/<im_id:06d>.png   (BOP: uint16, millimetres = value * depth_scale, 0 = none)
        mask/<im_id:06d>_<gt_id:06d>.png, mask_visib/<im_id:06d>_<gt_id:06d>.png   (0/255)
        nocs/<im_id:06d>.exr, normal/<im_id:06d>.exr   (optional label maps, float32, NaN = none)
        scene_camera.json, scene_gt.json, scene_gt_info.json   (BOP)
        scene_gt_c2f.json                          (ours, per gt, see C2FInfo)

dataset.json's optional `files` (DatasetInfo.files) declares which of rgb, depth, depth_png,
mask, mask_visib, nocs and normal every image has; without it (older datasets) only the rgb is
promised.

`write_depth` writes both depth files: the EXR and, beside it, BOP's 16-bit PNG with a
per-image depth_scale (`depth_scale_for`) recorded in the PNG itself (a tEXt chunk, which
BOP readers ignore); `write_scene_labels` writes that scale into scene_camera.json, so the
PNG and its depth_scale always agree whatever CameraRecord.depth_scale the caller passed.

In memory everything is in metres (code units); BOP's millimetres exist only in the files.
Every write is atomic (temporary file in the same folder, then os.replace), and a whole scene
can be written atomically with `scene_transaction`. Every read validates and raises
RecordError naming the file and the field at fault.

The package's modules, one job each (every public name is re-exported here, so
`records.read_scene_labels` and `from posecore.records import RecordError` are the ways in):
`files` (atomic writes, JSON reads, RecordError), `fields` (checks of JSON values),
`images` (rgb, mask and depth files), `dataset_info` (dataset.json), `layout` (the paths of
a dataset's files), `label_maps` (NOCS and normal EXRs and the NOCS normalisation),
`scene_labels` (the label JSON files of a scene) and `models`
(models/, models_info.json, registering models under the dataset's lock).
"""

from posecore.records.dataset_info import (
    ALL_FILES,
    IMAGE_FILES,
    LABEL_MAP_FILES,
    RGB_AND_MASKS,
    SCHEMA_VERSION,
    CategoryInfo,
    DatasetInfo,
    ModelInfo,
    check_files,
    derived_files,
    read_dataset_info,
    write_dataset_info,
)
from posecore.records.files import (
    RecordError,
    atomic_write_bytes,
    atomic_write_json,
    finite_or_none,
    read_json,
    scene_transaction,
)
from posecore.records.images import (
    DEPTH_PNG_MAX,
    DEPTH_SCALE_KEY,
    MIN_DEPTH_SCALE,
    depth_png_scale,
    depth_png_values,
    depth_scale_for,
    read_depth,
    read_depth_png,
    read_mask,
    read_rgb,
    write_depth,
    write_depth_png,
    write_exr_channels,
    write_mask,
    write_rgb,
)
from posecore.records.label_maps import (
    LABEL_MAP_CHANNELS,
    camera_normals,
    label_map_path,
    nocs_from_points,
    nocs_map,
    nocs_path,
    normal_path,
    points_from_nocs,
    read_label_map,
    read_nocs,
    read_normals,
    write_label_map,
)
from posecore.records.layout import (
    SPLIT_NAME,
    check_split_name,
    depth_path,
    depth_png_path,
    find_rgb,
    list_scenes,
    mask_path,
    model_path,
    rgb_path,
    scene_dir,
)
from posecore.records.models import (
    DATASET_LOCK,
    dataset_lock,
    model_info_from_vertices,
    register_models,
    write_model,
    write_models_info,
)
from posecore.records.scene_labels import (
    ROLES,
    C2FInfo,
    CameraRecord,
    FrameRecord,
    GTInfo,
    ObjectRecord,
    bbox_of_mask,
    gt_info_from_masks,
    read_scene_labels,
    write_scene_labels,
)

__all__ = [
    "ALL_FILES",
    "C2FInfo",
    "CameraRecord",
    "CategoryInfo",
    "DATASET_LOCK",
    "DEPTH_PNG_MAX",
    "DEPTH_SCALE_KEY",
    "DatasetInfo",
    "FrameRecord",
    "GTInfo",
    "IMAGE_FILES",
    "LABEL_MAP_CHANNELS",
    "LABEL_MAP_FILES",
    "MIN_DEPTH_SCALE",
    "ModelInfo",
    "ObjectRecord",
    "RGB_AND_MASKS",
    "ROLES",
    "RecordError",
    "SCHEMA_VERSION",
    "SPLIT_NAME",
    "atomic_write_bytes",
    "atomic_write_json",
    "bbox_of_mask",
    "camera_normals",
    "check_files",
    "check_split_name",
    "dataset_lock",
    "depth_path",
    "depth_png_path",
    "depth_png_scale",
    "depth_png_values",
    "depth_scale_for",
    "derived_files",
    "find_rgb",
    "finite_or_none",
    "gt_info_from_masks",
    "label_map_path",
    "list_scenes",
    "mask_path",
    "model_info_from_vertices",
    "model_path",
    "nocs_from_points",
    "nocs_map",
    "nocs_path",
    "normal_path",
    "points_from_nocs",
    "read_dataset_info",
    "read_depth",
    "read_depth_png",
    "read_json",
    "read_label_map",
    "read_mask",
    "read_nocs",
    "read_normals",
    "read_rgb",
    "read_scene_labels",
    "register_models",
    "rgb_path",
    "scene_dir",
    "scene_transaction",
    "write_dataset_info",
    "write_depth",
    "write_depth_png",
    "write_exr_channels",
    "write_label_map",
    "write_mask",
    "write_model",
    "write_models_info",
    "write_rgb",
    "write_scene_labels",
]
