"""Strict construction of frozen dataclasses from TOML tables (robot files, books, stage configs).

A base module (docs/design.md sec. 5): it imports nothing from qpflip but :mod:`qpflip.errors`, so
that :mod:`qpflip.config` (robot files) and the app's loaders (stage and book files) share it.

Every key must be a field of the dataclass (an unknown key is an error with a "did you mean"
suggestion), every value is type-checked against the field's annotation (``float`` accepts a
TOML integer, ``int`` and ``float`` never accept a boolean, ``tuple[float, float, float]`` is an
array of exactly three numbers and ``tuple[float, ...]`` one of any length), and a nested
dataclass field (e.g. ``StageConfig.press_gains``, a :class:`~qpflip.control.pid.PIDGains`) is a
nested table that overrides the fields it names on the base value.
"""

from __future__ import annotations

import difflib
import tomllib
import types
import typing
from collections.abc import Iterable, Mapping
from dataclasses import MISSING, fields, is_dataclass, replace
from pathlib import Path
from typing import Any, TypeVar

from qpflip.errors import ConfigError

T = TypeVar("T")


def did_you_mean(key: str, choices: Iterable[str]) -> str:
    """``"; did you mean 'x'?"`` for the closest of ``choices`` to ``key``, or ``""``."""
    match = difflib.get_close_matches(key, list(choices), n=1, cutoff=0.6)
    return f"; did you mean {match[0]!r}?" if match else ""


def read_toml(path: str | Path, what: str) -> dict[str, Any]:
    """Parse a TOML file.

    Args:
        path: The file.
        what: What the file holds, for the messages ("book file", "stage file").

    Returns:
        The parsed document.

    Raises:
        ConfigError: The file is missing, unreadable or not valid TOML.
    """
    p = Path(path)
    try:
        with p.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"{what} {str(p)!r} not found") from None
    except OSError as exc:
        raise ConfigError(f"cannot read {what} {str(p)!r}: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{what} {str(p)!r} is not valid TOML: {exc}") from None


def _type_name(tp: Any) -> str:
    if isinstance(tp, type):
        return {"float": "a number", "int": "an integer", "bool": "true or false", "str": "a string"}.get(
            tp.__name__, f"a [{tp.__name__}] table"
        )
    return str(tp)


def check_value(value: Any, tp: Any, where: str) -> Any:
    """``value`` checked against the annotation ``tp`` and converted (int -> float, list -> tuple).

    Args:
        value: A value read from TOML.
        tp: ``bool``, ``int``, ``float``, ``str``, a tuple annotation of those, a union, or a dataclass.
        where: The section and key, first in every message (e.g. ``"[limits] q_min"``).

    Raises:
        ConfigError: ``"<where> must be <what>, got <type> <value>"``.
    """
    return _check(value, tp, where, None)


def _check(value: Any, tp: Any, where: str, base: Any) -> Any:
    """``value`` converted to the annotation ``tp`` (int -> float), or a ConfigError."""
    if typing.get_origin(tp) is tuple:
        args = typing.get_args(tp)
        variadic = len(args) == 2 and args[1] is Ellipsis
        if variadic:
            what = "an array of numbers" if args[0] is float else f"an array, each {_type_name(args[0])}"
        else:
            noun = "numbers" if all(a is float for a in args) else "values"
            what = f"an array of {len(args)} {noun}"
        if not isinstance(value, list):
            raise ConfigError(f"{where} must be {what}, got {type(value).__name__} {value!r}")
        if not variadic and len(value) != len(args):
            raise ConfigError(f"{where} must hold {len(args)} {noun}, got {len(value)}")
        item_types = [args[0]] * len(value) if variadic else list(args)
        return tuple(_check(v, a, f"{where}[{i}]", None) for i, (v, a) in enumerate(zip(value, item_types)))
    if isinstance(tp, types.UnionType) or typing.get_origin(tp) is typing.Union:
        errors = []
        for arm in typing.get_args(tp):
            if arm is type(None):
                continue
            try:
                return _check(value, arm, where, base)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(errors[0] if errors else f"{where}: unsupported value {value!r}")
    if tp is bool:
        ok = isinstance(value, bool)
    elif tp is int:
        ok = isinstance(value, int) and not isinstance(value, bool)
    elif tp is float:
        ok = isinstance(value, int | float) and not isinstance(value, bool)
        value = float(value) if ok else value
    elif tp is str:
        ok = isinstance(value, str)
    elif isinstance(tp, type) and is_dataclass(tp):
        if not isinstance(value, Mapping):
            raise ConfigError(
                f"{where} must be {_type_name(tp)} of {tp.__name__} fields, "
                f"got {type(value).__name__} {value!r}"
            )
        return build_dataclass(tp, value, where=where, base=base if isinstance(base, tp) else None)
    else:  # a field type this loader does not know: a programming error, said plainly
        raise ConfigError(f"{where}: fields of type {tp!r} cannot be set from a file")
    if not ok:
        raise ConfigError(f"{where} must be {_type_name(tp)}, got {type(value).__name__} {value!r}")
    return value


def build_dataclass(
    cls: type[T], table: Mapping[str, Any], *, where: str, base: T | None = None, ignore: Iterable[str] = ()
) -> T:
    """An instance of the dataclass ``cls`` from a TOML table, strictly checked.

    Args:
        cls: The dataclass (frozen or not).
        table: Key -> value, the keys being field names of ``cls``.
        where: Where the table is, for the messages (e.g. ``"books.toml: book 'r01'"``).
        base: Values for the fields the table does not name (``dataclasses.replace``);
            without it, the fields without a default are required.
        ignore: Keys allowed in the table but not used.

    Returns:
        The instance (its own ``__post_init__`` checks have run).

    Raises:
        ConfigError: An unknown key (with a suggestion), a value of the wrong type, a missing
            required key, or a value ``cls`` itself rejects; the message names ``where`` and the key.
    """
    hints = typing.get_type_hints(cls)
    known = {f.name: f for f in fields(cls)}  # type: ignore[arg-type]
    ignored = set(ignore)
    values: dict[str, Any] = {}
    for key, value in table.items():
        if key in ignored:
            continue
        if key not in known:
            hint = did_you_mean(key, [*known, *ignored]) or f" (known keys: {', '.join(known)})"
            raise ConfigError(f"{where}: unknown key {key!r}{hint}")
        values[key] = _check(
            value, hints[key], f"{where}: {key}", getattr(base, key) if base is not None else None
        )
    try:
        if base is not None:
            return replace(base, **values)  # type: ignore[type-var]
        missing = [
            name
            for name, f in known.items()
            if name not in values and f.default is MISSING and f.default_factory is MISSING
        ]
        if missing:
            raise ConfigError(f"{where}: missing key(s) {', '.join(missing)}")
        return cls(**values)
    except ConfigError as exc:
        if str(exc).startswith(where):
            raise
        raise ConfigError(f"{where}: {exc}") from None
