"""Procedural shapes (synth.shapes): frame (centred, z up, front -y), metric sizes, parts,
determinism, variation, outward winding, and the cuboid helpers."""

from __future__ import annotations

import numpy as np
import pytest

from posecore.cuboid import cuboid_bounds
from synth.shapes import (
    CATEGORIES,
    VARIANTS,
    instance_surface_points,
    instance_vertices,
    make_instance,
)

SEEDS = (0, 1, 2, 3, 4, 2**32 - 1)

# Bounding-box extents (x, y, z) in metres that every instance must fall inside: min, max.
SIZE_RANGES = {
    "aeroplane": ((8.0, 70.0), (6.5, 64.0), (2.0, 20.0)),
    "bicycle": ((0.35, 0.9), (1.35, 2.0), (0.75, 1.25)),
    "boat": ((0.9, 10.0), (2.5, 32.0), (0.45, 22.0)),
    "bottle": ((0.05, 0.12), (0.05, 0.12), (0.18, 0.36)),
    "bus": ((1.95, 2.95), (5.8, 14.0), (2.45, 4.5)),
    "car": ((1.6, 2.25), (3.7, 5.5), (1.25, 1.95)),
    "chair": ((0.38, 1.1), (0.4, 0.95), (0.7, 1.2)),
    "diningtable": ((0.75, 2.5), (0.7, 1.35), (0.7, 0.8)),
    "motorbike": ((0.55, 1.05), (1.55, 2.6), (0.85, 1.5)),
    "sofa": ((1.1, 2.7), (0.7, 1.85), (0.65, 1.05)),
    "train": ((2.6, 3.35), (10.0, 27.0), (3.3, 4.9)),
    "tvmonitor": ((0.3, 1.75), (0.02, 0.6), (0.28, 1.2)),
}

# Parts whose faces must reach the lowest plane (what the object stands on) and alone do so.
GROUND_PARTS = {
    "bicycle": "tyre",
    "boat": "hull",
    "bus": "tyre",
    "car": "tyre",
    "motorbike": "tyre",
    "train": "wheel",
}

# (a front part, a rear part): the front one lies further toward -y.
FRONT_BACK = {
    "aeroplane": ("cockpit", "tail"),
    "bicycle": ("handlebar", "saddle"),
    "bus": ("headlight", "taillight"),
    "car": ("headlight", "taillight"),
    "chair": ("seat", "backrest"),
    "motorbike": ("headlight", "taillight"),
    "sofa": ("seat", "backrest"),
    "train": ("headlight", "taillight"),
    "tvmonitor": ("screen", "bezel"),
}

# Categories whose length runs along y (front at -y).
LENGTHWISE = ("bicycle", "boat", "bus", "car", "motorbike", "train")


@pytest.fixture(scope="module")
def instances():
    """{(category, seed): Instance}, plus every variant once under seed 7."""
    out = {(c, s): make_instance(c, s) for c in CATEGORIES for s in SEEDS}
    for c in CATEGORIES:
        for v in VARIANTS[c]:
            out[(c, v)] = make_instance(c, 7, variant=v)
    return out


def _of(instances, category):
    return [inst for (c, _), inst in instances.items() if c == category]


def test_categories_and_variants():
    assert len(CATEGORIES) == len(set(CATEGORIES)) == 12
    assert set(VARIANTS) == set(CATEGORIES)
    assert all(len(v) >= 3 for v in VARIANTS.values())


