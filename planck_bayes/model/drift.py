"""Drift models of the calibration parameters: how ``psi_ref``,
``alpha_frp`` and ``rho`` change over the mission.

Each parameter ``gamma`` in {psi_ref, alpha_frp, rho} is a linear
combination of the same basis functions of time,
``gamma(day) = B(day) @ c``, with ``B`` (n, 2 + m) and ``day`` a ring's
mid-epoch in days from the mission's start:

* columns 0 and 1 are eq. (1), ``1`` and the mission time ``t`` of
  :class:`~planck_bayes.model.clock.MissionClock` (the epoch scaled to
  the first and last ring epochs, in [-1/2, 1/2]; the paper's
  ``(ring - ring_max / 2) / ring_max`` with equal rings), whose
  coefficients keep the paper's names and units (``gamma0`` [arcsec],
  ``gamma1`` [arcsec per unit of t, i.e. over the whole mission]);
* columns 2 .. m + 1 are the model's non-linear part, each made
  orthogonal to ``1`` and ``t`` over the mission (a uniform grid of
  ``n_rings`` epochs from the first ring's to the last's: with equal rings,
  the rings themselves). So ``gamma0`` is the drift's mean over the
  mission and ``gamma1`` its least-squares slope in every model, and the
  gauge (the detectors' mean offset against ``psi_ref0``, ``alpha_frp0``,
  ``rho0``: :mod:`planck_bayes.bayes.model.priors`) is that of the linear model.

The clock (first and last ring epochs) is the caller's: the simulator's
ring epochs, the ring table's (``Observations.clock``); without one, the
regular rings of ``n_rings`` and ``ring_hours`` (ring ``k`` at day
``(k + 1/2) ring_hours / 24``).

The models (``[drift]`` in the TOML, one model shared by the three
parameters; times in days from the mission's start):

* ``linear``: the paper's ``gamma0 + gamma1 t`` (m = 0), the default;
* ``piecewise``: continuous piecewise linear with a change of slope at each
  of ``breakpoints_days`` (hinge ``max(0, t - t_b)``: its coefficient is
  the change of slope, arcsec per unit of t), plus a step at each of
  ``jumps_days`` (``1`` after the day, ``0`` before: its coefficient is
  the jump, arcsec) -- the flight's discontinuities;
* ``bspline``: a clamped B-spline of ``degree`` on the mission
  ``[0, end_day]`` (the clock's :attr:`~MissionClock.end_day`;
  ``n_rings ring_hours / 24`` with equal rings) with interior ``knots_days``; its
  ``n_knots + degree + 1`` functions span ``1`` and ``t``, so the first and
  last are dropped and the interior ones kept (coefficient in arcsec: the
  height of that bump beyond the line).

The simulator and the posterior call the same :meth:`DriftModel.basis`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planck_bayes.errors import InputError
from planck_bayes.model.clock import MissionClock
from planck_bayes.model.geometry import CalibrationParameters

__all__ = ["DRIFT_MODELS", "CALIBRATION", "DriftModel", "calibration_at", "check_drift"]

#: The drift models of ``[drift] model``.
DRIFT_MODELS = ("linear", "piecewise", "bspline")
#: The three calibration parameters, in the order of the coefficient rows.
CALIBRATION = ("psi_ref", "alpha_frp", "rho")
_MAX_DEGREE = 5


def check_drift(drift, span_days: float, *, ring_days: float = 0.0,
                source: str = "configuration") -> None:
    """Check a ``[drift]`` section against a mission of ``span_days``.

    Every list given must be strictly increasing, its values at least one
    ring (``ring_days``) apart and inside the mission ``(0, span_days)``,
    whatever the model (``planck-bayes compare`` fits the other models with
    them); the model's own list must not be empty.

    Raises
    ------
    InputError
        Naming the field (``drift.model``, ``drift.breakpoints_days``, ...)
        and the value.
    """
    if drift.model not in DRIFT_MODELS:
        raise InputError(f"{source}: drift.model", drift.model,
                         f"unknown drift model; known: {', '.join(DRIFT_MODELS)}")
    for name in ("breakpoints_days", "jumps_days", "knots_days"):
        days = [float(v) for v in getattr(drift, name)]
        for d in days:
            if not 0.0 < d < span_days:
                raise InputError(f"{source}: drift.{name}", d,
                                 f"outside the mission (0, {span_days:g}) days")
        if any(b <= a for a, b in zip(days, days[1:])):
            raise InputError(f"{source}: drift.{name}", days, "must be strictly increasing")
        if any(b - a < ring_days for a, b in zip(days, days[1:])):
            raise InputError(f"{source}: drift.{name}", days,
                             f"values closer than one ring ({ring_days:g} days) give the same column")
    if not 1 <= drift.degree <= _MAX_DEGREE:
        raise InputError(f"{source}: drift.degree", drift.degree,
                         f"must be an integer from 1 to {_MAX_DEGREE}")
    if drift.model == "piecewise" and not (drift.breakpoints_days or drift.jumps_days):
        raise InputError(f"{source}: drift.breakpoints_days", list(drift.breakpoints_days),
                         "the piecewise model needs at least one breakpoint (or drift.jumps_days)")
    if drift.model == "bspline" and len(drift.knots_days) < 1:
        raise InputError(f"{source}: drift.knots_days", list(drift.knots_days),
                         f"a B-spline of degree {drift.degree} needs at least one interior knot "
                         "(without, it is a polynomial)")


@dataclass(frozen=True)
class DriftModel:
    """The basis of the calibration's drift on one mission.

    Parameters
    ----------
    model : {"linear", "piecewise", "bspline"}
    n_rings : int
        The mission's rings (the projection's grid; with ``ring_hours``
        the default, regular, :attr:`clock`).
    ring_hours : float
    breakpoints_days, jumps_days, knots_days : tuple of float
        Days from the mission's start (see the module notes).
    degree : int
        The B-spline's degree.
    mission_days : float or None
        The mission's length [days from its start to its last ring's end]
        when its rings are not ``n_rings`` regular ones (an attitude table,
        whose gaps of months make it longer); None: ``n_rings ring_hours /
        24``. The breakpoints, jumps and knots must lie inside it.
    """

    model: str = "linear"
    n_rings: int = 10950
    ring_hours: float = 1.0
    breakpoints_days: tuple = ()
    jumps_days: tuple = ()
    knots_days: tuple = ()
    degree: int = 3
    mission_days: float | None = None

    def __post_init__(self):
        check_drift(self, self.span_days, ring_days=self.ring_hours / 24.0, source="drift model")

    @classmethod
    def from_config(cls, drift, mission, *, mission_days: float | None = None) -> "DriftModel":
        """From a ``[drift]`` section and a ``[mission]`` section (and the
        length of a mission of irregular rings, ``Config.drift_span_days``)."""
        return cls(model=drift.model, n_rings=int(mission.n_rings),
                   ring_hours=float(mission.ring_hours),
                   breakpoints_days=tuple(drift.breakpoints_days),
                   jumps_days=tuple(drift.jumps_days), knots_days=tuple(drift.knots_days),
                   degree=int(drift.degree), mission_days=mission_days)

    @property
    def span_days(self) -> float:
        """The mission's length [days]: ``mission_days``, or ``n_rings
        ring_hours / 24`` for regular rings."""
        if self.mission_days is not None:
            return float(self.mission_days)
        return self.n_rings * self.ring_hours / 24.0

    @property
    def clock(self) -> MissionClock:
        """The regular mission's clock: ``n_rings`` rings of ``ring_hours``."""
        return MissionClock.regular(self.n_rings, self.ring_hours)

    @property
    def is_linear(self) -> bool:
        return self.model == "linear"

    @property
    def n_extra(self) -> int:
        """m: the non-linear columns per calibration parameter."""
        if self.model == "piecewise":
            return len(self.breakpoints_days) + len(self.jumps_days)
        if self.model == "bspline":
            return len(self.knots_days) + self.degree - 1
        return 0

    @property
    def names(self) -> list[str]:
        """The globals: the paper's six, then ``<param>_c2 ..`` per parameter."""
        extra = [f"{p}_c{k}" for p in CALIBRATION for k in range(2, 2 + self.n_extra)]
        return list(CalibrationParameters.NAMES) + extra

    @property
    def n_globals(self) -> int:
        return 6 + 3 * self.n_extra

    def _raw(self, day, clock: MissionClock) -> np.ndarray:
        """The non-linear columns before the projection, (n, m)."""
        day = np.asarray(day, dtype=float)
        if self.model == "piecewise":
            t = clock.t(day)
            cols = [np.maximum(0.0, t - clock.t(b)) for b in self.breakpoints_days]
            cols += [(day >= b).astype(float) for b in self.jumps_days]
            return np.stack(cols, axis=1)
        if self.model == "bspline":
            from scipy.interpolate import BSpline

            k = self.degree
            end = max(clock.end_day, float(self.knots_days[-1]))
            knots = np.concatenate([[0.0] * (k + 1), np.asarray(self.knots_days, float),
                                    [end] * (k + 1)])
            mat = BSpline.design_matrix(np.clip(day, 0.0, end), knots, k).toarray()
            return mat[:, 1:-1]
        return np.zeros((day.size, 0))

    def _projection(self, clock: MissionClock) -> np.ndarray:
        """(2, m): the raw columns' least-squares line over the mission
        (``n_rings`` epochs evenly from the clock's first to its last)."""
        cache = self.__dict__.setdefault("_proj", {})
        if clock not in cache:
            grid = clock.day(np.linspace(-0.5, 0.5, self.n_rings))
            a = np.stack([np.ones(self.n_rings), clock.t(grid)], axis=1)
            cache[clock] = np.linalg.lstsq(a, self._raw(grid, clock), rcond=None)[0]
        return cache[clock]

    def extra_basis(self, day, *, clock: MissionClock | None = None) -> np.ndarray:
        """The non-linear columns, orthogonal to 1 and t over the mission, (n, m).

        Parameters
        ----------
        day : array_like, shape (n,)
            Ring mid-epochs [days from the mission's start].
        clock : MissionClock, optional
            The mission's first and last ring epochs; default :attr:`clock`.
        """
        day = np.asarray(day, dtype=float)
        if self.n_extra == 0:
            return np.zeros((day.size, 0))
        clock = self.clock if clock is None else clock
        t = clock.t(day)
        line = np.stack([np.ones_like(t), t], axis=1)
        return self._raw(day, clock) - line @ self._projection(clock)

    def basis(self, day, *, clock: MissionClock | None = None) -> np.ndarray:
        """``B(day)``, (n, 2 + m): ``[1, t, extra_basis]`` (see :meth:`extra_basis`)."""
        day = np.asarray(day, dtype=float)
        clock = self.clock if clock is None else clock
        t = clock.t(day)
        return np.concatenate([np.ones((day.size, 1)), t.reshape(-1, 1),
                               self.extra_basis(day, clock=clock)], axis=1)

    def split(self, theta) -> tuple[np.ndarray, np.ndarray]:
        """``(linear (W, 6), extra (W, 3, m))`` from globals (W, n_globals)."""
        theta = np.asarray(theta, dtype=float)
        if theta.shape[-1] != self.n_globals:
            raise ValueError(f"expected {self.n_globals} globals, got {theta.shape[-1]}")
        return theta[..., :6], theta[..., 6:].reshape(*theta.shape[:-1], 3, self.n_extra)


def calibration_at(linear: CalibrationParameters, extra, model: DriftModel | None,
                   day, clock: MissionClock):
    """``(psi_ref, d_alpha, rho)`` [rad] at epochs ``day`` of the mission ``clock``.

    Parameters
    ----------
    linear : CalibrationParameters
        The paper's six coefficients [rad].
    extra : ndarray, shape (3, m) [rad]
        The non-linear coefficients (rows in :data:`CALIBRATION` order).
    model : DriftModel or None
        None, or no extra coefficients: the linear model, exactly
        :meth:`CalibrationParameters.at`.
    day : ndarray, shape (n,)
        Ring mid-epochs [days from the mission's start].
    clock : MissionClock
        The mission's first and last ring epochs (``t = clock.t(day)``).

    Returns
    -------
    psi_ref, d_alpha, rho : ndarray, shape (n,) [rad]
    """
    values = linear.at(clock.t(day))
    extra = np.zeros((3, 0)) if extra is None else np.asarray(extra, dtype=float)
    if model is None or extra.shape[1] == 0:
        return values
    e = model.extra_basis(day, clock=clock)
    return tuple(v + e @ c for v, c in zip(values, extra))
