"""The ring perturbations: what moves every detection of a ring together.

Two effects, each written once here and used by both the simulator (which
applies drawn values) and the posterior (which differentiates the same
functions to marginalise them):

* the star tracker's error: the ring table reports the spin axis moved
  from the true one by ``error = (dlon cos lat, dlat)`` [rad];
* the nutation: the body tilted by a small angle towards the direction at
  phase ``psi_FRP + phi`` about the spin axis, written as the two
  components ``(a, b) = A (cos phi, sin phi)`` [rad] in the frame of the
  FRP's phase on that ring (``a`` along the scan circle's radius at the
  FRP, ``b`` perpendicular). The effect is linear in ``(a, b)``.

:func:`ring_error_responses` gives the first derivatives of a detection's
observed phase and ordinate with respect to the four per-ring errors
``(e_lon, e_lat, a, b)``.
"""

from __future__ import annotations

import numpy as np

from planck_bayes.model.geometry import (
    lonlat_to_vector,
    rotate_small,
    spin_frame,
    transit,
    vector_to_lonlat,
)

__all__ = ["report_spin_axis", "true_spin_axis", "nutation_tilt", "ring_error_responses",
           "RING_ERRORS"]

#: The four per-ring errors, in the order of :func:`ring_error_responses`'s columns.
RING_ERRORS = ("star_tracker_lon", "star_tracker_lat", "nutation_a", "nutation_b")


def report_spin_axis(lon, lat, error):
    """The star tracker's report of a spin axis at ecliptic ``(lon, lat)``.

    Parameters
    ----------
    lon, lat : ndarray, shape (N,) [rad]
        True spin axis.
    error : ndarray, shape (N, 2) [rad]
        ``(dlon cos lat, dlat)``: reported minus true.

    Returns
    -------
    lon, lat : ndarray, shape (N,) [rad]
        Reported axis, longitude wrapped to [0, 2 pi).
    """
    error = np.asarray(error, dtype=float)
    return (np.mod(lon + error[:, 0] / np.cos(lat), 2 * np.pi), lat + error[:, 1])


def true_spin_axis(spin_reported, error):
    """The inverse of :func:`report_spin_axis`, as unit vectors.

    Parameters
    ----------
    spin_reported : ndarray, shape (N, 3)
    error : ndarray, shape (N, 2) [rad]

    Returns
    -------
    ndarray, shape (N, 3)
    """
    lon, lat = vector_to_lonlat(spin_reported)
    error = np.asarray(error, dtype=float)
    lat_true = lat - error[:, 1]
    return lonlat_to_vector(lon - error[:, 0] / np.cos(lat_true), lat_true)


def nutation_tilt(spin_axis, planet, frp_phase, a, b):
    """The planet's direction as seen from the tilted body.

    Parameters
    ----------
    spin_axis, planet : ndarray, shape (N, 3)
        Spin axis and planet direction (unit vectors).
    frp_phase : ndarray, shape (N,) [rad]
        Geometric phase of the FRP at the crossing (without ``psi_ref``).
    a, b : ndarray, shape (N,) [rad]
        The tilt's components along and across the FRP's phase direction.

    Returns
    -------
    ndarray, shape (N, 3)
    """
    s = np.asarray(spin_axis, dtype=float)
    e_n, e_t = spin_frame(s)
    c, sn = np.cos(frp_phase)[:, None], np.sin(frp_phase)[:, None]
    a = np.asarray(a, dtype=float)[:, None]
    b = np.asarray(b, dtype=float)[:, None]
    towards = a * (c * e_n + sn * e_t) + b * (-sn * e_n + c * e_t)
    return rotate_small(planet, -np.cross(s, towards))


def ring_error_responses(spin_reported, planet, x, y, *, boresight, psi_ref, roll, step=1e-7):
    """d(observed phase, ordinate) / d(ring errors), by central differences
    of :func:`true_spin_axis`, :func:`nutation_tilt` and the exact
    :func:`~planck_bayes.model.geometry.transit`.

    Parameters
    ----------
    spin_reported, planet : ndarray, shape (N, 3)
        The ring table's axis and the planet's direction.
    x, y : ndarray, shape (N,) [rad]
        Detector positions (nominal plus offset, before roll).
    boresight, psi_ref, roll : ndarray, shape (N,) [rad]
    step : float
        Difference step [rad].

    Returns
    -------
    j_phase, j_eta : ndarray, shape (N, 4) [rad / rad]
        Columns in the order of :data:`RING_ERRORS`.
    """
    n = len(spin_reported)
    kw = dict(boresight=boresight, psi_ref=psi_ref, roll=roll)
    phase0, _ = transit(spin_reported, planet, x, y, **kw)
    frp = phase0 - psi_ref
    zero = np.zeros(n)
    cols_p, cols_e = [], []

    def diff(fp, fm):
        (pp, ep), (pm, em) = fp, fm
        dp = np.mod(pp - pm + np.pi, 2 * np.pi) - np.pi
        cols_p.append(dp / (2 * step))
        cols_e.append((ep - em) / (2 * step))

    for k in range(2):
        e = np.zeros((n, 2))
        e[:, k] = step
        diff(transit(true_spin_axis(spin_reported, e), planet, x, y, **kw),
             transit(true_spin_axis(spin_reported, -e), planet, x, y, **kw))
    for k in range(2):
        ab = [zero, zero]
        ab[k] = np.full(n, step)
        plus = nutation_tilt(spin_reported, planet, frp, *ab)
        ab[k] = np.full(n, -step)
        minus = nutation_tilt(spin_reported, planet, frp, *ab)
        diff(transit(spin_reported, plus, x, y, **kw), transit(spin_reported, minus, x, y, **kw))
    return np.stack(cols_p, axis=1), np.stack(cols_e, axis=1)