@pytest.mark.parametrize("category", CATEGORIES)
def test_parts_and_mesh_are_consistent(instances, category):
    for inst in _of(instances, category):
        n_faces = len(inst.mesh.faces)
        assert inst.category == category
        assert inst.variant in VARIANTS[category]
        assert inst.name.startswith(inst.variant + "_")
        assert 60 <= n_faces <= 5000, (inst.name, n_faces)  # light enough for CPU rendering
        assert inst.part_ids.shape == (n_faces,)
        assert inst.part_ids.dtype.kind == "i"
        n_parts = len(inst.part_names)
        assert len(set(inst.part_names)) == n_parts
        assert len(inst.part_materials) == n_parts
        assert inst.part_colors.shape == (n_parts, 3)
        assert np.all((inst.part_colors >= 0) & (inst.part_colors <= 1))
        # every declared part has faces, every face has a part
        assert set(np.unique(inst.part_ids)) == set(range(n_parts))
        assert np.all(np.isfinite(inst.mesh.vertices))


@pytest.mark.parametrize("category", CATEGORIES)
def test_bounding_box_centred_at_origin(instances, category):
    for inst in _of(instances, category):
        lo, hi = inst.mesh.bounds
        size = float(np.max(hi - lo))
        assert np.all(np.abs((lo + hi) / 2) < 1e-6 * size), inst.name


@pytest.mark.parametrize("category", CATEGORIES)
def test_metric_sizes_in_range(instances, category):
    ranges = np.array(SIZE_RANGES[category])  # (3 axes, min / max)
    for inst in _of(instances, category):
        ext = inst.extents
        ok = (ext >= ranges[:, 0]) & (ext <= ranges[:, 1])
        assert ok.all(), f"{inst.name}: extents {np.round(ext, 3)} outside {ranges.tolist()}"


@pytest.mark.parametrize("category", sorted(GROUND_PARTS))
def test_z_up_wheels_or_keel_at_the_bottom(instances, category):
    part = GROUND_PARTS[category]
    for inst in _of(instances, category):
        z = inst.mesh.vertices[:, 2]
        z_min = z.min()
        assert inst.part_vertices(part)[:, 2].min() == pytest.approx(z_min, abs=1e-9)
        others = [p for p in inst.part_names if p != part]
        lowest_other = min(inst.part_vertices(p)[:, 2].min() for p in others)
        assert lowest_other > z_min + 0.01, (inst.name, part)


@pytest.mark.parametrize("category", ["chair", "sofa"])
def test_z_up_seat_height(instances, category):
    for inst in _of(instances, category):
        floor = inst.mesh.vertices[:, 2].min()
        seat_top = inst.part_vertices("seat")[:, 2].max()
        assert 0.35 <= seat_top - floor <= 0.56, (inst.name, seat_top - floor)


def test_z_up_tops_of_tables_bottles_and_tails(instances):
    for category, part in (("diningtable", "top"), ("bottle", "cap"), ("aeroplane", "tail")):
        for inst in _of(instances, category):
            z = inst.mesh.vertices[:, 2]
            assert inst.part_vertices(part)[:, 2].max() == pytest.approx(z.max()), inst.name
            if category == "diningtable":
                assert 0.7 <= z.max() - z.min() <= 0.8
            if category == "bottle":
                assert inst.part_vertices("body")[:, 2].min() == pytest.approx(z.min())


def test_z_up_displays_stand_on_their_stand(instances):
    for inst in _of(instances, "tvmonitor"):
        z = inst.mesh.vertices[:, 2]
        screen = inst.part_vertices("screen")
        if inst.variant == "wall":
            continue
        assert inst.part_vertices("stand")[:, 2].min() == pytest.approx(z.min()), inst.name
        assert screen[:, 2].min() > z.min() + 0.01


@pytest.mark.parametrize("category", sorted(FRONT_BACK))
def test_front_toward_minus_y(instances, category):
    front, back = FRONT_BACK[category]
    for inst in _of(instances, category):
        y_front = inst.part_vertices(front)[:, 1].mean()
        y_back = inst.part_vertices(back)[:, 1].mean()
        assert y_front < y_back, (inst.name, front, y_front, back, y_back)


