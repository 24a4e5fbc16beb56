"""Declarative constraints on the configuration's values.

Each field of a section states its own constraints beside its default::

    n_rings: int = setting(10950, at_least(2, "a drift over the mission needs two rings"))

and :func:`check_section` checks every field of a section (nested sections
too) against them, raising :class:`~planck_bayes.errors.InputError` named
``"<source>: <section>.<field>"``. What relates two fields or two sections
(an orbit file that a kind needs, the emcee burn-in below its steps) stays
a function of :mod:`planck_bayes.config.loader`.

The constraints are plain dataclass metadata rather than attrs or pydantic
validators: the sections stay frozen standard dataclasses, whose equality,
hashing of ``to_dict`` and pickling (process pools) the rest of the package
relies on, and the package gains no dependency for some sixty range checks.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Callable

from planck_bayes.errors import InputError

__all__ = ["Check", "setting", "check_section", "constraints_of", "positive", "non_negative",
           "at_least", "at_most", "between", "one_of", "each", "not_empty", "no_repeats"]


@dataclass(frozen=True)
class Check:
    """One constraint: ``test(value)`` must hold, else ``reason`` is the error.

    ``element`` checks the elements of a tuple one by one (the error names
    the element), instead of the whole value.
    """

    test: Callable[[Any], bool]
    reason: str
    element: bool = False

    def __call__(self, value, where: str) -> None:
        for v in (value if self.element else (value,)):
            try:
                ok = bool(self.test(v))
            except TypeError:
                ok = False
            if not ok:
                raise InputError(where, v, self.reason)


def setting(default, *checks: Check):
    """A dataclass field of ``default`` with its ``checks``."""
    return dataclasses.field(default=default, metadata={"checks": checks})


def constraints_of(klass, name: str) -> tuple:
    """The checks of field ``name`` of section class ``klass``."""
    return next(f for f in dataclasses.fields(klass) if f.name == name).metadata.get("checks", ())


def check_section(section, where: str) -> None:
    """Check every field of ``section`` (and of sections nested in it).

    Raises
    ------
    InputError
        The first value that breaks a constraint, named ``where.field``.
    """
    for f in dataclasses.fields(section):
        value = getattr(section, f.name)
        if dataclasses.is_dataclass(value):
            check_section(value, f"{where}.{f.name}")
            continue
        for check in f.metadata.get("checks", ()):
            check(value, f"{where}.{f.name}")


def _with(reason: str, why: str) -> str:
    return f"{reason} ({why})" if why else reason


def positive(why: str = "", *, reason: str = "must be positive") -> Check:
    """``value > 0`` (NaN fails)."""
    return Check(lambda v: v > 0, _with(reason, why))


def non_negative(why: str = "", *, reason: str = "must be >= 0") -> Check:
    """``value >= 0`` (NaN fails)."""
    return Check(lambda v: v >= 0, _with(reason, why))


def at_least(low, why: str = "", *, reason: str | None = None) -> Check:
    """``value >= low``."""
    return Check(lambda v: v >= low, _with(reason or f"must be at least {low}", why))


def at_most(high, reason: str) -> Check:
    """``value <= high``."""
    return Check(lambda v: v <= high, reason)


def between(low, high, *, low_open=True, high_open=True, reason: str | None = None) -> Check:
    """``low < value < high``, each end open or closed."""
    def test(v):
        return ((v > low) if low_open else (v >= low)) and ((v < high) if high_open else (v <= high))

    ends = f"{'(' if low_open else '['}{low:g}, {high:g}{')' if high_open else ']'}"
    return Check(test, reason or f"must be in {ends}")


def one_of(values, *, reason: str | None = None) -> Check:
    """``value in values``."""
    values = tuple(values)
    return Check(lambda v: v in values, reason or f"must be one of {', '.join(map(str, values))}")


def each(check: Check) -> Check:
    """``check`` of every element of a tuple."""
    return dataclasses.replace(check, element=True)


def not_empty(reason: str) -> Check:
    """A non-empty tuple."""
    return Check(lambda v: len(v) > 0, reason)


def no_repeats(reason: str, key=lambda v: v) -> Check:
    """No element twice (compared by ``key``); the error names the first repeated one."""
    return _Repeats(lambda v: True, reason, key=key)


@dataclass(frozen=True)
class _Repeats(Check):
    key: Callable[[Any], Any] = lambda v: v

    def __call__(self, value, where: str) -> None:
        seen = [self.key(x) for x in value]
        for x in seen:
            if seen.count(x) > 1:
                raise InputError(where, x, self.reason)
