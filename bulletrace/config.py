"""Typed configuration loaded from YAML, with validation that names file and field.

Every configuration in bulletrace is a dataclass. :func:`from_mapping` builds one
from a parsed YAML mapping, checking each field against its type annotation, and
raises :class:`ConfigError` with the file, the dotted field path and what was
expected when something is wrong.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from pathlib import Path
from typing import Any, TypeVar

import yaml

T = TypeVar("T")


class ConfigError(ValueError):
    """A configuration file or mapping is invalid.

    Attributes:
        source: the file (or a description of the mapping's origin).
        field: dotted path of the offending field, e.g. ``gates[3].position``.
        expected: what the field should have been.
    """

    def __init__(self, source: str, field: str, expected: str, got: Any = dataclasses.MISSING):
        self.source, self.field, self.expected = source, field, expected
        msg = f"{source}: field '{field}': expected {expected}"
        if got is not dataclasses.MISSING:
            msg += f", got {got!r}"
        super().__init__(msg)


def load_yaml(path: str | Path) -> dict[str, Any]:
    """Read a YAML file whose top level is a mapping."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except FileNotFoundError:
        raise ConfigError(str(path), "<file>", "an existing YAML file") from None
    except yaml.YAMLError as e:
        raise ConfigError(str(path), "<file>", f"valid YAML ({e})") from None
    if not isinstance(data, dict):
        raise ConfigError(str(path), "<top level>", "a mapping", type(data).__name__)
    return data


def _is_number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _convert(value: Any, tp: Any, source: str, field: str) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if tp is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return _convert(value, a, source, field)
            except ConfigError as e:
                errors.append(e.expected)
        raise ConfigError(source, field, " or ".join(errors), value)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ConfigError(source, field, f"a mapping ({tp.__name__})", value)
        return from_mapping(tp, value, source, prefix=field + ".")
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(source, field, f"a list of {len(args)} items", value)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(v, args[0], source, f"{field}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(source, field, f"a list of {len(args)} items", value)
        return tuple(_convert(v, a, source, f"{field}[{i}]") for i, (v, a) in enumerate(zip(value, args)))
    if origin is list:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(source, field, "a list", value)
        return [_convert(v, args[0], source, f"{field}[{i}]") for i, v in enumerate(value)]
    if tp is float:
        if not _is_number(value) or not math.isfinite(value):
            raise ConfigError(source, field, "a finite number", value)
        return float(value)
    if tp is int:
        if not isinstance(value, int) or isinstance(value, bool):
            raise ConfigError(source, field, "an integer", value)
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(source, field, "true or false", value)
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(source, field, "a string", value)
        return value
    if origin is typing.Literal:
        if value not in args:
            raise ConfigError(source, field, "one of " + ", ".join(map(repr, args)), value)
        return value
    raise TypeError(f"unsupported config type {tp!r} for {field}")


def from_mapping(cls: type[T], data: dict[str, Any], source: str = "<mapping>", prefix: str = "") -> T:
    """Build dataclass ``cls`` from ``data``, validating every field.

    Unknown keys and missing required fields are errors; fields with defaults may be
    omitted. After construction the dataclass's own ``validate(source, prefix)``
    method, if it has one, checks value ranges.
    """
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    for key in data:
        if key not in fields:
            raise ConfigError(source, prefix + str(key), "one of the known fields " + ", ".join(fields))
    kwargs = {}
    for name, f in fields.items():
        if name in data:
            kwargs[name] = _convert(data[name], hints[name], source, prefix + name)
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise ConfigError(source, prefix + name, f"a value (required field of {cls.__name__})")
    obj = cls(**kwargs)
    validate = getattr(obj, "validate", None)
    if callable(validate):
        validate(source, prefix)
    return obj


def load_config(cls: type[T], path: str | Path) -> T:
    """Load dataclass ``cls`` from the YAML file at ``path``."""
    return from_mapping(cls, load_yaml(path), str(path))


def to_mapping(obj: Any) -> Any:
    """Dataclass (nested) to plain YAML-friendly Python objects."""
    if dataclasses.is_dataclass(obj):
        return {f.name: to_mapping(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, (list, tuple)):
        return [to_mapping(v) for v in obj]
    return obj
