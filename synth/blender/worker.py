"""Render and label one scene in this (worker) process, then write it atomically.

Steps: build the scene from its spec; a full-silhouette label pass per object rendered alone
(on a canvas cut to its projected box, reaching past the image border for truncation); occluder
offsets searched against each target's requested level (cheap hull estimates), verified by an
exact label pass of the whole scene, corrected and re-verified up to `max_tries` times; the
RGB pass; labels written in the dataset format (posecore.records) inside a scene transaction.
"""

from __future__ import annotations

import math
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from posecore import camera, pascal3d, records, se3
from posecore.levels import level_of
from posecore.records import C2FInfo, CameraRecord, FrameRecord, ObjectRecord
from synth.blender import passes
from synth.blender import scene as bscene
from synth.occluder_placement import (
    Placement,
    bisect_offset,
    hull_mask,
    measure,
    occluder_pose,
    random_placement,
)
from synth.pool import build_mesh
from synth.spec import ObjectSpec, SceneResult, SceneSpec


class _Timer:
    def __init__(self):
        self.t: dict[str, float] = {}

    def add(self, key: str, start: float) -> None:
        self.t[key] = self.t.get(key, 0.0) + time.perf_counter() - start


def _mesh_centre_radius(obj: ObjectSpec) -> tuple[np.ndarray, float]:
    built = build_mesh(obj.source)
    lo, hi = built.vertices.min(0), built.vertices.max(0)
    centre = (lo + hi) / 2
    return centre, float(np.linalg.norm(built.vertices - centre, axis=1).max())


