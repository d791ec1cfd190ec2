"""Inference runs on one device through one code path (issue #18).

The coarse grid, the refinement, the pixel competition and the rasterizer make every tensor on
the device of their inputs, so that `c2f infer --device cuda` keeps the whole estimator on the
GPU and `--device cpu` runs the very same functions. What a CPU machine can check:

- `DeviceRecorder` (a TorchFunctionMode) sees every torch factory call (torch.zeros, tensor,
  as_tensor, full, arange, ...) made directly by the inference modules while they run, and
  records each one without a `device=` argument, by file and line: the estimator, the box
  initialisation, the cache build and the loss landscape run without any;
- every `.numpy()` in those modules is on a tensor brought to the host in the same expression
  (`.cpu()`, free on a host tensor), read from the source;
- `c2f infer --device cpu` (a 2-step checkpoint, --viz and --trace on) runs with no factory
  call without a device, every device passed is the CPU, and the estimator, the coarse scorer
  and the refinement receive their tensors on the predictor's device;
- bf16 autocast of the backbone (`autocast: bf16`) gives a float32 feature map close to the
  float32 one.

With a CUDA device present, the same estimate on the CPU and on the GPU agree.
"""

from __future__ import annotations

import ast
import json
import math
import os
import sys
from pathlib import Path

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import numpy as np
import pytest
import torch
from torch.overrides import TorchFunctionMode

from infer.config import EstimateConfig, GridConfig, InferConfig, RefineConfig
from infer.estimate import CategoryModel, Trace, estimate
from posecore import metrics, pascal3d
from posecore.cuboid import make_cuboid
from posecore.pascal3d import Viewpoint
from testing.features import smooth_vertex_features, synthetic_feature_map

ROOT = Path(__file__).resolve().parents[1]
TORCH_DIR = str(Path(torch.__file__).resolve().parent)

#: the inference modules whose tensors must all be made on a device (files or folders)
CHECKED = (
    "infer/coarse.py",
    "infer/refine.py",
    "infer/estimate.py",
    "infer/grid.py",
    "infer/predictor.py",
    "infer/landscape.py",
    "posecore/diff/",
)

#: torch functions that make a new tensor, on the default device unless told otherwise
FACTORIES = {
    torch.zeros, torch.ones, torch.full, torch.empty, torch.tensor, torch.as_tensor,
    torch.arange, torch.eye, torch.linspace, torch.logspace, torch.rand, torch.randn,
    torch.randint, torch.randperm, torch.empty_strided,
}  # fmt: skip

H, W = 40, 56
K = np.array([[375.0, 0, 27.5], [0, 375.0, 19.5], [0, 0, 1]])
SMALL_GRID = GridConfig(azimuths=8, elevations=2, thetas=1, distances=5, locations=(9, 9))
VPS = [Viewpoint(0.9, 0.2, 0.0, 24.0, 20.0, 20.0, 375.0),
       Viewpoint(4.0, 0.35, 0.1, 34.0, 35.0, 19.0, 375.0)]  # fmt: skip


def _checked_file(filename: str) -> str | None:
    """The repository-relative path of a file of the checked modules, else None."""
    try:
        rel = Path(filename).resolve().relative_to(ROOT).as_posix()
    except ValueError:
        return None
    return rel if any(rel == c or rel.startswith(c) for c in CHECKED if c) else None