def test_front_of_displays_is_the_screen(instances):
    for inst in _of(instances, "tvmonitor"):
        head = [p for p in ("bezel", "back") if p in inst.part_names]
        screen_y = inst.part_vertices("screen")[:, 1].min()
        assert all(screen_y < inst.part_vertices(p)[:, 1].min() for p in head), inst.name
        if inst.variant == "wall":  # nothing else in front of the screen
            assert screen_y == pytest.approx(inst.mesh.vertices[:, 1].min())
        # the screen's front face looks toward -y
        faces = inst.part_faces("screen")
        normals = inst.mesh.face_normals[faces]
        areas = inst.mesh.area_faces[faces]
        front = normals[:, 1] < -0.99
        assert areas[front].sum() > 0.4 * areas.sum()  # a thin plate: front, back, rim


@pytest.mark.parametrize("category", LENGTHWISE)
def test_length_runs_along_y(instances, category):
    for inst in _of(instances, category):
        ext = inst.extents
        assert ext[1] > ext[0], (inst.name, ext)


def test_aeroplane_fuselage_along_y_wings_along_x(instances):
    for inst in _of(instances, "aeroplane"):
        fus = np.ptp(inst.part_vertices("fuselage"), axis=0)
        wing = np.ptp(inst.part_vertices("wing"), axis=0)
        assert fus[1] > 4 * fus[0] and wing[0] > wing[1], inst.name


def test_boat_bow_is_narrow_and_at_minus_y(instances):
    for inst in _of(instances, "boat"):
        hull = inst.part_vertices("hull")
        y0, y1 = hull[:, 1].min(), hull[:, 1].max()
        length = y1 - y0
        bow = np.abs(hull[hull[:, 1] < y0 + 0.12 * length, 0]).max()
        stern = np.abs(hull[hull[:, 1] > y1 - 0.12 * length, 0]).max()
        assert bow < 0.8 * stern, (inst.name, bow, stern)


def test_tables_and_sofas_are_wider_than_deep(instances):
    for inst in _of(instances, "diningtable"):
        assert inst.extents[0] >= inst.extents[1] - 1e-9, inst.name
    for inst in _of(instances, "sofa"):
        assert inst.extents[0] > inst.extents[1], inst.name


@pytest.mark.parametrize("category", CATEGORIES)
def test_deterministic_for_a_seed(instances, category):
    a = instances[(category, 3)]
    b = make_instance(category, 3)
    assert a.name == b.name and a.part_names == b.part_names
    np.testing.assert_array_equal(a.mesh.vertices, b.mesh.vertices)
    np.testing.assert_array_equal(a.mesh.faces, b.mesh.faces)
    np.testing.assert_array_equal(a.part_ids, b.part_ids)
    np.testing.assert_array_equal(a.part_colors, b.part_colors)
    c = make_instance(category, np.uint32(3))  # numpy integers are seeds too
    np.testing.assert_array_equal(a.mesh.vertices, c.mesh.vertices)


@pytest.mark.parametrize("category", CATEGORIES)
def test_seeds_vary_proportions_and_parts(instances, category):
    insts = [instances[(category, s)] for s in SEEDS]
    extents = np.array([i.extents for i in insts])
    for i in range(len(insts)):
        for j in range(i + 1, len(insts)):
            assert not np.allclose(extents[i], extents[j]), (category, SEEDS[i], SEEDS[j])
    assert len({i.variant for i in insts}) >= 2, category
    # forcing a variant changes the parts or the proportions, and is honoured
    forced = [instances[(category, v)] for v in VARIANTS[category]]
    assert [i.variant for i in forced] == list(VARIANTS[category])
    assert len({(i.part_names, tuple(np.round(i.extents, 6))) for i in forced}) == len(forced)


def test_bad_input():
    with pytest.raises(ValueError, match="category"):
        make_instance("cat", 0)
    with pytest.raises(ValueError, match="variant"):
        make_instance("car", 0, variant="tank")
    for bad in (-1, 1.5, True, "3"):
        with pytest.raises(ValueError, match="seed"):
            make_instance("car", bad)


