"""The figures of `c2f eval` (infer.evaluate) as people read them: the Markdown table of every
group (overall, per category, per level, with the mAP's thresholds, the confusions, the
calibration and the ladder tables) and the plot of accuracy against occlusion level."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

#: The accuracies of the ladder curve: name -> rotation-error threshold (radians).
ACC_THRESHOLDS = {"acc_pi6": math.pi / 6, "acc_pi18": math.pi / 18}


def markdown_table(result: dict) -> str:
    """The metrics as Markdown: a table per group (per_level rows with their mAP), the mAP's
    thresholds with units, and the ladder tables when present."""
    cols = ["n", "acc_pi6", "acc_pi18", "median_rot_err_deg", "median_add", "add_01d", "map",
            "map_01d"]  # fmt: skip
    lines = ["| group | " + " | ".join(cols) + " |", "| --- " * (len(cols) + 1) + "|"]

    def f(v) -> str:
        return "-" if v is None else f"{v:.3f}"

    def row(name, s):
        cells = [str(s.get(c)) if c == "n" else f(s.get(c)) for c in cols]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")

    row("overall", result["overall"])
    for c, s in result["per_category"].items():
        row(c, s)
    for lvl, s in result["per_level"].items():
        row(f"L{lvl}", s)
    th = result.get("thresholds", {})
    if th:
        unit = th["map_add_unit"]
        add = f"{th['map_add']:g} x the category diameter" if unit == "diameter" else (
            f"{th['map_add']:g} {unit}")  # fmt: skip
        per = ", ".join(f"{c} {v:.3g} {th['length_unit']}"
                        for c, v in th["map_add_by_category"].items())  # fmt: skip
        rot = th["map_rot"]
        lines += ["", f"mAP: true positive at ADD < {add}" + (f" ({per})" if per else "")
                  + f" and rotation error < {math.degrees(rot):.1f} deg ({rot:.4g} rad); "
                  "per level: targets of other levels ignored."]  # fmt: skip
    con = result.get("confusions")
    if con and len(con["categories"]) > 1:
        share = "-" if con["share"] is None else f"{100 * con['share']:.1f}%"
        pairs = ", ".join(f"{k} {v}" for k, v in con["pairs"].items()) or "none"
        lines += ["", f"Cross-category confusions (an estimate of A on a target of B, by the "
                  f"matching gate of B or on B's pixels): {con['confused']} of {con['matched']} "
                  f"matched estimates ({share}): {pairs}."]  # fmt: skip
    cal = result.get("calibration")
    if cal and cal["n"]:
        lines += ["", f"Calibrated probabilities: {cal['n']} estimates, {cal['positives']} of "
                  f"them real objects; ECE {f(cal['ece'])}, Brier {f(cal['brier'])} "
                  "(infer.reliability; the diagram: METRICS.reliability.png)."]  # fmt: skip
    lad = result.get("ladder")
    if lad:
        names = list(ACC_THRESHOLDS)
        lines += ["", "Occlusion ladders, paired (drop = acc(L) - acc(L+1) over the targets "
                  f"present at both; {lad['interval']}, {lad['resamples']} resamples):", "",
                  "| pair | n_pairs | ladders | " + " | ".join(f"drop {k} [95%]" for k in names)
                  + " |", "| --- " * (3 + len(names)) + "|"]  # fmt: skip

        def cell(entry: dict, value_key: str, k: str) -> str:
            ci = entry.get(f"ci95_{k}")
            return f(entry[value_key]) + (f" [{f(ci[0])}, {f(ci[1])}]" if ci else "")

        for p in lad["pairs"]:
            lines.append(f"| L{p['from']} -> L{p['to']} | {p['n_pairs']} | {p['n_ladders']} | "
                         + " | ".join(cell(p, f"drop_{k}", k) for k in names) + " |")  # fmt: skip
        ratios = lad.get("ratios", {})
        lines += ["", "Paired accuracy per level (targets present at every level of their "
                  "ladder) [95%], and its ratio to L0 [95%]:", "",
                  "| level | n | ladders | " + " | ".join(names) + " | "
                  + " | ".join(f"{k} / L0" for k in names) + " |",
                  "| --- " * (3 + 2 * len(names)) + "|"]  # fmt: skip
        for lv, s in lad["levels"].items():
            r = ratios.get(lv)
            rcells = [cell(r, k, k) if r else "-" for k in names]
            lines.append(f"| L{lv} | {s['n']} | {s['n_ladders']} | "
                         + " | ".join(cell(s, k, k) for k in names) + " | "
                         + " | ".join(rcells) + " |")  # fmt: skip
    return "\n".join(lines) + "\n"


def plot_accuracy_by_level(result: dict, path: str | Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    levels = sorted(result["per_level"], key=int)
    fig, ax = plt.subplots(figsize=(4.5, 3.2))
    for key, label in (("acc_pi6", "acc @ pi/6"), ("acc_pi18", "acc @ pi/18")):
        ys = [result["per_level"][lv][key] for lv in levels]
        ax.plot(
            [int(lv) for lv in levels], [np.nan if y is None else y for y in ys], "o-", label=label
        )
    ax.set_xlabel("occlusion level")
    ax.set_ylabel("accuracy")
    ax.set_ylim(0, 1)
    ax.set_xticks([int(lv) for lv in levels])
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
