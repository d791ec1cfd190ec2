import numpy as np
import pytest
import trimesh

from posecore import cuboid


def test_shortest_interval_known_values():
    vals = np.concatenate([np.arange(100.0), [1000.0]])  # one outlier in 101 values
    assert cuboid.shortest_interval(vals, 0.99) == (0.0, 99.0)
    assert cuboid.shortest_interval([5.0, 1.0, 3.0], 1.0) == (1.0, 5.0)


def test_bounds_drop_outliers_and_cover_99_percent(rng):
    a = rng.uniform([-2, -1, -0.5], [2, 1, 0.5], size=(5000, 3))
    b = rng.uniform([-2, -1, -0.5], [2, 1, 0.5], size=(5000, 3))
    outliers = np.full((20, 3), 50.0)
    lo, hi = cuboid.cuboid_bounds([a, np.vstack([b, outliers])])
    assert np.all(hi < 2.1) and np.all(lo > -2.1)
    allv = np.vstack([a, b, outliers])
    for ax in range(3):
        inside = np.mean((allv[:, ax] >= lo[ax]) & (allv[:, ax] <= hi[ax]))
        assert inside >= 0.99


def test_cuboid_mesh_properties():
    m = cuboid.make_cuboid([-2.0, -0.9, -0.7], [2.0, 0.9, 0.7], 1100)
    assert 1000 <= len(m.vertices) <= 1200
    assert 1600 <= len(m.faces) <= 2100
    # six contiguous side ranges covering all vertices, each vertex on its side's plane
    assert m.side_ranges[0][0] == 0 and m.side_ranges[-1][1] == len(m.vertices)
    for i, (a, b) in enumerate(m.side_ranges):
        axis, sign = i // 2, (-1, 1)[i % 2]
        plane = m.upper[axis] if sign > 0 else m.lower[axis]
        np.testing.assert_allclose(m.vertices[a:b, axis], plane)
    # faces never mix sides, are non-degenerate and face outward
    side = m.vertex_side
    assert np.all(side[m.faces[:, 0]] == side[m.faces[:, 1]])
    assert np.all(side[m.faces[:, 0]] == side[m.faces[:, 2]])
    tm = trimesh.Trimesh(m.vertices, m.faces, process=False)
    assert np.all(tm.area_faces > 0)
    assert tm.area == pytest.approx(2 * (4 * 1.8 + 4 * 1.4 + 1.8 * 1.4))
    centre_to_face = tm.triangles_center - (m.lower + m.upper) / 2
    assert np.all(np.einsum("ij,ij->i", tm.face_normals, centre_to_face) > 0)
    # outward normals mean the closed surface has positive signed volume
    assert tm.volume == pytest.approx(4 * 1.8 * 1.4)


def test_cuboid_is_deterministic():
    a = cuboid.make_cuboid([-1, -1, -1], [1, 2, 3], 900)
    b = cuboid.make_cuboid([-1, -1, -1], [1, 2, 3], 900)
    np.testing.assert_array_equal(a.vertices, b.vertices)
    np.testing.assert_array_equal(a.faces, b.faces)


def test_add_keypoints():
    kp = cuboid.add_keypoints([-1, -2, -3], [1, 2, 3])
    assert kp.shape == (26, 3)
    assert not np.any(np.all(kp == 0, axis=1))  # no centre
    assert len({tuple(p) for p in kp}) == 26
    assert set(np.unique(kp[:, 1])) == {-2.0, 0.0, 2.0}


def test_mirror_map_is_an_involution_onto_mirrored_positions():
    m = cuboid.make_cuboid([-2.0, -1.0, -0.5], [2.0, 1.0, 0.5], 800)
    mm = cuboid.mirror_vertex_map(m, axis=0)
    np.testing.assert_array_equal(mm[mm], np.arange(len(mm)))
    mirrored = m.vertices * [-1, 1, 1]
    np.testing.assert_allclose(m.vertices[mm], mirrored, atol=1e-9)


def test_bad_input():
    with pytest.raises(ValueError, match="upper"):
        cuboid.make_cuboid([0, 0, 0], [1, 0, 1])
    with pytest.raises(ValueError, match="model_vertices"):
        cuboid.cuboid_bounds([])
    with pytest.raises(ValueError, match=r"model_vertices\[0\]: expected shape"):
        cuboid.cuboid_bounds([np.zeros((3, 2))])


def test_diagonal_known_value_and_bad_input():
    """The one diameter definition: a 3-4-12 box has diagonal 13, whatever its offset; the
    mesh's diameter is the same number; a wrong shape names the argument."""
    assert cuboid.diagonal([1, 1, 1], [4, 5, 13]) == pytest.approx(13.0)
    mesh = cuboid.make_cuboid([-2.0, -1.0, -0.7], [2.0, 1.0, 0.7], n_vertices=200)
    assert mesh.diameter == pytest.approx(np.linalg.norm([4.0, 2.0, 1.4]))
    with pytest.raises(ValueError, match="upper"):
        cuboid.diagonal([0, 0, 0], [1, 1])
