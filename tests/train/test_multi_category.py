"""Several categories in one model (issue #28 item 1): one shared network, one neural mesh
(cuboid, vertex memory, clutter) per category; an equal share of every batch per category;
the other categories' vertices as negatives. The single-category paths are those of before."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from infer.config import GridConfig, InferConfig, RefineConfig
from infer.predictor import Predictor
from posecore import records
from testing.presets import TINY_TRAIN
from testing.toydata import TOY_CUBOIDS, write_toy_dataset
from train.checkpoint import load_model, read_checkpoint
from train.cli import main
from train.index import ObjectRef, SourceIndex, StepSampler, TrainIndex
from train.loss import batch_contrastive_loss, contrastive_logits, vertex_loss
from train.memory import NeuralMeshBank


@pytest.fixture(scope="module")
def two_category_run(tmp_path_factory):
    """A 4-step tiny run through `c2f train` on a toy set of cars and buses: (data, run)."""
    root = tmp_path_factory.mktemp("multi")
    data = write_toy_dataset(root / "toy", n_images=8, seed=5, categories=("car", "bus"))
    run = root / "run"
    rc = main(["--config", str(TINY_TRAIN), "--data", str(data), "--out", str(run),
               "--max-steps", "4", "--device", "cpu", "--no-progress"])  # fmt: skip
    assert rc == 0
    return data, run


def test_two_category_checkpoint_holds_both_meshes_with_their_cuboids(two_category_run):
    data, run = two_category_run
    ck = read_checkpoint(run)
    assert set(ck["categories"]) == {"bus", "car"}
    cfg = load_model(run).config
    fresh = NeuralMeshBank.create(
        {c: TOY_CUBOIDS[c] for c in ("bus", "car")}, cfg.memory.n_vertices,
        cfg.model.feature_dim, cfg.memory.clutter_size, cfg.seed,
    )  # fmt: skip
    bank = load_model(run).bank
    assert bank.categories == ["bus", "car"]
    for c in ("bus", "car"):
        lower, upper = TOY_CUBOIDS[c]
        assert ck["categories"][c]["cuboid_lower"] == list(lower)
        assert ck["categories"][c]["cuboid_upper"] == list(upper)
        torch.testing.assert_close(bank[c].lower, torch.tensor(lower, dtype=torch.float64))
        torch.testing.assert_close(bank[c].upper, torch.tensor(upper, dtype=torch.float64))
        mesh = bank[c].cuboid()  # the geometry is the cuboid's grid (checked against make_cuboid)
        np.testing.assert_allclose(mesh.vertices.min(0), lower)
        np.testing.assert_allclose(mesh.vertices.max(0), upper)
        # each category's memory learnt from its own samples: changed from the seeded start
        assert not torch.equal(bank[c].vertex_features, fresh[c].vertex_features), c
        assert int(bank[c].updates) == 4
    # the bus's cuboid is not the car's
    assert bank["bus"].num_vertices > 0 and not torch.equal(bank["bus"].upper, bank["car"].upper)


def test_the_predictor_proposes_every_category_of_the_checkpoint(two_category_run):
    """`c2f infer`'s predictor on the two-category checkpoint: both meshes are category models
    of the one estimate over the image (what they find after 4 steps is not the point)."""
    data, run = two_category_run
    config = InferConfig(grid=GridConfig(azimuths=4, elevations=1, thetas=1, distances=3),
                         refine=RefineConfig(steps=5, milestones=(3,)))  # fmt: skip
    pred = Predictor(run / "checkpoints" / "last.pt", "cpu", config)
    assert pred.categories == ["bus", "car"]
    scene = records.list_scenes(data, "train")[0]
    frame = records.read_scene_labels(scene)[0]
    rgb = records.read_rgb(records.find_rgb(scene, frame.im_id))
    ests, _ = pred.predict(rgb, frame.camera.K)
    assert {e.category for e in ests} <= {"bus", "car"}


def _index(sources: list[tuple[float, list[str]]]) -> TrainIndex:
    """A TrainIndex of hand-written sources: (weight, [category of each object])."""
    info = records.DatasetInfo("t", "m", {}, {})
    srcs = []
    for k, (w, cats) in enumerate(sources):
        refs = [ObjectRef(f"s{k}", i, 0, c) for i, c in enumerate(cats)]
        srcs.append(SourceIndex(f"s{k}", Path(f"/s{k}"), w, info, refs))
    cuboids = {c: ([-1.0] * 3, [1.0] * 3) for _, cats in sources for c in cats}
    return TrainIndex(srcs, cuboids, "m")


def test_each_category_gets_an_equal_share_of_every_batch():
    """Source 0: 9 cars and 1 bus, weight 1; source 1: 3 buses, weight 3. Per batch of 2, one
    car and one bus (the cars are 9 of 13 objects); a bus comes from source 1 with probability
    3 / 4 (the weights among the sources that have buses), source 0's bus is its object 9."""
    index = _index([(1.0, ["car"] * 9 + ["bus"]), (3.0, ["bus"] * 3)])
    cats = {(0, i): "car" for i in range(9)} | {(0, 9): "bus"} | {(1, i): "bus" for i in range(3)}
    sampler = StepSampler(index, 2, 1, 0, 2000, seed=4)
    from_1 = buses = 0
    for keys in sampler:
        assert sorted(cats[(k.source, k.index)] for k in keys) == ["bus", "car"]
        for k in keys:
            if cats[(k.source, k.index)] == "bus":
                buses += 1
                from_1 += k.source == 1
    assert buses == 2000
    assert abs(from_1 / buses - 0.75) < 0.03  # binomial sd 0.0097
    # a batch of 3 over 2 categories: 2 + 1 slots, either way round; 50 / 50 over the run
    counts = [sum(cats[(k.source, k.index)] == "car" for k in keys)
              for keys in StepSampler(index, 3, 1, 0, 2000, seed=4)]  # fmt: skip
    assert set(counts) == {1, 2} and abs(np.mean(counts) - 1.5) < 0.05