class SceneRenderer:
    """Holds the Blender objects of one scene while it is labelled and rendered."""

    def __init__(self, spec: SceneSpec, textures, tmpdir: str, threads: int):
        self.spec = spec
        self.tmpdir = tmpdir
        self.K = np.asarray(spec.K, float)
        self.W, self.H = spec.width, spec.height
        self.world_from_cam = np.asarray(spec.world_from_cam, float)
        self.cam_from_world = se3.invert(self.world_from_cam)
        self.objs = bscene.build_scene(spec, textures)
        passes.configure_engine(threads)
        self.by_gt = {o.gt_id: o for o in spec.objects}
        self.n_passes = 0

    # ---------------------------------------------------------------- label passes
    def label_pass(self, K=None, width=None, height=None, only=None) -> passes.LabelPass:
        self.n_passes += 1
        path = os.path.join(self.tmpdir, f"labels_{self.n_passes}.exr")
        return passes.render_labels(
            path, self.K if K is None else K, width or self.W, height or self.H,
            self.world_from_cam, only,
        )  # fmt: skip

    def full_silhouette(self, gt_id: int) -> tuple[np.ndarray, int]:
        """(full mask inside the image (H, W) bool, full pixel count incl. outside).

        One pass of the object alone on a canvas cut to its projected bounding box (within
        the truncation margin around the image): the same rays as the whole canvas (integer
        principal-point shift), so exact, and the cost scales with the object's box rather
        than the image (about 4x fewer pixels for a typical target at 640 x 480).
        """
        full = np.zeros((self.H, self.W), dtype=bool)
        x0, y0, x1, y1 = self._silhouette_window(gt_id, max(0.0, self.spec.truncation_margin))
        if x1 < x0 or y1 < y0:  # wholly outside the expanded canvas
            return full, 0
        K2 = self.K.copy()
        K2[0, 2] -= x0
        K2[1, 2] -= y0
        win = self.label_pass(K2, x1 - x0 + 1, y1 - y0 + 1, only=[self.objs[gt_id]])
        inside = win.id_map == gt_id + 1
        # paste the part of the window that lies in the image
        ix0, iy0, ix1, iy1 = max(x0, 0), max(y0, 0), min(x1, self.W - 1), min(y1, self.H - 1)
        if ix1 >= ix0 and iy1 >= iy0:
            full[iy0 : iy1 + 1, ix0 : ix1 + 1] = inside[
                iy0 - y0 : iy1 - y0 + 1, ix0 - x0 : ix1 - x0 + 1
            ]
        return full, int(inside.sum())

    def _silhouette_window(self, gt_id: int, margin: float) -> tuple[int, int, int, int]:
        """Pixel box (x0, y0, x1, y1), inclusive, holding the object's whole silhouette within
        the expanded canvas [-mx, W - 1 + mx] x [-my, H - 1 + my]; that whole canvas when a
        vertex is behind the camera."""
        mx, my = int(math.ceil(margin * self.W)), int(math.ceil(margin * self.H))
        lo_x, lo_y, hi_x, hi_y = -mx, -my, self.W - 1 + mx, self.H - 1 + my
        o = self.by_gt[gt_id]
        T = self.cam_from_world @ np.asarray(o.world_from_obj)
        pts = build_mesh(o.source).vertices * o.scale @ T[:3, :3].T + T[:3, 3]
        if np.any(pts[:, 2] <= 1e-6):
            return lo_x, lo_y, hi_x, hi_y
        uv = camera.project(pts, self.K)
        # pixel centres inside the silhouette lie within the vertices' projected box
        x0 = max(lo_x, int(np.floor(uv[:, 0].min())) - 1)
        y0 = max(lo_y, int(np.floor(uv[:, 1].min())) - 1)
        x1 = min(hi_x, int(np.ceil(uv[:, 0].max())) + 1)
        y1 = min(hi_y, int(np.ceil(uv[:, 1].max())) + 1)
        return x0, y0, x1, y1

    # ---------------------------------------------------------------- occluder placement
    def place(self, occ: ObjectSpec, placement: Placement) -> np.ndarray:
        """Move an occluder to a placement; returns its world_from_obj (mesh centre frame)."""
        target = self.by_gt[occ.aimed_at]
        t_centre, t_radius = _mesh_centre_radius(target)
        T_target = np.asarray(target.world_from_obj)
        world_centre = se3.transform_points(T_target, t_centre[None])[0]
        o_centre, o_radius = _mesh_centre_radius(occ)
        # Keep the occluder clear of the camera and of the target (bounding spheres).
        D = float(np.linalg.norm(world_centre - self.world_from_cam[:3, 3]))
        lam_max = (D - 1.2 * t_radius) / (D + 1.2 * placement.size * t_radius)
        lam = float(np.clip(placement.lam, 0.1, max(0.1, lam_max)))
        p = Placement(lam, placement.phi, placement.offset, placement.size, placement.rotvec)
        world_from_centre, scale = occluder_pose(
            p, self.world_from_cam, world_centre, t_radius, o_radius
        )
        # The mesh's bounding-box centre is at o_centre in its own frame: shift it there.
        world_from_obj = world_from_centre @ se3.make_transform(np.eye(3), -o_centre * scale)
        occ.world_from_obj = world_from_obj.tolist()
        occ.scale = scale
        bscene.set_object_pose(self.objs[occ.gt_id], world_from_obj, scale)
        return world_from_obj

    def occluder_hull(self, occ: ObjectSpec) -> np.ndarray:
        built = build_mesh(occ.source)
        T = self.cam_from_world @ np.asarray(occ.world_from_obj)
        pts = built.vertices * occ.scale @ T[:3, :3].T + T[:3, 3]
        return hull_mask(pts, self.K, self.W, self.H)

    def search(self, target_gid: int, full: np.ndarray, goal: float, placements, rng) -> None:
        """Set the offsets of the occluders aimed at a target so that the estimated covered
        share of its full silhouette reaches `goal` (occluders placed one after another)."""
        occs = [o for o in self.spec.objects if o.aimed_at == target_gid]
        n_full = max(1, int(full.sum()))
        covered = np.zeros_like(full)
        for k, occ in enumerate(occs):
            share = goal * (k + 1) / len(occs)
            base = placements[occ.gt_id]

            def coverage(offset, occ=occ, base=base, covered=covered):
                p = Placement(base.lam, base.phi, offset, base.size, base.rotvec)
                self.place(occ, p)
                return ((covered | self.occluder_hull(occ)) & full).sum() / n_full

            best = bisect_offset(coverage, share, hi=2.5 + base.size)
            placements[occ.gt_id] = Placement(base.lam, base.phi, best, base.size, base.rotvec)
            self.place(occ, placements[occ.gt_id])
            covered |= self.occluder_hull(occ)


