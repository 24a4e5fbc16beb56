"""A truth in the posterior's gauge.

With every detector's offsets sampled, the gauge prior
(:func:`~planck_bayes.bayes.model.priors.gauge_matrix`) ties three linear
combinations of the sampled offsets to zero: their mean ``dx``, their
mean ``dy`` and their mean rotation ``(x dy - y dx) / r_rms``. The globals
then describe the mean focal plane. A truth whose offsets have a mean or a
rotation (any truth from outside: a flown focal plane, a focal-length
change) describes the same detections with other globals, and is compared
with the posterior only after it is carried into that gauge.

The geometry. The three globals are three rotations of the focal plane on
the sky (docs/geometry.md): ``psi_ref`` about the spin axis, ``alpha_frp``
about the scan direction at the FRP (it opens the boresight), ``rho``
about the FRP's line of sight. A detector's line of sight at a ring is

    D_i(t) = R_phase(psi_ref(t)) M(alpha(t)) R_roll(rho(t)) v_i,

with ``v_i`` its azimuthal-equidistant position ``(cos r, x sin r / r,
y sin r / r)`` in the FRP frame ``(f, u, w)``, ``M(alpha)`` that frame in
the spin frame ``(s, e_n, e_t)``, ``R_roll`` the roll about ``f`` and
``R_phase`` the reference phase (a rotation about ``s``); the detection's
phase and ordinate are functions of ``D_i`` alone
(:func:`~planck_bayes.model.geometry.transit`). For any rotation ``Q`` of
the FRP frame, the truth with positions ``v_i' = Q v_i`` and orientation
``O'(t) = O(t) Q^T`` predicts the same detections, exactly. A common
along-scan shift of the detectors is a rotation about ``w``, absorbed
mostly by ``psi_ref0`` (``-mean dx / sin alpha``; a shift along the scan
at 85 deg from the spin axis is a phase of ``dx / sin 85 deg``, and that
rotation about ``s`` also turns the focal plane about ``f`` by ``cos 85
deg`` of it, so ``rho0`` takes a part); a common cross-scan shift is a
rotation about ``u``, absorbed by ``alpha_frp0`` (``+ mean dy``); a common
rotation is a rotation about ``f``, absorbed by ``rho0``.

:func:`to_posterior_gauge` finds the ``Q`` whose positions satisfy the
gauge exactly (Newton on three equations), and decomposes ``O(t) Q^T``
into the three angles on a grid of the mission's times. With a roll or a
boresight that does not drift the angles are constants, and the mapping
is exact to rounding. With drifts (``alpha_frp1``, ``rho1``, a non-linear
drift) ``O(t) Q^T`` is not quite of the model's form: the angles are
fitted in the drift model's basis (least squares over the grid), and what
is left, of order ``|Q| drift^2`` (1.6e-13 rad for a 20 arcsec shift, a
7 arcmin rotation and the default drifts of 10 and 30 arcsec; 7e-9 rad
had the slopes not been refitted), is returned as ``residual``.

Radians in and out, as in the numerical core; :func:`~planck_bayes.bayes.job.truth_arcsec`
converts at the edge.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from planck_bayes.model.clock import MissionClock
from planck_bayes.model.drift import calibration_at
from planck_bayes.model.geometry import NOMINAL_BORESIGHT, CalibrationParameters, rotate_small

__all__ = ["GaugedTruth", "to_posterior_gauge"]

#: Newton on the three gauge equations stops when a step is below this [rad].
_NEWTON_TOL = 1e-17
_NEWTON_MAX = 30
#: Mission times of the grid on which the drifts are refitted.
_N_TIMES = 201


class GaugedTruth(NamedTuple):
    """A truth in the posterior's gauge (:func:`to_posterior_gauge`), radians."""

    calibration: CalibrationParameters  #: the six globals
    dx: np.ndarray  #: (D,) offsets from nominal [rad]
    dy: np.ndarray  #: (D,) [rad]
    drift: np.ndarray  #: (3, m) a non-linear drift's coefficients [rad]
    rotation: np.ndarray  #: (3,) Q as a rotation vector in the FRP frame (f, u, w) [rad]
    residual: float  #: largest departure of the refitted angles over the mission [rad]


