"""Every bench script runs in its smoke mode and prints one JSON line (figures come from full
runs, see the README)."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _run(script: str) -> dict:
    res = subprocess.run([sys.executable, f"bench/{script}", "--smoke"], cwd=ROOT,
                         capture_output=True, text=True, timeout=600)  # fmt: skip
    assert res.returncode == 0, res.stderr[-3000:]
    lines = [ln for ln in res.stdout.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("{"), res.stdout[-2000:]
    return json.loads(lines[0])


def test_rasterizer_bench_smoke():
    out = _run("rasterizer.py")
    assert out["fast_ms_per_pose_b8_40x56"] > 0 and out["speedup_vs_reference"] > 1


def test_infer_speed_bench_smoke():
    out = _run("infer_speed.py")
    assert out["coarse_s"] > 0 and out["fine_batched_s_per_object_3obj"] > 0


def test_train_speed_bench_smoke():
    assert "cpu" in json.dumps(_run("train_speed.py"))


@pytest.mark.bpy
def test_synth_throughput_bench_smoke():
    out = _run("synth_throughput.py")
    assert out["scenes_per_min"] > 0 and out["full_over_bare"] > 0
    assert out["worker_total_over_rgb"] >= 1.0  # the RGB stage is a part of the total