def render_scene(
    spec: SceneSpec, out_scene_dir: Path, textures, image_format: str, threads: int = 1
) -> SceneResult:
    """Render, label and write one scene attempt; returns ok=False when the requested levels
    were not met within spec.max_tries exact label passes (nothing is written then)."""
    timer = _Timer()
    t0 = time.perf_counter()
    rng = np.random.default_rng([spec.seed, 17])
    with tempfile.TemporaryDirectory(prefix="c2f_labels_") as tmpdir:
        r = SceneRenderer(spec, textures, tmpdir, threads)
        timer.add("build", t0)
        t = time.perf_counter()
        targets = spec.targets()
        full, totals = {}, {}
        occluders = [o for o in spec.objects if o.role == "occluder"]
        for o in occluders:  # out of the way while the targets' silhouettes render
            r.objs[o.gt_id].hide_render = True
        for o in targets:
            full[o.gt_id], totals[o.gt_id] = r.full_silhouette(o.gt_id)
        for o in occluders:
            r.objs[o.gt_id].hide_render = False
        timer.add("silhouettes", t)

        t = time.perf_counter()
        placements = {
            o.gt_id: random_placement(rng, upright=o.category != "generic") for o in occluders
        }
        goals: dict[int, float] = {}
        for o in targets:
            if o.level is not None and o.level > 0:
                lo, hi = spec.bins[o.level]
                goals[o.gt_id] = float(rng.uniform(lo + 0.25 * (hi - lo), hi - 0.25 * (hi - lo)))
        for o in occluders:  # uncontrolled occluders: a random offset, sometimes clear
            if r.by_gt[o.aimed_at].level is None:
                p = placements[o.gt_id]
                placements[o.gt_id] = Placement(
                    p.lam, p.phi, float(rng.uniform(0, 3)), p.size, p.rotvec
                )
                r.place(o, placements[o.gt_id])
        wanted = dict(goals)
        ok = False
        stats = None
        lp = None
        for _ in range(spec.max_tries):
            for gid, goal in goals.items():
                r.search(gid, full[gid], goal, placements, rng)
            lp = r.label_pass()
            stats = measure(lp.id_map, full, totals)
            ok = True
            for o in targets:
                if o.level is None:
                    continue
                s = stats[o.gt_id]
                if level_of(s.occ_ratio, spec.bins) != o.level:
                    ok = False
                    if o.gt_id in goals:
                        # Secant-like correction of the estimate's bias, kept inside [0, 0.95].
                        goals[o.gt_id] = float(
                            np.clip(goals[o.gt_id] + wanted[o.gt_id] - s.occ_ratio, 0.0, 0.95)
                        )
            if ok:
                break
        timer.add("occlusion_search", t)
        result = SceneResult(spec.scene_id, ok, attempt=spec.attempt, label_passes=r.n_passes)
        if not ok:
            result.reason = "occlusion levels not met"
            result.seconds = timer.t
            return result

        t = time.perf_counter()
        for o in occluders:  # their own full silhouettes, now that they are placed
            full[o.gt_id], totals[o.gt_id] = r.full_silhouette(o.gt_id)
        stats = measure(lp.id_map, full, totals)
        timer.add("silhouettes", t)

        with records.scene_transaction(out_scene_dir) as tmp_scene:
            t = time.perf_counter()
            rgb_file = records.rgb_path(tmp_scene, 0, ".png" if image_format == "png" else ".jpg")
            rgb_file.parent.mkdir(parents=True, exist_ok=True)
            passes.render_rgb(
                str(rgb_file), r.K, r.W, r.H, r.world_from_cam, spec.samples, spec.denoise,
                spec.cycles_seed, image_format,
            )  # fmt: skip
            strip_image_metadata(rgb_file)
            timer.add("rgb", t)
            t = time.perf_counter()
            _write_labels(tmp_scene, spec, r, lp, full, stats)
            timer.add("write", t)
        result.levels = {o.gt_id: level_of(stats[o.gt_id].occ_ratio, spec.bins) for o in targets}
        result.categories = {o.gt_id: o.category for o in targets}
        result.seconds = timer.t
        result.label_passes = r.n_passes
        return result


_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
#: PNG chunks that hold Blender's render metadata (date, time, render times, file path)
_PNG_TEXT_CHUNKS = {b"tEXt", b"zTXt", b"iTXt", b"tIME"}


