"""Render and label one scene in this (worker) process, then write it atomically.

Steps: build the scene from its spec; a full-silhouette label pass per object rendered alone
(on a canvas cut to its projected box, reaching past the image border for truncation); occluder
offsets searched against each target's requested level (cheap hull estimates), verified by an
exact label pass of the whole scene, corrected and re-verified up to `max_tries` times; the
RGB pass; labels written in the dataset format (posecore.records) inside a scene transaction.
A dropped layout (layout "drop", _drop_image) settles every object by rigid-body simulation
instead (synth.blender.physics), the silhouettes and the exact label pass following each drop.
"""

from __future__ import annotations

import dataclasses
import math
import os
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from posecore import camera, pascal3d, records, se3
from posecore.levels import level_of
from posecore.records import C2FInfo, CameraRecord, FrameRecord, ObjectRecord
from synth.blender import passes, physics
from synth.blender import scene as bscene
from synth.drop import DropSearch, release_poses
from synth.obj_ids import scaled_obj_id, split_index
from synth.occluder_placement import (
    CollisionWorld,
    Placement,
    bisect_offset,
    footprint_radius,
    ground_pose,
    hull_mask,
    measure,
    occluder_pose,
    random_placement,
    rest_rotations,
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


def _footprint_radius(obj: ObjectSpec) -> float:
    """Radius (metres) of the object's footprint circle on the ground about its mesh centre
    (the centre `SceneRenderer.place` aims occluders at)."""
    built = build_mesh(obj.source)
    centre, _ = _mesh_centre_radius(obj)
    R = np.asarray(obj.world_from_obj)[:3, :3]
    return footprint_radius((built.vertices - centre) * obj.scale @ R.T, np.zeros(2))


class SceneRenderer:
    """Holds the Blender objects of one scene while it is labelled and rendered."""

    def __init__(self, spec: SceneSpec, textures, tmpdir: str, threads: int, device: str = "CPU"):
        self.spec = spec
        self.tmpdir = tmpdir
        self.K = np.asarray(spec.K, float)
        self.W, self.H = spec.width, spec.height
        self.world_from_cam = np.asarray(spec.world_from_cam, float)
        self.cam_from_world = se3.invert(self.world_from_cam)
        self.objs = bscene.build_scene(spec, textures)
        passes.configure_engine(threads, device)
        self.by_gt = {o.gt_id: o for o in spec.objects}
        self.n_passes = 0
        self._collision_world = CollisionWorld()  # physical layouts: meshes kept between checks

    # ---------------------------------------------------------------- label passes
    def label_pass(
        self, K=None, width=None, height=None, only=None, maps: tuple[str, ...] = ()
    ) -> passes.LabelPass:
        self.n_passes += 1
        path = os.path.join(self.tmpdir, f"labels_{self.n_passes}.exr")
        return passes.render_labels(
            path, self.K if K is None else K, width or self.W, height or self.H,
            self.world_from_cam, only, maps,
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
        D = float(np.linalg.norm(world_centre - self.world_from_cam[:3, 3]))
        if self.spec.layout == "physical":
            # On the ground in front of the target, clear of its footprint; other occluders
            # are kept clear by the search (collisions).
            built = build_mesh(occ.source)
            rests = rest_rotations(
                built.vertices, built.faces, repr(occ.source)
            ) if occ.category == "generic" else (np.eye(3),)  # fmt: skip
            rest = rests[int(placement.rest * len(rests)) % len(rests)]
            world_from_obj, scale = ground_pose(
                placement, self.world_from_cam, world_centre, t_radius, built.vertices,
                o_radius, rest, _footprint_radius(target), 1.0 if occ.rigid else None,
            )  # fmt: skip
        else:
            # Keep the occluder clear of the camera and of the target (bounding spheres).
            lam_max = (D - 1.2 * t_radius) / (D + 1.2 * placement.size * t_radius)
            lam = float(np.clip(placement.lam, 0.1, max(0.1, lam_max)))
            p = dataclasses.replace(placement, lam=lam)
            world_from_centre, scale = occluder_pose(
                p, self.world_from_cam, world_centre, t_radius, o_radius,
                1.0 if occ.rigid else None,
            )  # fmt: skip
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

    def search(
        self, target_gid: int, occs: list[ObjectSpec], full: np.ndarray, goal: float,
        placements, rng,
    ) -> None:  # fmt: skip
        """Set the offsets of the occluders `occs` aimed at a target so that the estimated
        covered share of its full silhouette reaches `goal` (occluders placed one after
        another)."""
        n_full = max(1, int(full.sum()))
        covered = np.zeros_like(full)
        for k, occ in enumerate(occs):
            share = goal * (k + 1) / len(occs)
            base = placements[occ.gt_id]

            def cover(p, occ=occ, covered=covered):
                self.place(occ, p)
                return ((covered | self.occluder_hull(occ)) & full).sum() / n_full

            # Even centred on the target the occluder covers too little (by the hull
            # estimate): grow it, up to MAX_OCCLUDER_SIZE.
            while (
                not occ.rigid
                and base.size < MAX_OCCLUDER_SIZE
                and cover(base.with_offset(0.0)) < share
            ):
                base = dataclasses.replace(base, size=min(MAX_OCCLUDER_SIZE, base.size * 1.25))

            def coverage(offset, occ=occ, base=base):
                return cover(base.with_offset(offset))

            best = bisect_offset(coverage, share, hi=2.5 + base.size)
            placements[occ.gt_id] = base.with_offset(best)
            self.place(occ, placements[occ.gt_id])
            covered |= self.occluder_hull(occ)

    def collisions(self, objects: list[ObjectSpec]) -> set[int]:
        """gt_ids of the occluders to move so that no two meshes among `objects`
        interpenetrate: of each colliding pair, the occluder (the later one of two)."""
        for o in objects:
            built = build_mesh(o.source)
            self._collision_world.set(
                str(o.gt_id), built.vertices * o.scale, built.faces, o.world_from_obj,
                key=float(o.scale),
            )  # fmt: skip
        self._collision_world.keep_only({str(o.gt_id) for o in objects})
        move = set()
        for pair in self._collision_world.pairs():
            a, b = sorted(int(name) for name in pair)
            # targets and distractors are placed clear of each other by the sampler
            movable = [g for g in (b, a) if self.by_gt[g].role == "occluder"]
            if movable:
                move.add(movable[0])
        return move

    def set_view(self, image: int) -> None:
        """Look through the camera of image `image` (spec.camera: a multi-view scene's view;
        the backdrop follows it, behind every object as seen from there). The K, world and
        objects stay."""
        self.world_from_cam = np.asarray(self.spec.camera(image), float)
        self.cam_from_world = se3.invert(self.world_from_cam)
        if self.spec.backdrop is None:
            return
        distance = self.spec.backdrop.distance
        if image > 0:  # the first view keeps the sampler's plane (single-view scenes as before)
            far = 0.0
            for o in self.spec.objects:
                centre, radius = _mesh_centre_radius(o)
                T = self.cam_from_world @ np.asarray(o.world_from_obj)
                z = float(T[2, :3] @ (centre * o.scale) + T[2, 3])
                far = max(far, z + 1.5 * radius * o.scale)
            distance = far + 0.5
        bscene.move_backdrop(self.spec, self.world_from_cam, distance)

    def show_image(self, image: int) -> None:
        """Show the objects of one image of the scene (a ladder's occluders of other images
        are hidden: no pixels, no shadows)."""
        for o in self.spec.objects:
            self.objs[o.gt_id].hide_render = not self.spec.in_image(o, image)


@dataclass
class ImageLabels:
    """The verified occlusion of one image of a scene: its objects (targets first, then the
    distractors, then its occluders; the image's gt_id of each is its index here), the exact
    label pass, every object's full silhouette and the occlusion figures (keyed by the spec's
    gt_id)."""

    image: int
    objects: list[ObjectSpec]
    label_pass: passes.LabelPass
    full: dict[int, np.ndarray]
    totals: dict[int, int]
    stats: dict
    #: spec gt_id -> the role written for it where it differs from the spec's
    roles: dict[int, str] = dataclasses.field(default_factory=dict)


#: fresh occluder placements (new directions, sizes and turns) tried for one image before its
#: scene attempt is given up; each round has spec.max_tries exact label passes
PLACEMENT_ROUNDS = 5
#: the highest estimated cover the search aims at, and the largest occluder size (Placement.
#: size, times the target's radius) it grows occluders to when even that cover falls short
MAX_GOAL = 1.0
MAX_OCCLUDER_SIZE = 2.5
#: physical layouts: an occluder that interpenetrates another object moves this share of the
#: way towards the camera (its lam is multiplied by it)
COLLISION_STEP = 0.85
COLLISION_STEPS = 10


def _occlude_image(r: SceneRenderer, image: int, full_t, totals_t) -> ImageLabels | None:
    """Place the occluders of one image until every target of it measures its requested
    level (None when PLACEMENT_ROUNDS rounds of spec.max_tries exact label passes do not reach
    them). Only the occluders move: the rest of the scene (a ladder's fixed part) stays."""
    spec = r.spec
    r.show_image(image)
    # The same stream for every image of a ladder: image L is then placed as the single-image
    # scene of level L of the same seed would be (its occluders are the same, synth.sampler).
    rng = np.random.default_rng([spec.seed, 17])
    targets = spec.targets()
    occluders = [o for o in spec.objects if o.role == "occluder" and spec.in_image(o, image)]
    requested = {o.gt_id: spec.requested_level(o, image) for o in targets}
    wanted: dict[int, float] = {}
    for o in targets:
        lvl = requested[o.gt_id]
        if lvl is not None and lvl > 0:
            lo, hi = spec.bins[lvl]
            wanted[o.gt_id] = float(rng.uniform(lo + 0.25 * (hi - lo), hi - 0.25 * (hi - lo)))
    lp = None
    for _round in range(PLACEMENT_ROUNDS):
        placements = {
            o.gt_id: random_placement(rng, o.category != "generic", spec.layout) for o in occluders
        }
        for o in occluders:  # uncontrolled occluders: a random offset, sometimes clear
            if requested[o.aimed_at] is None:
                placements[o.gt_id] = placements[o.gt_id].with_offset(rng.uniform(0, 3))
                r.place(o, placements[o.gt_id])
        lp = _search_levels(
            r, targets, occluders, requested, wanted, placements, full_t, totals_t, rng
        )
        if lp is not None:
            break
        if not wanted:  # nothing to search: another round would measure the same
            return None
    if lp is None:
        return None
    full, totals = dict(full_t), dict(totals_t)
    for o in occluders:  # their own full silhouettes, now that they are placed
        full[o.gt_id], totals[o.gt_id] = r.full_silhouette(o.gt_id)
    stats = measure(lp.id_map, full, totals)
    # A same-category occluder visible enough is a target of this image (no requested level).
    roles = _visible_same_category(occluders, stats, spec)
    objects = targets + spec.distractors() + occluders
    return ImageLabels(image, objects, lp, full, totals, stats, roles)


def _visible_same_category(objects, stats, spec) -> dict[int, str]:
    """{gt_id: "target"} of the same-category (rigid) objects among `objects` that are in the
    frame and at least spec.same_category_min_visible visible (their label `stats`): a
    same-category occluder that shows enough of itself is a target of the image, with no
    requested level."""
    return {
        o.gt_id: "target"
        for o in objects
        if o.rigid
        and stats[o.gt_id].full_in
        and 1.0 - stats[o.gt_id].occ_ratio >= spec.same_category_min_visible
    }


def _measure_view(r: SceneRenderer, image: int) -> ImageLabels:
    """Another camera view (image >= 1) of a multi-view scene, measured: the occluders stand
    where the search put them for image 0, so nothing moves; every object's full silhouette
    and one exact label pass from this view's camera give its occlusion figures. Its objects
    are image 0's, in the same order (gt_id k is the same object in every view); a same-
    category occluder is a target where enough of it is visible in this view."""
    spec = r.spec
    r.set_view(image)
    r.show_image(image)
    objects = spec.targets() + spec.distractors()
    objects += [o for o in spec.objects if o.role == "occluder" and spec.in_image(o, image)]
    full, totals = {}, {}
    for o in objects:
        full[o.gt_id], totals[o.gt_id] = r.full_silhouette(o.gt_id)
    lp = r.label_pass()
    stats = measure(lp.id_map, full, totals)
    roles = _visible_same_category(objects, stats, spec)
    return ImageLabels(image, objects, lp, full, totals, stats, roles)


def _drop_image(r: SceneRenderer, timer: _Timer) -> tuple[ImageLabels | None, str]:
    """A dropped layout's image 0 (layout "drop"): every object released (synth.drop.
    release_poses) and settled by the rigid-body simulation (synth.blender.physics.settle),
    up to spec.drop.max_drops drops of new seeds. A drop still moving at the time limit is
    retried; one whose targets miss their requested levels (exact label pass over the
    targets' and distractors' full silhouettes, rendered afresh per drop) is retried with
    the occluders' spread and sizes adapted (synth.drop.DropSearch). The spec's objects take
    the settled poses. Returns (labels, "") or (None, why the layout failed)."""
    spec = r.spec
    params = spec.drop
    assert params is not None
    targets, fixed = spec.targets(), spec.targets() + spec.distractors()
    occluders = [o for o in spec.objects if o.role == "occluder"]
    order = fixed + occluders
    objs = [r.objs[o.gt_id] for o in order]
    requested = {o.gt_id: spec.requested_level(o, 0) for o in targets}
    search, moving = DropSearch(), 0
    r.show_image(0)
    for k in range(params.max_drops):
        t = time.perf_counter()
        rel = release_poses(spec, k, search.spread, search.size)
        radii = [
            float(np.linalg.norm(build_mesh(o.source).vertices, axis=1).max()) * rel[o.gt_id].scale
            for o in order
        ]
        settled = physics.settle(
            objs, [rel[o.gt_id].world_from_obj for o in order], [rel[o.gt_id].scale for o in order],
            radii, params.settle_s, params.rest_speed,
        )  # fmt: skip
        timer.add("drop", t)
        if not settled.rested:
            moving += 1
            continue
        for o, T, scale in zip(order, settled.poses, settled.scales, strict=True):
            o.world_from_obj, o.scale = T.tolist(), float(scale)
        t = time.perf_counter()
        full, totals = {}, {}
        for o in fixed:
            full[o.gt_id], totals[o.gt_id] = r.full_silhouette(o.gt_id)
        lp = r.label_pass()
        stats = measure(lp.id_map, full, totals)
        missed = [
            o.gt_id for o in targets
            if requested[o.gt_id] is not None
            and level_of(stats[o.gt_id].occ_ratio, spec.bins) != requested[o.gt_id]
        ]  # fmt: skip
        for gid in missed:
            search.update(gid, stats[gid].occ_ratio, spec.bins[requested[gid] or 0])
        if missed:
            timer.add("occlusion_search", t)
            continue
        for o in occluders:
            full[o.gt_id], totals[o.gt_id] = r.full_silhouette(o.gt_id)
        stats = measure(lp.id_map, full, totals)
        timer.add("occlusion_search", t)
        roles = _visible_same_category(occluders, stats, spec)
        return ImageLabels(0, order, lp, full, totals, stats, roles), ""
    why = f"drop: {moving} of {params.max_drops} drops not at rest within {params.settle_s} s"
    return None, why + (
        ", the others missed the occlusion levels" if moving < params.max_drops else ""
    )


def _separate(r: SceneRenderer, objects: list[ObjectSpec], placements) -> bool:
    """Step occluders that interpenetrate another object towards the camera until no two
    meshes do (at most COLLISION_STEPS steps); whether that was reached."""
    for _ in range(COLLISION_STEPS):
        hit = r.collisions(objects)
        if not hit:
            return True
        for gid in hit:
            p = placements[gid]
            placements[gid] = dataclasses.replace(p, lam=p.lam * COLLISION_STEP)
            r.place(r.by_gt[gid], placements[gid])
    return not r.collisions(objects)


def _search_levels(
    r: SceneRenderer, targets, occluders, requested, wanted, placements, full_t, totals_t, rng
) -> passes.LabelPass | None:
    """One round of the occlusion search from `placements`: offsets searched on hull
    estimates towards each target's goal, verified by an exact label pass, the goals corrected
    by the measured error, up to spec.max_tries passes. The verified pass, or None."""
    spec = r.spec
    goals = dict(wanted)
    for _ in range(spec.max_tries):
        for gid, goal in goals.items():
            aimed = [o for o in occluders if o.aimed_at == gid]
            r.search(gid, aimed, full_t[gid], goal, placements, rng)
        fixed = targets + spec.distractors()
        if spec.layout == "physical" and not _separate(r, fixed + occluders, placements):
            return None
        lp = r.label_pass()
        stats = measure(lp.id_map, full_t, totals_t)
        ok = True
        for o in targets:
            lvl = requested[o.gt_id]
            if lvl is None:
                continue
            s = stats[o.gt_id]
            if level_of(s.occ_ratio, spec.bins) != lvl:
                ok = False
                if o.gt_id not in goals:
                    continue
                if goals[o.gt_id] >= wanted[o.gt_id] + 0.15 and s.occ_ratio < wanted[o.gt_id]:
                    # Too little cover although the search already aims well beyond the goal
                    # (the hull over-estimates see-through occluders, such as chairs, and
                    # ground-standing ones reach only so high): make them bigger.
                    for occ in occluders:
                        if occ.aimed_at == o.gt_id:
                            p = placements[occ.gt_id]
                            size = min(MAX_OCCLUDER_SIZE, p.size * 1.3)
                            placements[occ.gt_id] = dataclasses.replace(p, size=size)
                # Secant-like correction of the estimate's bias, kept inside [0, MAX_GOAL].
                goals[o.gt_id] = float(
                    np.clip(goals[o.gt_id] + wanted[o.gt_id] - s.occ_ratio, 0.0, MAX_GOAL)
                )
        if ok:
            return lp
    return None


def render_scene(
    spec: SceneSpec,
    out_scene_dir: Path,
    textures,
    image_format: str,
    threads: int = 1,
    device: str = "CPU",
    label_maps: tuple[str, ...] = (),
) -> SceneResult:
    """Render, label and write one scene attempt: one image, or one per level of a ladder
    (spec.ladder: the targets' silhouettes are rendered once, each image's occluders placed
    with the others hidden, then the images rendered one after another in one scene, so that
    only the occluders differ), or one per camera view (spec.views: the layout, occluder
    search and collisions done once, for image 0; the other views measured, _measure_view);
    a dropped layout's image 0 is settled and measured by _drop_image.
    Returns ok=False when some image's requested levels were not met within spec.max_tries
    exact label passes (nothing is written then: a ladder is kept whole or not at all).
    `label_maps` ("nocs", "normal"; config `label_maps`): one more label pass per image gives
    those maps (_write_label_maps)."""
    timer = _Timer()
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="c2f_labels_") as tmpdir:
        r = SceneRenderer(spec, textures, tmpdir, threads, device)
        timer.add("build", t0)
        targets = spec.targets()
        images: list[ImageLabels] = []
        searched = spec.image_count() if spec.ladder is not None else 1
        failure = "occlusion levels not met"
        if spec.layout == "drop":  # the drops move every object: silhouettes per drop
            dropped, failure = _drop_image(r, timer)
            images += [dropped] if dropped is not None else []
        else:
            t = time.perf_counter()
            full_t, totals_t = {}, {}
            for o in spec.objects:  # occluders out of the way while targets' silhouettes render
                r.objs[o.gt_id].hide_render = o.role == "occluder"
            for o in targets + spec.distractors():  # fixed in every image
                full_t[o.gt_id], totals_t[o.gt_id] = r.full_silhouette(o.gt_id)
            timer.add("silhouettes", t)
            t = time.perf_counter()
            for image in range(searched):
                labels = _occlude_image(r, image, full_t, totals_t)
                if labels is None:
                    break
                images.append(labels)
            timer.add("occlusion_search", t)
        if len(images) == searched and spec.views:  # the other views: measured, never retried
            t = time.perf_counter()
            images += [_measure_view(r, image) for image in range(1, spec.image_count())]
            timer.add("views", t)
        ok = len(images) == spec.image_count()
        result = SceneResult(spec.scene_id, ok, attempt=spec.attempt, label_passes=r.n_passes)
        if not ok:
            failed = len(images)
            level = spec.ladder[failed] if spec.ladder is not None else None
            result.reason = failure + (
                f" (image {failed}, level {level})" if level is not None else ""
            )
            result.failed_level = level
            result.seconds = timer.t
            return result

        ext = ".png" if image_format == "png" else ".jpg"
        with records.scene_transaction(out_scene_dir) as tmp_scene:
            frames = []
            for im in images:
                t = time.perf_counter()
                if spec.views:
                    r.set_view(im.image)
                r.show_image(im.image)
                rgb_file = records.rgb_path(tmp_scene, im.image, ext)
                rgb_file.parent.mkdir(parents=True, exist_ok=True)
                passes.render_rgb(
                    str(rgb_file), r.K, r.W, r.H, r.world_from_cam, spec.samples, spec.denoise,
                    spec.cycles_seed, image_format,
                )  # fmt: skip
                strip_image_metadata(rgb_file)
                timer.add("rgb", t)
                t = time.perf_counter()
                frames.append(_image_labels(tmp_scene, spec, r, im))
                timer.add("write", t)
                if label_maps:
                    t = time.perf_counter()
                    _write_label_maps(tmp_scene, r, im, tuple(label_maps))
                    timer.add("label_maps", t)
            records.write_scene_labels(tmp_scene, frames)
        result.levels = [
            level_of(im.stats[o.gt_id].occ_ratio, spec.bins) for im in images for o in targets
        ]
        result.categories = {o.gt_id: o.category for o in targets}
        result.images = len(images)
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


def _scaled_models(tmp_scene: Path, spec: SceneSpec, im: ImageLabels) -> dict[int, int]:
    """Give every object of the image rendered as a scaled copy of its model (scale != 1, the
    resized occluders) a model of its own, that scaled mesh, so that the BOP files alone are
    exact: its obj_id (synth.obj_ids.scaled_obj_id: split, scene, spec gt_id), its PLY,
    models_info.json and dataset.json `models` entries (category: the source model's,
    instance "<instance>@x<scale>"), registered under the dataset's lock
    (records.register_models) before the scene's transaction commits. Returns {spec gt_id:
    obj_id}. A scene rendered outside a dataset (no dataset.json beside its split folder, as
    in bench/synth_throughput.py) registers nothing: {} (pool obj_id and scale kept)."""
    scaled = [o for o in im.objects if float(o.scale) != 1.0]
    root = tmp_scene.parent.parent  # scene_transaction: beside DATASET/<split>/<scene_id>
    if not scaled or not (root / "dataset.json").is_file():
        return {}
    index = split_index(records.read_dataset_info(root), tmp_scene.parent.name)
    own: dict[int, int] = {}
    models = {}
    for o in scaled:
        built = build_mesh(o.source)
        own[o.gt_id] = scaled_obj_id(index, spec.scene_id, o.gt_id)
        models[own[o.gt_id]] = (
            records.ModelInfo(o.category, f"{o.instance}@x{float(o.scale):.4f}"),
            built.vertices * float(o.scale),
            built.faces,
        )
    records.register_models(root, models)
    return own


def _image_labels(tmp_scene: Path, spec: SceneSpec, r: SceneRenderer, im: ImageLabels):
    """Write one image's depth and masks; returns its FrameRecord. The image's gt_ids are
    the objects' indices in `im.objects` (targets first, so a target keeps its gt_id in
    every image of a ladder); the label pass's pass indices are the spec's gt_ids + 1."""
    lp, full, stats = im.label_pass, im.full, im.stats
    local = {o.gt_id: k for k, o in enumerate(im.objects)}
    own = _scaled_models(tmp_scene, spec, im)
    records.write_depth(records.depth_path(tmp_scene, im.image), lp.depth)
    objects = []
    for o in im.objects:
        gid = o.gt_id
        visible = (lp.id_map == gid + 1) & full[gid]
        records.write_mask(records.mask_path(tmp_scene, im.image, local[gid]), full[gid])
        records.write_mask(
            records.mask_path(tmp_scene, im.image, local[gid], visible=True), visible
        )
        # BOP poses are rigid: an object rendered as a scaled copy of its model (an occluder;
        # targets have scale 1) is labelled as its own scaled model (_scaled_models) at its
        # rigid pose, scale 1.0; scene_gt_c2f keeps the pool model and its scale (applied to
        # the model in its own frame first) as source_obj_id and source_scale.
        world_from_obj = np.asarray(o.world_from_obj)
        cam_from_obj = r.cam_from_world @ world_from_obj
        s = stats[gid]
        n_full = int(full[gid].sum())
        info = records.gt_info_from_masks(full[gid], visible)
        vp = None
        if cam_from_obj[2, 3] > 0:
            vp = pascal3d.from_cam_from_obj(cam_from_obj, r.K)
        requested = spec.requested_level(o, im.image) if o.role == "target" else None
        ladder = {"ladder": spec.scene_id} if spec.ladder is not None else {}
        scale = {"scale": float(o.scale)}
        if gid in own:
            scale = {"scale": 1.0, "source_obj_id": o.obj_id, "source_scale": float(o.scale)}
        c2f = C2FInfo(
            category=o.category,
            instance=o.instance,
            role=im.roles.get(o.gt_id, o.role),
            viewpoint=vp,
            occ_ratio=float(s.occ_ratio),
            trunc_ratio=float(s.trunc_ratio),
            level=level_of(s.occ_ratio, spec.bins) if n_full else None,
            occluders={local[g]: n for g, n in s.occluders.items()},
            seed=spec.seed,
            extra={
                "requested_level": requested,
                "attempt": spec.attempt,
                **scale,
                **ladder,
                **({"aimed_at": o.aimed_at} if o.aimed_at is not None else {}),
            },
        )
        objects.append(ObjectRecord(own.get(gid, o.obj_id), cam_from_obj, info, c2f))
    return FrameRecord(im.image, CameraRecord(r.K, 1.0, r.world_from_cam), objects)


def _write_label_maps(
    tmp_scene: Path, r: SceneRenderer, im: ImageLabels, maps: tuple[str, ...]
) -> None:
    """Write an image's NOCS and / or normal map (posecore.records.label_maps) from one more
    label pass of it with those passes on: the same rays as its verified label pass (its ids
    are checked to be the same, pixel for pixel), so the maps agree with the masks exactly.
    NOCS: on the pixels of the image's targets (the role written for it), each normalised by
    its category's cuboid in dataset.json; normals: wherever there is a surface."""
    r.show_image(im.image)
    lp = r.label_pass(maps=maps)
    if not np.array_equal(lp.id_map, im.label_pass.id_map):
        n = int((lp.id_map != im.label_pass.id_map).sum())
        raise RuntimeError(f"label-maps pass of image {im.image}: {n} pixel id(s) differ")
    if "nocs" in maps:
        root = tmp_scene.parent.parent  # scene_transaction: beside DATASET/<split>/<scene_id>
        if not (root / "dataset.json").is_file():
            raise RuntimeError(f"label_maps nocs: no dataset.json in {root} (category cuboids)")
        cats = records.read_dataset_info(root).categories
        cuboids = {
            o.gt_id + 1: (cats[o.category].cuboid_lower, cats[o.category].cuboid_upper)
            for o in im.objects
            if im.roles.get(o.gt_id, o.role) == "target"
        }
        assert lp.object_coords is not None
        nocs = records.nocs_map(lp.id_map, lp.object_coords, cuboids)
        records.write_label_map(records.nocs_path(tmp_scene, im.image), "nocs", nocs)
    if "normal" in maps:
        assert lp.normals_world is not None
        normals = records.camera_normals(lp.normals_world, r.cam_from_world, lp.depth > 0)
        records.write_label_map(records.normal_path(tmp_scene, im.image), "normal", normals)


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
                r.place(o, p.with_offset(rng.uniform(0, 1.5)))
        passes.render_rgb(
            rgb_file, r.K, r.W, r.H, r.world_from_cam, spec.samples, spec.denoise,
            spec.cycles_seed, image_format,
        )  # fmt: skip
    return time.perf_counter() - t0
