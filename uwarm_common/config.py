"""TOML into frozen dataclasses, with one clear error per mistake.

Every key is checked against the dataclass fields (unknown keys are errors, not ignored),
every value against the field's type; ``__post_init__`` range checks raise ``ValueError``
which is re-raised naming the file and the key.  Nodes turn ``ConfigError`` into exit code 2
before any frame is sent.
"""

from __future__ import annotations

import dataclasses
import tomllib
import types
import typing
from pathlib import Path
from typing import Any, TypeVar, get_args, get_origin, get_type_hints

T = TypeVar("T")


class ConfigError(ValueError):
    """A configuration file or value is wrong; the message names file, key and expectation."""


def load_toml(path: str | Path) -> dict[str, Any]:
    p = Path(path)
    try:
        with p.open("rb") as fh:
            return tomllib.load(fh)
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
        return float(value)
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