def test_one_category_draws_as_before():
    """With one category the sampler's rule is the one it had before categories were
    balanced (written out here): the source by weight, then the object uniformly in it."""
    index = _index([(1.0, ["car"] * 5), (2.0, ["car"] * 7)])
    sampler = StepSampler(index, 4, 2, 0, 10, seed=9, rank=1)
    p = np.array([1.0, 2.0]) / 3.0
    sizes = [5, 7]
    for step in range(10):
        for micro in range(2):
            rng = np.random.default_rng([9, 1, step, micro, 1])
            want = []
            for s in rng.choice(2, size=4, p=p):
                idx = int(rng.integers(0, sizes[s]))
                want.append((int(s), idx, int(rng.integers(0, 2**63 - 1))))
            got = [(k.source, k.index, k.seed) for k in sampler.batch(step, micro)]
            assert got == want


def _unit(*rows):
    return F.normalize(torch.tensor(rows, dtype=torch.float64), dim=1)


def test_other_categories_vertices_are_negatives_known_value():
    """f = (1, 0) at own vertex 0 of (1, 0), (0, 1); the other category has a vertex (1, 0)
    too: one more e^(1 / T) in the denominator, unweighted and unmasked."""
    f = _unit([1.0, 0.0])
    own = _unit([1.0, 0.0], [0.0, 1.0])
    other = _unit([1.0, 0.0], [-1.0, 0.0])
    clutter = _unit([0.0, 1.0])
    T, w = 0.1, 0.005
    nb = torch.zeros(2, 2, dtype=torch.bool)
    got = vertex_loss(f, torch.tensor([0]), own, clutter, nb, T, w, negatives=other)
    want = math.log(math.exp(10) + 1 + math.exp(10) + math.exp(-10) + w) - 10
    assert got.item() == pytest.approx(want, rel=1e-12)
    logits = contrastive_logits(f, torch.tensor([0]), own, clutter, nb, T, w, negatives=other)
    expected = torch.tensor([[10.0, 0.0, 10.0, -10.0, math.log(w)]], dtype=torch.float64)
    torch.testing.assert_close(logits, expected)


def test_fused_loss_with_negatives_equals_cross_entropy_of_the_logits():
    g = torch.Generator().manual_seed(3)
    f = F.normalize(torch.randn(40, 8, generator=g, dtype=torch.float64), dim=1)
    mem = F.normalize(torch.randn(25, 8, generator=g, dtype=torch.float64), dim=1)
    neg = F.normalize(torch.randn(30, 8, generator=g, dtype=torch.float64), dim=1)
    clutter = F.normalize(torch.randn(10, 8, generator=g, dtype=torch.float64), dim=1)
    labels = torch.randint(0, 25, (40,), generator=g)
    nb = torch.cdist(mem, mem) < 1.0
    nb.fill_diagonal_(False)
    a, b = f.clone().requires_grad_(True), f.clone().requires_grad_(True)
    fused = vertex_loss(a, labels, mem, clutter, nb, 0.07, 0.005, negatives=neg)
    logits = contrastive_logits(b, labels, mem, clutter, nb, 0.07, 0.005, negatives=neg)
    ref = F.cross_entropy(logits, labels, reduction="none")
    assert torch.allclose(fused, ref, rtol=1e-12, atol=1e-12)
    (fused * torch.arange(40.0, dtype=torch.float64)).sum().backward()
    (ref * torch.arange(40.0, dtype=torch.float64)).sum().backward()
    assert torch.allclose(a.grad, b.grad, rtol=1e-10, atol=1e-12)


