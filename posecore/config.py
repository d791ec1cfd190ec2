"""One strict YAML-to-dataclass loader for every config tree (synth, train, infer).

A config is a tree of dataclasses whose fields are declared once, with their help text, by
`option(default, help)`. Plain data (a YAML preset, a checkpoint's saved config, command-line
overrides) becomes that tree through `from_plain`, which checks every key and value against
the annotated types and raises `ConfigError` naming the key, what was expected and what came:

- an unknown key is an error (a key the program would ignore is a mistake by the user);
- `bool`, `int`, `float`, `str`, `Literal[...]`, `X | None`, `list[X]`, `tuple[X, Y]`,
  `tuple[X, ...]`, `dict[K, V]` and nested dataclasses are understood;
- YAML 1.1 reads `1e-4` as a string: a float field accepts it as the number it means.

`to_plain` is the inverse (tuples become lists, mapping keys strings), for yaml.safe_dump or
JSON beside every output. `leaf_fields` and `set_field` let a command line offer one flag per
scalar field. Nothing here knows any particular config.
"""

from __future__ import annotations

import copy
import dataclasses
import types
import typing
from functools import partial
from pathlib import Path
from typing import Any, Literal

import yaml

__all__ = [
    "ConfigError",
    "from_plain",
    "leaf_fields",
    "load_yaml",
    "option",
    "read_yaml",
    "set_field",
    "to_plain",
]


class ConfigError(ValueError):
    """A config file, key, value or flag is malformed; the message names it, the expected and
    the actual value."""


def option(default: Any, help: str, **kw: Any) -> Any:
    """A dataclass field with its documentation (shown by `--help` and in docs).

    Mutable defaults (list, dict, set, a dataclass instance) are deep-copied per instance."""
    meta = {"help": help}
    if isinstance(default, list | dict | set) or (
        dataclasses.is_dataclass(default) and not isinstance(default, type)
    ):
        fresh = partial(copy.deepcopy, default)  # nested lists / dicts too, never shared
        return dataclasses.field(default_factory=fresh, metadata=meta, **kw)
    return dataclasses.field(default=default, metadata=meta, **kw)


def help_of(cls: type, name: str) -> str:
    """The help text declared with `option` for field `name` of dataclass `cls`."""
    for f in dataclasses.fields(cls):
        if f.name == name:
            return str(f.metadata.get("help", ""))
    raise KeyError(name)


# --------------------------------------------------------------------------- plain data


def to_plain(cfg: Any) -> Any:
    """A config dataclass (or any nesting of them) -> dicts / lists / scalars (tuples become
    lists and mapping keys strings, so that yaml.safe_dump and json.dumps take it)."""
    if dataclasses.is_dataclass(cfg) and not isinstance(cfg, type):
        return {f.name: to_plain(getattr(cfg, f.name)) for f in dataclasses.fields(cfg)}
    if isinstance(cfg, dict):
        return {str(k): to_plain(v) for k, v in cfg.items()}
    if isinstance(cfg, list | tuple):
        return [to_plain(x) for x in cfg]
    return cfg


def _type_name(tp: Any) -> str:
    if typing.get_origin(tp) is Literal:
        return " | ".join(repr(a) for a in typing.get_args(tp))
    return getattr(tp, "__name__", str(tp))


