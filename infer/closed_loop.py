"""`c2f demo --closed-loop`: a closed loop through the renderer and the fine stage, no learning.

Each cuboid vertex gets a smooth unit feature (testing.features), a feature map is rendered
from them at a known pose (PASCAL3D+ camera at stride 8) with noise and, in every other trial,
a block of the object replaced by clutter (an occluder); the fine stage recovers the pose from
a start 10-15 degrees off. Writes DIR/report.md and DIR/closed_loop.png (this run's figures).
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np
import torch

from infer.config import RefineConfig
from infer.refine import ImageScores, refine
from posecore import metrics, pascal3d, se3
from posecore.cuboid import make_cuboid
from posecore.pascal3d import Viewpoint
from testing.features import smooth_vertex_features, synthetic_feature_map

STRIDE = 8


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="c2f demo", description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out/demo", help="output folder")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--trials", type=int, default=8, help="poses to recover")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(args.seed)
    mesh = make_cuboid([-1.0, -0.45, -0.35], [1.0, 0.45, 0.35], 1100)
    C = 128
    vfeat = smooth_vertex_features(mesh.vertices, C, args.seed)
    H, W = 40, 56
    f = 3000.0 / STRIDE
    K = np.array([[f, 0, (W - 1) / 2], [0, f, (H - 1) / 2], [0, 0, 1]])
    rows = []
    t_start = time.perf_counter()
    for i in range(args.trials):
        vp = Viewpoint(
            azimuth=rng.uniform(0, 2 * math.pi),
            elevation=rng.uniform(-0.2, 0.6),
            theta=rng.uniform(-0.2, 0.2),
            distance=rng.uniform(20, 28),
            px=rng.uniform(20, 36),
            py=rng.uniform(15, 25),
            focal=f,
        )
        gt = pascal3d.to_cam_from_obj(vp, K)
        occ = 0.3 if i % 2 else 0.0
        fmap, clutter, _, _ = synthetic_feature_map(
            mesh, vfeat, gt, K, (H, W), rng, noise=0.06, occlude=occ
        )
        # Start 10-15 degrees off, 8% too far, 2 feature pixels off.
        axis = rng.normal(size=3)
        dR = se3.axis_angle_to_matrix(
            axis / np.linalg.norm(axis) * math.radians(rng.uniform(10, 15))
        )
        init = gt.copy()
        init[:3, :3] = dR @ gt[:3, :3]
        init[:3, 3] = gt[:3, 3] * 1.08 + np.r_[2 * gt[2, 3] / f, 0, 0]
        t0 = time.perf_counter()
        res = refine(
            ImageScores.compute(fmap, vfeat, clutter),
            torch.tensor(mesh.vertices).float(),
            torch.tensor(mesh.faces),
            torch.tensor(K).float(),
            torch.tensor(init[None]).float(),
            RefineConfig(),
        )
        est = res.cam_from_obj[0].double().numpy()
        rows.append(
            {
                "occluded": occ,
                "init_rot_err_deg": math.degrees(
                    float(metrics.rotation_error(init[:3, :3], gt[:3, :3]))
                ),
                "rot_err_deg": math.degrees(float(metrics.rotation_error(est[:3, :3], gt[:3, :3]))),
                "dist_err_pct": 100 * abs(np.linalg.norm(est[:3, 3]) / vp.distance - 1),
                "steps": res.steps,
                "seconds": time.perf_counter() - t0,
                "history": res.history,
            }
        )
        print(
            f"[{i + 1}/{args.trials}] rotation error {rows[-1]['init_rot_err_deg']:.1f} -> "
            f"{rows[-1]['rot_err_deg']:.2f} deg, distance error {rows[-1]['dist_err_pct']:.2f}%"
            f", {res.steps} steps, {rows[-1]['seconds']:.1f} s",
            flush=True,
        )
    total = time.perf_counter() - t_start
    _write_report(out, rows, total)
    ok = sum(r["rot_err_deg"] < 5 and r["dist_err_pct"] < 2 for r in rows)
    print(f"recovered {ok}/{len(rows)} poses within 5 deg and 2% distance")
    print(f"report: {out / 'report.md'}")
    return 0


def _write_report(out: Path, rows: list[dict], total: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5))
    for r in rows:
        ax.plot(r["history"], alpha=0.8, color="tab:red" if r["occluded"] else "tab:blue")
    ax.set_xlabel("refinement step")
    ax.set_ylabel("loss")
    ax.set_title("fine stage from a 10-15 degree start (red: 30% occluded)")
    fig.tight_layout()
    fig.savefig(out / "closed_loop.png", dpi=100)
    plt.close(fig)
    lines = [
        "# c2f demo (closed-loop preview)",
        "",
        "Synthetic feature maps rendered at known poses from smooth random vertex features, plus",
        "noise and, for every other trial, a 30% occluder; the fine stage refines from a perturbed",
        "start. No learning is involved: this checks renderer + refinement end to end.",
        "",
        "| trial | occluded | start error (deg) | rotation error (deg) | distance error (%) "
        "| steps | s |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for i, r in enumerate(rows):
        lines.append(
            f"| {i} | {r['occluded']:.0%} | {r['init_rot_err_deg']:.1f} | {r['rot_err_deg']:.2f} | "
            f"{r['dist_err_pct']:.2f} | {r['steps']} | {r['seconds']:.1f} |"
        )
    lines += ["", f"Total time: {total:.1f} s.", "", "![loss curves](closed_loop.png)", ""]
    (out / "report.md").write_text("\n".join(lines))
    summary = [{k: v for k, v in r.items() if k != "history"} for r in rows]
    (out / "results.json").write_text(json.dumps(summary, indent=2))
