"""The one strict config loader (posecore.config): types, unknown keys, files, round trips."""

from dataclasses import dataclass
from typing import Literal

import pytest

from posecore.config import (
    ConfigError,
    from_plain,
    leaf_fields,
    load_yaml,
    option,
    read_yaml,
    set_field,
    to_plain,
)


@dataclass
class Inner:
    mode: Literal["fast", "exact"] = option("fast", "how")
    size: tuple[int, int] = option((2, 3), "a pair")
    bins: dict[int, tuple[float, float]] = option({0: (0.0, 0.5)}, "level bins")


@dataclass
class Outer:
    inner: Inner = option(Inner(), "a section")
    rate: float = option(0.1, "a number")
    names: list[str] = option(["a"], "a list")
    path: str | None = option(None, "optional")


def test_defaults_are_fresh_per_instance():
    a, b = Outer(), Outer()
    a.names.append("x")
    a.inner.bins[1] = (0.5, 1.0)
    assert b.names == ["a"] and b.inner.bins == {0: (0.0, 0.5)}


def test_values_are_coerced_to_the_annotated_types():
    cfg = from_plain(
        Outer,
        {"inner": {"mode": "exact", "size": [4, 5.0], "bins": {"1": [0.2, 0.4]}}, "rate": "1e-4"},
    )
    assert cfg.inner.size == (4, 5) and isinstance(cfg.inner.size[1], int)
    assert cfg.inner.bins == {1: (0.2, 0.4)}
    assert cfg.rate == pytest.approx(1e-4)
    assert cfg.path is None


@pytest.mark.parametrize(
    "data, match",
    [
        ({"inner": {"mdoe": "fast"}}, r"config\.inner: unknown key\(s\) \['mdoe'\]"),
        ({"inner": {"mode": "quick"}}, r"config\.inner\.mode: expected one of \['fast', 'exact'\]"),
        ({"inner": {"size": [1, 2, 3]}}, r"config\.inner\.size: expected 2 values"),
        ({"inner": {"size": [1, 2.5]}}, r"config\.inner\.size\[1\]: expected an integer"),
        ({"inner": {"bins": {"one": [0, 1]}}}, r"config\.inner\.bins: expected integer keys"),
        ({"rate": "fast"}, r"config\.rate: expected a number, got 'fast'"),
        ({"rate": True}, r"config\.rate: expected a number"),
        ({"names": "a"}, r"config\.names: expected a list"),
        ({"inner": 3}, r"config\.inner: expected a mapping"),
    ],
)
def test_bad_values_name_the_dotted_key(data, match):
    with pytest.raises(ConfigError, match=match):
        from_plain(Outer, data)


def test_plain_round_trip():
    cfg = from_plain(Outer, {"inner": {"mode": "exact", "bins": {2: [0.4, 0.6]}}, "path": "p"})
    plain = to_plain(cfg)
    assert plain["inner"]["size"] == [2, 3] and plain["inner"]["bins"] == {"2": [0.4, 0.6]}
    assert from_plain(Outer, plain) == cfg


@pytest.mark.parametrize(
    "text, match",
    [("- a\n- b\n", "expected a mapping of keys at the top, got list"), ("3\n", "got int")],
)
def test_yaml_top_must_be_a_mapping(tmp_path, text, match):
    p = tmp_path / "c.yaml"
    p.write_text(text)
    with pytest.raises(ConfigError, match=match) as info:
        read_yaml(p)
    assert str(p) in str(info.value)


def test_yaml_files_that_are_not_configs(tmp_path):
    with pytest.raises(ConfigError, match="config file not found"):
        read_yaml(tmp_path / "missing.yaml")
    binary = tmp_path / "b.yaml"
    binary.write_bytes(b"\xff\xfe\x00\x81")
    with pytest.raises(ConfigError, match=f"{binary}: expected a YAML text file"):
        read_yaml(binary)
    bad = tmp_path / "bad.yaml"
    bad.write_text("a: [1, 2\n")
    with pytest.raises(ConfigError, match=f"{bad}: invalid YAML"):
        read_yaml(bad)
    empty = tmp_path / "empty.yaml"
    empty.write_text("")
    assert load_yaml(Outer, empty) == Outer()


def test_load_yaml_names_the_file_in_key_errors(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_text("inner:\n  mode: slow\n")
    with pytest.raises(ConfigError, match=rf"{p}\.inner\.mode"):
        load_yaml(Outer, p)


def test_flags_from_leaf_fields():
    names = [n for n, _, _ in leaf_fields(Outer, skip=("names",))]
    assert names == ["inner.mode", "inner.size", "inner.bins", "rate", "path"]
    cfg = Outer()
    set_field(cfg, "inner.mode", "exact")
    set_field(cfg, "rate", "0.5")
    assert cfg.inner.mode == "exact" and cfg.rate == 0.5
    with pytest.raises(ConfigError, match="--inner.speed: no such config field"):
        set_field(cfg, "inner.speed", "1")
    with pytest.raises(ConfigError, match="--inner.mode: expected one of"):
        set_field(cfg, "inner.mode", "slow")
