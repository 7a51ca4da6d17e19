"""The one loader of configurations: a TOML or YAML file read into nested keys (:func:`read_table`), and nested keys
turned into a frozen configuration dataclass (:func:`from_dict`), checked against the fields' types.

Every error names the key (``es.sigma``), the value and what is allowed: the keys of the table for an unknown one,
the choices of a ``Literal`` field, the type otherwise; the caller adds the file's name.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import types
import typing
from pathlib import Path
from typing import Any, Literal, TypeVar, get_args, get_origin, get_type_hints

from tclflex.core.errors import ConfigError
from tclflex.core.io import read_text

T = TypeVar("T")


def read_table(path: str | Path) -> dict[str, Any]:
    """The nested keys of a TOML (``.toml``) or YAML (``.yaml``/``.yml``) file."""
    p = Path(path)
    text = read_text(p, ConfigError, "a configuration, TOML or YAML,")
    if p.suffix == ".toml":
        try:
            values = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"{p}: not valid TOML ({exc})") from None
    elif p.suffix in (".yaml", ".yml"):
        try:
            import yaml
        except ImportError as exc:
            raise ConfigError("YAML configurations need PyYAML: pip install pyyaml") from exc
        try:
            values = yaml.safe_load(text) or {}
        except yaml.YAMLError as exc:
            mark = getattr(exc, "problem_mark", None)
            where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
            problem = getattr(exc, "problem", None) or type(exc).__name__
            raise ConfigError(f"{p}: not valid YAML{where} ({problem})") from None
    else:
        raise ConfigError(f"{p}: a configuration is a .toml, .yaml or .yml file")
    if not isinstance(values, dict):
        raise ConfigError(f"{p}: the configuration must be a table of keys")
    if not values:
        raise ConfigError(f"{p}: the configuration is empty (leave out --config to run the defaults)")
    return values


def check_number(key: str, value: float, *, low: float | None = None, high: float | None = None,
                 low_open: bool = False, high_open: bool = False, unit: str = "") -> None:  # fmt: skip
    """ConfigError unless ``value`` is a finite number in the range (``low_open``: > low, else >= low; the same
    for ``high``); the message names the key, the value, the range and the unit."""
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    if ok and low is not None:
        ok = value > low if low_open else value >= low
    if ok and high is not None:
        ok = value < high if high_open else value <= high
    if not ok:
        lo = "" if low is None else (f"> {low:g}" if low_open else f">= {low:g}")
        hi = "" if high is None else (f"< {high:g}" if high_open else f"<= {high:g}")
        rule = " and ".join(x for x in (lo, hi) if x) or "finite"
        raise ConfigError(f"{key} must be a finite number {rule}{(' ' + unit) if unit else ''}, got {value!r}")


def check_choice(key: str, value: object, choices: tuple[str, ...]) -> None:
    """ConfigError unless ``value`` is one of ``choices``; the message names the key, the choices and the value."""
    if value not in choices:
        raise ConfigError(f"{key} must be one of {', '.join(map(repr, choices))}, got {value!r}")


def from_dict(cls: type[T], values: Any, where: str = "") -> T:
    """An instance of the configuration dataclass ``cls`` from nested plain values: unknown keys, values of the
    wrong type and values outside a ``Literal`` field's choices are errors; nested dataclass fields are tables."""
    if not isinstance(values, dict):
        raise ConfigError(f"{where or 'the configuration'} must be a table of keys")
    hints = get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]  # type: ignore[arg-type]
    unknown = sorted(set(values) - set(names))
    if unknown:
        key = (where + "." if where else "") + unknown[0]
        of = f" of [{where}]" if where else ""
        raise ConfigError(f"unknown configuration key {key!r} (the keys{of}: {', '.join(names)})")
    kwargs = {
        name: _value(hints[name], value, f"{where + '.' if where else ''}{name}") for name, value in values.items()
    }
    return cls(**kwargs)


def _value(hint: Any, value: Any, key: str) -> Any:
    """``value`` checked against the field's type ``hint`` (and converted: an integral number to int or float, a
    list to a tuple)."""
    if dataclasses.is_dataclass(hint) and isinstance(hint, type):
        return from_dict(hint, value, key)
    origin = get_origin(hint)
    if origin is Literal:
        choices = get_args(hint)
        if value not in choices:
            raise ConfigError(f"{key} must be one of {', '.join(map(repr, choices))}; got {value!r}")
        return value
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{key} must be true or false, got {value!r}")
        return value
    if hint in (int, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{key} must be a number, got {value!r}")
        if not math.isfinite(value):
            raise ConfigError(f"{key} must be a finite number, got {value!r}")
        if hint is int and not float(value).is_integer():
            raise ConfigError(f"{key} must be an integer, got {value!r}")
        return hint(value)
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key} must be text, got {value!r}")
        return value
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{key} must be a list, got {value!r}")
        item = get_args(hint)[0]
        return tuple(_value(item, v, f"{key}[{k}]") for k, v in enumerate(value))
    if origin in (types.UnionType, typing.Union) and value is None and type(None) in get_args(hint):
        return None
    return value
