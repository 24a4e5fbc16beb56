"""Errors raised on bad input.

Every error that a user can cause by a bad file, option or argument is an
:class:`InputError`: it names the field and the offending value, and the
command line turns it into one line on standard error and exit status 2.
"""

from __future__ import annotations

__all__ = ["PlanckBayesError", "InputError", "FitError", "FitWarning", "plain"]


def plain(value) -> str:
    """``value`` as a user reads it: ``inf``, not ``np.float64(inf)``;
    ``[1, 2]``, not ``array([1, 2])``; strings quoted (``repr``)."""
    if isinstance(value, str):
        return repr(str(value))  # numpy's str_ too
    tolist = getattr(value, "tolist", None)  # numpy scalars and arrays
    if callable(tolist):
        try:
            value = tolist()
        except Exception:
            pass
    if isinstance(value, (list, tuple)):
        inner = ", ".join(plain(v) for v in value)
        return f"[{inner}]" if isinstance(value, list) else f"({inner}{',' if len(value) == 1 else ''})"
    return repr(value)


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
        The offending value, shown plainly (:func:`plain`): numpy scalars
        and arrays as Python numbers and lists, strings quoted.
    reason : str
        What is wrong with it.
    """

    def __init__(self, field: str, value, reason: str):
        self.field = field
        self.value = value
        self.reason = reason
        super().__init__(f"{field} = {plain(value)}: {reason}")

    def __reduce__(self):  # picklable across process pools
        return (type(self), (self.field, self.value, self.reason))


class FitError(PlanckBayesError):
    """An estimator did not reach a finite solution (the message says which)."""

    def __reduce__(self):  # picklable across process pools
        return (type(self), self.args)


class FitWarning(UserWarning):
    """A fit that returned but may not be trusted: its rebuilds did not
    settle, or the model does not describe the detections. The command
    line prints it as one line (``planck-bayes: warning: ...``)."""
