"""Interruption trials of `c2f synth`: SIGKILL a tiny CLI run at seeded random moments (the
whole process group, as a dying job or an OOM kill of the session would, or the parent alone),
then re-run the same command to the end. Each trial checks that no worker outlives the kill,
that the scenes visible after it are complete, and that the resumed dataset equals one
uninterrupted run (shared by the trials) byte for byte: dataset.json, models, every scene's
JSON files, masks, depth and RGB (renders are deterministic for a seed; Blender's PNG metadata
is stripped). No scene is lost or duplicated, and no temporary folder of ours (c2f-synth-<pid>,
Blender's blender_*) is left in the run's temp folder.

Worker processes are found without psutil: every process whose /proc/PID/cmdline or environ
names the trial's unique folder (the parent's --out, everyone's TMPDIR), zombies excluded.
"""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from posecore import records

pytestmark = pytest.mark.slow  # about 80 s on 2 shared cores

ROOT = Path(__file__).resolve().parents[2]
TINY = ROOT / "configs" / "synth" / "tiny.yaml"
#: 3 scenes at 96 x 72, 2 spp, one worker: about 6 s uninterrupted on 2 shared cores
ARGS = ["--config", str(TINY), "--scenes", "3", "--seed", "11", "--workers", "1",
        "--resolution", "96x72", "--samples", "2", "--quiet"]  # fmt: skip
TRIALS = 5
SEED = 20240613
#: per-run files that differ between runs by design (timings, counts of resumed scenes)
VOLATILE = ("synth_summary_",)


def _synth(out: Path, tmp: Path, wait: bool = True):
    """`c2f synth ARGS --out out` in its own session (process group), TMPDIR=tmp."""
    tmp.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "TMPDIR": str(tmp), "PYTHONUNBUFFERED": "1"}
    cmd = [sys.executable, "-m", "c2f", "synth", *ARGS, "--out", str(out)]
    if wait:
        return subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True,
                              timeout=300)  # fmt: skip
    log = open(tmp.parent / "stderr.txt", "ab")  # noqa: SIM115 (closed by the caller)
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=log,
                            start_new_session=True)  # fmt: skip
    log.close()
    return proc


def processes_naming(token: str) -> list[tuple[int, str]]:
    """(pid, cmdline) of live processes whose cmdline or environment contains `token`."""
    found = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit() or int(d.name) == os.getpid():
            continue
        try:
            if (d / "stat").read_text().rsplit(")", 1)[-1].split()[0] == "Z":
                continue
            cmdline = (d / "cmdline").read_bytes()
            environ = (d / "environ").read_bytes()
        except OSError:  # gone meanwhile, or not ours
            continue
        if token.encode() in cmdline or token.encode() in environ:
            found.append((int(d.name), cmdline.replace(b"\0", b" ").decode(errors="replace")))
    return found


def wait_until_gone(token: str, timeout: float = 15.0) -> list[tuple[int, str]]:
    """Processes naming `token` still alive after `timeout` seconds (the resource tracker of
    multiprocessing may take a moment to notice that its users are gone)."""
    deadline = time.monotonic() + timeout
    while (left := processes_naming(token)) and time.monotonic() < deadline:
        time.sleep(0.1)
    return left


def tree(root: Path) -> dict[str, bytes]:
    """{relative path: bytes} of every file under root (hidden ones included)."""
    return {
        str(p.relative_to(root)): p.read_bytes()
        for p in sorted(root.rglob("*"))
        if p.is_file() and not p.name.startswith(VOLATILE)
    }


def _worker_ready(tmp: Path) -> bool:
    """A worker has imported bpy: Blender's session folder exists in the run's temp folder."""
    return any(tmp.glob("c2f-synth-*/*/blender_*"))


def _writing_scene(out: Path) -> bool:
    """A scene is being written: its hidden temporary folder exists (scene_transaction)."""
    return any((out / "train").glob(".*.tmp")) if (out / "train").is_dir() else False


def _wait_for(cond, proc, timeout: float = 120.0) -> float:
    """Poll `cond()` every 10 ms until it holds or `proc` ends; returns the seconds waited."""
    t0 = time.monotonic()
    while not cond() and proc.poll() is None and time.monotonic() - t0 < timeout:
        time.sleep(0.01)
    return time.monotonic() - t0


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    base = tmp_path_factory.mktemp("reference")
    out, tmp = base / "ds", base / "tmp"
    t0 = time.monotonic()
    proc = _synth(out, tmp, wait=False)
    ready = _wait_for(lambda: _worker_ready(tmp), proc)  # seconds to a working worker
    assert proc.wait(timeout=300) == 0, (base / "stderr.txt").read_text()[-3000:]
    wall = time.monotonic() - t0
    ref = tree(out)
    scenes = [p.name for p in records.list_scenes(out, "train")]
    assert len(scenes) >= 2, scenes  # tiny.yaml drops a scene now and then, not most
    assert any(k.endswith(".png") and "/rgb/" in k for k in ref)
    return ref, scenes, ready, wall


