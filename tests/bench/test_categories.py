"""bench/categories.py: its smoke (car and bottle, tiny renders, a 2-step two-category model)
prints one JSON line with every key and writes Table 1's rows, the bottle both ways and the
figure; its summary and table have known values on hand-made scores; bad arguments exit 2."""

import importlib.util
import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
LEVELS = ("L0", "L1", "L2", "L3")
FIGS = ("acc_pi6", "acc_pi18", "median_rot_err_deg", "add_01d", "median_add")


def _bench():
    """bench/categories.py as a module (sys.path as before: the bench puts bench/ on it)."""
    spec = importlib.util.spec_from_file_location(
        "bench_categories", ROOT / "bench" / "categories.py"
    )
    mod = importlib.util.module_from_spec(spec)
    path = list(sys.path)
    try:
        spec.loader.exec_module(mod)
    finally:
        sys.path[:] = path
    return mod


def _levels(acc6: list[float], n: int = 2) -> dict:
    return {
        f"L{i}": {"acc_pi6": a, "acc_pi18": a / 2, "median_rot_err_deg": 10.0 * (i + 1),
                  "add_01d": a, "median_add": 0.5, "n": n}
        for i, a in enumerate(acc6)
    }  # fmt: skip


def _scored(acc6, pairs, matched, symmetry="none"):
    return {"known": True, "levels": _levels(acc6), "symmetry": symmetry,
            "confusions": {"pairs": pairs, "matched": matched}}  # fmt: skip


def test_summary_and_table_known_values():
    """car L0-L3 acc 1, .5, .5, 0 and bottle 0.5, 0.5, 0, 0 (and, with `none`, 0 everywhere):
    mean L0 0.75, L2 0.25, L2 / L0 1/3; confusions summed over the categories' images 3 of
    10; a category the model does not know has no figures and no place in the mean."""
    b = _bench()
    per = {
        "car": _scored([1.0, 0.5, 0.5, 0.0], {"car->bottle": 1}, 4),
        "bottle": _scored([0.5, 0.5, 0.0, 0.0], {"bottle->car": 2}, 6, "zinf")
        | {"levels_none": _levels([0.0] * 4)},
        "bus": {"known": False, "levels": None, "confusions": None},
    }
    s = b.summarise(per)
    assert s["mean"]["L0"]["acc_pi6"] == pytest.approx(0.75)
    assert s["mean"]["L2"]["acc_pi6"] == pytest.approx(0.25)
    assert s["mean"]["L1"]["median_rot_err_deg"] == pytest.approx(20.0)
    assert s["mean"]["L3"]["categories"] == 2
    assert s["l2_over_l0"] == pytest.approx(1 / 3)
    assert s["confusions"] == {"pairs": {"bottle->car": 2, "car->bottle": 1}, "confused": 3,
                               "matched": 10, "share": pytest.approx(0.3)}  # fmt: skip
    assert s["bottle"]["zinf"]["L0"]["acc_pi6"] == 0.5 and s["bottle"]["none"]["L0"]["acc_pi6"] == 0
    line = {"categories": ["car", "bottle", "bus"], "per_category": per, "trained": None,
            "checkpoint": "m.pt", "ladders": 1, "seed": 600, "preset": "p.yaml",
            "resolution": "96x72", **s}  # fmt: skip
    rows = {tuple(c.strip() for c in r.strip("|").split("|")): r
            for r in b.table(line).splitlines() if r.startswith("| ")}  # fmt: skip
    keys = {k[:2] for k in rows}
    for name in ("targets", "acc @ pi/6", "acc @ pi/18", "median rotation error (deg)",
                 "ADD < 0.1 d", "median ADD (m)"):  # fmt: skip
        assert {(name, lv) for lv in LEVELS} <= keys, name
    by = {k[:2]: k[2:] for k in rows}
    assert by[("acc @ pi/6", "L0")] == ("1.000", "0.500", "-", "0.750")
    assert by[("targets", "L0")] == ("2", "2", "-", "2 categories")
    text = b.table(line)
    assert "3 of 10 matched estimates (30.0%): bottle->car 2, car->bottle 1." in text
    assert "| zinf | 0.500 / 0.250 / 10.0 |" in text and "| none | 0.000 / 0.000 / 10.0 |" in text
    assert (
        "L2 / L0 of the mean acc @ pi/6: 0.333" in text and "Not scored" in text and "bus" in text
    )


