"""Build frozen, typed config objects from YAML mappings, with validation.

Every config section is a frozen dataclass. A field's type hint says what the
YAML must hold; its metadata can add ``unit`` (documentation), ``min``/``max``
(inclusive bounds, numbers only), ``gt``/``lt`` (exclusive bounds) and
``doc``. :func:`build` walks a mapping into such a dataclass and raises one
:class:`~monitor.errors.ConfigError` that names the file, the key path and
what was expected. Unknown keys are errors.

Supported field types: ``bool``, ``int``, ``float`` (ints accepted), ``str``,
``typing.Literal[...]``, ``enum.Enum`` subclasses (by value or name),
``X | None``, ``tuple[T, ...]``, ``tuple[T1, T2]``, ``dict[str, T]`` and
nested dataclasses.

Example::

    @dataclass(frozen=True)
    class Vehicle:
        mass_kg: float = field(default=1850.0, metadata={"gt": 0, "unit": "kg"})

    build(Vehicle, {"mass_kg": 1700}, file="car.yaml", path="vehicle")
"""

from __future__ import annotations

import dataclasses
import enum
import math
import types
import typing
from typing import Any, Literal, get_args, get_origin, get_type_hints

from monitor.errors import ConfigError

__all__ = ["build", "field", "to_dict", "describe"]

field = dataclasses.field

_MISSING = dataclasses.MISSING


def _where(file: str | None, path: str) -> str:
    loc = f"{file}: " if file else ""
    return f"{loc}{path or '<top level>'}"


def _fail(file: str | None, path: str, expected: str, got: Any) -> typing.NoReturn:
    shown = repr(got)
    if len(shown) > 80:
        shown = shown[:77] + "..."
    raise ConfigError(f"{_where(file, path)}: expected {expected}, got {shown}")


def _type_name(tp: Any) -> str:
    origin = get_origin(tp)
    if tp is float:
        return "a number"
    if tp is int:
        return "an integer"
    if tp is bool:
        return "true or false"
    if tp is str:
        return "a string"
    if origin is Literal:
        return "one of " + ", ".join(repr(a) for a in get_args(tp))
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        return "one of " + ", ".join(repr(m.value) for m in tp)
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        return f"a mapping ({tp.__name__})"
    if origin in (tuple,):
        return "a list"
    if origin in (dict,):
        return "a mapping"
    if origin in (typing.Union, types.UnionType):
        return " or ".join(_type_name(a) for a in get_args(tp))
    return str(tp)


def _convert(tp: Any, value: Any, file: str | None, path: str, meta: dict) -> Any:
    origin = get_origin(tp)
    if tp is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        args = get_args(tp)
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _convert(arg, value, file, path, meta)
            except ConfigError as exc:
                errors.append(exc)
        if len(errors) == 1:
            raise errors[0]
        _fail(file, path, _type_name(tp), value)
    if tp is bool:
        if not isinstance(value, bool):
            _fail(file, path, "true or false", value)
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            _fail(file, path, "an integer", value)
        _check_bounds(float(value), file, path, meta)
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            _fail(file, path, "a number", value)
        value = float(value)
        if not math.isfinite(value):
            _fail(file, path, "a finite number", value)
        _check_bounds(value, file, path, meta)
        return value
    if tp is str:
        if not isinstance(value, str):
            _fail(file, path, "a string", value)
        return value
    if origin is Literal:
        allowed = get_args(tp)
        if value not in allowed:
            _fail(file, path, "one of " + ", ".join(repr(a) for a in allowed), value)
        return value
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        for member in tp:
            if value == member.value or (isinstance(value, str) and value == member.name):
                return member
        _fail(file, path, _type_name(tp), value)
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        return build(tp, value, file=file, path=path)
    if origin is tuple:
        args = get_args(tp)
        if not isinstance(value, (list, tuple)):
            _fail(file, path, "a list", value)
        if len(args) == 2 and args[1] is Ellipsis:
            items = [_convert(args[0], v, file, f"{path}[{i}]", meta) for i, v in enumerate(value)]
            if "min_len" in meta and len(items) < meta["min_len"]:
                _fail(file, path, f"a list of at least {meta['min_len']} items", value)
            if meta.get("increasing") and any(b <= a for a, b in zip(items, items[1:])):
                _fail(file, path, "a strictly increasing list", value)
            return tuple(items)
        if len(value) != len(args):
            _fail(file, path, f"a list of {len(args)} items", value)
        return tuple(_convert(a, v, file, f"{path}[{i}]", meta) for i, (a, v) in enumerate(zip(args, value)))
    if origin is dict:
        key_tp, val_tp = get_args(tp)
        if not isinstance(value, dict):
            _fail(file, path, "a mapping", value)
        out = {}
        for k, v in value.items():
            kk = _convert(key_tp, k, file, f"{path}.{k}", {})
            out[kk] = _convert(val_tp, v, file, f"{path}.{k}", meta)
        return types.MappingProxyType(out)
    raise TypeError(f"unsupported config field type {tp!r} at {path}")


