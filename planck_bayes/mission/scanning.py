"""Scanning strategies: the spin-axis position on each ring.

The paper's two laws (Section 4.1) are here, behind one small interface:
a scanning law is any object with a ``spin_axis(rings, lambda0)`` method
returning the ecliptic longitude and latitude [rad] of the nominal spin
axis on each ring. :func:`get_law` finds a law by name; :class:`TableLaw`
takes a user's table of spin-axis positions.

Defaults are the paper's: ``theta = 2.5 arcmin`` between rings,
``n_s = 2``, ``n_p = 2.05``, ``A = 10 deg``, ``lambda0 = lambda_sun + pi``
at the first ring, one ring per hour.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from planck_bayes.errors import InputError
from planck_bayes.units import ARCMIN, DEG

__all__ = [
    "ScanningLaw",
    "SinusoidalLaw",
    "PrecessionalLaw",
    "TableLaw",
    "STRATEGIES",
    "get_law",
]


class ScanningLaw(Protocol):
    """What the simulator needs of a scanning strategy."""

    def spin_axis(self, rings, lambda0: float):
        """Nominal spin axis on each ring.

        Parameters
        ----------
        rings : ndarray of int, shape (n,)
            Ring numbers from zero.
        lambda0 : float
            Longitude of the anti-Sun direction at the first ring [rad].

        Returns
        -------
        lon, lat : ndarray, shape (n,) [rad]
        """


@dataclass(frozen=True)
class SinusoidalLaw:
    """The paper's eq. (10): ``lambda_k = lambda0 + k theta``,
    ``beta_k = A sin(n_s lambda_k)``.

    Parameters are in radians (``theta`` per ring, ``amplitude``)."""

    theta: float = 2.5 * ARCMIN
    amplitude: float = 10.0 * DEG
    n_s: float = 2.0

    def spin_axis(self, rings, lambda0):
        lam = lambda0 + np.asarray(rings, dtype=float) * self.theta
        return np.mod(lam, 2 * np.pi), self.amplitude * np.sin(self.n_s * lam)


@dataclass(frozen=True)
class PrecessionalLaw:
    """The paper's eq. (11): precession of the spin axis about the anti-Sun
    direction.

    ``nu = lambda0 + k theta``; ``sin beta = -sin A sin(n_p nu)``;
    ``cos phi = cos A / cos beta``; ``lambda = nu + phi`` when
    ``pi/2 < n_p nu < 3 pi/2`` (mod 2 pi), else ``nu - phi``.
    """

    theta: float = 2.5 * ARCMIN
    amplitude: float = 10.0 * DEG
    n_p: float = 2.05

    def spin_axis(self, rings, lambda0):
        nu = lambda0 + np.asarray(rings, dtype=float) * self.theta
        beta = np.arcsin(-np.sin(self.amplitude) * np.sin(self.n_p * nu))
        phi = np.arccos(np.clip(np.cos(self.amplitude) / np.cos(beta), -1.0, 1.0))
        arg = np.mod(self.n_p * nu, 2 * np.pi)
        plus = (arg > 0.5 * np.pi) & (arg < 1.5 * np.pi)
        lam = np.where(plus, nu + phi, nu - phi)
        return np.mod(lam, 2 * np.pi), beta


@dataclass(frozen=True)
class TableLaw:
    """A user's table of spin-axis positions, one row per ring.

    Parameters
    ----------
    lon, lat : array_like, shape (n,) [rad]
        Spin axis on rings 0 .. n-1. ``lambda0`` is ignored.
    """

    lon: np.ndarray
    lat: np.ndarray

    def spin_axis(self, rings, lambda0=None):
        rings = np.asarray(rings)
        if rings.size and (rings.min() < 0 or rings.max() >= len(self.lon)):
            raise InputError(
                "mission.n_rings", int(rings.max()) + 1,
                f"the spin-axis table has only {len(self.lon)} rings",
            )
        return np.asarray(self.lon)[rings], np.asarray(self.lat)[rings]


STRATEGIES = {"sinusoidal": SinusoidalLaw, "precessional": PrecessionalLaw}


def get_law(name: str, *, theta_arcmin=2.5, amplitude_deg=10.0, n_s=2.0, n_p=2.05):
    """A scanning law by name, with the paper's parameters by default.

    Raises
    ------
    InputError
        If ``name`` is not one of :data:`STRATEGIES`.
    """
    key = str(name).lower()
    if key == "sinusoidal":
        return SinusoidalLaw(theta=theta_arcmin * ARCMIN, amplitude=amplitude_deg * DEG, n_s=n_s)
    if key == "precessional":
        return PrecessionalLaw(theta=theta_arcmin * ARCMIN, amplitude=amplitude_deg * DEG, n_p=n_p)
    raise InputError("mission.strategy", name, f"unknown strategy; known: {', '.join(STRATEGIES)}")