@pytest.mark.parametrize(
    "args, message",
    [(["--categories", "car,cat"], "--categories: expected distinct names"),
     (["--categories", "car,car"], "--categories"),
     (["--out", "x", "--checkpoint", "/nonexistent.pt"], "--checkpoint: /nonexistent.pt not found"),
     (["--out", "x", "--ladders", "0"], "--ladders: expected an integer >= 1, got 0"),
     (["--categories", "car"], "--out: required")],
)  # fmt: skip
def test_bad_arguments_exit_2(args, message, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert _bench().main(args) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "x").exists()  # nothing written


@pytest.mark.slow(seconds=80)
@pytest.mark.bpy
def test_categories_bench_smoke(tmp_path):
    out = tmp_path / "out"
    res = subprocess.run([sys.executable, "bench/categories.py", "--smoke", "--out", str(out)],
                         cwd=ROOT, capture_output=True, text=True, timeout=900)  # fmt: skip
    assert res.returncode == 0, res.stderr[-3000:]
    lines = [ln for ln in res.stdout.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("{"), res.stdout[-2000:]
    line = json.loads(lines[0])
    assert line["bench"] == "categories" and line["categories"] == ["car", "bottle"]
    assert json.loads((out / "categories.json").read_text()) == line
    keys = ("checkpoint", "train_config", "trained", "preset", "seed", "ladders", "per_category",
            "mean", "l2_over_l0", "confusions", "bottle", "seconds")  # fmt: skip
    for key in keys:
        assert key in line, key
    assert line["trained"]["steps"] == 2 and Path(line["checkpoint"]).is_file()
    # the checkpoint holds both categories' meshes: both are scored
    for c in ("car", "bottle"):
        r = line["per_category"][c]
        assert r["known"] is True and set(r["levels"]) == set(LEVELS)
        for lv in LEVELS:
            assert set(FIGS) | {"n"} <= set(r["levels"][lv]) and r["levels"][lv]["n"] >= 1
            acc = r["levels"][lv]["acc_pi6"]
            assert 0 <= acc <= 1 and r["levels"][lv]["acc_pi18"] <= acc
    for lv in LEVELS:  # the mean is the categories' mean
        vals = [line["per_category"][c]["levels"][lv]["acc_pi6"] for c in ("car", "bottle")]
        assert math.isclose(line["mean"][lv]["acc_pi6"], sum(vals) / 2)
    con = line["confusions"]
    assert set(con) == {"pairs", "confused", "matched", "share"}
    assert con["confused"] == sum(con["pairs"].values()) <= con["matched"]
    assert set(line["bottle"]) == {"zinf", "none"}
    assert line["bottle"]["zinf"] == line["per_category"]["bottle"]["levels"]
    for lv in LEVELS:  # scored modulo the turn about z, the bottle can only do better
        assert line["bottle"]["zinf"][lv]["acc_pi6"] >= line["bottle"]["none"][lv]["acc_pi6"]
    # the scored dataset says zinf, the copy scored both ways says none
    ds = json.loads((out / "eval_600" / "bottle_none" / "dataset.json").read_text())
    assert ds["categories"]["bottle"]["symmetry"] == "none"
    table = (out / "table1.md").read_text()
    assert "| figure | level | car | bottle | mean |" in table
    for name in ("targets", "acc @ pi/6", "acc @ pi/18", "median rotation error (deg)",
                 "ADD < 0.1 d", "median ADD (m)"):  # fmt: skip
        for lv in LEVELS:
            assert f"| {name} | {lv} | " in table, (name, lv)
    assert "| zinf |" in table and "| none |" in table and "Confusions" in table
    assert (out / "table1.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # a re-run resumes: the model, the ladders and the predictions are reused, the same line
    made = {p: p.stat().st_mtime_ns for p in out.glob("scores/*/predictions.json")}
    made[out / "model" / "run" / "checkpoints" / "last.pt"] = (
        Path(line["checkpoint"]).stat().st_mtime_ns
    )
    again = subprocess.run([sys.executable, "bench/categories.py", "--smoke", "--out", str(out)],
                           cwd=ROOT, capture_output=True, text=True, timeout=900)  # fmt: skip
    assert again.returncode == 0, again.stderr[-3000:]
    second = json.loads(again.stdout)
    assert {p: p.stat().st_mtime_ns for p in made} == made and len(made) == 3
    for key in ("per_category", "mean", "confusions", "bottle", "trained"):
        assert second[key] == line[key], key
