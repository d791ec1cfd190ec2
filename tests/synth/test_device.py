"""`c2f synth --device cpu|gpu|auto`: the device is asked of Cycles before anything is written;
gpu without a GPU is bad input (exit 2, nothing written); auto falls back to the CPU and then
renders exactly what cpu renders."""

from __future__ import annotations

import functools
import hashlib
import sys
from pathlib import Path

import pytest

from synth import cli
from synth.pipeline import probe_device

pytestmark = [pytest.mark.bpy, pytest.mark.slow]
TINY = Path(__file__).resolve().parents[2] / "configs" / "synth" / "tiny.yaml"


def _synth(out: Path, device: str) -> int:
    """`c2f synth` of one tiny scene in this process (its workers are processes of their own,
    and bpy stays out of this one); its exit code. One worker whatever the device (the
    default is 2 on cpu, 1 else): the runs compared differ in --device only."""
    return cli.main(["--config", str(TINY), "--out", str(out), "--scenes", "1", "--seed", "2",
                     "--workers", "1", "--quiet", "--device", device])  # fmt: skip


@functools.cache
def _has_gpu() -> bool:
    """Whether Cycles sees a GPU here: asked once per process (a Blender process of its own)."""
    return probe_device("auto") == "gpu"


def _digest(root: Path) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file() and not p.name.startswith("synth_summary")
    }


def test_gpu_without_a_gpu_is_bad_input(tmp_path, capsys):
    if _has_gpu():
        pytest.skip("this machine has a GPU Cycles can use")
    assert _synth(tmp_path / "ds", "gpu") == 2
    err = capsys.readouterr().err
    assert err.startswith("c2f synth: --device gpu") and err.count("\n") == 1, err
    assert not (tmp_path / "ds").exists()


def test_auto_without_a_gpu_renders_what_cpu_renders(tmp_path):
    if _has_gpu():
        pytest.skip("this machine has a GPU Cycles can use")
    for device in ("cpu", "auto"):
        assert _synth(tmp_path / device, device) == 0
    assert "bpy" not in sys.modules  # asked of Cycles in a child process
    assert _digest(tmp_path / "cpu") == _digest(tmp_path / "auto")
