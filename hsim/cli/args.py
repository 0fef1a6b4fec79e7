"""Command-line flags derived from a config dataclass, so a verb never re-declares its config.

:func:`add_config_arguments` adds one flag per field of a frozen dataclass
config: its name (``out_dir`` -> ``--out-dir``), type, default and help text
(the field's entry in the class docstring's ``Attributes:`` section, see
:func:`hsim.schema.attribute_docs`). A ``bool`` field that defaults to True
becomes ``--no-<name>``, one that defaults to False ``--<name>``. Field
metadata refines a flag where the command line wants something else:

- ``{"cli": False}``: not a flag (set by the code, e.g. a demonstration's frame rate);
- ``{"flag": "--out"}``: the flag's name (established names, e.g. ``--out`` for ``out_dir``);
- ``{"flag": "--log-inline", "const": False}``: a switch that sets the field to ``const``;
- ``{"positional": True}``: a positional argument (e.g. the scene);
- ``{"choices": (...)}``: the allowed values;
- ``{"optional_value": True}``: ``--flag [VALUE]``, the field's default when VALUE is left out (the
  default shown, e.g. None for "off", comes from ``overrides``);
- ``{"metavar": "..."}``.

Fields of other types (nested configs, fixed-size tuples) are not flags: they
keep their defaults on the command line.

:func:`config_from_args` builds the config back from the parsed namespace; the
config's own ``__post_init__`` validates the values, and the CLI turns its
error into one line.
"""

from __future__ import annotations

import argparse
import dataclasses
import typing
from pathlib import Path
from typing import Any, Union

from hsim.errors import InvalidConfig
from hsim.schema import attribute_docs

if typing.TYPE_CHECKING:
    from hsim.loop.ray_cluster import RayConfig


def _flag(f: dataclasses.Field) -> str:
    return f.metadata.get("flag") or "--" + f.name.replace("_", "-")


def _base_type(tp: Any) -> tuple[Any, bool]:
    """(the type without None, whether None was allowed)."""
    if typing.get_origin(tp) in (Union, getattr(__import__("types"), "UnionType", Union)):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        return args[0], len(args) < len(typing.get_args(tp))
    return tp, False


_SCALARS = (str, int, float, bool, Path)


def _dest(f: dataclasses.Field) -> str:
    return f"cfg_{f.name}"


def add_config_arguments(parser: argparse.ArgumentParser, cls: type, overrides: dict[str, Any] | None = None,
                         skip: tuple[str, ...] = ()) -> None:
    """Add a flag for every field of dataclass ``cls`` to ``parser``.

    Args:
        overrides: field name -> default shown and used on this command line (e.g. ``hsim collect``'s
            seed 0 where RunConfig's is 10000).
        skip: fields this verb does not expose.
    """
    overrides = overrides or {}
    docs = attribute_docs(cls)
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        if not f.init or not f.metadata.get("cli", True) or f.name in skip:
            continue
        default = overrides.get(f.name, f.default if f.default is not dataclasses.MISSING else None)
        tp, nullable = _base_type(hints[f.name])
        kw: dict[str, Any] = {"dest": _dest(f)}
        many = typing.get_origin(tp) is tuple and typing.get_args(tp)[1:] == (Ellipsis,)
        if many:
            kw["nargs"] = "+"
            tp = typing.get_args(tp)[0]
        if tp not in _SCALARS:
            continue
        help_text = docs.get(f.name, "").rstrip(".").replace("%", "%%")
        if "choices" in f.metadata:
            kw["choices"] = f.metadata["choices"]
        kw["metavar"] = f.metadata.get("metavar") or _flag(f).lstrip("-").replace("-", "_").upper()
        if "const" in f.metadata:
            kw.pop("metavar")
            parser.add_argument(_flag(f), action="store_const", const=f.metadata["const"], default=default,
                                help=help_text, **kw)
            continue
        if f.metadata.get("optional_value"):  # --flag [VALUE]: the field's default when VALUE is left out
            parser.add_argument(_flag(f), nargs="?", const=f.default, default=default, type=tp, help=help_text, **kw)
            continue
        if f.metadata.get("positional"):
            kw["metavar"] = f.metadata.get("metavar") or f.name.upper()
            parser.add_argument(_dest(f), type=Path if tp is Path else tp, help=help_text,
                                **{k: v for k, v in kw.items() if k != "dest"})
            continue
        if tp is bool and not nullable:
            kw.pop("metavar")
            if default:
                name = f.metadata.get("flag") or "--no-" + f.name.replace("_", "-")
                parser.add_argument(name, action="store_false", default=True,
                                    help=f"turn off (on by default): {help_text}", **kw)
            else:
                parser.add_argument(_flag(f), action="store_true", default=False, help=help_text, **kw)
            continue
        if tp is bool:  # an optional bool (None: automatic) is a tri-state choice
            kw["choices"] = ("auto", "yes", "no")
            parser.add_argument(_flag(f), default="auto" if default is None else ("yes" if default else "no"),
                                help=f"{help_text} (auto, yes or no; default %(default)s)", **kw)
            continue
        shown = "" if default is None else " (default: %(default)s)"
        parser.add_argument(_flag(f), type=Path if tp is Path else tp, default=default,
                            help=help_text + shown, **kw)


def config_from_args(cls: type, args: argparse.Namespace, **fixed: Any) -> Any:
    """The config ``cls`` from a namespace parsed with :func:`add_config_arguments` (plus ``fixed`` fields)."""
    hints = typing.get_type_hints(cls)
    kwargs: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        if not hasattr(args, _dest(f)):
            continue
        value = getattr(args, _dest(f))
        tp, nullable = _base_type(hints[f.name])
        if tp is bool and nullable and isinstance(value, str):
            value = {"auto": None, "yes": True, "no": False}[value]
        if isinstance(value, list):
            value = tuple(value)
        kwargs[f.name] = value
    kwargs.update(fixed)
    return cls(**kwargs)


def add_json_flag(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of text")


def ray_config_from_args(args: Any) -> RayConfig | None:
    """The :class:`~hsim.loop.ray_cluster.RayConfig` of a command line parsed with :func:`add_ray_arguments`,
    None without ``--ray``."""
    from hsim.loop.ray_cluster import RayConfig, import_ray

    if getattr(args, "cfg_address", None) is None:
        if getattr(args, "cfg_gpus_per_worker", 0.0):
            raise InvalidConfig("--ray-gpus-per-worker needs --ray")
        return None
    import_ray()  # without the extra: one line, before any work
    return config_from_args(RayConfig, args)


def add_ray_arguments(parser: Any) -> None:
    """``--ray [ADDRESS]`` and ``--ray-gpus-per-worker`` (from :class:`~hsim.loop.ray_cluster.RayConfig`), off by
    default."""
    from hsim.loop.ray_cluster import RayConfig

    add_config_arguments(parser, RayConfig, overrides={"address": None})
