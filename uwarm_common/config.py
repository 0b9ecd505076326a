"""TOML into frozen dataclasses, with one clear error per mistake.

Every key is checked against the dataclass fields (unknown keys are errors, not ignored),
every value against the field's type; ``__post_init__`` range checks raise ``ValueError``
which is re-raised naming the file and the key.  Nodes turn ``ConfigError`` into exit code 2
before any frame is sent.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar, get_args, get_origin, get_type_hints

T = TypeVar("T")

# Deeper than any config of ours (3 levels): a pathological file (thousands of nested
# arrays) is refused with one line instead of exhausting the parser's recursion.
MAX_NESTING = 16


class ConfigError(ValueError):
    """A configuration file or value is wrong; the message names file, key and expectation."""


def load_toml(path: str | Path) -> dict[str, Any]:
    p = Path(path)
    try:
        with p.open("rb") as fh:
            data = tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"{p}: config file not found") from None
    except IsADirectoryError:
        raise ConfigError(f"{p}: is a directory; expected a TOML file") from None
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read ({exc.strerror or exc}); expected a readable "
                          "TOML file") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{p}: not UTF-8 text (byte {exc.start}); expected a TOML file") \
            from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: not valid TOML: {exc}") from None
    except RecursionError:
        raise ConfigError(f"{p}: nested too deeply for a config (more than {MAX_NESTING} "
                          "levels of arrays/tables)") from None
    if nesting_depth(data) > MAX_NESTING:
        raise ConfigError(f"{p}: nested too deeply for a config (more than {MAX_NESTING} "
                          "levels of arrays/tables)")
    return data


def nesting_depth(value: Any, limit: int = MAX_NESTING + 1) -> int:
    """How deep arrays and tables nest (stops counting past ``limit``: no deep recursion)."""
    if isinstance(value, dict):
        children: Any = value.values()
    elif isinstance(value, list):
        children = value
    else:
        return 0
    if limit <= 0:
        return 1
    return 1 + max((nesting_depth(v, limit - 1) for v in children), default=0)


def build(cls: type[T], data: dict[str, Any], *, source: str = "<config>", key: str = "") -> T:
    """Instantiate dataclass ``cls`` from a mapping, recursively and strictly."""
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: [{key or 'top level'}] must be a table, got "
                          f"{type(data).__name__}")
    hints = get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(data) - set(fields))
    if unknown:
        where = f"[{key}]" if key else "the top level"
        raise ConfigError(f"{source}: unknown key(s) {', '.join(map(repr, unknown))} in {where}; "
                          f"expected some of: {', '.join(sorted(fields))}")
    kwargs = {}
    for name, value in data.items():
        full = f"{key}.{name}" if key else name
        kwargs[name] = _convert(hints[name], value, source, full)
    try:
        return cls(**kwargs)
    except (ValueError, TypeError) as exc:
        raise ConfigError(f"{source}: [{key or 'top level'}] {exc}") from None


def _convert(hint: Any, value: Any, source: str, key: str) -> Any:
    origin = get_origin(hint)
    if dataclasses.is_dataclass(hint):
        return build(hint, value, source=source, key=key)  # type: ignore[arg-type]
    if origin is typing.Literal:
        allowed = get_args(hint)
        if value not in allowed:
            raise ConfigError(f"{source}: {key} = {value!r}; expected one of "
                              f"{', '.join(map(repr, allowed))}")
        return value
    if origin in (types.UnionType, typing.Union):
        options = get_args(hint)
        if value is None and type(None) in options:
            return None
        errors = []
        for option in options:
            if option is type(None):
                continue
            try:
                return _convert(option, value, source, key)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(errors[0] if errors else f"{source}: {key}: bad value {value!r}")
    if origin is tuple:
        args = get_args(hint)
        if not isinstance(value, list):
            raise ConfigError(f"{source}: {key} = {value!r}; expected an array")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(args[0], v, source, f"{key}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(f"{source}: {key} = {value!r}; expected an array of {len(args)}")
        return tuple(_convert(a, v, source, f"{key}[{i}]")
                     for i, (a, v) in enumerate(zip(args, value, strict=True)))
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{source}: {key} = {value!r}; expected a number")
        if not math.isfinite(value):  # TOML's inf and nan: no config key means them
            raise ConfigError(f"{source}: {key} = {value!r}; expected a finite number")
        try:
            return float(value)
        except OverflowError:  # an integer beyond any double
            raise ConfigError(f"{source}: {key} = {value:.3g}; expected a finite number") \
                from None
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{source}: {key} = {value!r}; expected an integer")
        return value
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{source}: {key} = {value!r}; expected true or false")
        return value
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"{source}: {key} = {value!r}; expected a string")
        return value
    raise ConfigError(f"{source}: {key}: unsupported config type {hint!r}")


def to_dict(obj: Any) -> Any:
    """A dataclass tree as plain TOML/JSON-able data (tuples become lists)."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, tuple | list):
        return [to_dict(v) for v in obj]
    return obj


def require(condition: bool, message: str) -> None:
    """For ``__post_init__`` range checks: raise ValueError(message) unless condition."""
    if not condition:
        raise ValueError(message)


@dataclasses.dataclass(frozen=True)
class Range:
    """The allowed values of one numeric config key: finite, within [low, high] (open at
    either end when said), and an integer where the field is one."""

    low: float
    high: float
    low_open: bool = False
    unit: str = ""

    def describe(self) -> str:
        unit = f" {self.unit}" if self.unit else ""
        if self.low_open:
            return f"> {self.low:g} and <= {self.high:g}{unit}"
        return f"{self.low:g}..{self.high:g}{unit}"

    def contains(self, value: Any) -> bool:
        if isinstance(value, bool) or not isinstance(value, int | float):
            return False
        if isinstance(value, float) and not math.isfinite(value):
            return False
        above = value > self.low if self.low_open else value >= self.low
        return above and value <= self.high


Bounds = Mapping[str, Range]


def shown(value: Any) -> str:
    """A value as an error message shows it (huge integers in exponent form)."""
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) >= 10**6:
        return f"{value:.3g}" if abs(value) < 10**300 else f"an integer of {len(str(value))} digits"
    return repr(value)


def check_bounds(obj: Any, bounds: Bounds) -> None:
    """For ``__post_init__``: every numeric field named in ``bounds`` (each element of a
    tuple field) finite and in its range; raise ValueError naming the key otherwise."""
    for name, allowed in bounds.items():
        value = getattr(obj, name)
        items = value if isinstance(value, tuple) else (value,)
        for item in items:
            if not allowed.contains(item):
                what = f"{name} = {shown(list(value) if isinstance(value, tuple) else value)}"
                raise ValueError(f"{what}: expected {'each ' if isinstance(value, tuple) else ''}"
                                 f"{allowed.describe()}")


def numeric_fields(cls: type) -> list[str]:
    """The fields of a config dataclass that hold numbers (int, float or tuples of them):
    each must have a ``Range`` in the class's ``BOUNDS`` (a test walks them all)."""
    hints = get_type_hints(cls)
    out = []
    for f in dataclasses.fields(cls):
        hint = hints[f.name]
        args = get_args(hint) if get_origin(hint) is tuple else (hint,)
        if any(a in (int, float) for a in args):
            out.append(f.name)
    return out