def _batch(g, n_categories):
    mems = [F.normalize(torch.randn(v, 4, generator=g, dtype=torch.float64), dim=1)
            for v in (3, 5)[:n_categories]]  # fmt: skip
    clutter = F.normalize(torch.randn(2, 4, generator=g, dtype=torch.float64), dim=1)
    feats = F.normalize(torch.randn(2, 5, 4, generator=g, dtype=torch.float64), dim=-1)
    vis = torch.tensor([[True, True, False, False, False], [False, True, True, False, False]])
    bg = F.normalize(torch.randn(2, 1, 4, generator=g, dtype=torch.float64), dim=-1)
    valid = torch.ones(2, 1, dtype=torch.bool)
    memories = [(m, clutter, torch.zeros(len(m), len(m), dtype=torch.bool)) for m in mems]
    return feats, vis, bg, valid, memories


def test_batch_loss_across_categories():
    """Two categories: each image's features against its own memory, with the other's vertices
    as negatives; the background term is per category as without them."""
    feats, vis, bg, valid, memories = _batch(torch.Generator().manual_seed(2), 2)
    (m0, clutter, nb0), (m1, _, nb1) = memories
    vis[1, 3:] = True
    cat = torch.tensor([0, 1])
    parts = batch_contrastive_loss(feats, vis, cat, bg, valid, memories, cross_category=True)
    ce0 = vertex_loss(feats[0, :2], torch.tensor([0, 1]), m0, clutter, nb0, negatives=m1)
    ce1 = vertex_loss(feats[1, 1:], torch.tensor([1, 2, 3, 4]), m1, clutter, nb1, negatives=m0)
    want_v = torch.cat([ce0, ce1]).mean()
    plain = batch_contrastive_loss(feats, vis, cat, bg, valid, memories)
    assert parts.vertex == pytest.approx(float(want_v)) and parts.vertex > plain.vertex
    assert parts.background == plain.background


def test_one_category_loss_is_unchanged_by_cross_category():
    feats, vis, bg, valid, memories = _batch(torch.Generator().manual_seed(5), 1)
    cat = torch.tensor([0, 0])
    a = batch_contrastive_loss(feats, vis, cat, bg, valid, memories, cross_category=True)
    b = batch_contrastive_loss(feats, vis, cat, bg, valid, memories)
    assert torch.equal(a.total, b.total) and a.n_vertices == b.n_vertices == 4


def test_a_category_only_in_held_out_images_neither_crashes_nor_validates(tmp_path, monkeypatch):
    """The hold-out takes every bus image and one car image: buses are not trained (no cuboid),
    so their held-out objects are dropped from validation instead of failing for want of a
    scale (a KeyError in train.data before); the held-out car validates."""
    import train.index as index
    from train.config import load_config

    data = write_toy_dataset(tmp_path / "toy", n_images=8, seed=5, categories=("car", "bus"))
    cfg = load_config(TINY_TRAIN)
    cfg.data.sources = [index.DataSource(str(data))]
    cfg.data.val_holdout = 0.0
    every = index.build_index(cfg.data).sources[0].train
    buses = {(Path(r.scene).name, r.im_id) for r in every if r.category == "bus"}
    cars = [(Path(r.scene).name, r.im_id) for r in every if r.category == "car"]
    assert buses and len(cars) > 1
    held = buses | {cars[0]}  # every bus image and one car image
    monkeypatch.setattr(
        index, "_held_out", lambda scene, im_id, share: (Path(scene).name, im_id) in held
    )
    cfg.data.val_holdout = 0.5
    built = index.build_index(cfg.data)
    src = built.sources[0]
    assert set(built.cuboids) == {"car"} and {r.category for r in src.train} == {"car"}
    assert {(Path(r.scene).name, r.im_id) for r in src.val} == {cars[0]}
    assert src.scale == {"car": 1.0}
