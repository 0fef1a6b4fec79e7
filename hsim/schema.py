"""Dataclasses as the one definition of a message or a config: their JSON schema, their docs, JSON round trips.

- :func:`attribute_docs` reads the ``Attributes:`` section of a dataclass's
  docstring (Google style, as every config and message here writes it), so
  the docs are written once and reused by the JSON schema and the CLI's
  ``--help``.
- :func:`json_schema` derives a JSON schema (draft 2020-12) from the type hints.
- :func:`to_jsonable` / :func:`from_jsonable` convert an instance to plain JSON
  types and back (non-finite floats become null, as JSON has no NaN).

Supported field types: ``str``, ``int``, ``float``, ``bool``, ``None`` unions,
``list[T]``, ``tuple[T, ...]``, ``tuple[T1, T2, ...]``, ``dict[str, T]``,
string enums, nested dataclasses and ``Any`` (any JSON value).
"""

from __future__ import annotations

import dataclasses
import math
import re
import types
import typing
from collections.abc import Mapping
from enum import Enum
from pathlib import Path
from typing import Any, Union

_ATTR_LINE = re.compile(r"^(\s*)([A-Za-z_][A-Za-z0-9_]*(?:\s*/\s*[A-Za-z_][A-Za-z0-9_]*)*)(?:\s*\([^)]*\))?:\s*(.*)$")


def attribute_docs(cls: type) -> dict[str, str]:
    """Field name -> its one-paragraph description from the class docstring's ``Attributes:`` section.

    A line ``a / b: text`` documents both ``a`` and ``b``; continuation lines are
    joined with spaces.
    """
    doc = cls.__doc__ or ""
    lines = doc.expandtabs().splitlines()
    out: dict[str, str] = {}
    in_section, indent, current = False, None, []  # type: ignore[var-annotated]
    names: list[str] = []

    def flush() -> None:
        if names:
            text = " ".join(" ".join(current).split())
            for n in names:
                out[n] = text

    for line in lines:
        stripped = line.strip()
        if not in_section:
            in_section = stripped.startswith("Attributes") and stripped.endswith(":")
            continue
        if not stripped:
            continue
        lead = len(line) - len(line.lstrip())
        m = _ATTR_LINE.match(line)
        if indent is None and m:
            indent = lead
        if indent is not None and lead < indent:
            break  # the section ended
        if m and lead == indent:
            flush()
            names = [n.strip() for n in m.group(2).split("/")]
            current = [m.group(3)]
        elif names:
            current.append(stripped)
    flush()
    return out


def _is_optional(tp: Any) -> tuple[bool, Any]:
    origin = typing.get_origin(tp)
    if origin in (Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(args) < len(typing.get_args(tp)):
            return True, (args[0] if len(args) == 1 else Union[tuple(args)])
    return False, tp


def type_schema(tp: Any) -> dict[str, Any]:
    """The JSON schema of one Python type (see the module docstring for what is supported)."""
    if tp is Any:
        return {}
    optional, inner = _is_optional(tp)
    if optional:
        s = type_schema(inner)
        return {"anyOf": [s, {"type": "null"}]} if "type" not in s or isinstance(s["type"], list) or "enum" in s \
            else {**s, "type": [s["type"], "null"]}
    if tp is str or tp is Path:
        return {"type": "string"}
    if tp is bool:
        return {"type": "boolean"}
    if tp is int:
        return {"type": "integer"}
    if tp is float:
        return {"type": "number"}
    if isinstance(tp, type) and issubclass(tp, Enum):
        return {"type": "string", "enum": [m.value for m in tp]}
    if dataclasses.is_dataclass(tp):
        return json_schema(tp, title=False)
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (list, tuple) and (origin is list or (len(args) == 2 and args[1] is Ellipsis)):
        return {"type": "array", "items": type_schema(args[0])}
    if origin is tuple:
        return {"type": "array", "prefixItems": [type_schema(a) for a in args], "minItems": len(args),
                "maxItems": len(args)}
    if origin in (dict, Mapping) or origin is typing.get_origin(Mapping[str, int]):
        return {"type": "object", "additionalProperties": type_schema(args[1])}
    raise TypeError(f"no JSON schema for type {tp!r}")


def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def json_schema(cls: type, title: bool = True) -> dict[str, Any]:
    """The JSON schema of a dataclass: every field a property (described from the docstring),
    fields without a default required; the class docstring's first line is the description."""
    hints = _hints(cls)
    docs = attribute_docs(cls)
    props: dict[str, Any] = {}
    required: list[str] = []
    for f in dataclasses.fields(cls):
        if not f.init or f.name.startswith("_"):
            continue
        s = dict(type_schema(hints[f.name]))
        if f.name in docs:
            s["description"] = docs[f.name]
        props[f.name] = s
        if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:  # type: ignore[misc]
            required.append(f.name)
    schema: dict[str, Any] = {"type": "object", "properties": props, "required": required}
    summary = (cls.__doc__ or "").strip().splitlines()
    if summary:
        schema["description"] = summary[0]
    if title:
        schema = {"$schema": "https://json-schema.org/draft/2020-12/schema",
                  "title": getattr(cls, "SCHEMA_NAME", cls.__name__), **schema}
    return schema


def to_jsonable(obj: Any) -> Any:
    """Dataclasses, enums, numpy arrays and scalars, tuples, Paths -> plain JSON types (recursively).

    Non-finite floats become None (JSON has no NaN).
    """
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_jsonable(getattr(obj, f.name)) for f in dataclasses.fields(obj)
                if f.init and not f.name.startswith("_")}
    if isinstance(obj, Enum):
        return obj.value
    if isinstance(obj, Mapping):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if hasattr(obj, "tolist") and hasattr(obj, "dtype"):  # numpy arrays and scalars
        return to_jsonable(obj.tolist())
    if isinstance(obj, bool) or obj is None or isinstance(obj, (int, str)):
        return obj
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, Path):
        return str(obj)
    return obj


def _convert(tp: Any, value: Any) -> Any:
    if value is None or tp is Any:
        return value
    optional, inner = _is_optional(tp)
    if optional:
        return _convert(inner, value)
    if isinstance(tp, type) and issubclass(tp, Enum):
        return tp(value)
    if dataclasses.is_dataclass(tp):
        return from_jsonable(tp, value)
    if tp is float:
        return float(value)
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin is list:
        return [_convert(args[0], v) for v in value]
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(args[0], v) for v in value)
        return tuple(_convert(a, v) for a, v in zip(args, value))
    if origin in (dict, Mapping) or origin is typing.get_origin(Mapping[str, int]):
        return {k: _convert(args[1], v) for k, v in value.items()}
    return value


def from_jsonable(cls: type, data: Mapping[str, Any]) -> Any:
    """An instance of dataclass ``cls`` from its JSON form (unknown keys are ignored, missing ones take
    their defaults; a missing required one raises TypeError)."""
    if not isinstance(data, Mapping):
        raise TypeError(f"{cls.__name__}: expected a JSON object, got {type(data).__name__}")
    hints = _hints(cls)
    kwargs = {f.name: _convert(hints[f.name], data[f.name]) for f in dataclasses.fields(cls)
              if f.init and f.name in data}
    return cls(**kwargs)