class DeviceRecorder(TorchFunctionMode):
    """Records the torch factory calls that the checked modules make themselves: `missing`
    lists those without a device argument ("file:line torch.name"), `devices` the devices
    the others name. A call made inside torch (the optimiser's step counter, say) is torch's
    business and not recorded; nor is torch.tensor / as_tensor of a tensor (it keeps the
    tensor's device)."""

    def __init__(self) -> None:
        super().__init__()
        self.missing: list[str] = []
        self.devices: set[torch.device] = set()
        self.calls = 0

    def __torch_function__(self, func, types, args=(), kwargs=None):
        kwargs = kwargs or {}
        if func in FACTORIES:
            frame = sys._getframe(1)
            while frame is not None and frame.f_code.co_filename == __file__:
                frame = frame.f_back
            where = _checked_file(frame.f_code.co_filename) if frame is not None else None
            keeps = func in (torch.tensor, torch.as_tensor) and args
            keeps = keeps and isinstance(args[0], torch.Tensor)
            if where is not None and not frame.f_code.co_filename.startswith(TORCH_DIR):
                self.calls += 1
                if kwargs.get("device") is not None:
                    self.devices.add(torch.device(kwargs["device"]))
                elif not keeps:
                    self.missing.append(f"{where}:{frame.f_lineno} torch.{func.__name__}")
        return func(*args, **kwargs)


@pytest.fixture(scope="module")
def scene():
    """A map of two overlapping objects with its model (64-D features, 600 vertices)."""
    mesh = make_cuboid([-1.0, -0.45, -0.35], [1.0, 0.45, 0.35], 600)
    vfeat = smooth_vertex_features(mesh.vertices, 64, 0, length=0.2)
    gts = [pascal3d.to_cam_from_obj(vp, K) for vp in VPS]
    rng = np.random.default_rng(7)
    fmap, clutter, _, _ = synthetic_feature_map(mesh, vfeat, gts, K, (H, W), rng, 0.06, 0.0)
    return mesh, vfeat, fmap, clutter, gts


def _config() -> InferConfig:
    return InferConfig(grid=SMALL_GRID, refine=RefineConfig(steps=40, milestones=(20,)),
                       estimate=EstimateConfig(second_round_steps=10), cache_dir=None)  # fmt: skip


def test_the_recorder_sees_a_factory_without_a_device():
    """The check itself: a factory call without a device in a checked module is recorded
    with its file and line; one with a device is not, and names its device."""
    code = compile(
        "import torch\ndef make():\n    return torch.zeros(2), torch.ones(1, device='cpu')\n",
        str(ROOT / "infer" / "refine.py"), "exec",
    )  # fmt: skip
    namespace: dict = {}
    exec(code, namespace)
    with DeviceRecorder() as rec:
        namespace["make"]()
    assert rec.missing == ["infer/refine.py:3 torch.zeros"]
    assert rec.devices == {torch.device("cpu")}


def test_the_estimator_makes_every_tensor_on_a_device(scene):
    """Coarse grid (cache build, scoring, two proposal rounds), refinement of both rounds,
    masks, the pixel competition, a trace, the box initialisation and the loss landscape:
    no factory call without a device."""
    from infer.coarse import propose_at
    from infer.landscape import loss_landscape
    from infer.refine import ImageScores

    mesh, vfeat, fmap, clutter, gts = scene
    model = CategoryModel("car", mesh, vfeat, clutter)
    config = _config()
    with DeviceRecorder() as rec:
        ests = estimate(fmap, K, [model], config, trace=Trace())
        locs = np.array([[vp.px, vp.py] for vp in VPS])
        props = propose_at(fmap, vfeat, clutter, model.cache(K, W, SMALL_GRID), K, locs,
                           config.coarse)  # fmt: skip
        init = {"car": props}
        estimate(fmap, K, [model], config, init=init)
        scores = ImageScores.compute(fmap, vfeat, clutter)
        loss_landscape(scores, mesh, K, gts[0])
    assert len(ests) >= 2 and len(props) == 4
    assert rec.calls > 20, rec.calls  # the recorder saw the modules at work
    missing = sorted(set(rec.missing))
    assert missing == [], "tensors made without a device:\n" + "\n".join(missing)
    assert rec.devices == {torch.device("cpu")}


def _receiver_chain(node: ast.AST):
    """The attribute names along the receiver of a call chain: a.b().c[0].numpy() -> c, b."""
    while True:
        if isinstance(node, ast.Call):
            node = node.func
        elif isinstance(node, ast.Subscript):
            node = node.value
        elif isinstance(node, ast.Attribute):
            yield node.attr
            node = node.value
        else:
            return


