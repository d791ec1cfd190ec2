"""How far an estimate's calibrated probability (`c2f calibrate`) can be trusted on a labelled
set: the expected calibration error (ECE) and a reliability diagram, which `c2f eval` reports
when the predictions carry probabilities.

An estimate's label is the one `c2f calibrate` fits on (infer.calibrate.frame_labels): 1 when
it claims a labelled target under the eval's matching gate (ADD below the category's diameter,
taken in order of score, one estimate per target), else 0; the rotation is not part of it.

    ECE = sum over bins b of (n_b / N) |mean probability_b - share of positives_b|

over BINS equal-width bins of the probability in [0, 1] (the last closed), N the estimates with
a probability. The Brier score (mean squared error of the probability) is reported beside it.
A set unlike the calibration's (real photos behind renders calibrated without them) shows here
as a curve below the diagonal: confident false estimates.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

#: equal-width probability bins of the ECE and the diagram
BINS = 10


def reliability(probability: np.ndarray, label: np.ndarray, bins: int = BINS) -> dict:
    """{"n", "positives", "ece", "brier", "bins": [{"lo", "hi", "n", "mean_probability",
    "positive_rate"}]} of probabilities (N,) in [0, 1] and labels (N,) in {0, 1}; the rates of
    an empty bin are None, and ece / brier are None for N = 0."""
    p = np.asarray(probability, float).reshape(-1)
    y = np.asarray(label, float).reshape(-1)
    if p.shape != y.shape:
        raise ValueError(f"probability and label: shapes {p.shape} and {y.shape} differ")
    edges = np.linspace(0.0, 1.0, bins + 1)
    which = np.clip(np.searchsorted(edges, p, side="right") - 1, 0, bins - 1)
    rows, ece = [], 0.0
    for b in range(bins):
        sel = which == b
        n = int(sel.sum())
        mean_p = float(p[sel].mean()) if n else None
        rate = float(y[sel].mean()) if n else None
        if n:
            ece += n / len(p) * abs(mean_p - rate)
        rows.append({"lo": float(edges[b]), "hi": float(edges[b + 1]), "n": n,
                     "mean_probability": mean_p, "positive_rate": rate})  # fmt: skip
    return {
        "n": int(len(p)),
        "positives": int(y.sum()),
        "ece": float(ece) if len(p) else None,
        "brier": float(np.mean((p - y) ** 2)) if len(p) else None,
        "bins": rows,
    }


def plot_reliability(result: dict, path: str | Path, title: str = "") -> None:
    """The reliability diagram of `reliability`'s result: the share of real objects against the
    mean probability per bin (marker area ~ estimates in the bin), the diagonal, and a histogram
    of the probabilities below; written to `path` (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from posecore import records

    rows = [r for r in result["bins"] if r["n"]]
    fig, (ax, hist) = plt.subplots(2, 1, figsize=(4.6, 5.6), height_ratios=[3, 1], sharex=True)
    ax.plot([0, 1], [0, 1], color="0.6", lw=1, ls="--", label="perfect calibration")
    if rows:
        x = [r["mean_probability"] for r in rows]
        yv = [r["positive_rate"] for r in rows]
        size = np.array([r["n"] for r in rows], float)
        ax.plot(x, yv, color="tab:blue", lw=1.2)
        ax.scatter(x, yv, s=20 + 180 * size / size.max(), color="tab:blue", zorder=3,
                   label="estimates (area ~ count)")  # fmt: skip
    ece = result["ece"]
    if not title and ece is not None:
        title = f"ECE {ece:.3f} over {result['n']} estimates"
    ax.set_title(title)
    ax.set_ylabel("share that are real objects")
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    ax.legend(loc="upper left", fontsize=8)
    centres = [(r["lo"] + r["hi"]) / 2 for r in result["bins"]]
    hist.bar(centres, [r["n"] for r in result["bins"]], width=1.0 / len(centres), color="0.7",
             edgecolor="0.4")  # fmt: skip
    hist.set_xlabel("calibrated probability")
    hist.set_ylabel("estimates")
    fig.tight_layout()
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    records.atomic_write_bytes(path, buf.getvalue())