def _ae(x, y):
    """Azimuthal-equidistant positions as unit vectors in (f, u, w), (D, 3)."""
    r = np.hypot(x, y)
    k = np.sinc(r / np.pi)
    return np.stack([np.cos(r), k * x, k * y], axis=-1)


def _ae_inverse(v):
    """(x, y) of unit vectors in (f, u, w), the inverse of :func:`_ae`."""
    h = np.hypot(v[..., 1], v[..., 2])
    r = np.arctan2(h, v[..., 0])
    scale = np.where(h > 0, r / np.where(h > 0, h, 1.0), 1.0)
    return v[..., 1] * scale, v[..., 2] * scale


def _orientation(psi, alpha, rho):
    """``R_phase(psi) M(alpha) R_roll(rho)``, shape (..., 3, 3): the FRP
    frame (f, u, w) in the spin frame (s, e_n, e_t), the reference phase
    applied (a lead reduced by ``psi``: the phase of
    :func:`~planck_bayes.model.geometry.transit` raised by it)."""
    psi, alpha, rho = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (psi, alpha, rho)))
    z, o = np.zeros_like(psi), np.ones_like(psi)
    cp, sp = np.cos(psi), np.sin(psi)
    ca, sa = np.cos(alpha), np.sin(alpha)
    cr, sr = np.cos(rho), np.sin(rho)
    phase = np.stack([np.stack([o, z, z], -1), np.stack([z, cp, sp], -1),
                      np.stack([z, -sp, cp], -1)], -2)
    frame = np.stack([np.stack([ca, z, -sa], -1), np.stack([sa, z, ca], -1),
                      np.stack([z, o, z], -1)], -2)
    roll = np.stack([np.stack([o, z, z], -1), np.stack([z, cr, sr], -1),
                     np.stack([z, -sr, cr], -1)], -2)
    return phase @ frame @ roll


def _angles(o):
    """``(psi, alpha, rho)`` of orientations (..., 3, 3): the inverse of
    :func:`_orientation` (row 0 is ``(cos a, sin a sin rho, -sin a cos
    rho)``, column 0 ``(cos a, sin a cos psi, -sin a sin psi)``)."""
    alpha = np.arctan2(np.hypot(o[..., 0, 1], o[..., 0, 2]), o[..., 0, 0])
    rho = np.arctan2(o[..., 0, 1], -o[..., 0, 2])
    psi = np.arctan2(-o[..., 2, 0], o[..., 1, 0])
    return psi, alpha, rho


def _rotation_matrix(w):
    """The rotation by the rotation vector ``w`` (3,), as a matrix."""
    return rotate_small(np.eye(3), np.broadcast_to(w, (3, 3))).T


def _wrap(a):
    return np.mod(a + np.pi, 2.0 * np.pi) - np.pi