def test_every_numpy_is_on_a_tensor_brought_to_the_host():
    """`.numpy()` fails on a GPU tensor: in the checked modules each one reads a tensor
    moved to the host by `.cpu()` in the same expression."""
    bad = []
    files = []
    for c in CHECKED:
        p = ROOT / c
        files += sorted(p.glob("*.py")) if c.endswith("/") else [p]
    for path in files:
        for node in ast.walk(ast.parse(path.read_text())):
            if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                    and node.func.attr == "numpy" and not node.args):  # fmt: skip
                chain = list(_receiver_chain(node.func.value))
                if "cpu" not in chain:
                    bad.append(f"{path.relative_to(ROOT)}:{node.lineno}")
    assert len(files) >= 9
    assert bad == [], f".numpy() without .cpu(): {bad}"


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    """(checkpoint of 2 training steps of the tiny preset, its toy dataset, a fast config)."""
    from testing.presets import TINY_TRAIN
    from testing.toydata import write_toy_dataset
    from train.config import DataSource, load_config
    from train.loop import train

    root = tmp_path_factory.mktemp("device_path")
    data = write_toy_dataset(root / "toy", n_images=3, seed=5)
    cfg = load_config(TINY_TRAIN)
    cfg.data.sources = [DataSource(str(data), 1.0, "toy")]
    train(cfg, root / "run", progress=False)
    conf = root / "fast.yaml"
    conf.write_text(json.dumps({
        "grid": {"azimuths": 4, "elevations": 1, "thetas": 1, "locations": [3, 3],
                 "distances": 2},
        "refine": {"steps": 3, "milestones": [1]},
        "estimate": {"second_round_steps": 2, "proposal_rounds": 2},
        "cache_dir": None,
    }))  # fmt: skip
    return root / "run" / "checkpoints" / "last.pt", data, conf


def test_c2f_infer_on_the_cpu_runs_the_device_path(tiny_run, tmp_path, monkeypatch):
    """The whole `c2f infer --device cpu` (with --viz and --trace): no tensor made without a
    device, every device named is the CPU, and the estimator, the scorer and the refinement
    get the predictor's device: the CPU runs the functions a GPU runs."""
    import infer.coarse
    import infer.estimate
    import infer.predictor
    from infer.cli import main

    ckpt, data, conf = tiny_run
    seen: dict[str, set] = {"estimate": set(), "scorer": set(), "refine": set()}

    def spy(name, fn, device_of):
        def wrapped(*args, **kwargs):
            seen[name].add(device_of(*args, **kwargs))
            return fn(*args, **kwargs)

        return wrapped

    monkeypatch.setattr(
        infer.predictor,
        "estimate",
        spy("estimate", infer.estimate.estimate, lambda fmap, *a, **k: fmap.device),
    )
    monkeypatch.setattr(
        infer.estimate,
        "refine",
        spy("refine", infer.estimate.refine, lambda scores, *a, **k: scores.vertex_scores.device),
    )
    call = infer.coarse.GridScorer.__call__
    monkeypatch.setattr(
        infer.coarse.GridScorer,
        "__call__",
        spy("scorer", call, lambda self, fmap, *a, **k: (self.device, fmap.device)),
    )
    # fmt: skip
    out = tmp_path / "pred.json"
    with DeviceRecorder() as rec:
        rc = main(["--checkpoint", str(ckpt), "--input", str(data), "--out", str(out),
                   "--config", str(conf), "--device", "cpu", "--viz", str(tmp_path / "viz"),
                   "--trace", str(tmp_path / "trace.json"), "--quiet"])  # fmt: skip
    assert rc == 0 and out.is_file()
    assert len(list((tmp_path / "viz").iterdir())) == 3
    missing = sorted(set(rec.missing))
    assert missing == [], "tensors made without a device:\n" + "\n".join(missing)
    assert rec.devices == {torch.device("cpu")}
    cpu = torch.device("cpu")
    assert seen == {"estimate": {cpu}, "scorer": {(cpu, cpu)}, "refine": {cpu}}, seen


