"""c2f synth end to end with Blender (bpy): labels checked against an independent z-buffer
(posecore.diff), determinism, resume, and occlusion levels. Marked bpy; CI runs them."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh

from posecore import pascal3d, records
from posecore.diff import rasterize
from synth.config import load_config
from synth.pipeline import run

# slow: the module's dataset takes 6 s to render, and every test here starts Blender workers
pytestmark = [pytest.mark.bpy, pytest.mark.slow]
ROOT = Path(__file__).resolve().parents[2]
TINY = ROOT / "configs" / "synth" / "tiny.yaml"


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("synth") / "ds"
    cfg = load_config(TINY)
    summary = run(cfg, out, scenes=4, base_seed=3, workers=2, split="train", progress=False)
    return out, summary, cfg


def _frames(out: Path):
    for scene in records.list_scenes(out, "train"):
        for frame in records.read_scene_labels(scene):
            yield scene, frame


def _model(out: Path, obj_id: int):
    mesh = trimesh.load(records.model_path(out, obj_id), process=False)
    return np.asarray(mesh.vertices) / 1000.0, np.asarray(mesh.faces)


def test_every_scene_accounted_for(dataset):
    out, summary, _ = dataset
    # bpy lives in the worker processes only: the parent never imports it (a bpy import
    # would also break later spawned workers, whose sys.path it changes).
    assert "bpy" not in sys.modules
    assert summary.rendered + summary.dropped == 4
    assert summary.rendered >= 3
    assert len(records.list_scenes(out, "train")) == summary.rendered
    info = records.read_dataset_info(out)
    assert "car" in info.categories and info.generator["base_seed"] == 3
    # the workers' temporary folder (Blender's session folders inside) went with the run
    assert not (Path(tempfile.gettempdir()) / f"c2f-synth-{os.getpid()}").exists()


def test_labels_reproduce_masks_and_depth(dataset):
    out, _, _ = dataset
    checked = 0
    for scene, frame in _frames(out):
        rgb = records.read_rgb(records.find_rgb(scene, frame.im_id))
        H, W = rgb.shape[:2]
        depth = records.read_depth(records.depth_path(scene, frame.im_id))
        K = torch.tensor(frame.camera.K)
        visibs = []
        for gt_id, obj in enumerate(frame.objects):
            full = records.read_mask(records.mask_path(scene, frame.im_id, gt_id), (H, W))
            visib = records.read_mask(records.mask_path(scene, frame.im_id, gt_id, True), (H, W))
            visibs.append(visib)
            assert not (visib & ~full).any(), "visible mask outside the full mask"
            v, f = _model(out, obj.obj_id)
            v = v * obj.c2f.extra.get("scale", 1.0)
            T = obj.cam_from_obj
            vc = torch.tensor(v @ T[:3, :3].T + T[:3, 3])[None]
            frag = rasterize(vc, torch.tensor(f), K, (H, W))
            proj = frag.mask[0].numpy()
            iou = (proj & full).sum() / max(1, (proj | full).sum())
            assert iou >= 0.99, (scene, gt_id, iou)
            on = visib & proj
            err = np.abs(frag.zbuf[0].numpy()[on] - depth[on])
            # Cycles samples within its 0.01 px minimum filter: on steep surfaces that moves the
            # depth by up to a few mm; on typical pixels it is exact to float32. The bounds grow
            # with the pixel's footprint (depth / f metres): a far, small target's visible rest
            # may be all steep surface.
            footprint = float(np.median(depth[on])) / float(frame.camera.K[0][0])
            med, p95 = max(1e-4, 0.005 * footprint), max(1e-3, 0.05 * footprint)
            assert np.median(err) < med and np.percentile(err, 95) < p95, (scene, gt_id)
            # gt_info counts and ratios follow the masks
            assert obj.info.px_count_all == int(full.sum())
            assert obj.info.px_count_visib == int(visib.sum())
            n = full.sum()
            assert obj.c2f.occ_ratio == pytest.approx((n - visib.sum()) / n)
            # occluded pixels are covered by listed objects (template surfaces such as the
            # ground, index 0, are not listed; they hide almost nothing of a target, while a
            # floating occluder of the stress layout may reach below the ground)
            hidden = n - visib.sum()
            assert sum(obj.c2f.occluders.values()) <= hidden
            if obj.c2f.role == "target":
                assert 0.98 * hidden - 2 <= sum(obj.c2f.occluders.values())
            # the viewpoint is a lossless view of (R, t, K)
            back = pascal3d.to_cam_from_obj(obj.c2f.viewpoint, frame.camera.K)
            np.testing.assert_allclose(back, T, atol=1e-6)
            checked += 1
        stack = np.stack(visibs).sum(0)
        assert stack.max() <= 1, "visible masks overlap"
    assert checked >= 4


def test_requested_levels_met(dataset):
    out, summary, cfg = dataset
    levels = []
    for _, frame in _frames(out):
        for obj in frame.objects:
            if obj.c2f.role == "target":
                assert obj.c2f.level == obj.c2f.extra["requested_level"]
                lo, hi = cfg.occlusion.bins[obj.c2f.level]
                assert lo <= obj.c2f.occ_ratio < hi
                levels.append(obj.c2f.level)
    assert sum(summary.targets_per_level.values()) == len(levels)


def test_same_seed_same_labels_and_resume(dataset, tmp_path):
    out, summary, cfg = dataset
    copy = tmp_path / "again"
    run(cfg, copy, scenes=2, base_seed=3, workers=1, split="train", progress=False)
    for scene in records.list_scenes(copy, "train"):
        ref = out / "train" / scene.name
        for name in ("scene_gt.json", "scene_gt_c2f.json", "scene_camera.json"):
            assert json.loads((scene / name).read_text()) == json.loads((ref / name).read_text())
        for m in sorted((scene / "mask_visib").iterdir()):
            np.testing.assert_array_equal(
                records.read_mask(m), records.read_mask(ref / "mask_visib" / m.name)
            )
        # RGB files are byte-identical too (other workers and thread counts): Blender's
        # metadata (date, render times, temp path) is stripped from them
        rgb = (scene / "rgb" / "000000.png").read_bytes()
        assert rgb == (ref / "rgb" / "000000.png").read_bytes()
        assert b"tEXt" not in rgb and b"Blender" not in rgb
    # A killed run: one scene lost, a half-written temp folder left behind.
    first = records.list_scenes(copy, "train")[0]
    gt_before = (first / "scene_gt.json").read_text()
    shutil.rmtree(first)
    stale = copy / "train" / f".{first.name}.abc.tmp"
    stale.mkdir()
    (stale / "scene_gt.json").write_text("{")
    again = run(cfg, copy, scenes=2, base_seed=3, workers=1, split="train", progress=False)
    assert again.skipped_existing == 1 and again.rendered + again.dropped == 1
    assert not stale.exists()
    assert (first / "scene_gt.json").read_text() == gt_before
    assert len(list((copy / "train").iterdir())) == len(records.list_scenes(copy, "train"))


def test_other_config_refused_on_resume(dataset):
    out, _, _ = dataset
    cfg2 = load_config(TINY, {"samples": 5})
    with pytest.raises(ValueError, match="another config"):
        run(cfg2, out, scenes=4, base_seed=3, workers=1, progress=False)


def test_c2f_check_accepts_the_rendered_dataset(dataset):
    from datasets.check import check_dataset

    out, _, _ = dataset
    defects = check_dataset(out)
    assert defects == [], defects[:5]


def _our_processes(token: str) -> list[int]:
    """Live (not zombie) processes whose cmdline or environment names `token`."""
    pids = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit() or int(d.name) == os.getpid():
            continue
        try:
            if (d / "stat").read_text().rsplit(")", 1)[-1].split()[0] == "Z":
                continue
            text = (d / "cmdline").read_bytes() + (d / "environ").read_bytes()
        except OSError:
            continue
        if token.encode() in text:
            pids.append(int(d.name))
    return pids


def _start_synth_of_8_scenes(tmp_path):
    """`c2f synth` of 8 tiny scenes with one worker, in its own session and TMPDIR, returned
    once the first scene is written: (dataset folder, TMPDIR, the running process)."""
    out, tmp = tmp_path / "ds", tmp_path / "tmp"
    tmp.mkdir()
    cmd = [sys.executable, "-m", "c2f", "synth", "--config", str(TINY), "--out", str(out),
           "--scenes", "8", "--workers", "1", "--resolution", "96x72", "--samples", "2",
           "--quiet"]  # fmt: skip
    proc = subprocess.Popen(cmd, cwd=ROOT, env={**os.environ, "TMPDIR": str(tmp)},
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)  # fmt: skip
    deadline = time.monotonic() + 120
    while not (out / "train" / "000000").is_dir() and time.monotonic() < deadline:
        assert proc.poll() is None, proc.stderr.read()
        time.sleep(0.02)
    return out, tmp, proc


@pytest.mark.parametrize(
    "sig, to_group", [(signal.SIGTERM, False), (signal.SIGINT, True)], ids=["term", "ctrl-c"]
)
def test_stop_signal_ends_the_run_cleanly(tmp_path, sig, to_group):
    """SIGTERM to the parent, or Ctrl-C (SIGINT to the whole process group) while a worker
    renders: exit 128 + signal with one line and no traceback, no process left, finished
    scenes whole, no half-written scene, no temp folder."""
    out, tmp, proc = _start_synth_of_8_scenes(tmp_path)
    if to_group:
        os.killpg(proc.pid, sig)
    else:
        os.kill(proc.pid, sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + sig, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"c2f synth: stopped by {sig.name}"), err
    deadline = time.monotonic() + 10
    while _our_processes(str(tmp_path)) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not _our_processes(str(tmp_path))
    assert list(tmp.iterdir()) == []
    names = sorted(p.name for p in (out / "train").iterdir())
    assert names and all(n.isdigit() for n in names), names
    assert all((out / "train" / n / "scene_gt_c2f.json").is_file() for n in names)
    assert len(names) < 8


def test_dead_worker_fails_the_run_with_exit_1(tmp_path):
    """A worker killed from outside (or crashed) ends the run: exit 1, one line naming the
    scene, the other processes gone, finished scenes kept, no temp folder."""
    out, tmp, proc = _start_synth_of_8_scenes(tmp_path)
    workers = [int(p.parent.name) for p in tmp.glob(f"c2f-synth-{proc.pid}/*/blender_*")]
    assert len(workers) == 1, workers
    os.kill(workers[0], signal.SIGKILL)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 1, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "a Blender worker died while rendering scene" in lines[0], err
    deadline = time.monotonic() + 10
    while _our_processes(str(tmp_path)) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not _our_processes(str(tmp_path))
    assert list(tmp.iterdir()) == []
    names = sorted(p.name for p in (out / "train").iterdir())
    assert names and all((out / "train" / n / "scene_gt_c2f.json").is_file() for n in names)


_SILHOUETTE_SCRIPT = """
import math, sys, tempfile
import numpy as np
from posecore.textures import TextureSource
from synth.blender.worker import SceneRenderer
from synth.config import load_config
from synth.pool import build_pool
from synth.sampler import bundled_hdris, sample_scene
from synth.templates import load_template

