"""`c2f synth --device cpu|gpu|auto`: the device is asked of Cycles before anything is written;
gpu without a GPU is bad input (exit 2, nothing written); auto falls back to the CPU and then
renders exactly what cpu renders."""

from __future__ import annotations

import hashlib
import subprocess
import sys
from pathlib import Path

import pytest

from synth.pipeline import probe_device

pytestmark = [pytest.mark.bpy, pytest.mark.slow]
TINY = Path(__file__).resolve().parents[2] / "configs" / "synth" / "tiny.yaml"


def _synth(out: Path, device: str) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "c2f", "synth", "--config", str(TINY), "--out", str(out),
           "--scenes", "1", "--seed", "2", "--quiet", "--device", device]  # fmt: skip
    return subprocess.run(cmd, capture_output=True, text=True, timeout=600)


def _digest(root: Path) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file() and not p.name.startswith("synth_summary")
    }


def test_gpu_without_a_gpu_is_bad_input(tmp_path):
    if probe_device("auto") == "gpu":
        pytest.skip("this machine has a GPU Cycles can use")
    run = _synth(tmp_path / "ds", "gpu")
    assert run.returncode == 2, run.stderr
    assert "--device gpu" in run.stderr and "Traceback" not in run.stderr
    assert not (tmp_path / "ds").exists()


def test_auto_without_a_gpu_renders_what_cpu_renders(tmp_path):
    if probe_device("auto") == "gpu":
        pytest.skip("this machine has a GPU Cycles can use")
    for device in ("cpu", "auto"):
        assert _synth(tmp_path / device, device).returncode == 0
    assert _digest(tmp_path / "cpu") == _digest(tmp_path / "auto")