def test_bf16_autocast_of_the_backbone(tiny_run):
    """autocast: bf16 gives a float32 feature map of unit vectors, within bfloat16's precision
    of the float32 one (per-pixel cosine), and the same estimator afterwards."""
    from infer.predictor import Predictor
    from posecore import records

    ckpt, data, _ = tiny_run
    rgb = records.read_rgb(records.find_rgb(records.list_scenes(data, "train")[0], 0))
    Kim = np.array([[150.0, 0, 63.5], [0, 150.0, 47.5], [0, 0, 1]])
    maps = {}
    for mode in ("none", "bf16"):
        p = Predictor(ckpt, "cpu", InferConfig(autocast=mode, cache_dir=None))
        maps[mode] = p.prepare(rgb, Kim).feature_map
    assert maps["bf16"].dtype == torch.float32 and maps["bf16"].shape == maps["none"].shape
    cos = (maps["bf16"] * maps["none"]).sum(0) / maps["none"].norm(dim=0) / maps["bf16"].norm(dim=0)
    assert float(cos.min()) > 0.98, float(cos.min())
    assert not torch.equal(maps["bf16"], maps["none"])  # bf16 did run


def test_prepare_many_batches_what_prepare_does_alone(tiny_run):
    """Images sharing a canvas go through the network together: the same canvases, K and
    feature maps (to float32 rounding of a batched convolution) as one at a time."""
    from infer.predictor import Predictor
    from posecore import records

    ckpt, data, _ = tiny_run
    scene = records.list_scenes(data, "train")[0]
    rgbs = [records.read_rgb(records.find_rgb(scene, i)) for i in range(3)]
    Kim = np.array([[150.0, 0, 63.5], [0, 150.0, 47.5], [0, 0, 1]])
    p = Predictor(ckpt, "cpu", InferConfig(cache_dir=None))
    many = p.prepare_many([(r, Kim) for r in rgbs], batch_size=2)
    for rgb, m in zip(rgbs, many, strict=True):
        one = p.prepare(rgb, Kim)
        np.testing.assert_array_equal(m.K_feat, one.K_feat)
        assert (m.scale, m.offset) == (one.scale, one.offset) and m.seconds > 0
        torch.testing.assert_close(m.feature_map, one.feature_map, atol=1e-5, rtol=1e-4)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_the_gpu_estimate_equals_the_cpu_one(scene):
    """On a GPU: the scorer's tensors, the scores and the estimates stay there, and give the
    CPU's estimates (the same objects, poses within 0.5 degrees and 0.5% distance)."""
    mesh, vfeat, fmap, clutter, gts = scene
    config = _config()
    cpu = estimate(fmap, K, [CategoryModel("car", mesh, vfeat, clutter)], config)
    dev = torch.device("cuda")
    gpu_model = CategoryModel("car", mesh, vfeat.to(dev), clutter.to(dev))
    gpu = estimate(fmap.to(dev), K, [gpu_model], config)
    assert all(s.start.device.type == "cuda" for s in gpu_model._scorers.values())
    assert len(gpu) == len(cpu) >= 2
    for a in cpu:
        b = min(gpu, key=lambda e: np.linalg.norm(e.cam_from_obj[:3, 3] - a.cam_from_obj[:3, 3]))
        rot = math.degrees(float(metrics.rotation_error(a.cam_from_obj[:3, :3],
                                                        b.cam_from_obj[:3, :3])))  # fmt: skip
        dist = np.linalg.norm(b.cam_from_obj[:3, 3]) / np.linalg.norm(a.cam_from_obj[:3, 3])
        assert rot < 0.5 and abs(dist - 1) < 5e-3, (rot, dist)


# --------------------------------------------------------------------------- training on a GPU


