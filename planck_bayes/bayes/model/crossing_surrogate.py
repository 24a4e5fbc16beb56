"""The stand-in of the crossing model: a second-order expansion of each
crossing's phase and ordinate, evaluated for many walkers at once.

The exact model (:func:`~planck_bayes.model.local_attitude.crossing_observables`:
Newton's method on the attitude about the crossing) is too slow to call
for every walker. Each crossing's phase and ordinate depend on the
calibration and the detector's position through four local variables
only::

    v = (psi_ref, d_alpha, xi, zeta),   (x0 + xi, y0 + zeta) = roll(x0 + dx, y0 + dy, rho)

the roll entering exactly through the rolled position (``R_z(rho)
det2bore(x, y) z = det2bore(roll(x, y, rho)) z``), ``psi_ref`` and
``d_alpha`` evaluated at the crossing's epoch by the drift model. Both
observables are expanded to second order in ``v`` about the nominal
calibration and the detector's nominal position (zero), by central
differences of the exact model with a step of 1e-4 rad, the ring
stand-in's step (:func:`~planck_bayes.model.geometry.detector_expansion`).

On a ring the phase is ``psi_ref`` plus the ring model's function of
``(xi, zeta, d_alpha)``: the expansion is then the ring stand-in's series
(:mod:`planck_bayes.bayes.model.surrogate`), to the rounding of the exact
models (tests/test_crossing_surrogate.py: 1e-8 arcsec). On a
precessing scan ``psi_ref`` is a turn of the spin phase, not a shift in
time, and its second-order terms are not zero. The truncation error is
measured against the exact model in the same test.

With the detectors at nominal and the linear drift, ``xi`` and ``zeta``
are ``y rho - x rho^2 / 2`` and ``-x rho - y rho^2 / 2`` (the roll's
third-order terms, below 1e-11 rad for ``|rho| < 1e-3``, dropped, as the
ring stand-in drops them), and the series is a quadratic in the six
globals: one matrix product over their 28 monomials for all walkers
(:func:`global_monomials`). The sampled detectors' crossings go through
the series in ``v``.

:class:`CrossingExpansion` is a :class:`~planck_bayes.bayes.model.surrogate.ForwardExpansion`
with this geometry: the profile's series, the ring errors' responses (on
rings; :meth:`CrossingExpansion.attitude_error_responses` gives a pass's
attitude errors' elsewhere) and the posterior's interface are the ring
stand-in's. Only circular Gaussian beams: of the table's FWHM, or (``beams``,
:class:`~planck_bayes.model.beams.Beams`) of other widths, circular,
without time constants or a nonlinearity, whose width-scale nuisances
the posterior then marginalises (the ring stand-in's
:meth:`~planck_bayes.bayes.model.surrogate.ForwardExpansion.beam_responses`,
:mod:`planck_bayes.bayes.model.beam_nuisances`): such a beam's profile
is :func:`~planck_bayes.model.photometry.disc_beam_response` to the
last bit and it does not move the phase.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planck_bayes.bayes.model.crossing_track import track_observables
from planck_bayes.bayes.model.surrogate import ForwardExpansion
from planck_bayes.model.local_attitude import (attitude_error_responses, crossing_observables,
                                               nutation_responses)

__all__ = ["CrossingSeries", "crossing_series", "CrossingExpansion", "global_monomials", "STEP"]

#: The difference step of the expansion [rad].
STEP = 1e-4
_N_TERMS = 14  # v0..v3, their squares, the six cross products
_PAIRS = [(i, j) for i in range(4) for j in range(i + 1, 4)]
_FAST_LIMIT = 1e-3  # |rho| [rad] below which the monomial path holds
#: The six globals' pairs (k <= l), in :func:`global_monomials`' order after 1 and the six.
_GLOBAL_PAIRS = [(k, m) for k in range(6) for m in range(k, 6)]


def global_monomials(theta):
    """The globals' monomials (W, 28): 1, the six, then ``theta_k theta_l``
    for k <= l (in the order 00, 01, .., 05, 11, .., 55)."""
    i, j = np.array(_GLOBAL_PAIRS).T
    return np.concatenate([np.ones((len(theta), 1)), theta, theta[:, i] * theta[:, j]], axis=1)


def _wrap(a):
    return (a + np.pi) % (2.0 * np.pi) - np.pi


@dataclass(frozen=True)
class CrossingSeries:
    """The expansion of every crossing's phase and ordinate.

    Attributes
    ----------
    value : ndarray, shape (N, 2)
        Phase (unwrapped) and ordinate at the expansion point [rad].
    coef : ndarray, shape (N, 2, 14)
        Their coefficients on ``v0..v3``, ``v0^2..v3^2`` (half the
        Hessian's diagonal) and the cross products ``v_i v_j`` (i < j, in
        the order 01, 02, 03, 12, 13, 23).
    """

    value: np.ndarray
    coef: np.ndarray

    def __len__(self):
        return len(self.value)

    def __getitem__(self, index) -> "CrossingSeries":
        return CrossingSeries(self.value[index], self.coef[index])

    def evaluate(self, v):
        """The series at local variables ``v`` (N, 4, W): changes of
        (phase, ordinate) from :attr:`value`, (N, 2, W)."""
        prods = np.empty((v.shape[0], _N_TERMS, v.shape[2]))
        prods[:, :4] = v
        np.multiply(v, v, out=prods[:, 4:8])
        for k, (i, j) in enumerate(_PAIRS):
            np.multiply(v[:, i], v[:, j], out=prods[:, 8 + k])
        return self.coef @ prods


def crossing_series(crossings, *, step: float = STEP, chunk: int = 4096,
                    method: str = "exact") -> CrossingSeries:
    """:class:`CrossingSeries` of a :class:`~planck_bayes.detections.crossings.CrossingList`,
    by central differences of the crossing model about the nominal
    calibration and the nominal detector positions (33 points per
    crossing, vectorised over ``chunk`` crossings: memory bounded by the
    chunk).

    ``method``: "exact", each point a Newton solve on the attitude
    (:func:`~planck_bayes.model.local_attitude.crossing_observables`);
    "track", each point a Newton solve on the planet's track in the
    boresight frame from five evaluations of the attitude a crossing
    (:mod:`planck_bayes.bayes.model.crossing_track`: a scanning law or a
    ring, not an attitude stream; tests/test_crossing_track.py states its
    difference from "exact")."""
    if method not in ("exact", "track"):
        raise ValueError(f"method must be 'exact' or 'track', got {method!r}")
    n = len(crossings)
    h = float(step)
    eye = np.eye(4) * h
    points = [np.zeros(4)]
    for i in range(4):
        points += [eye[i], -eye[i]]
    for i, j in _PAIRS:
        points += [eye[i] + eye[j], eye[i] - eye[j], -eye[i] + eye[j], -eye[i] - eye[j]]
    points = np.array(points)  # (33, 4)
    value, coef = np.empty((n, 2)), np.empty((n, 2, _N_TERMS))
    for a in range(0, n, chunk):
        rows = np.arange(a, min(a + chunk, n))
        value[rows], coef[rows] = _differences(crossings, rows, points, h, method)
    return CrossingSeries(value, coef)


def _differences(crossings, rows, points, h, method="exact"):
    """The series' value (n, 2) and coefficients (n, 2, 14) of the crossings ``rows``."""
    n = len(rows)
    fp = crossings.focal_plane
    det = np.asarray(crossings.det)[rows]
    x0, y0 = fp.x[det], fp.y[det]
    if method == "track":
        phase, eta = track_observables(crossings.attitude.subset(rows),
                                       crossings.planet_track.subset(rows), x0, y0, points,
                                       step=h)
        return _coefficients(np.stack([phase, eta], axis=-1), h)
    idx = np.tile(np.arange(n), len(points))
    v = np.repeat(points, n, axis=0)
    phase, eta, _ = crossing_observables(crossings.attitude.subset(rows[idx]),
                                         crossings.planet_track.subset(rows[idx]),
                                         x0[idx] + v[:, 2], y0[idx] + v[:, 3], v[:, 0], v[:, 1],
                                         np.zeros(len(idx)))
    return _coefficients(np.stack([phase, eta], axis=-1).reshape(len(points), n, 2), h)


