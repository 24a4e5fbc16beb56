"""Errors raised on bad input.

Every error that a user can cause by a bad file, option or argument is an
:class:`InputError`: it names the field and the offending value, and the
command line turns it into one line on standard error and exit status 2.
"""

from __future__ import annotations

__all__ = ["PlanckBayesError", "InputError"]


class PlanckBayesError(Exception):
    """Base class of the package's own errors."""


class InputError(PlanckBayesError, ValueError):
    """A bad value in user input.

    Parameters
    ----------
    field : str
        Where the value came from, e.g. ``"mission.n_rings"`` or
        ``"focal plane row 12, column fwhm_arcmin"``.
    value : object
        The offending value (``repr`` is shown).
    reason : str
        What is wrong with it.
    """

    def __init__(self, field: str, value, reason: str):
        self.field = field
        self.value = value
        self.reason = reason
        super().__init__(f"{field} = {value!r}: {reason}")

    def __reduce__(self):  # picklable across process pools
        return (type(self), (self.field, self.value, self.reason))


class FitError(PlanckBayesError):
    """An estimator did not reach a finite solution (the message says which)."""

    def __reduce__(self):  # picklable across process pools
        return (type(self), self.args)
