"""DistributedDataParallel with 2 CPU processes (torchrun, gloo): both ranks end with the same
memory bank and the same network weights."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
import torch

from testing.presets import REPO_ROOT as ROOT


@pytest.mark.slow(seconds=15)  # 27 s: torchrun starts two processes that import torch
def test_two_cpu_ranks_keep_one_memory_bank(toy_dataset, tmp_path):
    worker = ROOT / "tests" / "train" / "ddp_worker.py"
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
           str(worker), str(toy_dataset), str(tmp_path)]  # fmt: skip
    env = {
        **os.environ,
        "PYTHONPATH": str(ROOT),
        "OMP_NUM_THREADS": "1",
        "OMP_WAIT_POLICY": "PASSIVE",
    }
    out = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=240)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    r0 = torch.load(tmp_path / "rank0.pt", weights_only=True)
    r1 = torch.load(tmp_path / "rank1.pt", weights_only=True)
    assert r0["step"] == r1["step"] == 3
    for k in r0["bank"]:
        assert torch.equal(r0["bank"][k], r1["bank"][k]), k
    for k in r0["params"]:
        assert torch.allclose(r0["params"][k], r1["params"][k], atol=1e-6), k
    # The memory moved away from its initialisation, with contributions of both ranks.
    assert int(r0["bank"]["meshes.car.updates"]) == 3 * 2
    assert (tmp_path / "run" / "checkpoints" / "last.pt").is_file()
