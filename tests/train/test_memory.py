"""train.memory: EMA update, FIFO clutter queue, rebuild from a state_dict."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from posecore.cuboid import make_cuboid
from train.memory import MeshStats, NeuralMesh, NeuralMeshBank


def _mesh(C=4, Q=3):
    g = torch.Generator().manual_seed(0)
    return NeuralMesh.create([-1, -1, -1], [1, 1, 1], 30, C, Q, g)


def test_create_matches_posecore_cuboid():
    m = _mesh()
    ref = make_cuboid([-1, -1, -1], [1, 1, 1], 30)
    np.testing.assert_array_equal(m.vertices.numpy(), ref.vertices)
    np.testing.assert_array_equal(m.faces.numpy(), ref.faces)
    np.testing.assert_array_equal(m.cuboid().vertices, ref.vertices)
    torch.testing.assert_close(m.vertex_features.norm(dim=1), torch.ones(m.num_vertices))


def test_ema_update_known_values_and_unseen_vertices_unchanged():
    m = _mesh()
    V, C = m.vertex_features.shape
    before = m.vertex_features.clone()
    f = F.normalize(torch.randn(3, C), dim=1)
    labels = torch.tensor([2, 2, 5])
    st = m.stats(f, labels, torch.zeros(0, C), torch.zeros(0, dtype=torch.bool))
    m.update(st, momentum=0.9)
    want2 = F.normalize(0.9 * before[2] + 0.1 * (f[0] + f[1]) / 2, dim=0)
    want5 = F.normalize(0.9 * before[5] + 0.1 * f[2], dim=0)
    torch.testing.assert_close(m.vertex_features[2], want2)
    torch.testing.assert_close(m.vertex_features[5], want5)
    others = [i for i in range(V) if i not in (2, 5)]
    torch.testing.assert_close(m.vertex_features[others], before[others])


def test_clutter_fifo_wraps_and_skips_invalid_rows():
    m = _mesh(C=2, Q=3)
    rows = F.normalize(torch.tensor([[1.0, 0], [0, 1.0], [1.0, 1.0], [-1.0, 0]]), dim=1)
    valid = torch.tensor([True, False, True, True])
    V = m.num_vertices
    st = MeshStats(torch.zeros(V, 2), torch.zeros(V), rows, valid)
    m.update(st, 0.96)
    # Three valid rows fill slots 0, 1, 2; the pointer wraps to 0.
    torch.testing.assert_close(m.clutter, rows[valid])
    assert int(m.clutter_ptr) == 0
    st2 = MeshStats(torch.zeros(V, 2), torch.zeros(V), rows[1:2], torch.tensor([True]))
    m.update(st2, 0.96)
    torch.testing.assert_close(m.clutter[0], rows[1])
    assert int(m.clutter_ptr) == 1 and int(m.updates) == 2


def test_bank_round_trip_through_state_dict():
    bank = NeuralMeshBank.create(
        {"car": ([-1, -2, -0.5], [1, 2, 0.5]), "chair": ([-0.3] * 3, [0.3] * 3)}, 60, 8, 5, seed=1
    )
    state = bank.state_dict()
    again = NeuralMeshBank.from_state_dict(state)
    assert again.categories == ["car", "chair"]
    for c in bank.categories:
        for k, v in bank[c].state_dict().items():
            torch.testing.assert_close(getattr(again[c], k), v)
    torch.testing.assert_close(again.digest(), bank.digest())
    with pytest.raises(KeyError, match="bike"):
        bank["bike"]


def test_a_category_named_like_a_module_attribute_round_trips():
    """PASCAL3D+'s "train" is nn.Module.train, which nn.ModuleDict refuses as a key (bench/
    categories.py's twelve-category run failed on it): such a category is stored as
    "category:train", every other under its own name (earlier checkpoints' state dicts keep
    their keys), and the bank reads, orders and round-trips it by its name."""
    from train.memory import category_of_key, module_key

    assert module_key("car") == "car" and module_key("train") == "category:train"
    for name in ("train", "eval", "training", "cuda", "keys", "category:x", "car", "tvmonitor"):
        assert category_of_key(module_key(name)) == name
    cuboids = {"train": ([-5, -1, -1], [5, 1, 1]), "car": ([-1, -2, -0.5], [1, 2, 0.5]),
               "bus": ([-3, -1, -1], [3, 1, 1])}  # fmt: skip
    bank = NeuralMeshBank.create(cuboids, 60, 8, 5, seed=1)
    assert bank.categories == ["bus", "car", "train"] and "train" in bank and "eval" not in bank
    state = bank.state_dict()
    assert "meshes.car.vertices" in state and "meshes.category:train.vertices" in state
    again = NeuralMeshBank.from_state_dict(state)
    assert again.categories == ["bus", "car", "train"]
    assert again["train"].upper.tolist() == [5.0, 1.0, 1.0]
    torch.testing.assert_close(again.digest(), bank.digest())
    assert callable(again.train) and again.train(False) is again  # the method is untouched


def test_bad_stats_shape_raises():
    m = _mesh()
    with pytest.raises(ValueError, match="feature_sum"):
        m.update(MeshStats(torch.zeros(2, 4), torch.zeros(2), torch.zeros(0, 4),
                           torch.zeros(0, dtype=torch.bool)), 0.9)  # fmt: skip