def _check_bounds(value: float, file: str | None, path: str, meta: dict) -> None:
    lo, hi = meta.get("min"), meta.get("max")
    gt, lt = meta.get("gt"), meta.get("lt")
    if lo is not None and value < lo:
        _fail(file, path, f"a value >= {lo}", value)
    if hi is not None and value > hi:
        _fail(file, path, f"a value <= {hi}", value)
    if gt is not None and value <= gt:
        _fail(file, path, f"a value > {gt}", value)
    if lt is not None and value >= lt:
        _fail(file, path, f"a value < {lt}", value)


def build(cls: type, data: Any, *, file: str | None = None, path: str = "") -> Any:
    """Return ``cls(**data)`` after checking every key and value.

    Missing keys take the dataclass default; a missing key without a default
    is an error. ``data=None`` means "all defaults".
    """
    if data is None:
        data = {}
    if not isinstance(data, dict):
        _fail(file, path, f"a mapping ({cls.__name__})", data)
    hints = get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = [k for k in data if k not in fields]
    if unknown:
        known = ", ".join(sorted(fields))
        key = unknown[0]
        sub = f"{path}.{key}" if path else str(key)
        raise ConfigError(f"{_where(file, sub)}: unknown key; expected one of: {known}")
    kwargs = {}
    for name, f in fields.items():
        sub = f"{path}.{name}" if path else name
        if name in data:
            kwargs[name] = _convert(hints[name], data[name], file, sub, dict(f.metadata))
        elif f.default is _MISSING and f.default_factory is _MISSING:
            raise ConfigError(f"{_where(file, sub)}: missing key; expected {_type_name(hints[name])}")
    try:
        obj = cls(**kwargs)
    except (ValueError, TypeError) as exc:
        raise ConfigError(f"{_where(file, path)}: {exc}") from None
    check = getattr(obj, "validate", None)
    if callable(check):
        try:
            check()
        except ValueError as exc:
            raise ConfigError(f"{_where(file, path)}: {exc}") from None
    return obj


def to_dict(obj: Any) -> Any:
    """Plain-Python (YAML/JSON-ready) view of a config object."""
    if dataclasses.is_dataclass(obj):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, enum.Enum):
        return obj.value
    if isinstance(obj, (tuple, list)):
        return [to_dict(v) for v in obj]
    if isinstance(obj, (dict, types.MappingProxyType)):
        return {k: to_dict(v) for k, v in obj.items()}
    return obj


def describe(cls: type, indent: str = "") -> str:
    """Human-readable listing of a section's keys, types, units and defaults."""
    lines = []
    hints = get_type_hints(cls)
    for f in dataclasses.fields(cls):
        tp = hints[f.name]
        unit = f.metadata.get("unit")
        doc = f.metadata.get("doc", "")
        default = f.default if f.default is not _MISSING else ("..." if f.default_factory is not _MISSING else "required")
        extra = f" [{unit}]" if unit else ""
        lines.append(f"{indent}{f.name}: {_type_name(tp)}{extra} (default {default!r}) {doc}".rstrip())
        if isinstance(tp, type) and dataclasses.is_dataclass(tp):
            lines.append(describe(tp, indent + "  "))
    return "\n".join(lines)
