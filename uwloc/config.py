"""Frozen-dataclass configs built from plain data (CLI overrides, JSON beside a run).

Unknown or mistyped fields raise :class:`UwlocError` naming the dotted field, so a typo in an
override fails loudly instead of being ignored. Shared by every room (numpy-free, torch-free).
"""

from __future__ import annotations

import dataclasses
import json
import types
from typing import Any, TypeVar, Union, get_args, get_origin, get_type_hints

from uwloc.errors import UwlocError

T = TypeVar("T")


def to_dict(config: Any) -> Any:
    """A JSON-ready copy of a (nested) dataclass config."""
    if dataclasses.is_dataclass(config) and not isinstance(config, type):
        return {f.name: to_dict(getattr(config, f.name)) for f in dataclasses.fields(config)}
    if isinstance(config, (list, tuple)):
        return [to_dict(v) for v in config]
    if isinstance(config, dict):
        return {k: to_dict(v) for k, v in config.items()}
    return config


def from_dict(cls: type[T], data: Any, where: str = "") -> T:
    """Build ``cls`` from a dict, recursively; an instance of ``cls`` passes through."""
    if isinstance(data, cls):
        return data
    if not isinstance(data, dict):
        raise UwlocError(f"{where or cls.__name__}: expected a mapping of fields, got {data!r}")
    hints = get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(data) - names)
    if unknown:
        raise UwlocError(
            f"{where or cls.__name__}: unknown field(s) {', '.join(unknown)} "
            f"(known: {', '.join(sorted(names))})"
        )
    kwargs = {k: _coerce(hints[k], v, f"{where}.{k}" if where else k) for k, v in data.items()}
    try:
        return cls(**kwargs)
    except TypeError as exc:
        raise UwlocError(f"{where or cls.__name__}: {exc}") from None


def apply_overrides(config: T, overrides: dict[str, Any]) -> T:
    """A copy of ``config`` with dotted overrides (``{"filter_fix.kind": "pattern"}``)."""
    data = to_dict(config)
    for dotted, value in overrides.items():
        node = data
        parts = dotted.split(".")
        for part in parts[:-1]:
            if not isinstance(node.get(part), dict):
                raise UwlocError(f"override {dotted!r}: {part!r} is not a config section")
            node = node[part]
        if parts[-1] not in node:
            raise UwlocError(f"override {dotted!r}: no field {parts[-1]!r}")
        node[parts[-1]] = value
    return from_dict(type(config), data)


def parse_override(text: str) -> tuple[str, Any]:
    """``key=value`` with a JSON value where it parses (numbers, lists, true), else a string."""
    if "=" not in text:
        raise UwlocError(f"override {text!r} must read key=value")
    key, raw = text.split("=", 1)
    try:
        value = json.loads(raw)
    except json.JSONDecodeError:
        value = raw
    return key.strip(), value


def _coerce(hint: Any, value: Any, where: str) -> Any:
    origin = get_origin(hint)
    if origin in (Union, types.UnionType):
        args = [a for a in get_args(hint) if a is not type(None)]
        if value is None:
            return None
        for arg in args:
            if dataclasses.is_dataclass(arg) and isinstance(value, dict):
                return from_dict(arg, value, where)
        return _coerce(args[0], value, where) if len(args) == 1 else value
    if dataclasses.is_dataclass(hint) and isinstance(value, dict):
        return from_dict(hint, value, where)  # type: ignore[arg-type]
    if origin is tuple and isinstance(value, list):
        return tuple(value)
    if hint is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    return value  # the dataclass checks its own values
