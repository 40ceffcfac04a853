"""Typed command-line configs: one frozen dataclass per entry point, parsed with argparse.

Each field becomes ``--field-name``; its help text is the trailing ``# comment`` on the field's
line in the class source (so a config reads as its own documentation). Supported field types:
int, float, str, bool (``--flag`` / ``--no-flag``), ``X | None``, and tuples of int/float/str
(comma-separated, e.g. ``--context-sizes 1,2,5``).

Numbers are checked here, once for every command, so that a bad value ends in a one-line
argparse error (exit status 2) instead of reaching ``torch.set_num_threads`` or a loop bound:
every int option (and every int in a tuple) is a count, size, budget, seed or thread number, at
least 1, or at least 0 where 0 means something (its default is 0 or its help says ``0: ...``);
every float option is finite and, unless it is in ``SIGNED``, not negative.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import inspect
import math
import re
import types
import typing
from collections.abc import Iterator
from typing import Any, TypeVar

from activerir.io import field_default

T = TypeVar("T")

_COMMENT = re.compile(r"^\s+(\w+)\s*:[^#]*#\s*(.+)$")

#: float options that may be negative (an angle); every other float is a rate, a length of
#: time, a scale or a fraction
SIGNED: frozenset[str] = frozenset({"heading"})
_ZERO_MEANS = re.compile(r"\b0\s*:")


def _int_minimum(default: Any, help_text: str) -> int:
    """0 where 0 is a documented or default value (``--threads 0``: torch's default), else 1."""
    return 0 if default == 0 or _ZERO_MEANS.search(help_text) else 1


def _check_number(name: str, value: Any, minimum: int, signed: bool) -> Any:
    """``value`` if it is a count >= ``minimum`` (ints) or finite and in range (floats)."""
    if isinstance(value, int) and not isinstance(value, bool) and value < minimum:
        raise argparse.ArgumentTypeError(
            f"expected an integer >= {minimum}, got {value}")
    if isinstance(value, float):
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"expected a finite number, got {value}")
        if value < 0 and not signed:
            raise argparse.ArgumentTypeError(f"expected a number >= 0, got {value}")
    return value


@contextlib.contextmanager
def user_errors(command: str) -> Iterator[None]:
    """Bad input (an unknown scene, a pose off the floor, NaN) ends the command with its
    message and exit status 1 instead of a traceback."""
    from activerir.io import StaleFileError

    try:
        yield
    except (ValueError, KeyError, OSError, StaleFileError) as exc:
        msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else str(exc)
        raise SystemExit(f"activerir {command}: error: {msg}") from exc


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


def _parser_for(tp: Any, name: str, default: Any = None, help_text: str = ""):
    base, optional = _base_type(tp)
    origin = typing.get_origin(base)
    minimum = _int_minimum(default, help_text)
    signed = name.replace("-", "_") in SIGNED

    def parse(text: str) -> Any:
        if optional and text.lower() in ("none", ""):
            return None
        if origin is tuple:
            args = typing.get_args(base)
            elem = args[0] if args else str
            items = [s for s in text.split(",") if s != ""]
            try:
                values = tuple(elem(s) for s in items)
            except ValueError:
                raise argparse.ArgumentTypeError(
                    f"expected comma-separated {elem.__name__}s, got {text!r}"
                ) from None
            if elem is int:  # tuples of floats are coordinates, checked where they are used
                for v in values:
                    _check_number(name, v, 1, signed)
            return values
        try:
            value = base(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"expected {getattr(base, '__name__', base)}, got {text!r}"
            ) from None
        return _check_number(name, value, minimum, signed)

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
        parse = _parser_for(tp, flag, default, help_text)
        if f.name in positional:
            parser.add_argument(f.name, type=parse, help=help_text)
        elif tp is bool:
            parser.add_argument(f"--{flag}", dest=f.name, action=argparse.BooleanOptionalAction,
                                default=default, help=help_text)
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            # a field without a default is a required option (it was None, failing far away)
            parser.add_argument(f"--{flag}", dest=f.name, type=parse, required=True, help=help_text)
        else:
            shown = ",".join(map(str, default)) if isinstance(default, tuple) else default
            parser.add_argument(f"--{flag}", dest=f.name, type=parse, default=default,
                                help=f"{help_text} (default: {shown})")


def from_args(cls: type[T], ns: argparse.Namespace) -> T:
    names = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    return cls(**{k: v for k, v in vars(ns).items() if k in names})

