"""The drift's time: the one definition of the mission time ``t``.

Each calibration parameter drifts as ``gamma0 + gamma1 t`` (the paper's
eq. 1, and the first two columns of every drift model,
:mod:`planck_bayes.model.drift`). ``t`` is the ring's epoch -- its
mid-epoch, the ring table's ``mjd_tdb`` -- scaled to the mission's first
and last ring epochs::

    t = (day - first_day) / (last_day - first_day) - 1/2,   in [-1/2, 1/2]

with ``day`` the epoch in days of TT from the mission's start
(:func:`planck_bayes.mission.rings.mission_days`: the drift is a process
on board, timed by TT; TDB swings about TT by 1.7 ms over the year). The
simulator, the least squares, the posterior's stand-in, the drift models
and the forecast all take ``t`` from :class:`MissionClock`.

The paper's definition is ``t = (ring - ring_max / 2) / ring_max``, with
``ring`` the ring number from 0 and ``ring_max`` the last. It is the
special case of equal rings: ring ``k`` of a mission of rings of ``h``
hours is at ``day_k = (k + 1/2) h / 24``, so ``day_k - first_day = k h /
24``, ``last_day - first_day = ring_max h / 24`` and ``t = k / ring_max -
1/2``, the paper's ``t`` (to the rounding of the epochs: a float JD
resolves 40 microseconds, 1e-12 of a 456-day mission; tested on the
default mission's ring table). With pointing
periods of unequal length, or gaps of months between them, the ring
number is not a clock and a drift linear in time is not linear in it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["MissionClock"]


@dataclass(frozen=True)
class MissionClock:
    """The mission's first and last ring epochs, and ``t`` from them.

    Parameters
    ----------
    first_day, last_day : float
        Mid-epochs of the mission's first and last rings [days of TT from
        the mission's start]; ``last_day > first_day``.

    Raises
    ------
    ValueError
        ``last_day`` not after ``first_day`` (a mission of one ring has no
        drift to measure).
    """

    first_day: float
    last_day: float

    def __post_init__(self):
        if not float(self.last_day) > float(self.first_day):
            raise ValueError(f"the mission's last ring epoch (day {self.last_day}) must be after "
                             f"its first (day {self.first_day})")

    @classmethod
    def regular(cls, n_rings: int, ring_hours: float) -> "MissionClock":
        """Equal rings of ``ring_hours`` from the start: ring ``k`` at day
        ``(k + 1/2) ring_hours / 24`` (the paper's eq. 1)."""
        day = float(ring_hours) / 24.0
        return cls(0.5 * day, (int(n_rings) - 0.5) * day)

    @property
    def span_days(self) -> float:
        """From the first to the last ring epoch [days]."""
        return float(self.last_day) - float(self.first_day)

    @property
    def end_day(self) -> float:
        """The mission's end [days from its start]: the last epoch plus the
        half ring the first epoch is after the start (with equal rings, the
        end of the last ring)."""
        return float(self.last_day) + float(self.first_day)

    def t(self, day) -> np.ndarray:
        """The mission time of ``day`` [days from the start], shape of ``day``."""
        return (np.asarray(day, dtype=float) - self.first_day) / self.span_days - 0.5

    def day(self, t) -> np.ndarray:
        """The day [from the start] of mission time ``t``: the inverse of :meth:`t`."""
        return self.first_day + (np.asarray(t, dtype=float) + 0.5) * self.span_days