def test_a_checkpoint_is_read_onto_the_cpu(tiny_run, monkeypatch):
    """Checkpoints are read with map_location="cpu" (a GPU run's checkpoint loads on a machine
    without one) and weights only; the model then runs on the CPU."""
    import train.checkpoint
    from train.checkpoint import load_model

    ckpt, _, _ = tiny_run
    seen = []
    real_load = torch.load

    def load(*args, **kwargs):
        seen.append(kwargs)
        return real_load(*args, **kwargs)

    monkeypatch.setattr(train.checkpoint.torch, "load", load)
    loaded = load_model(ckpt, "cpu")
    assert seen and all(k.get("map_location") == "cpu" and k.get("weights_only") for k in seen)
    assert all(p.device.type == "cpu" for p in loaded.model.parameters())
    with torch.no_grad():
        out = loaded.model(loaded.model.normalize(torch.rand(1, 3, 64, 64)))
    assert out.shape[-2:] == (8, 8) and bool(torch.isfinite(out).all())


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_a_gpu_checkpoint_loads_on_the_cpu(tiny_run, tmp_path):
    from testing.presets import TINY_TRAIN
    from train.checkpoint import load_model
    from train.config import DataSource, load_config
    from train.loop import train

    _, data, _ = tiny_run
    cfg = load_config(TINY_TRAIN)
    cfg.device = "cuda"
    cfg.data.sources = [DataSource(str(data), 1.0, "toy")]
    train(cfg, tmp_path / "run", progress=False)
    loaded = load_model(tmp_path / "run" / "checkpoints" / "last.pt", "cpu")
    assert all(p.device.type == "cpu" for p in loaded.model.parameters())


def test_bf16_amp_trains_on_the_cpu(tiny_run, tmp_path, monkeypatch):
    """optim.amp with amp_dtype bfloat16 runs the forward passes in bfloat16 autocast on the
    CPU (no gradient scaling); with float16 amp stays off on the CPU, as before."""
    from testing.presets import TINY_TRAIN
    from train.checkpoint import read_checkpoint
    from train.config import DataSource, load_config
    from train.loop import train

    _, data, _ = tiny_run
    calls = []
    real_autocast = torch.autocast

    def autocast(device_type, dtype=None, enabled=True, **kw):
        calls.append((device_type, dtype, enabled))
        return real_autocast(device_type, dtype=dtype, enabled=enabled, **kw)

    monkeypatch.setattr(torch, "autocast", autocast)
    for dtype in ("bfloat16", "float16"):
        cfg = load_config(TINY_TRAIN)
        cfg.data.sources = [DataSource(str(data), 1.0, "toy")]
        cfg.optim.amp, cfg.optim.amp_dtype, cfg.optim.max_steps = True, dtype, 3
        calls.clear()
        res = train(cfg, tmp_path / dtype, progress=False)
        assert res.step == 3 and math.isfinite(res.val["acc"])
        want = (torch.bfloat16, True) if dtype == "bfloat16" else (torch.float16, False)
        assert calls and {(c[1], c[2]) for c in calls} == {want}, calls
        saved = read_checkpoint(tmp_path / dtype / "checkpoints" / "last.pt")
        assert saved["config"]["optim"]["amp_dtype"] == dtype
        assert not saved["scaler"]  # a disabled GradScaler: nothing to scale with bfloat16


def test_amp_dtype_is_checked_and_older_runs_resume():
    """A bad amp_dtype is a ConfigError naming the key; a checkpoint written before the key
    existed resumes (it ran with the default), one with another value does not."""
    from train.config import ConfigError, TrainConfig, to_dict
    from train.loop import check_resume_config

    cfg = TrainConfig()
    cfg.optim.amp_dtype = "float8"
    with pytest.raises(ConfigError, match=r"optim\.amp_dtype: expected float16 \| bfloat16"):
        cfg.validate()
    cfg.optim.amp_dtype = "float16"
    old = to_dict(cfg)
    del old["optim"]["amp_dtype"]
    check_resume_config(old, cfg, "old.pt")
    cfg.optim.amp_dtype = "bfloat16"
    with pytest.raises(ConfigError, match="amp_dtype"):
        check_resume_config(old, cfg, "old.pt")
