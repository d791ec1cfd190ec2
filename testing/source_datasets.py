"""Tiny source datasets in their authors' own layouts, built at test time (for the importer tests).

* PASCAL3D+ release: Annotations/<cls>_<subset>/*.mat written with scipy.io.savemat as a
  `record` struct (filename, size, objects struct array with class, bbox, viewpoint, ...),
  JPEG images showing the object (its CAD model's silhouette drawn with the published
  projection, posecore.pascal3d.project_pascal3d), CAD/<cls>/NN.off boxes, Image_sets lists
  and the PASCAL VOC lists; plus bad items (a .mat without `size`, an undecodable image, a
  viewpoint without px).
* ObjectNet3D: Annotations/<name>.mat (imgsize, several classes), Images/, CAD/off/.
* OccludedPASCAL3D+: images/carFGL<l>_BGL<l>/<name>.JPEG and annotations/.../<name>.npz
  (source, mask as a JPEG-like uint8 image, occluder_mask, box, occluder_box, ...) for two of
  the PASCAL3D+ val images.
* A BOP dataset: models/ (PLY, mm), test/000003/ with two boxes, masks, scene_gt_info, depth
  (more scenes on request, each with some of the boxes).
* A "secret" file (`write_secret_image`): a small PNG of seeded noise whose bytes appear in no
  fixture, to plant outside a source root and check that an import never copies it.

The record file names of the PASCAL3D+ and ObjectNet3D fixtures can be overridden (e.g. with
a path out of the release), to build crafted annotations.

Silhouettes are computed exactly at pixel centres (a convex polygon test), the way the
project's rasterizer samples, so imported masks and projected labels can be compared.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np
import scipy.io
import trimesh
from scipy.spatial import ConvexHull

from posecore import camera, se3
from posecore.pascal3d import Viewpoint, project_pascal3d

# Box CAD models (extents x, y, z in CAD units; the car's length along y: front toward -y).
# Car 02 is shifted up: the importer must keep the CAD frame's origin, not re-centre it.
CAD_BOXES = {
    ("car", 1): ((1.8, 4.0, 1.5), (0.0, 0.0, 0.0)),
    ("car", 2): ((1.6, 3.6, 1.2), (0.0, 0.0, 0.2)),
    ("bus", 1): ((2.5, 10.0, 3.0), (0.0, 0.0, 0.0)),
    ("aeroplane", 1): ((10.0, 10.0, 2.0), (0.0, 0.0, 0.0)),  # a category without annotations
    ("chair", 1): ((0.6, 0.6, 1.0), (0.0, 0.0, 0.0)),  # ObjectNet3D only
}

#: The annotated objects of the PASCAL3D+ fixture: image -> (folder, split, size, objects);
#: each object: (class, cad_index, viewpoint fields as in the file (degrees, 1-based px, py)).
#: "centre" puts the object origin at the image centre: 1-based (W - 1) / 2 + 1.
P3D_IMAGES = {
    "n02958343_centre": (
        "car_imagenet",
        "train",
        (96, 72),
        [("car", 1, dict(azimuth=30.0, elevation=15.0, theta=5.0, distance=250.0,
                         px=48.5, py=36.5))],
    ),
    "n02958343_corner": (
        "car_imagenet",
        "train",
        (320, 240),
        [
            ("car", 2, dict(azimuth=300.0, elevation=25.0, theta=-8.0, distance=150.0,
                            px=70.0, py=60.0)),
            # No distance: a coarse-only annotation, to be kept unlabelled.
            ("car", 1, dict(azimuth_coarse=90.0, elevation_coarse=0.0, distance=0.0,
                            px=0.0, py=0.0, theta=0.0)),
        ],
    ),
    "n02958343_nopx": (
        "car_imagenet",
        "train",
        (96, 72),
        [("car", 1, dict(azimuth=10.0, elevation=5.0, theta=0.0, distance=250.0, py=30.0))],
    ),
    "n02958343_val1": (
        "car_imagenet",
        "val",
        (96, 72),
        [("car", 1, dict(azimuth=200.0, elevation=10.0, theta=0.0, distance=220.0,
                         px=50.0, py=38.0))],
    ),
    "n02958343_val2": (
        "car_imagenet",
        "val",
        (96, 72),
        [("car", 2, dict(azimuth=120.0, elevation=20.0, theta=3.0, distance=200.0,
                         px=45.0, py=35.0))],
    ),
    "n02924116_bus1": (
        "bus_imagenet",
        "train",
        (96, 72),
        [("bus", 1, dict(azimuth=60.0, elevation=10.0, theta=0.0, distance=600.0,
                         px=48.0, py=36.0))],
    ),
}  # fmt: skip
#: Items that must be skipped: a record without `size`, and an image that does not decode.
P3D_BAD = {"n02958343_nosize": "car_imagenet", "n02958343_badjpg": "car_imagenet"}
#: A PASCAL VOC image annotated under car and bus (one scene with both), plus a person.
VOC_IMAGE = "2008_000001"


def box_vertices(category: str, cad: int) -> tuple[np.ndarray, np.ndarray]:
    """(vertices (8, 3), faces (12, 3)) of a fixture CAD box in CAD units."""
    extents, offset = CAD_BOXES[(category, cad)]
    mesh = trimesh.creation.box(extents=extents)
    return np.asarray(mesh.vertices) + np.asarray(offset), np.asarray(mesh.faces)


def raw_viewpoint(raw: dict, focal: float = 1.0, viewport: float = 3000.0) -> Viewpoint:
    """The published PASCAL3D+ camera of an annotation, px, py made 0-based (MATLAB - 1)."""
    return Viewpoint(
        math.radians(raw["azimuth"]),
        math.radians(raw["elevation"]),
        math.radians(raw["theta"]),
        raw["distance"],
        raw["px"] - 1.0,
        raw["py"] - 1.0,
        focal * viewport,
    )


def silhouette(uv: np.ndarray, width: int, height: int) -> np.ndarray:
    """Boolean (H, W) mask of the pixel centres inside the convex hull of points uv (N, 2)."""
    hull = ConvexHull(uv)
    vv, uu = np.mgrid[0:height, 0:width]
    pts = np.stack([uu.ravel(), vv.ravel()], axis=1).astype(float)
    inside = np.all(pts @ hull.equations[:, :2].T + hull.equations[:, 2] <= 1e-9, axis=1)
    return inside.reshape(height, width)


def _background(rng: np.random.Generator, width: int, height: int) -> np.ndarray:
    return rng.integers(60, 110, size=(height, width, 3), dtype=np.uint8)


def _jpeg(path: Path, rgb: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    ok, buf = cv2.imencode(
        ".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 95]
    )
    assert ok
    path.write_bytes(buf.tobytes())


_OBJ_DTYPE = [
    ("class", "O"),
    ("bbox", "O"),
    ("viewpoint", "O"),
    ("cad_index", "O"),
    ("truncated", "O"),
    ("occluded", "O"),
    ("difficult", "O"),
]


def _objects_array(objects: list[tuple]) -> np.ndarray:
    """A 1 x N MATLAB struct array of objects (class, bbox, viewpoint, cad_index, flags)."""
    arr = np.zeros((1, len(objects)), dtype=_OBJ_DTYPE)
    for i, (cls, bbox, vp, cad) in enumerate(objects):
        arr[0, i] = (cls, np.asarray(bbox, float), vp, cad, 0, 0, 0)
    return arr


def _save_record(path: Path, filename: str, size: tuple[int, int] | None, objects, key="size"):
    record: dict = {"filename": filename, "objects": _objects_array(objects)}
    if size is not None:
        w, h = size
        record[key] = {"width": w, "height": h, "depth": 3} if key == "size" else [w, h, 3]
    path.parent.mkdir(parents=True, exist_ok=True)
    scipy.io.savemat(str(path), {"record": record})


def _draw(rgb: np.ndarray, mask: np.ndarray, colour) -> None:
    rgb[mask] = colour


def _mat_viewpoint(raw: dict, viewport: float | None = 3000.0) -> dict:
    vp = {"focal": 1.0, **raw}
    if viewport is not None:
        vp["viewport"] = viewport
    return vp


def _bbox_of(mask: np.ndarray) -> list[float]:
    ys, xs = np.nonzero(mask)
    return [xs.min() + 1.0, ys.min() + 1.0, xs.max() + 1.0, ys.max() + 1.0]  # MATLAB 1-based


def write_secret_image(path: Path, seed: int = 1234) -> bytes:
    """Write a 24 x 16 PNG of seeded noise at `path` (folders made); return its bytes."""
    rgb = np.random.default_rng(seed).integers(0, 256, size=(16, 24, 3), dtype=np.uint8)
    ok, buf = cv2.imencode(".png", rgb)
    assert ok
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(buf.tobytes())
    return buf.tobytes()


def build_pascal3d(root: Path, filenames: dict[str, str] | None = None) -> dict[str, np.ndarray]:
    """Write the PASCAL3D+ fixture release; return the full object mask of each image.

    `filenames` {image name: record.filename} replaces the file name written in the records
    of those images (the image files keep their names).
    """
    filenames = filenames or {}
    rng = np.random.default_rng(7)
    for (cat, cad), _ in CAD_BOXES.items():
        if cat == "chair":
            continue
        v, f = box_vertices(cat, cad)
        p = root / "CAD" / cat / f"{cad:02d}.off"
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(trimesh.Trimesh(v, f, process=False).export(file_type="off"))
    (root / "CAD" / "car.mat").write_bytes(b"MATLAB cad struct (ignored by the importer)")
    masks = {}
    lists: dict[tuple[str, str], list[str]] = {}
    for name, (folder, split, (w, h), objs) in P3D_IMAGES.items():
        rgb = _background(rng, w, h)
        full = np.zeros((h, w), bool)
        mat_objs = []
        for cls, cad, raw in objs:
            bbox = [1.0, 1.0, 10.0, 10.0]
            if raw.get("distance", 0) > 0 and "px" in raw:
                v, _ = box_vertices(cls, cad)
                m = silhouette(project_pascal3d(v, raw_viewpoint(raw)), w, h)
                _draw(rgb, m, (200, 40, 40))
                full |= m
                bbox = _bbox_of(m)
            mat_objs.append((cls, bbox, _mat_viewpoint(raw), cad))
        masks[name] = full
        _jpeg(root / "Images" / folder / f"{name}.JPEG", rgb)
        filename = filenames.get(name, f"{name}.JPEG")
        _save_record(root / "Annotations" / folder / f"{name}.mat", filename, (w, h), mat_objs)
        lists.setdefault((folder.split("_")[0], split), []).append(name)
    # Bad items, listed in the train split.
    good = P3D_IMAGES["n02958343_val1"][3][0]
    _save_record(
        root / "Annotations" / "car_imagenet" / "n02958343_nosize.mat",
        "n02958343_nosize.JPEG",
        None,
        [("car", [1, 1, 5, 5], _mat_viewpoint(good[2]), 1)],
    )
    _jpeg(root / "Images" / "car_imagenet" / "n02958343_nosize.JPEG", _background(rng, 96, 72))
    _save_record(
        root / "Annotations" / "car_imagenet" / "n02958343_badjpg.mat",
        "n02958343_badjpg.JPEG",
        (96, 72),
        [("car", [1, 1, 5, 5], _mat_viewpoint(good[2]), 1)],
    )
    (root / "Images" / "car_imagenet" / "n02958343_badjpg.JPEG").write_bytes(b"\xff\xd8 not a jpeg")
    lists[("car", "train")] += list(P3D_BAD)
    lists.setdefault(("bus", "val"), [])
    for (cat, split), names in lists.items():
        p = root / "Image_sets" / f"{cat}_imagenet_{split}.txt"
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text("".join(f"{n}\n" for n in sorted(names)))
    # PASCAL VOC subset: one image annotated under car and under bus (with a person in it).
    w, h = 128, 96
    car_raw = dict(azimuth=90.0, elevation=10.0, theta=0.0, distance=300.0, px=40.0, py=50.0)
    bus_raw = dict(azimuth=270.0, elevation=5.0, theta=0.0, distance=900.0, px=95.0, py=45.0)
    rgb = _background(rng, w, h)
    for cls, raw in (("car", car_raw), ("bus", bus_raw)):
        v, _ = box_vertices(cls, 1)
        _draw(rgb, silhouette(project_pascal3d(v, raw_viewpoint(raw)), w, h), (30, 30, 200))
    person = ("person", [2, 2, 20, 40], np.zeros((0, 0)), 0)
    for cls in ("car", "bus"):
        _jpeg(root / "Images" / f"{cls}_pascal" / f"{VOC_IMAGE}.jpg", rgb)
        objs = [
            ("car", [20, 40, 60, 60], _mat_viewpoint(car_raw), 1),
            ("bus", [80, 30, 110, 60], _mat_viewpoint(bus_raw), 1),
            person,
        ]
        _save_record(
            root / "Annotations" / f"{cls}_pascal" / f"{VOC_IMAGE}.mat",
            f"{VOC_IMAGE}.jpg",
            (w, h),
            objs,
        )
    voc = root / "PASCAL" / "VOCdevkit" / "VOC2012" / "ImageSets" / "Main"
    voc.mkdir(parents=True, exist_ok=True)
    (voc / "car_train.txt").write_text(f"{VOC_IMAGE}  1\n2008_000002 -1\n")
    (voc / "bus_train.txt").write_text(f"{VOC_IMAGE}  1\n")
    return masks


def build_objectnet3d(root: Path, filenames: dict[str, str] | None = None) -> None:
    """Write the ObjectNet3D fixture: two images, car and chair objects, imgsize records.

    `filenames` {image name: record.filename} as in build_pascal3d.
    """
    filenames = filenames or {}
    rng = np.random.default_rng(11)
    for cat in ("car", "chair"):
        v, f = box_vertices(cat, 1)
        p = root / "CAD" / "off" / cat / "01.off"
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(trimesh.Trimesh(v, f, process=False).export(file_type="off"))
    w, h = 96, 72
    car = dict(azimuth=45.0, elevation=10.0, theta=0.0, distance=170.0, px=30.0, py=36.0)
    chair = dict(azimuth=0.0, elevation=20.0, theta=0.0, distance=60.0, px=70.0, py=40.0)
    for name, objs in (
        ("n00000001_1", [("car", car, 2000.0), ("chair", chair, None)]),
        ("n00000001_2", [("chair", chair, 2000.0)]),
    ):
        rgb = _background(rng, w, h)
        mat_objs = []
        for cls, raw, viewport in objs:
            v, _ = box_vertices(cls, 1)
            m = silhouette(project_pascal3d(v, raw_viewpoint(raw, viewport=2000.0)), w, h)
            _draw(rgb, m, (40, 200, 40))
            mat_objs.append((cls, _bbox_of(m), _mat_viewpoint(raw, viewport), 1))
        _jpeg(root / "Images" / f"{name}.JPEG", rgb)
        filename = filenames.get(name, f"{name}.JPEG")
        _save_record(root / "Annotations" / f"{name}.mat", filename, (w, h), mat_objs, "imgsize")
    (root / "Image_sets").mkdir(parents=True, exist_ok=True)
    (root / "Image_sets" / "train.txt").write_text("n00000001_1\nn00000001_2\n")


def build_occluded(root: Path, p3d: Path, masks: dict[str, np.ndarray]) -> dict:
    """Write OccludedPASCAL3D+ for the two car val images at levels 1 and 2 (and val1 at 3).

    The occluder is a grey band over the object's left part, sized so that the occluded share
    of the object mask sits in the level's bin. Returns {(folder, name): occ_ratio}.
    """
    targets = {1: 0.3, 2: 0.5, 3: 0.7}
    ratios = {}
    for level, names in ((1, ["n02958343_val1", "n02958343_val2"]), (2, ["n02958343_val1"]),
                         (3, ["n02958343_val1"])):  # fmt: skip
        folder = f"carFGL{level}_BGL{level}"
        lst = []
        for name in names:
            full = masks[name]
            h, w = full.shape
            img = cv2.cvtColor(
                cv2.imread(str(p3d / "Images" / "car_imagenet" / f"{name}.JPEG")), cv2.COLOR_BGR2RGB
            )
            cols = np.cumsum(full.sum(0)) / full.sum()
            cut = int(np.argmin(np.abs(cols - targets[level]))) + 1
            occ = np.zeros((h, w), bool)
            occ[:, :cut] = True
            img[occ] = (128, 128, 128)
            _jpeg(root / "images" / folder / f"{name}.JPEG", img)
            ann = root / "annotations" / folder / f"{name}.npz"
            ann.parent.mkdir(parents=True, exist_ok=True)
            ys, xs = np.nonzero(full)
            np.savez(
                ann,
                source=f"../PASCAL3D+/PASCAL3D+_release1.1/Images/car_imagenet/{name}.JPEG",
                # The object masks are JPEG-decoded: near-0 / near-255 values.
                mask=np.where(full, 252, 3).astype(np.uint8),
                occluder_mask=occ,
                box=np.array([ys.min(), ys.max() + 1, xs.min(), xs.max() + 1, h, w], float),
                occluder_box=np.array([np.array([0, h, 0, cut, h, w])], dtype=object),
                category="car",
                occluder_level="G",  # sic: the dataset's own script writes this
            )
            ratios[(folder, name)] = float((full & occ).sum() / full.sum())
            lst.append(f"{name}.JPEG")
        (root / "lists").mkdir(parents=True, exist_ok=True)
        (root / "lists" / f"{folder}.txt").write_text("\n".join(lst) + "\n")
    return ratios


BOP_K = np.array([[200.0, 0.0, 63.5], [0.0, 200.0, 47.5], [0.0, 0.0, 1.0]])
BOP_BOXES = {1: (60.0, 40.0, 30.0), 2: (50.0, 50.0, 80.0)}  # mm


def bop_poses() -> dict[int, np.ndarray]:
    """cam_from_obj (4, 4) in metres of the two BOP objects (1 in front of 2)."""
    R1 = se3.rotation_about("x", 0.4) @ se3.rotation_about("z", 0.3)
    R2 = se3.rotation_about("y", -0.5) @ se3.rotation_about("x", 0.2)
    return {
        1: se3.make_transform(R1, [-0.03, 0.0, 0.35]),
        2: se3.make_transform(R2, [0.01, 0.005, 0.5]),
    }


def build_bop(root: Path, scenes: dict[int, tuple[int, ...]] | None = None) -> dict:
    """Write a BOP dataset: 2 box models, split test, by default scene 3: one image with both
    boxes. `scenes` {scene_id: obj_ids shown} writes those scenes instead (one image each,
    the boxes at their bop_poses()). Returns the full and visible masks, poses and raw depth
    of the image showing both boxes."""
    (root / "models").mkdir(parents=True, exist_ok=True)
    info = {}
    verts = {}
    from posecore.records import model_info_from_vertices

    for obj_id, ext in BOP_BOXES.items():
        mesh = trimesh.creation.box(extents=ext)
        (root / "models" / f"obj_{obj_id:06d}.ply").write_bytes(mesh.export(file_type="ply"))
        verts[obj_id] = np.asarray(mesh.vertices) / 1000.0
        info[str(obj_id)] = model_info_from_vertices(verts[obj_id])
    (root / "models" / "models_info.json").write_text(json.dumps(info))
    w, h = 128, 96
    poses = bop_poses()
    full = {}
    for obj_id, T in poses.items():
        uv = camera.project(se3.transform_points(T, verts[obj_id]), BOP_K)
        full[obj_id] = silhouette(uv, w, h)
    for scene_id, shown in (scenes or {3: (1, 2)}).items():
        _bop_scene(root / "test" / f"{scene_id:06d}", {k: full[k] for k in shown}, poses)
    visib = {1: full[1], 2: full[2] & ~full[1]}
    depth = np.zeros((h, w), np.uint16)
    depth[full[2]] = 5000  # 0.5 m at depth_scale 0.1 mm
    depth[full[1]] = 3500
    return {"full": full, "visib": visib, "poses": poses, "depth": depth}


def _bop_scene(scene: Path, full: dict[int, np.ndarray], poses: dict[int, np.ndarray]) -> None:
    """One BOP scene folder: image 0 showing the boxes of `full` (box 1 in front of box 2)."""
    h, w = next(iter(full.values())).shape
    visib = dict(full)
    if 1 in full and 2 in full:
        visib[2] = full[2] & ~full[1]
    for sub in ("rgb", "mask", "mask_visib", "depth"):
        (scene / sub).mkdir(parents=True, exist_ok=True)
    rgb = np.full((h, w, 3), 90, np.uint8)
    depth = np.zeros((h, w), np.uint16)
    for obj_id, colour, z in ((2, (0, 180, 0), 5000), (1, (180, 0, 0), 3500)):
        if obj_id in full:
            rgb[full[obj_id]] = colour
            depth[full[obj_id]] = z  # at depth_scale 0.1 mm
    cv2.imwrite(str(scene / "rgb" / "000000.png"), rgb[..., ::-1])
    cv2.imwrite(str(scene / "depth" / "000000.png"), depth)
    gts, infos = [], []
    for gt_id, obj_id in enumerate(full):
        T = poses[obj_id]
        cv2.imwrite(
            str(scene / "mask" / f"000000_{gt_id:06d}.png"), full[obj_id].astype(np.uint8) * 255
        )
        cv2.imwrite(
            str(scene / "mask_visib" / f"000000_{gt_id:06d}.png"),
            visib[obj_id].astype(np.uint8) * 255,
        )
        gts.append(
            {
                "cam_R_m2c": T[:3, :3].ravel().tolist(),
                "cam_t_m2c": (T[:3, 3] * 1000.0).tolist(),
                "obj_id": obj_id,
            }
        )
        ys, xs = np.nonzero(full[obj_id])
        vy, vx = np.nonzero(visib[obj_id])
        n_all, n_vis = int(full[obj_id].sum()), int(visib[obj_id].sum())
        infos.append(
            {
                "bbox_obj": [
                    int(xs.min()),
                    int(ys.min()),
                    int(np.ptp(xs) + 1),
                    int(np.ptp(ys) + 1),
                ],
                "bbox_visib": [
                    int(vx.min()),
                    int(vy.min()),
                    int(np.ptp(vx) + 1),
                    int(np.ptp(vy) + 1),
                ],
                "px_count_all": n_all,
                "px_count_valid": n_all,
                "px_count_visib": n_vis,
                "visib_fract": n_vis / n_all,
            }
        )
    (scene / "scene_camera.json").write_text(
        json.dumps({"0": {"cam_K": BOP_K.ravel().tolist(), "depth_scale": 0.1}})
    )
    (scene / "scene_gt.json").write_text(json.dumps({"0": gts}))
    (scene / "scene_gt_info.json").write_text(json.dumps({"0": infos}))