def _coefficients(f, h):
    """The value (n, 2) and coefficients (n, 2, 14) from the 33 points'
    (phase, ordinate), (33, n, 2), in :func:`crossing_series`' order."""
    n = f.shape[1]
    f0 = f[0]
    df = f - f0  # small differences first: the phase's large value apart
    coef = np.empty((n, 2, _N_TERMS))
    for i in range(4):
        fp_, fm = df[1 + 2 * i], df[2 + 2 * i]
        coef[:, :, i] = (fp_ - fm) / (2 * h)
        coef[:, :, 4 + i] = 0.5 * (fp_ + fm) / h**2
    for k in range(len(_PAIRS)):
        fpp, fpm, fmp, fmm = df[9 + 4 * k:13 + 4 * k]
        coef[:, :, 8 + k] = (fpp - fpm - fmp + fmm) / (4 * h**2)
    return f0, coef


class CrossingExpansion(ForwardExpansion):
    """Phase residuals, ordinates and profiles of every crossing, by the
    crossing series and the profile's series.

    Parameters
    ----------
    obs : Observations
        The crossings as observations (:meth:`~planck_bayes.detections.crossings.CrossingList.observations`,
        in the same order as ``crossings``): phases, amplitudes, errors.
    crossings : CrossingList
    series : CrossingSeries, optional
        :func:`crossing_series` of ``crossings`` (default: computed).
    sampled, reference, reference_offsets, model_diameter, groups, width_scale, drift, reference_drift
        As :class:`~planck_bayes.bayes.model.surrogate.ForwardExpansion`'s.
    beams : Beams, optional
        Circular beams without time constants or a nonlinearity (module
        notes); default the table's.

    Raises
    ------
    ValueError
        ``beams`` elliptical, with time constants or a nonlinearity;
        ``series`` of another length.
    """

    def __init__(self, obs, crossings, *, sampled, reference, reference_offsets, series=None,
                 model_diameter=True, groups=None, beams=None, width_scale=None, drift=None,
                 reference_drift=None):
        if beams is not None and not (np.all(np.asarray(beams.ellipticity) == 1.0)
                                      and not np.any(beams.tau_bol)
                                      and np.all(np.isinf(beams.a_sat))):
            raise ValueError("the crossing model has circular Gaussian beams only: no "
                             "ellipticity, time constants or nonlinearity in beams")
        if len(obs) != len(crossings):
            raise ValueError(f"{len(obs)} observations for {len(crossings)} crossings")
        self.obs, self.crossings = obs, crossings
        fp = obs.focal_plane
        self.series = crossing_series(crossings) if series is None else series
        if len(self.series) != len(crossings):
            raise ValueError(f"a series of {len(self.series)} crossings for {len(crossings)}")
        self.sampled = np.asarray(sampled, dtype=np.int64)
        self.reference = reference
        self.drift = None if drift is None or drift.is_linear else drift
        self._extra = None
        self.reference_drift = np.zeros((3, 0))
        if self.drift is not None:
            self._extra = self.drift.extra_basis(obs.day, clock=obs.clock)
            self.reference_drift = (np.zeros((3, self.drift.n_extra)) if reference_drift is None
                                    else np.asarray(reference_drift, float).reshape(3, -1))
        self.reference_offsets = np.asarray(reference_offsets, dtype=float).reshape(-1, 2)
        self._t, self._det = obs.t, obs.det
        self._x, self._y = fp.x[obs.det], fp.y[obs.det]
        self._dpsi = _wrap(obs.phase - self.series.value[:, 0])
        self._eta0 = self.series.value[:, 1]
        self.offset_rows = np.flatnonzero(np.isin(obs.det, self.sampled))

        radius = obs.radius
        if not model_diameter:
            g = np.unique(obs.det * max(obs.n_transits, 1) + obs.transit, return_inverse=True)[1] \
                if groups is None else groups
            radius = (np.bincount(g, weights=radius) / np.bincount(g))[g]
        self.radius, self.sigma_beam = radius, obs.sigma_beam
        x_ref, y_ref = self.positions(self.reference_offsets[None])
        self._x_ref, self._y_ref = x_ref[0], y_ref[0]
        psi_ref, d_alpha, rho = self.reference_values()
        _, self.eta_ref, _ = crossing_observables(crossings.attitude, crossings.planet_track,
                                                  self._x_ref, self._y_ref, psi_ref, d_alpha, rho)
        self.beams = beams
        self._opening_angle = obs.boresight + d_alpha + self._y_ref
        self._set_beams(np.ones(len(fp)) if width_scale is None else width_scale)
        self._fast_matrix = self._monomial_matrix()  # (28, 2N)

    def _monomial_matrix(self):
        """B (28, 2N) such that ``global_monomials(theta) @ B`` is the
        series' change of ``[phase, ordinate]`` with the detectors at
        nominal, ``psi_ref = p0 + p1 t``, ``d_alpha = a0 + a1 t``,
        ``rho = r0 + r1 t``, the roll's third order dropped."""
        c = self.series.coef  # (N, 2, 14)
        x, y, t = self._x[:, None], self._y[:, None], self._t[:, None]
        g, h = c[:, :, :4], c[:, :, 4:8]
        cross = dict(zip(_PAIRS, np.moveaxis(c[:, :, 8:], 2, 0)))
        # in u = (psi_ref, d_alpha, rho): linear and quadratic coefficients (N, 2)
        lin = [g[:, :, 0], g[:, :, 1], g[:, :, 2] * y - g[:, :, 3] * x]
        quad = {(0, 0): h[:, :, 0], (1, 1): h[:, :, 1],
                (2, 2): -(g[:, :, 2] * x + g[:, :, 3] * y) / 2 + h[:, :, 2] * y * y
                + h[:, :, 3] * x * x - cross[(2, 3)] * x * y,
                (0, 1): cross[(0, 1)], (0, 2): cross[(0, 2)] * y - cross[(0, 3)] * x,
                (1, 2): cross[(1, 2)] * y - cross[(1, 3)] * x}
        n = len(self._t)
        b = np.zeros((28, n, 2))
        power = lambda k: t if k % 2 else 1.0  # noqa: E731  (theta_k's factor in u)
        for a in range(3):
            for k in (2 * a, 2 * a + 1):
                b[1 + k] += lin[a] * power(k)
        index = {pair: 7 + m for m, pair in enumerate(_GLOBAL_PAIRS)}
        for (a, e), q in quad.items():
            for k in (2 * a, 2 * a + 1):
                for m in (2 * e, 2 * e + 1):
                    b[index[(min(k, m), max(k, m))]] += q * power(k) * power(m)
        return np.concatenate([b[:, :, 0], b[:, :, 1]], axis=1)

    def _local(self, theta, offsets, rows=slice(None)):
        """The local variables ``v`` (n, 4, W) of the crossings ``rows``
        (default all) at globals (W, g) and the sampled detectors' offsets
        (W, D, 2)."""
        psi_ref, d_alpha, rho = (v[:, rows] for v in self.values(theta))  # (W, n) each
        x0, y0 = self._x[rows][:, None], self._y[rows][:, None]
        x, y = x0, y0
        if offsets.shape[1] and np.any(offsets):
            x, y = (a.T for a in self.positions(offsets, rows))
        cr, sr = np.cos(rho.T), np.sin(rho.T)
        v = np.empty((len(x0), 4, theta.shape[0]))
        v[:, 0] = psi_ref.T
        v[:, 1] = d_alpha.T
        v[:, 2] = x * cr + y * sr - x0
        v[:, 3] = y * cr - x * sr - y0
        return v

    def phase_and_ordinate(self, theta, offsets, *, path="auto"):
        """``(r_psi, eta)``, each (W, N) [rad]: observed minus model phase
        and the model ordinate. ``path``: "auto" takes the monomial product
        for the detectors at nominal where it holds (module notes);
        "series" the series in ``v`` everywhere."""
        if path not in ("auto", "series"):
            raise ValueError(f"path must be 'auto' or 'series', got {path!r}")
        moved, fast = self._crossing_paths(theta, offsets, path)
        if not fast:
            d = self.series.evaluate(self._local(theta, offsets))  # (N, 2, W)
            return (self._dpsi[:, None] - d[:, 0]).T, (self._eta0[:, None] + d[:, 1]).T
        n = len(self._t)
        d = global_monomials(theta) @ self._fast_matrix  # (W, 2N)
        r_psi, eta = self._dpsi - d[:, :n], self._eta0 + d[:, n:]
        if moved:
            rows = self.offset_rows
            dr = self.series[rows].evaluate(self._local(theta, offsets, rows))
            r_psi[:, rows] = (self._dpsi[rows, None] - dr[:, 0]).T
            eta[:, rows] = (self._eta0[rows, None] + dr[:, 1]).T
        return r_psi, eta

    def _crossing_paths(self, theta, offsets, path):
        """``(moved, fast)``: any sampled offset is nonzero; the monomial
        product holds (the linear drift, the roll below its limit, some
        crossing of a detector at nominal)."""
        moved = bool(offsets.shape[1]) and bool(np.any(offsets))
        every = moved and len(self.offset_rows) == len(self._t)
        rho_max = np.max(np.abs(theta[:, 4]) + np.abs(theta[:, 5]) * np.max(np.abs(self._t)))
        return moved, (path == "auto" and self._extra is None and not every
                       and rho_max < _FAST_LIMIT)

    def stacked(self, theta, offsets, *, weight, scale, offset, phase_offset=0.0):
        """``[(r_psi - phase_offset) w_psi, (offset + scale profile) w_amp]``
        stacked, (2N, W) (:meth:`ForwardExpansion.stacked`'s layout)."""
        n = len(self._t)
        r_psi, eta = self.phase_and_ordinate(theta, offsets)
        x = np.empty((2 * n, theta.shape[0]))
        np.multiply((r_psi - phase_offset).T, weight[:n, None], out=x[:n])
        np.multiply(self.profile(eta, scale, offset).T, weight[n:, None], out=x[n:])
        return x

    def attitude_error_responses(self):
        """d(observed phase, ordinate) / d(attitude error) at the reference,
        each (N, 3): the true attitude a rotation of the reconstructed one
        about each ecliptic axis, the crossing seen on it
        (:func:`~planck_bayes.model.local_attitude.attitude_error_responses`;
        the ring model's :meth:`ring_error_responses` in kind)."""
        c = self.crossings
        return attitude_error_responses(c.attitude, c.planet_track, self._x_ref, self._y_ref,
                                        *self.reference_values())

    def nutation_responses(self):
        """d(observed phase, ordinate) / d(body tilt) at the reference,
        each (N, 2): the body tilted against its spin axis, fixed in the
        spinning frame (:func:`~planck_bayes.model.local_attitude.nutation_responses`)."""
        c = self.crossings
        return nutation_responses(c.attitude, c.planet_track, self._x_ref, self._y_ref,
                                  *self.reference_values())

    def exact(self, theta, offsets):
        """What the stand-in stands for: the exact crossing model and
        :func:`~planck_bayes.model.photometry.disc_beam_response`, walker
        by walker. Same arguments and returns as :meth:`__call__`."""
        c = self.crossings
        x, y = self.positions(offsets)
        psi_ref, d_alpha, rho = self.values(theta)
        out = []
        for w in range(theta.shape[0]):
            phase, eta, _ = crossing_observables(c.attitude, c.planet_track, x[w], y[w],
                                                 psi_ref[w], d_alpha[w], rho[w])
            out.append((_wrap(self.obs.phase - phase), self.exact_profile(eta), eta))
        return tuple(np.stack(v) for v in zip(*out))
