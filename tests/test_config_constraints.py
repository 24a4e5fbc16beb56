"""planck_bayes/config/constraints.py: the constraints each section's fields
declare are what the loader enforces.

The cases come from the schema itself: every field whose constraint is a
sign (positive, >= 0) or a list of choices is given a value that breaks
it through ``Config.override`` (as the TOML loader and the command line
reach it), and must be refused in one InputError naming that field.
"""

from __future__ import annotations

import dataclasses

import pytest

from planck_bayes.config import Config
from planck_bayes.config.constraints import (Check, at_least, between, check_section, each,
                                             no_repeats, one_of, positive)
from planck_bayes.config.loader import _SECTIONS
from planck_bayes.errors import InputError


def _fields():
    """(section, nested, field, checks) of every constrained field."""
    for name, klass in _SECTIONS.items():
        for f in dataclasses.fields(klass):
            if dataclasses.is_dataclass(f.default):
                for g in dataclasses.fields(type(f.default)):
                    if g.metadata.get("checks"):
                        yield name, f.name, g.name, g.metadata["checks"], g.default
            elif f.metadata.get("checks"):
                yield name, None, f.name, f.metadata["checks"], f.default


def _breaking(check: Check, default):
    """A value that breaks ``check`` (None when the test does not know one)."""
    if check.element or isinstance(default, tuple):
        return None
    if isinstance(default, str):
        return "no-such-choice"
    if check.reason.startswith(("must be positive", "must be >= 0", "must be zero (off)")):
        return -1 if isinstance(default, int) and not isinstance(default, bool) else -1.0
    return None


CASES = [(s, n, f, c, d, _breaking(c, d)) for s, n, f, checks, d in _fields() for c in checks]
SIGNS = [c for c in CASES if c[-1] is not None]


def test_the_schema_covers_every_section_with_numbers():
    sections = {s for s, *_ in SIGNS}
    assert {"mission", "noise", "truth", "beams", "priors", "sampling", "validation", "orbit",
            "tod", "attitude", "focal_plane"} <= sections
    assert len(SIGNS) >= 50


def test_every_default_meets_its_constraints():
    config = Config()
    for name in _SECTIONS:
        check_section(getattr(config, name), name)


@pytest.mark.parametrize("section, nested, name, check, default, bad", SIGNS,
                         ids=[f"{s}.{n + '.' if n else ''}{f}" for s, n, f, *_ in SIGNS])
def test_a_value_breaking_a_declared_constraint_is_refused(section, nested, name, check, default,
                                                           bad):
    key = f"{nested}.{name}" if nested else name
    if nested:
        change = {f"{section}__{nested}": {name: bad}}
    else:
        change = {f"{section}__{name}": bad}
    with pytest.raises(InputError) as exc:
        Config().override(**change)
    message = str(exc.value)
    assert f"{section}.{key}" in message and check.reason in message, message


def test_the_checks_themselves():
    with pytest.raises(InputError, match="x = 0: must be positive"):
        positive()(0, "x")
    positive()(1e-300, "x")
    with pytest.raises(InputError, match="must be positive"):
        positive()(float("nan"), "x")
    with pytest.raises(InputError, match=r"must be in \(0, 180\)"):
        between(0, 180)(180, "x")
    between(0, 1, low_open=False)(0.0, "x")
    with pytest.raises(InputError, match="must be at least 2 \\(two\\)"):
        at_least(2, "two")(1, "x")
    with pytest.raises(InputError, match="x = 'c': must be one of a, b"):
        each(one_of(("a", "b")))(("a", "c"), "x")
    with pytest.raises(InputError, match="x = 'a': twice"):
        no_repeats("twice")(("a", "b", "a"), "x")
    with pytest.raises(InputError, match="must be positive"):
        positive()("text", "x")  # a comparison that cannot be made fails the check