@pytest.mark.parametrize("category", CATEGORIES)
def test_pieces_are_closed_and_wound_outward(instances, category):
    # Pieces share no vertices, so each connected component is one primitive or hull.
    inst = instances[(category, 0)]
    pieces = inst.mesh.split(only_watertight=False)
    assert len(pieces) > 1
    for piece in pieces:
        assert piece.is_watertight, (inst.name, len(piece.faces))
        assert piece.volume > 0, inst.name


def test_cuboid_from_instance_vertices(instances):
    cars = _of(instances, "car")
    verts = instance_vertices(cars)
    assert len(verts) == len(cars) and all(v.shape[1] == 3 for v in verts)
    lower, upper = cuboid_bounds(verts)
    allv = np.concatenate(verts)
    assert np.all(lower >= allv.min(axis=0) - 1e-12) and np.all(upper <= allv.max(axis=0) + 1e-12)
    assert (upper - lower)[1] > (upper - lower)[0]  # the car cuboid is long along y
    with pytest.raises(ValueError):
        instance_vertices([])


def test_cuboid_from_surface_points(instances):
    planes = _of(instances, "aeroplane")
    pts = instance_surface_points(planes, n_per_instance=500, seed=1)
    assert [p.shape for p in pts] == [(500, 3)] * len(planes)
    again = instance_surface_points(planes, n_per_instance=500, seed=1)
    np.testing.assert_array_equal(pts[0], again[0])
    for inst, p in zip(planes, pts, strict=True):
        lo, hi = inst.mesh.bounds
        assert np.all(p >= lo - 1e-9) and np.all(p <= hi + 1e-9)
    lower, upper = cuboid_bounds(pts)
    assert np.all(upper > lower)
    with pytest.raises(ValueError, match="n_per_instance"):
        instance_surface_points(planes, n_per_instance=0)


# Requested-only car variants (synth.shapes.car.make_car, the config's car_variants): extents
# (x, y, z) in metres, min / max, like SIZE_RANGES.
EXTRA_CAR_SIZES = {
    "van": ((1.85, 2.2), (4.5, 5.6), (1.85, 2.25)),
    "sports": ((1.8, 2.15), (4.1, 4.9), (1.05, 1.3)),
}


@pytest.mark.parametrize("variant", sorted(EXTRA_CAR_SIZES))
def test_extra_car_variants(variant):
    from synth.shapes.car import make_car

    ranges = np.array(EXTRA_CAR_SIZES[variant])
    cars = [make_car(s, variant) for s in SEEDS]
    for inst in cars:
        assert inst.variant == variant and inst.name == f"{variant}_{inst.name.split('_')[-1]}"
        ext = inst.extents
        assert ((ext >= ranges[:, 0]) & (ext <= ranges[:, 1])).all(), (inst.name, ext)
        lo, hi = inst.mesh.bounds
        assert np.all(np.abs((lo + hi) / 2) < 1e-6 * ext.max())
        z_min = inst.mesh.vertices[:, 2].min()
        assert inst.part_vertices("tyre")[:, 2].min() == pytest.approx(z_min, abs=1e-9)
        y = {p: inst.part_vertices(p)[:, 1].mean() for p in ("headlight", "taillight")}
        assert y["headlight"] < y["taillight"]
        assert 60 <= len(inst.mesh.faces) <= 5000
        for piece in inst.mesh.split(only_watertight=False):
            assert piece.is_watertight and piece.volume > 0, inst.name
    again = make_car(SEEDS[2], variant)
    np.testing.assert_array_equal(again.mesh.vertices, cars[2].mesh.vertices)
    # other proportions than today's five: vans are the tallest, sports cars the lowest
    todays = [make_instance("car", s).extents[2] for s in SEEDS]
    heights = [c.extents[2] for c in cars]
    assert min(heights) > max(todays) if variant == "van" else max(heights) < min(todays)
