"""Print the `uv pip install` flags under which uv resolves what this machine's pip would.

`make` installs the project with uv (about 3 s with uv's cache warm, against about 56 s for pip,
which keeps no wheel cache here and so unpacks the multi-GB torch and bpy wheels afresh each
time; docs/performance.md). uv reads no pip configuration, so this turns pip's (its files and
PIP_* variables, as `python -m pip config list` prints them) into uv's flags:

    index-url        -> --index-url URL
    extra-index-url  -> --extra-index-url URL   (one per URL)
    find-links       -> --find-links PATH        (one per entry)
    constraint       -> --constraint FILE        (one per file)

and always `--index-strategy unsafe-best-match`: pip takes the best version over every index,
uv by default only the first index that has a package. Other keys (cert, timeouts) have no
uv flag here; where uv then fails, the Makefile falls back to pip.

Usage: python tools/uv_flags.py   (prints the flags on one line; nothing when pip has no config)
"""

from __future__ import annotations

import shlex
import subprocess
import sys

#: pip configuration key -> uv flag (each value of the key, split on white space, one flag)
FLAGS = {
    "index-url": "--index-url",
    "extra-index-url": "--extra-index-url",
    "find-links": "--find-links",
    "constraint": "--constraint",
}


def pip_config(text: str) -> dict[str, list[str]]:
    """{key: values} from `pip config list` lines "scope.key='value'" (scopes global, install,
    user, site, :env:). pip lists them in its order of precedence (files, then the PIP_*
    variables), and a later scope's key replaces an earlier one's, as in pip; a value holds
    one or more entries separated by white space."""
    out: dict[str, list[str]] = {}
    for line in text.splitlines():
        name, sep, value = line.partition("=")
        if not sep:
            continue
        key = name.rsplit(".", 1)[-1].strip()
        out[key] = [item for v in shlex.split(value) for item in v.split()]
    return out


def uv_flags(config: dict[str, list[str]]) -> list[str]:
    """The uv flags of a pip configuration (pip_config)."""
    flags = ["--index-strategy", "unsafe-best-match"]
    for key, flag in FLAGS.items():
        for v in config.get(key, [])[-1:] if key == "index-url" else config.get(key, []):
            flags += [flag, v]
    return flags


def main() -> int:
    res = subprocess.run([sys.executable, "-m", "pip", "config", "list"],
                         capture_output=True, text=True, check=False)  # fmt: skip
    print(shlex.join(uv_flags(pip_config(res.stdout if res.returncode == 0 else ""))))
    return 0


if __name__ == "__main__":
    sys.exit(main())
