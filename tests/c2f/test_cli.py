import subprocess
import sys

import pytest

from c2f import cli


def test_help_lists_subcommands(capsys):
    assert cli.main(["--help"]) == 0
    out = capsys.readouterr().out
    for name in (
        "synth",
        "check",
        "augment",
        "occlude",
        "import",
        "train",
        "infer",
        "eval",
        "merge",
        "viz",
        "demo",
    ):
        assert name in out


def test_unknown_or_missing_subcommand_exits_2(capsys):
    assert cli.main(["frobnicate"]) == 2
    assert "unknown subcommand" in capsys.readouterr().err
    assert cli.main([]) == 2


def test_every_target_resolves():
    import importlib

    for name, (target, _) in cli.COMMANDS.items():
        mod, func = target.split(":")
        assert callable(getattr(importlib.import_module(mod), func)), name


def test_console_script_runs():
    out = subprocess.run([sys.executable, "-m", "c2f", "--version"], capture_output=True, text=True)
    assert out.returncode == 0 and "c2f-pose" in out.stdout


def test_every_subcommand_help_renders(capsys):
    # argparse formats help strings with %-interpolation: a stray "%" crashes --help only
    for name in cli.COMMANDS:
        try:
            code = cli.main([name, "--help"])
        except SystemExit as exc:
            code = exc.code
        out = capsys.readouterr().out
        assert code == 0, name
        assert "usage:" in out, name


@pytest.mark.parametrize(
    ("argv", "named"),
    [
        (["check", "{tmp}/nowhere"], "nowhere: dataset folder not found"),
        (["train", "--out", "{tmp}/run"], "--data: no dataset given"),
        (["train", "--data", "{tmp}", "--out", "{tmp}/run", "--device", "gpu7"], "--device"),
        (["import", "bop", "--root", "{tmp}/nowhere", "--out", "{tmp}/o", "--split", "test",
          "--category-map", "1=mug"], "not a BOP dataset"),
        (["augment", "--in", "{tmp}/nowhere", "--out", "{tmp}/o"], "--in"),
        (["occlude", "--in", "{tmp}/nowhere", "--out", "{tmp}/o", "--level", "1"], "--in"),
        (["demo", "--out", "{tmp}/o", "--minutes", "-1"], "--minutes"),
        (["merge", "{tmp}/nowhere.json", "--out", "{tmp}/m.json"], "nowhere.json: file not found"),
    ],
)  # fmt: skip
def test_bad_input_exits_2_with_one_line_in_every_subcommand(argv, named, tmp_path, capsys):
    """docs/design.md, "Command line": bad input exits 2 with one line on stderr naming the
    file or argument, no traceback, nothing written."""
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and named in err and "Traceback" not in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == []
