"""tools/uv_flags.py turns pip's configuration into the flags of `uv pip install` (the
Makefile's install): known values, pip's precedence (a later scope's key replaces an earlier
one's), several entries in one value, and nothing but the index strategy without a config."""

import importlib.util
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _tool():
    spec = importlib.util.spec_from_file_location("uv_flags", ROOT / "tools" / "uv_flags.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


CONFIG = """global.cert='/etc/ssl/certs/ca-certificates.crt'
global.constraint='/etc/xdg/pip/constraints.txt'
global.extra-index-url='file:///opt/pypi/simple file:///opt/pypi-more/simple'
global.find-links='/opt/wheels'
global.index-url='https://mirror.example/simple'
:env:.find-links='/data/wheels /more/wheels'
:env:.default-timeout='180'
"""


def test_pip_config_to_uv_flags_known_values():
    t = _tool()
    cfg = t.pip_config(CONFIG)
    assert cfg["extra-index-url"] == ["file:///opt/pypi/simple", "file:///opt/pypi-more/simple"]
    assert cfg["find-links"] == ["/data/wheels", "/more/wheels"]  # PIP_FIND_LINKS wins
    assert t.uv_flags(cfg) == [
        "--index-strategy", "unsafe-best-match",
        "--index-url", "https://mirror.example/simple",
        "--extra-index-url", "file:///opt/pypi/simple",
        "--extra-index-url", "file:///opt/pypi-more/simple",
        "--find-links", "/data/wheels", "--find-links", "/more/wheels",
        "--constraint", "/etc/xdg/pip/constraints.txt",
    ]  # fmt: skip


def test_no_config_gives_the_index_strategy_alone():
    t = _tool()
    assert t.uv_flags(t.pip_config("")) == ["--index-strategy", "unsafe-best-match"]
    assert t.uv_flags(t.pip_config("not a config line\n")) == t.uv_flags({})


def test_the_script_prints_one_line_of_this_pythons_pip_config():
    res = subprocess.run([sys.executable, str(ROOT / "tools" / "uv_flags.py")],
                         capture_output=True, text=True, timeout=60)  # fmt: skip
    assert res.returncode == 0 and res.stdout.count("\n") == 1
    assert res.stdout.startswith("--index-strategy unsafe-best-match")