def _moments(mode: str, ready: float, wall: float) -> list[tuple[str, float]]:
    """Seeded kill moments (anchor, seconds after it): two anywhere from the start (Python's
    start, model pool, header, worker start), two while the worker renders, one while a scene
    is being written (its hidden folder exists)."""
    rng = random.Random(f"{SEED}-{mode}")
    return [
        ("start", rng.uniform(0.2, 0.95 * wall)),
        ("start", rng.uniform(0.2, 0.95 * wall)),
        ("worker", rng.uniform(0.0, 0.9 * (wall - ready))),
        ("worker", rng.uniform(0.0, 0.9 * (wall - ready))),
        ("write", rng.uniform(0.0, 0.05)),
    ][:TRIALS]


@pytest.mark.slow(seconds=26)
@pytest.mark.bpy
@pytest.mark.parametrize("mode", ["group", "parent"])
def test_kill_9_then_resume_equals_uninterrupted(reference, tmp_path, mode):
    ref, ref_scenes, ready, wall = reference
    report = []
    for k, (anchor, delay) in enumerate(_moments(mode, ready, wall)):
        base = tmp_path / f"trial{k}"
        out, tmp = base / "ds", base / "tmp"
        proc = _synth(out, tmp, wait=False)
        if anchor == "worker":
            _wait_for(lambda: _worker_ready(tmp), proc)  # noqa: B023
        elif anchor == "write":
            _wait_for(lambda: _writing_scene(out), proc)  # noqa: B023
        time.sleep(delay)
        finished = proc.poll() is not None
        if not finished:
            if mode == "group":
                os.killpg(proc.pid, signal.SIGKILL)
            else:
                os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        left = wait_until_gone(str(base))
        assert not left, f"trial {k} ({mode}, {anchor}+{delay:.2f} s): outlived the kill: {left}"
        # What a kill leaves visible is whole: finished scenes only, each complete.
        done = []
        if (out / "train").is_dir():
            done = [p.name for p in records.list_scenes(out, "train")]
            for name in done:
                files = set(tree(out / "train" / name))
                want = {k2.split("/", 2)[2] for k2 in ref if k2.startswith(f"train/{name}/")}
                assert files == want, (k, name, sorted(files ^ want))
        res = _synth(out, tmp)
        assert res.returncode == 0, (k, mode, res.stderr[-3000:])
        got = tree(out)
        assert sorted(got) == sorted(ref), (k, mode, sorted(set(got) ^ set(ref)))
        differ = [name for name in ref if got[name] != ref[name]]
        assert not differ, (k, mode, delay, differ)
        # no scene lost or duplicated, no hidden half-written folder left
        assert sorted(p.name for p in (out / "train").iterdir()) == ref_scenes, k
        assert list(tmp.iterdir()) == [], (k, mode, list(tmp.iterdir()))
        assert not processes_naming(str(base))
        report.append(f"{anchor}+{delay:.2f}s:{'ended' if finished else len(done)}")
    print(f"\n{mode} kills (anchor+delay: scenes finished before): {', '.join(report)}")


def test_worker_dies_with_its_parent_sigkill(tmp_path):
    """die_with_parent: a process made a worker of P is killed when P is SIGKILLed, and one
    whose parent is already gone (the start-up race) stops at once. No bpy needed."""
    token = str(tmp_path / "parent-death")
    child = (
        "import ctypes, sys, time\n"
        "from synth.pipeline import die_with_parent\n"
        "die_with_parent(int(sys.argv[1]))\n"
        "sig = ctypes.c_int(0)\n"
        "ctypes.CDLL(None).prctl(2, ctypes.byref(sig), 0, 0, 0)  # PR_GET_PDEATHSIG\n"
        "print('ready', sig.value, flush=True)\n"
        "time.sleep(60)\n"
    )
    parent = (
        "import os, subprocess, sys, time\n"
        f"c = subprocess.Popen([sys.executable, '-c', {child!r}, str(os.getpid()), {token!r}],\n"
        "                     stdout=subprocess.PIPE, text=True)\n"
        "print(c.pid, c.stdout.readline().strip(), flush=True)\n"
        "time.sleep(60)\n"
    )
    p = subprocess.Popen([sys.executable, "-c", parent], cwd=ROOT, stdout=subprocess.PIPE,
                         text=True)  # fmt: skip
    _, state, deathsig = p.stdout.readline().split()
    assert state == "ready" and processes_naming(token)
    assert int(deathsig) == signal.SIGKILL  # the kernel's guard, not only the watchdog thread
    p.kill()
    p.wait()
    assert not wait_until_gone(token, timeout=5.0)
    # The race: the parent died before prctl was set; the check right after catches it.
    late = subprocess.run([sys.executable, "-c", child, str(p.pid), token], cwd=ROOT,
                          capture_output=True, text=True, timeout=60)  # fmt: skip
    assert late.returncode == -signal.SIGKILL and "ready" not in late.stdout
