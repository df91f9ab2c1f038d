"""Declared options: every method and controller lists what it accepts, checked on construction.

A class declares a table ``OPTIONS: dict[str, Option]``; :func:`validate_options` fills the
defaults and raises :class:`~wsancvx.errors.ConfigError` naming the option for an unknown
name, a value of the wrong type (``true`` for a number, ``"50"`` for an integer) or a value
outside its range (``max_iter=-5``, ``tol=NaN``). Values come from Python or from the CLI's
``--option key=value`` (parsed as JSON), so integers are accepted where floats are expected,
never booleans.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any

from wsancvx.errors import ConfigError


@dataclass(frozen=True)
class Option:
    """One declared option.

    Attributes
    ----------
    default
        The value when the option is not given.
    types
        Accepted Python types (``float`` also accepts ``int``; ``bool`` is never a number).
    doc
        One line for help texts.
    check
        Predicate the value must satisfy (after the type check), or ``None``.
    requirement
        What ``check`` requires, in words (for the error message).
    nullable
        Whether ``None`` is accepted.
    """

    default: Any
    types: tuple[type, ...]
    doc: str = ""
    check: Callable[[Any], bool] | None = None
    requirement: str = ""
    nullable: bool = False


def number(default: float | None, doc: str = "", check: Callable[[float], bool] | None = None,
           requirement: str = "", nullable: bool = False) -> Option:
    """A finite real option (integers accepted)."""
    def finite_and(value: float) -> bool:
        return math.isfinite(value) and (check is None or check(value))

    return Option(default, (float,), doc, finite_and, requirement or "a finite number",
                  nullable or default is None)


#: The largest integer option accepted unless an option says otherwise: iteration limits
#: and counts beyond it are typos, and solver libraries store them in 32-bit fields.
MAX_INTEGER = 2**31 - 1


def integer(default: int | None, doc: str = "", minimum: int | None = None,
            nullable: bool = False, maximum: int = MAX_INTEGER) -> Option:
    """An integer option in ``minimum..maximum``."""
    lowest = -maximum - 1 if minimum is None else minimum

    def within(value: int) -> bool:
        return lowest <= value <= maximum

    requirement = (f"<= {maximum}" if minimum is None else f">= {minimum} and <= {maximum}")
    return Option(default, (int,), doc, within, requirement, nullable or default is None)


def flag(default: bool, doc: str = "") -> Option:
    """A boolean option."""
    return Option(default, (bool,), doc)


def choice(default: str, values: Iterable[str], doc: str = "") -> Option:
    """A string option from a fixed set."""
    allowed = tuple(values)
    return Option(default, (str,), doc, lambda value: value in allowed,
                  f"one of {', '.join(map(repr, allowed))}")


def positive(value: float) -> bool:
    """value > 0."""
    return value > 0


def non_negative(value: float) -> bool:
    """value >= 0."""
    return value >= 0


def _type_ok(value: Any, types: tuple[type, ...]) -> bool:
    if isinstance(value, bool):
        return bool in types
    if isinstance(value, int) and float in types:
        return True
    return isinstance(value, types)


def _type_names(option: Option) -> str:
    names = ["a number" if t is float else f"a {t.__name__}" for t in option.types]
    return " or ".join(names + (["null"] if option.nullable else []))


def check_option(name: str, option: Option, value: Any) -> Any:
    """The value of one option, or :class:`ConfigError` naming it."""
    if value is None and option.nullable:
        return None
    if not _type_ok(value, option.types):
        raise ConfigError(name, f"expected {_type_names(option)}, got {value!r} "
                                f"({type(value).__name__})")
    if float in option.types and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if option.check is not None and not option.check(value):
        raise ConfigError(name, f"must be {option.requirement}, got {value!r}")
    return value


def validate_options(owner: str, declared: Mapping[str, Option],
                     given: Mapping[str, Any]) -> dict[str, Any]:
    """Every declared option's value: the given ones checked, the others their defaults.

    Raises
    ------
    ConfigError
        For an unknown name (listing the known ones), a wrong type or a value out of range.
    """
    unknown = sorted(set(given) - set(declared))
    if unknown:
        known = ", ".join(sorted(declared)) or "none"
        raise ConfigError(unknown[0], f"not an option of {owner} (its options: {known})")
    values = {name: option.default for name, option in declared.items()}
    for name, value in given.items():
        values[name] = check_option(name, declared[name], value)
    return values


__all__ = [
    "MAX_INTEGER",
    "Option",
    "check_option",
    "choice",
    "flag",
    "integer",
    "non_negative",
    "number",
    "positive",
    "validate_options",
]