def strip_image_metadata(path: str | Path) -> None:
    """Remove the metadata Blender writes into a PNG (text chunks) or JPEG (COM segments):
    its date, render times and temporary file path differ from run to run, so without them
    the same scene and seed give byte-identical files (the pixels are identical already).
    The pixel data is kept as written; files of other formats are left alone."""
    path = Path(path)
    data = path.read_bytes()
    if data.startswith(_PNG_SIGNATURE):
        parts, i = [_PNG_SIGNATURE], len(_PNG_SIGNATURE)
        while i + 8 <= len(data):
            n = int.from_bytes(data[i : i + 4], "big")
            kind = data[i + 4 : i + 8]
            end = i + 12 + n  # length, type, data, CRC
            if kind not in _PNG_TEXT_CHUNKS:
                parts.append(data[i:end])
            i = end
            if kind == b"IEND":
                break
        clean = b"".join(parts)
    elif data.startswith(b"\xff\xd8"):
        parts, i = [data[:2]], 2
        while i + 4 <= len(data) and data[i] == 0xFF:
            marker = data[i + 1]
            if marker == 0xDA:  # start of scan: entropy-coded data to the end, kept as is
                break
            end = i + 2 + int.from_bytes(data[i + 2 : i + 4], "big")
            if marker != 0xFE:  # COM
                parts.append(data[i:end])
            i = end
        parts.append(data[i:])
        clean = b"".join(parts)
    else:
        return
    if clean != data:
        path.write_bytes(clean)


def _write_labels(tmp_scene: Path, spec: SceneSpec, r: SceneRenderer, lp, full, stats) -> None:
    records.write_depth(records.depth_path(tmp_scene, 0), lp.depth)
    objects = []
    for o in spec.objects:
        gid = o.gt_id
        visible = (lp.id_map == gid + 1) & full[gid]
        records.write_mask(records.mask_path(tmp_scene, 0, gid), full[gid])
        records.write_mask(records.mask_path(tmp_scene, 0, gid, visible=True), visible)
        # BOP poses are rigid: an occluder rendered as a scaled copy of its model gets its
        # rigid pose here and the scale in scene_gt_c2f (extra "scale", applied to the model
        # in its own frame first). Targets always have scale 1.
        world_from_obj = np.asarray(o.world_from_obj)
        cam_from_obj = r.cam_from_world @ world_from_obj
        s = stats[gid]
        n_full = int(full[gid].sum())
        info = records.gt_info_from_masks(full[gid], visible)
        vp = None
        if cam_from_obj[2, 3] > 0:
            vp = pascal3d.from_cam_from_obj(cam_from_obj, r.K)
        c2f = C2FInfo(
            category=o.category,
            instance=o.instance,
            role=o.role,
            viewpoint=vp,
            occ_ratio=float(s.occ_ratio),
            trunc_ratio=float(s.trunc_ratio),
            level=level_of(s.occ_ratio, spec.bins) if n_full else None,
            occluders=s.occluders,
            seed=spec.seed,
            extra={
                "requested_level": o.level,
                "attempt": spec.attempt,
                "scale": float(o.scale),
                **({"aimed_at": o.aimed_at} if o.aimed_at is not None else {}),
            },
        )
        objects.append(ObjectRecord(o.obj_id, cam_from_obj, info, c2f))
    frame = FrameRecord(0, CameraRecord(r.K, 1.0, r.world_from_cam), objects)
    records.write_scene_labels(tmp_scene, [frame])


def render_bare(
    spec: SceneSpec, rgb_file: str, textures, image_format: str, threads: int = 1
) -> float:
    """Build the scene and render only its RGB: occluders at random placements, no label
    passes, no search. The baseline the benchmark compares the full pipeline with. Seconds."""
    t0 = time.perf_counter()
    rng = np.random.default_rng([spec.seed, 17])
    with tempfile.TemporaryDirectory(prefix="c2f_bare_") as tmpdir:
        r = SceneRenderer(spec, textures, tmpdir, threads)
        for o in spec.objects:
            if o.role == "occluder":
                p = random_placement(rng, upright=o.category != "generic")
                r.place(o, Placement(p.lam, p.phi, float(rng.uniform(0, 1.5)), p.size, p.rotvec))
        passes.render_rgb(
            rgb_file, r.K, r.W, r.H, r.world_from_cam, spec.samples, spec.denoise,
            spec.cycles_seed, image_format,
        )  # fmt: skip
    return time.perf_counter() - t0