cfg = load_config(sys.argv[1])
pool, tmpl = build_pool(cfg, 5), load_template("studio")
truncated = inside = 0
for sid in range(4):
    spec = sample_scene(cfg, pool, tmpl, bundled_hdris(), 5, sid, 0)
    if sid < 3:  # push objects off the image; scene 3 stays as sampled
        spec.K[0][2] += (0.45 if sid % 2 else -0.45) * spec.width
        spec.K[1][2] += 0.3 * spec.height
    with tempfile.TemporaryDirectory() as tmp:
        r = SceneRenderer(spec, TextureSource.builtin(), tmp, 1)
        for o in spec.targets():
            full, total = r.full_silhouette(o.gt_id)
            # references: the object alone on the whole image and on the whole expanded canvas
            ref_full = r.label_pass(only=[r.objs[o.gt_id]]).id_map == o.gt_id + 1
            assert np.array_equal(full, ref_full), (sid, o.gt_id, full.sum(), ref_full.sum())
            m = spec.truncation_margin
            mx, my = int(math.ceil(m * r.W)), int(math.ceil(m * r.H))
            K2 = r.K.copy()
            K2[0, 2] += mx
            K2[1, 2] += my
            big = r.label_pass(K2, r.W + 2 * mx, r.H + 2 * my, only=[r.objs[o.gt_id]])
            ref = int((big.id_map == o.gt_id + 1).sum())
            assert total == ref, (sid, o.gt_id, total, ref)
            truncated += int(total > full.sum())
            inside += int(0 < total == full.sum())
print("TRUNCATED", truncated, "INSIDE", inside)
"""


def test_box_cut_silhouettes_equal_whole_canvas_passes():
    """The full-silhouette pass on a canvas cut to the object's projected box gives exactly
    the mask of a pass on the whole image and the pixel count of the whole expanded canvas,
    for objects pushed across the image border and objects inside it.
    Runs in its own process: bpy must not be imported by the test process."""
    import subprocess

    res = subprocess.run([sys.executable, "-c", _SILHOUETTE_SCRIPT, str(TINY)], cwd=ROOT,
                         capture_output=True, text=True, timeout=300)  # fmt: skip
    assert res.returncode == 0, res.stderr[-3000:]
    line = [ln for ln in res.stdout.splitlines() if ln.startswith("TRUNCATED")][-1].split()
    assert int(line[1]) >= 1 and int(line[3]) >= 1, line