def to_posterior_gauge(calibration: CalibrationParameters, dx, dy, *, x, y, gauge,
                       boresight: float = NOMINAL_BORESIGHT, drift=None, extra=None,
                       clock: MissionClock | None = None) -> GaugedTruth:
    """Carry a truth into the posterior's gauge, exactly (module notes).

    Parameters
    ----------
    calibration : CalibrationParameters
        The truth's six globals [rad].
    dx, dy : array_like, shape (D,) [rad]
        The truth's offsets of the posterior's sampled detectors, from
        their nominal positions ``x``, ``y``.
    x, y : array_like, shape (D,) [rad]
        The sampled detectors' nominal positions (the posterior's focal
        plane: ``obs.focal_plane.x[post.sampled]``).
    gauge : ndarray, shape (3, 2 D), or None
        The posterior's gauge combinations (``Posterior.gauge``), laid out
        as ``[dx_0, dy_0, dx_1, ...]``; None (no gauge prior: the detectors
        not sampled fix the gauge) returns the truth unchanged.
    boresight : float
        The nominal angle between the spin axis and the FRP [rad].
    drift : DriftModel, optional
        The truth's drift model (default: the linear eq. 1).
    extra : array_like, shape (3, m), optional
        Its non-linear coefficients [rad].
    clock : MissionClock, optional
        The mission's clock (``obs.clock``); needed with a non-linear
        drift, default ``drift.clock``.

    Returns
    -------
    GaugedTruth
        The globals, offsets and drift coefficients with ``gauge @
        offsets = 0`` (to rounding), predicting the same phases and
        ordinates as the truth given (to ``residual``, zero without drifts
        of ``alpha_frp`` and ``rho``).

    Raises
    ------
    ValueError
        ``gauge`` not of shape (3, 2 D), or the Newton iteration did not
        converge (a truth arcdegrees from nominal).
    """
    dx = np.asarray(dx, dtype=float)
    dy = np.asarray(dy, dtype=float)
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    m = 0 if drift is None else drift.n_extra
    extra = np.zeros((3, m)) if extra is None else np.asarray(extra, dtype=float).reshape(3, m)
    if gauge is None:
        return GaugedTruth(calibration, dx.copy(), dy.copy(), extra.copy(), np.zeros(3), 0.0)
    gauge = np.asarray(gauge, dtype=float)
    if gauge.shape != (3, 2 * len(x)) or dx.shape != x.shape or dy.shape != x.shape:
        raise ValueError(f"gauge of shape {gauge.shape} for {len(x)} detectors "
                         f"(offsets {dx.shape}, {dy.shape}): expected (3, {2 * len(x)})")
    v = _ae(x + dx, y + dy)

    def offsets(w):
        nx, ny = _ae_inverse(v @ _rotation_matrix(w).T)
        return nx - x, ny - y

    def combinations(w):
        ox, oy = offsets(w)
        return gauge @ np.column_stack([ox, oy]).ravel()

    # Newton on G offsets(w) = 0; the map is linear to 1e-4 of itself
    w = np.zeros(3)
    h = 1e-6
    for _ in range(_NEWTON_MAX):
        g0 = combinations(w)
        jac = np.column_stack([(combinations(w + h * e) - combinations(w - h * e)) / (2 * h)
                               for e in np.eye(3)])
        step = np.linalg.solve(jac, -g0)
        w = w + step
        if np.max(np.abs(step)) < _NEWTON_TOL:
            break
    else:
        if np.max(np.abs(combinations(w))) > 1e-15:
            raise ValueError("the gauge mapping did not converge: the truth's offsets are "
                             "too far from nominal")
    new_dx, new_dy = offsets(w)

    # the orientation O(t) Q^T, decomposed and refitted over the mission
    t = np.linspace(-0.5, 0.5, _N_TIMES)
    if drift is None or m == 0:
        psi, d_alpha, rho = calibration.at(t)
        basis = np.column_stack([np.ones_like(t), t])
    else:
        clock = drift.clock if clock is None else clock
        day = clock.day(t)
        psi, d_alpha, rho = calibration_at(calibration, extra, drift, day, clock)
        basis = drift.basis(day, clock=clock)
    old = _orientation(psi, boresight + d_alpha, rho)
    new = _angles(old @ _rotation_matrix(w).T)
    curves = [a + _wrap(b - a) for a, b in zip((psi, boresight + d_alpha, rho), new)]
    coef, *_ = np.linalg.lstsq(basis, np.column_stack(curves), rcond=None)  # (2 + m, 3)
    residual = float(np.max(np.abs(basis @ coef - np.column_stack(curves))))
    psi_c, alpha_c, rho_c = coef.T
    new_cal = CalibrationParameters(psi_c[0], psi_c[1], alpha_c[0] - boresight, alpha_c[1],
                                    rho_c[0], rho_c[1])
    return GaugedTruth(new_cal, new_dx, new_dy, coef[2:].T.copy(), w, residual)