def coerce(value: Any, tp: Any, where: str) -> Any:
    """Check / convert the plain `value` to the annotated type `tp`.

    Raises:
        ConfigError: naming `where` (e.g. "configs/infer/fast.yaml.coarse.max_peaks"), the
            expected type and the value found.
    """
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        return from_plain(tp, value, where)
    if origin is Literal:
        if isinstance(value, bool) or value not in args:
            raise ConfigError(f"{where}: expected one of {list(args)}, got {value!r}")
        return value
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return coerce(value, a, where)
            except ConfigError as exc:
                errors.append(str(exc))
        if len(errors) == 1:
            raise ConfigError(errors[0])
        names = " or ".join(_type_name(a) for a in args)
        raise ConfigError(f"{where}: expected {names}, got {value!r}")
    if origin is list:
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{where}: expected a list, got {value!r}")
        return [coerce(v, args[0], f"{where}[{i}]") for i, v in enumerate(value)]
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{where}: expected a list, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(coerce(v, args[0], f"{where}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(f"{where}: expected {len(args)} values, got {list(value)}")
        pairs = enumerate(zip(value, args, strict=True))
        return tuple(coerce(v, a, f"{where}[{i}]") for i, (v, a) in pairs)
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected a mapping, got {value!r}")
        key_tp, value_tp = args
        out = {}
        for k, v in value.items():
            if key_tp is int and isinstance(k, str):
                try:
                    k = int(k)  # JSON / YAML written by to_plain keeps keys as strings
                except ValueError:
                    raise ConfigError(f"{where}: expected integer keys, got {k!r}") from None
            k = coerce(k, key_tp, f"{where} key")
            out[k] = coerce(v, value_tp, f"{where}[{k!r}]")
        return out
    if tp is Any:
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, float) and value.is_integer():
            return int(value)
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected an integer, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, str):
            try:
                return float(value)  # YAML 1.1 reads "1e-4" (no dot) as a string
            except ValueError:
                pass
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{where}: expected a number, got {value!r}")
        return float(value)
    if tp is str:
        if value is None:
            return ""  # an empty YAML value (`name:`) means the empty string here
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {value!r}")
        return value
    raise ConfigError(f"{where}: unsupported field type {tp}")


def from_plain(cls: type, data: Any, where: str = "config") -> Any:
    """Plain nested dicts -> dataclass `cls`; missing keys take their defaults.

    Raises:
        ConfigError: `data` is not a mapping, has a key `cls` does not declare, or a value of
            the wrong type; the message names the dotted key under `where`.
    """
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a mapping, got {type(data).__name__} {data!r}")
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls) if f.init]
    unknown = sorted(str(k) for k in set(data) - set(names))
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {unknown}; expected some of {sorted(names)}")
    kwargs = {k: coerce(v, hints[k], f"{where}.{k}") for k, v in data.items()}
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as exc:
        if isinstance(exc, ConfigError):
            raise
        raise ConfigError(f"{where}: {exc}") from None


def read_yaml(path: str | Path) -> dict[str, Any]:
    """The mapping at the top of a YAML file (safe loader; an empty file is {}).

    Raises:
        ConfigError: the file is missing, not text, not YAML, or not a mapping at the top.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{path}: config file not found") from None
    except IsADirectoryError:
        raise ConfigError(f"{path}: expected a YAML file, got a directory") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{path}: expected a YAML text file, got binary data") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: invalid YAML: {exc}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(
            f"{path}: expected a mapping of keys at the top, got {type(data).__name__}"
        )
    return data


def load_yaml(cls: type, path: str | Path) -> Any:
    """Read a YAML preset into dataclass `cls` (strict, see `from_plain`)."""
    return from_plain(cls, read_yaml(path), where=str(path))


# --------------------------------------------------------------------------- flags


def leaf_fields(cls: type, prefix: str = "", skip: tuple[str, ...] = ()) -> list[tuple]:
    """(dotted name, type, help) of every non-dataclass field of `cls`, depth first, e.g.
    ("optim.lr", float, "peak learning rate"); dotted names in `skip` are left out."""
    out = []
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        tp = hints[f.name]
        name = f"{prefix}{f.name}"
        if name in skip:
            continue
        if isinstance(tp, type) and dataclasses.is_dataclass(tp):
            out += leaf_fields(tp, name + ".", skip)
        else:
            out.append((name, tp, f.metadata.get("help", "")))
    return out


def set_field(cfg: Any, dotted: str, text: str) -> None:
    """Set the leaf field `dotted` of a (mutable) config tree from a command-line string,
    parsed as YAML and then type-checked like a preset value.

    Raises:
        ConfigError: no such field, or a value of the wrong type (naming `--dotted`).
    """
    parts = dotted.split(".")
    obj: Any = cfg
    for p in parts[:-1]:
        obj = getattr(obj, p, None)
        if not dataclasses.is_dataclass(obj):
            raise ConfigError(f"--{dotted}: no such config field")
    if parts[-1] not in {f.name for f in dataclasses.fields(obj)}:
        raise ConfigError(f"--{dotted}: no such config field")
    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError:
        value = text
    tp = typing.get_type_hints(type(obj))[parts[-1]]
    if tp is str and not isinstance(value, str):
        value = text  # "none", "1e-4" and the like stay strings for string fields
    setattr(obj, parts[-1], coerce(value, tp, f"--{dotted}"))
