"""Typed command-line configs: one frozen dataclass per entry point, parsed with argparse.

Each field becomes ``--field-name``; its help text is the trailing ``# comment`` on the field's
line in the class source (so a config reads as its own documentation). Supported field types:
int, float, str, bool (``--flag`` / ``--no-flag``), ``X | None``, and tuples of int/float/str
(comma-separated, e.g. ``--context-sizes 1,2,5``).
"""

from __future__ import annotations

import argparse
import dataclasses
import inspect
import re
import types
import typing
from typing import Any, TypeVar

from activerir.io import field_default

T = TypeVar("T")

_COMMENT = re.compile(r"^\s+(\w+)\s*:[^#]*#\s*(.+)$")


def field_help(cls: type) -> dict[str, str]:
    """Field help from the trailing comments of ``cls`` and of the dataclasses it extends."""
    out: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if not dataclasses.is_dataclass(klass):
            continue
        try:
            src = inspect.getsource(klass)
        except (OSError, TypeError):
            continue
        out |= {m.group(1): m.group(2).strip()
                for m in map(_COMMENT.match, src.splitlines()) if m}
    return out


def _base_type(tp: Any) -> tuple[Any, bool]:
    """(type without None, whether None is allowed)."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(args) == 1:
            return args[0], True
    return tp, False


def _parser_for(tp: Any, name: str):
    base, optional = _base_type(tp)
    origin = typing.get_origin(base)

    def parse(text: str) -> Any:
        if optional and text.lower() in ("none", ""):
            return None
        if origin is tuple:
            args = typing.get_args(base)
            elem = args[0] if args else str
            items = [s for s in text.split(",") if s != ""]
            try:
                return tuple(elem(s) for s in items)
            except ValueError:
                raise argparse.ArgumentTypeError(
                    f"--{name}: expected comma-separated {elem.__name__}s, got {text!r}"
                ) from None
        try:
            return base(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"--{name}: expected {getattr(base, '__name__', base)}, got {text!r}"
            ) from None

    return parse


def add_dataclass_args(parser: argparse.ArgumentParser, cls: type,
                       positional: tuple[str, ...] = ()) -> None:
    helps = field_help(cls)
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        tp = hints[f.name]
        default = field_default(f)
        flag = f.name.replace("_", "-")
        help_text = helps.get(f.name, "")
        if f.name in positional:
            parser.add_argument(f.name, type=_parser_for(tp, flag), help=help_text)
        elif tp is bool:
            parser.add_argument(f"--{flag}", dest=f.name, action=argparse.BooleanOptionalAction,
                                default=default, help=help_text)
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            # a field without a default is a required option (it was None, failing far away)
            parser.add_argument(f"--{flag}", dest=f.name, type=_parser_for(tp, flag),
                                required=True, help=help_text)
        else:
            shown = ",".join(map(str, default)) if isinstance(default, tuple) else default
            parser.add_argument(f"--{flag}", dest=f.name, type=_parser_for(tp, flag),
                                default=default, help=f"{help_text} (default: {shown})")


def from_args(cls: type[T], ns: argparse.Namespace) -> T:
    names = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    return cls(**{k: v for k, v in vars(ns).items() if k in names})

