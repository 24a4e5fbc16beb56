"""The posterior of the calibration given the detections.

Parameters (the user's edge: arcsec): the six globals ``psi_ref0``,
``psi_ref1``, ``alpha_frp0``, ``alpha_frp1``, ``rho0``, ``rho1`` and the
offsets ``dx``, ``dy`` of any chosen set of detectors (the others stay at
their nominal positions). Every detection contributes its phase and its
amplitude.

The model is the package's forward model (:mod:`planck_bayes.geometry`
for phase and ordinate, :func:`planck_bayes.photometry.disc_beam_response`
for the amplitude). For speed it is evaluated through local expansions of
that same model, built once at a reference point (by default the
least-squares solution), each with a test of its size in
tests/test_likelihood.py:

1. Detector geometry: each detector's opening angle and phase lead, as
   functions of its rolled focal-plane position and of the boresight, to
   second order about its nominal position (error below 1e-10 rad for
   offsets, boresight changes and roll-induced displacements up to
   10 arcmin). The planet's own angle and phase about the reported spin
   axis are data, computed exactly once.
2. Amplitude profile: the disc-in-beam response of each detection to third
   order in the ordinate about its reference value, within 5 arcsec of it
   (error below 1e-6 of the peak); beyond, the exact response.

Nuisances, marginalised analytically:

* the ring errors, common to every detection of a ring: the star tracker's
  error of the spin axis (two coordinates, ``noise.star_tracker_arcsec``
  each) and the nutation (two components of the tilt, ``A cos(phi)`` and
  ``A sin(phi)``, Gaussian with variance ``A^2 / 2`` each: the covariance
  of the simulator's fixed-amplitude, random-phase tilt). Their effect on
  phases and amplitudes is linearised at the reference point: a rank-4
  covariance per ring, handled by the Woodbury identity. Their
  second-order effect on the amplitude (the curvature of the beam) is
  added to the amplitude variance;
* the peak amplitude of each (detector, transit) -- unknown brightness and
  calibration -- with a flat prior, which enters linearly: it is
  marginalised jointly with the ring errors, by projecting the
  amplitude residuals off the reference profile of each group in the
  metric of the ring-error covariance (one small dense matrix per transit,
  built once).

The nuisances thus give a fixed precision matrix ``Pi`` (built once at the
reference point) and the log-likelihood is ``-r(theta)^T Pi r(theta) / 2``
with ``r`` the exact-model residuals at ``theta``; the determinant terms
are constant. The approximation is the linearisation of the nuisances'
effect at the reference point (the ring errors are arcsec against beams
of arcmin; the amplitude profile moves by less than 1e-3 of itself within
the posterior).

Switches: ``ring_errors=False`` treats the detections as independent (the
honesty test shows that the posterior is then far too narrow);
``model_diameter=False`` holds each planet's disc at its mean over the
transit, the assumption behind the least-squares method's cross-scan bias
(docs/lsq.md), which the full model removes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import sparse

from .errors import InputError
from .geometry import (
    CalibrationParameters,
    detector_in_spin_frame,
    rotate_small,
    spin_frame,
    transit,
)
from .observations import Observations
from .photometry import disc_beam_response
from .priors import Priors, gauge_matrix
from .units import ARCSEC

__all__ = ["Posterior", "GLOBAL_NAMES"]

GLOBAL_NAMES = CalibrationParameters.NAMES
_H_GEOM = 1e-4  # step of the geometry expansion [rad]
_H_RING = 1e-7  # step of the ring-error responses [rad]
_PROFILE_RANGE = 5 * ARCSEC  # beyond this from the reference, the exact profile


def _wrap(a):
    return (a + np.pi) % (2.0 * np.pi) - np.pi


@dataclass(frozen=True)
class _Expansion:
    """Value, gradient and Hessian of a function of (dx', dy', db)."""

    v0: np.ndarray  # (D,)
    g: np.ndarray  # (D, 3)
    h: np.ndarray  # (D, 3, 3)


def _detector_expansions(x, y, boresight):
    """Second-order expansions of opening angle and lead about (x, y, b)."""
    h = _H_GEOM
    base = np.stack([x, y, np.full_like(x, boresight)], axis=1)
    steps = np.eye(3) * h

    def f(p):
        a, lead = detector_in_spin_frame(p[..., 0], p[..., 1], p[..., 2])
        return np.stack([a, lead], axis=-1)

    f0 = f(base)
    grad = np.empty((len(x), 3, 2))
    hess = np.empty((len(x), 3, 3, 2))
    for i in range(3):
        fp, fm = f(base + steps[i]), f(base - steps[i])
        grad[:, i] = (fp - fm) / (2 * h)
        hess[:, i, i] = (fp - 2 * f0 + fm) / h**2
        for j in range(i + 1, 3):
            fpp = f(base + steps[i] + steps[j])
            fpm = f(base + steps[i] - steps[j])
            fmp = f(base - steps[i] + steps[j])
            fmm = f(base - steps[i] - steps[j])
            hess[:, i, j] = hess[:, j, i] = (fpp - fpm - fmp + fmm) / (4 * h**2)
    alpha = _Expansion(f0[:, 0], grad[..., 0], hess[..., 0])
    lead = _Expansion(f0[:, 1], grad[..., 1], hess[..., 1])
    return alpha, lead


class Posterior:
    """Log-posterior of the calibration, vectorised over walkers.

    Parameters
    ----------
    obs : Observations
    detectors : sequence of str
        Detectors whose offsets are sampled (may be empty).
    reference : CalibrationParameters, optional
        Where the expansions and the ring-error responses are built
        (default: zero offsets; pass the least-squares solution).
    priors : Priors
    ring_errors : bool
        Marginalise the ring-common star-tracker and nutation errors.
    model_diameter : bool
        Use each ring's disc of the planet (True) or the transit's mean.
    use_amplitudes : bool
        Include the amplitudes (the cross-scan information).
    gauge : {"auto", "on", "off"}
        The gauge prior (see :mod:`planck_bayes.priors`); "auto" applies it
        when every detector of the focal plane is sampled.
    sigma_star_tracker, sigma_nutation : float, optional
        Ring errors [rad]; default from the mission's noise configuration
        (``obs.sigma_pointing`` splits into these as the simulator draws).

    Call it with parameters of shape (W, ndim) (or (ndim,)) in arcsec, in
    :attr:`names` order; it returns the log-posterior, shape (W,).
    """

    def __init__(self, obs: Observations, *, detectors=(), reference=None, priors=None,
                 ring_errors=True, model_diameter=True, use_amplitudes=True, gauge="auto",
                 sigma_star_tracker=None, sigma_nutation=None):
        fp = obs.focal_plane
        if len(obs) == 0:
            raise InputError("detections", 0, "there are no detections to fit")
        # ring order: each ring's detections contiguous (sums by reduceat)
        obs = obs.subset(np.argsort(obs.ring, kind="stable"))
        self.obs = obs
        self.priors = Priors() if priors is None else priors
        self.ring_errors = bool(ring_errors)
        self.model_diameter = bool(model_diameter)
        self.use_amplitudes = bool(use_amplitudes)
        self.reference = CalibrationParameters() if reference is None else reference
        names = list(np.asarray(fp.names).astype(str))
        self.detectors = tuple(str(d) for d in detectors)
        for d in self.detectors:
            if d not in names:
                raise InputError("detectors", d, "not in the focal plane")
        if len(set(self.detectors)) != len(self.detectors):
            raise InputError("detectors", list(self.detectors), "repeated detector")
        self.sampled = np.array([names.index(d) for d in self.detectors], dtype=np.int64)
        self.names = list(GLOBAL_NAMES) + [f"{c}[{d}]" for d in self.detectors for c in ("dx", "dy")]
        self.ndim = len(self.names)
        if gauge not in ("auto", "on", "off"):
            raise InputError("gauge", gauge, "must be 'auto', 'on' or 'off'")
        use_gauge = gauge == "on" or (gauge == "auto" and len(self.detectors) == len(fp) > 1)
        self.gauge = gauge_matrix(fp.x[self.sampled], fp.y[self.sampled]) if use_gauge else None

        # --- data-only geometry: the planet about the reported spin axis
        s, q = obs.spin, obs.planet_vec
        e_n, e_t = spin_frame(s)
        q_s, q_n, q_t = (np.sum(q * s, 1), np.sum(q * e_n, 1), np.sum(q * e_t, 1))
        self._alpha_p = np.arctan2(np.hypot(q_n, q_t), q_s)
        psi_p = np.arctan2(q_t, q_n)
        self._dpsi = _wrap(obs.phase - psi_p)
        self._t = obs.t
        self._det = obs.det
        self._x = fp.x[obs.det]
        self._y = fp.y[obs.det]
        alpha_exp, lead_exp = _detector_expansions(fp.x, fp.y, obs.boresight)
        self._alpha_coef = self._coefficients(alpha_exp, obs.det)
        self._lead_coef = self._coefficients(lead_exp, obs.det)
        self._alpha_fast = self._roll_boresight_coefficients(self._alpha_coef)
        self._lead_fast = self._roll_boresight_coefficients(self._lead_coef)
        self._w_psi = 1.0 / obs.phase_err**2

        # --- reference ordinates, amplitude profile expansion
        ref = self.reference
        psi_ref, d_alpha, rho = ref.at(obs.t)
        phase_ref, eta_ref = transit(s, q, self._x, self._y, boresight=obs.boresight + d_alpha,
                                     psi_ref=psi_ref, roll=rho)
        self._eta_ref = eta_ref
        key = obs.det * max(obs.n_transits, 1) + obs.transit
        self._groups, self._g = np.unique(key, return_inverse=True)
        self.n_groups = len(self._groups)
        radius = obs.radius
        if not self.model_diameter:
            mean_r = np.bincount(self._g, weights=radius) / np.bincount(self._g)
            radius = mean_r[self._g]
        sb = obs.sigma_beam
        self._radius, self._sigma_b = radius, sb
        hs = sb / 200.0
        vals = [disc_beam_response(eta_ref + k * hs, radius, sb, 1.0) for k in (-2, -1, 0, 1, 2)]
        self._s0 = vals[2]
        self._s1 = (vals[3] - vals[1]) / (2 * hs)
        self._s2 = (vals[3] - 2 * vals[2] + vals[1]) / hs**2
        self._s3 = (vals[4] - 2 * vals[3] + 2 * vals[1] - vals[0]) / (2 * hs**3)
        self._amp = obs.amp
        w_a = 1.0 / obs.amp_err**2
        c_ref = (np.bincount(self._g, weights=w_a * obs.amp * self._s0, minlength=self.n_groups)
                 / np.bincount(self._g, weights=w_a * self._s0**2, minlength=self.n_groups))
        self._c_ref = c_ref

        # --- ring errors: responses, per-ring Woodbury factors
        st, nut = (obs.sigma_star_tracker, obs.sigma_nutation)
        if sigma_star_tracker is not None:
            st = sigma_star_tracker
        if sigma_nutation is not None:
            nut = sigma_nutation
        self.sigma_star_tracker, self.sigma_nutation = float(st), float(nut)
        var_a = obs.amp_err**2
        self._rings, self._r = np.unique(obs.ring, return_inverse=True)
        self._ring_starts = np.flatnonzero(np.r_[True, np.diff(self._r) != 0])
        n_r = len(self._rings)
        self._linv = None
        self._minv = None
        self._blur = 0.0
        if self.ring_errors and (st > 0 or nut > 0):
            j_psi, j_eta = self._ring_responses(s, q, e_n, e_t, phase_ref - psi_ref, ref)
            prior_var = np.array([st**2, st**2, nut**2 / 2, nut**2 / 2])
            keep = prior_var > 0
            j_psi, j_eta, prior_var = j_psi[:, keep], j_eta[:, keep], prior_var[keep]
            k_amp = (c_ref[self._g] * self._s1)[:, None] * j_eta
            var_eta = np.sum(j_eta**2 * prior_var, axis=1)
            # second order: the ring errors blur the profile (mean
            # S'' var_eta / 2) and add S'' (deta^2 - var_eta) / 2, common to
            # the ring: one more ring nuisance with that column and the
            # variance 2 var_eta^2 of a squared Gaussian
            self._blur = 0.5 * self._s2 * var_eta
            var_ring = np.bincount(self._r, weights=var_eta) / np.bincount(self._r)
            j_psi = np.concatenate([j_psi, np.zeros((len(j_psi), 1))], axis=1)
            k_amp = np.concatenate([k_amp, 0.5 * (c_ref[self._g] * self._s2)[:, None]], axis=1)
            prior_var = np.concatenate([prior_var, [1.0]])
            self._w_scale = np.sqrt(2.0) * var_ring  # sd of deta^2 per ring
            k_amp[:, -1] *= self._w_scale[self._r]
            m = len(prior_var)
            mat = np.zeros((n_r, m, m))
            np.add.at(mat, self._r, j_psi[:, :, None] * j_psi[:, None, :] * self._w_psi[:, None, None])
            if self.use_amplitudes:
                np.add.at(mat, self._r, k_amp[:, :, None] * k_amp[:, None, :] / var_a[:, None, None])
            mat += np.diag(1.0 / prior_var)
            self._linv = np.linalg.inv(np.linalg.cholesky(mat))  # (n_r, m, m)
            self._minv = np.einsum("rki,rkj->rij", self._linv, self._linv)  # M^-1
            self._jw_psi = j_psi * self._w_psi[:, None]
            self._kw_amp = k_amp / var_a[:, None]
            self._m = m
            # sparse (ring x component, detection) matrices: b = P r sums each
            # ring's weighted residuals; P^T maps M^-1 b back to detections
            rows = (self._r[:, None] * m + np.arange(m)).ravel()
            cols = np.repeat(np.arange(len(self._r)), m)
            shape = (n_r * m, len(self._r))
            self._p_psi = sparse.csr_matrix((self._jw_psi.ravel(), (rows, cols)), shape=shape)
            self._p_amp = sparse.csr_matrix((self._kw_amp.ravel(), (rows, cols)), shape=shape)
            self._p_psi_t = self._p_psi.T.tocsr()
            self._p_amp_t = self._p_amp.T.tocsr()
            # unweighted responses (detection, ring x component) and the prior
            # precision, for the stable form of the quadratic
            self._q_psi = sparse.csr_matrix((j_psi.ravel(), (cols, rows)), shape=shape[::-1])
            self._q_amp = sparse.csr_matrix((k_amp.ravel(), (cols, rows)), shape=shape[::-1])
            self._p_inv = np.tile(1.0 / prior_var, n_r)[:, None]
        self._w_a = 1.0 / var_a
        if self.use_amplitudes:
            self._build_amplitude_projection(obs)

    def _build_amplitude_projection(self, obs):
        """Cholesky factors of the Gram matrix of the groups' reference
        profiles in the metric C^-1 (C: white noise plus ring errors), one
        block per transit (groups of different transits share no ring)."""
        s0, wa = self._s0, self._w_a
        n_g = self.n_groups
        gram = np.bincount(self._g, weights=wa * s0 * s0, minlength=n_g)
        group_transit = self._groups % max(obs.n_transits, 1)
        blocks = []
        if self._linv is not None:
            v = np.einsum("nk,nlk->nl", self._kw_amp * s0[:, None], self._linv[self._r])
        for t in np.unique(group_transit):
            idx = np.nonzero(group_transit == t)[0]
            block = np.diag(gram[idx])
            if self._linv is not None:
                local = -np.ones(n_g, dtype=np.int64)
                local[idx] = np.arange(len(idx))
                det_in = np.nonzero(np.isin(self._g, idx))[0]
                for r in np.unique(self._r[det_in]):
                    members = det_in[self._r[det_in] == r]
                    gl = local[self._g[members]]
                    vv = v[members]
                    np.add.at(block, (gl[:, None], gl[None, :]), -(vv @ vv.T))
            blocks.append((idx, np.linalg.inv(np.linalg.cholesky(block))))
        self._c_blocks = blocks

    def _ring_responses(self, s, q, e_n, e_t, frp_phase, ref):
        """d(phase, eta)/d(ring error): star tracker along e_n and e_t (the
        reported axis is the true one plus the error), nutation tilt
        components a, b."""
        h = _H_RING
        psi_ref, d_alpha, rho = ref.at(self._t)
        kw = dict(boresight=self.obs.boresight + d_alpha, psi_ref=psi_ref, roll=rho)
        p0, e0 = transit(s, q, self._x, self._y, **kw)
        cols_p, cols_e = [], []
        for direction in (e_n, e_t):
            s_true = s - h * direction
            s_true /= np.linalg.norm(s_true, axis=1)[:, None]
            p, e = transit(s_true, q, self._x, self._y, **kw)
            cols_p.append(_wrap(p - p0) / h)
            cols_e.append((e - e0) / h)
        n_psi = np.cos(frp_phase)[:, None] * e_n + np.sin(frp_phase)[:, None] * e_t
        n_perp = -np.sin(frp_phase)[:, None] * e_n + np.cos(frp_phase)[:, None] * e_t
        for direction in (n_psi, n_perp):
            q_tilt = rotate_small(q, -h * np.cross(s, direction))
            p, e = transit(s, q_tilt, self._x, self._y, **kw)
            cols_p.append(_wrap(p - p0) / h)
            cols_e.append((e - e0) / h)
        return np.stack(cols_p, axis=1), np.stack(cols_e, axis=1)

    # ------------------------------------------------------------------
    def split(self, params):
        """(theta [rad] (W, 6), offsets [rad] (W, D, 2)) from arcsec params."""
        p = np.atleast_2d(np.asarray(params, dtype=float)) * ARCSEC
        if p.shape[-1] != self.ndim:
            raise ValueError(f"expected {self.ndim} parameters ({', '.join(self.names)}), "
                             f"got {p.shape[-1]}")
        return p[:, :6], p[:, 6:].reshape(p.shape[0], -1, 2)

    def model(self, params):
        """Residuals of the phases [rad] and model amplitude profiles.

        Returns
        -------
        r_psi : ndarray, shape (W, N)
            Observed minus model phase.
        profile : ndarray, shape (W, N)
            Disc-in-beam response per unit brightness at the model ordinate.
        eta : ndarray, shape (W, N)
        """
        theta, offsets = self.split(params)
        t = self._t
        psi_ref = theta[:, 0:1] + theta[:, 1:2] * t
        d_alpha = theta[:, 2:3] + theta[:, 3:4] * t
        rho = theta[:, 4:5] + theta[:, 5:6] * t
        x, y = self._x, self._y
        if (not offsets.shape[1] or not np.any(offsets)) and np.max(np.abs(rho)) < 1e-3:
            # detectors at nominal: the series as a polynomial in roll and boresight
            alpha_d = self._fast(self._alpha_fast, rho, d_alpha)
            lead = self._fast(self._lead_fast, rho, d_alpha)
            return self._finish(alpha_d, lead, psi_ref)
        if offsets.shape[1]:
            n_det = len(self.obs.focal_plane)
            full = np.zeros((theta.shape[0], n_det, 2))
            full[:, self.sampled] = offsets
            x = x + full[:, self._det, 0]
            y = y + full[:, self._det, 1]
        if np.max(np.abs(rho)) < 1e-2:
            r2 = rho * rho
            cr = 1.0 - r2 / 2 + r2 * r2 / 24
            sr = rho * (1.0 - r2 / 6 + r2 * r2 / 120)
        else:
            cr, sr = np.cos(rho), np.sin(rho)
        dx = x * cr + y * sr - self._x
        dy = -x * sr + y * cr - self._y
        db = np.broadcast_to(d_alpha, dx.shape)
        prods = (dx, dy, db, dx * dx, dy * dy, db * db, dx * dy, dx * db, dy * db)
        alpha_d = self._series(self._alpha_coef, prods)
        lead = self._series(self._lead_coef, prods)
        return self._finish(alpha_d, lead, psi_ref)

    def _finish(self, alpha_d, lead, psi_ref):
        r_psi = self._dpsi + lead - psi_ref
        eta = self._alpha_p - alpha_d
        de = eta - self._eta_ref
        profile = self._s0 + self._blur + de * (self._s1 + de * (self._s2 / 2 + de * self._s3 / 6))
        far = np.abs(de) > _PROFILE_RANGE
        if far.any():  # outside the expansion's range: the exact profile
            cols = np.nonzero(far)[1]
            blur = self._blur if np.ndim(self._blur) == 0 else self._blur[cols]
            profile[far] = disc_beam_response(eta[far], self._radius[cols], self._sigma_b[cols],
                                              1.0) + blur
        return r_psi, profile, eta

    @staticmethod
    def _coefficients(e: _Expansion, det):
        """Per-detection coefficients of the second-order series in
        (dx, dy, db, dx^2, dy^2, db^2, dx dy, dx db, dy db)."""
        g, h = e.g[det], e.h[det]
        return (e.v0[det], g[:, 0], g[:, 1], g[:, 2], 0.5 * h[:, 0, 0], 0.5 * h[:, 1, 1],
                0.5 * h[:, 2, 2], h[:, 0, 1], h[:, 0, 2], h[:, 1, 2])

    def _roll_boresight_coefficients(self, coef):
        """The same series with the detectors at nominal, as a polynomial in
        the roll and the boresight change to second order: with
        dx = y rho - x rho^2/2, dy = -x rho - y rho^2/2, db = d_alpha
        (third-order terms below 1e-11 rad for |rho| < 1e-3 rad)."""
        v0, gx, gy, gb, hxx, hyy, hbb, hxy, hxb, hyb = coef  # h_ii are H_ii / 2
        x, y = self._x, self._y
        return (v0, gx * y - gy * x, gb,
                -(gx * x + gy * y) / 2 + hxx * y * y + hyy * x * x - hxy * x * y,
                hxb * y - hyb * x, hbb)

    @staticmethod
    def _fast(coef, rho, d_alpha):
        v0, c_r, c_a, c_rr, c_ra, c_aa = coef
        return v0 + rho * (c_r + rho * c_rr + d_alpha * c_ra) + d_alpha * (c_a + d_alpha * c_aa)

    @staticmethod
    def _series(coef, prods):
        out = coef[0] + coef[1] * prods[0]
        for c, p in zip(coef[2:], prods[1:]):
            out = out + c * p
        return out

    def log_likelihood(self, params):
        """Log-likelihood with the nuisances marginalised, shape (W,),
        up to a constant: ``-r^T Pi r / 2``.

        Computed in the stable form ``min over the nuisances of the
        chi-square plus their prior term`` (a sum of positive terms): first
        the groups' amplitudes at their generalised-least-squares values,
        then the ring errors at their conditional means."""
        r_psi, r_amp = self.residuals(params)
        if self._linv is None:
            if self.use_amplitudes:
                r_amp = r_amp - self._group_fit(r_amp * self._w_a)[:, self._g] * self._s0
            return -0.5 * self._stable_quad(r_psi, r_amp)
        w_count = r_psi.shape[0]
        b_psi = self._p_psi @ r_psi.T
        if not self.use_amplitudes:
            return -0.5 * self._stable_quad(r_psi, None, b_psi)
        b_amp = self._p_amp @ r_amp.T
        mb = np.matmul(self._minv, (b_psi + b_amp).reshape(-1, self._m, w_count)).reshape(b_psi.shape)
        u_amp = r_amp * self._w_a - (self._p_amp_t @ mb).T
        r_amp = r_amp - self._group_fit(u_amp)[:, self._g] * self._s0
        return -0.5 * self._stable_quad(r_psi, r_amp, b_psi)

    def _group_fit(self, u_amp):
        """Gram^-1 S^T C^-1 r: the groups' amplitude corrections, (W, G)."""
        w_count, n_g = u_amp.shape[0], self.n_groups
        gi = (self._g + n_g * np.arange(w_count)[:, None]).ravel()
        y = np.bincount(gi, weights=(u_amp * self._s0).ravel(),
                        minlength=w_count * n_g).reshape(w_count, n_g)
        coef = np.zeros_like(y)
        for idx, linv in self._c_blocks:
            coef[:, idx] = (y[:, idx] @ linv.T) @ linv
        return coef

    def _stable_quad(self, r_psi, r_amp, b_psi=None):
        """r^T C^-1 r as (r - J u)^T N^-1 (r - J u) + u^T P^-1 u at u = M^-1 b."""
        if self._linv is None:
            chi2 = np.sum(r_psi**2 * self._w_psi, axis=1)
            if r_amp is not None:
                chi2 = chi2 + np.sum(r_amp**2 * self._w_a, axis=1)
            return chi2
        b = self._p_psi @ r_psi.T if b_psi is None else b_psi
        if r_amp is not None:
            b = b + self._p_amp @ r_amp.T
        w_count = r_psi.shape[0]
        u = np.matmul(self._minv, b.reshape(-1, self._m, w_count)).reshape(b.shape)
        e_psi = r_psi - (self._q_psi @ u).T
        chi2 = np.sum(e_psi**2 * self._w_psi, axis=1) + np.sum(u * u * self._p_inv, axis=0)
        if r_amp is not None:
            e_amp = r_amp - (self._q_amp @ u).T
            chi2 = chi2 + np.sum(e_amp**2 * self._w_a, axis=1)
        return chi2

    def _ring_sums(self, r_psi, r_amp):
        """b = J^T N^-1 r per ring and M^-1 b, each (rings * m, W)."""
        b = self._p_psi @ r_psi.T
        if r_amp is not None:
            b = b + self._p_amp @ r_amp.T
        w_count = r_psi.shape[0]
        bb = b.reshape(-1, self._m, w_count)
        mb = np.matmul(self._minv, bb).reshape(b.shape)
        return b, mb

    def _c_inv(self, r_psi, r_amp):
        """C^-1 applied to residual vectors (white noise plus ring errors)."""
        u_psi = r_psi * self._w_psi
        u_amp = None if r_amp is None else r_amp * self._w_a
        if self._linv is not None:
            _, mb = self._ring_sums(r_psi, r_amp)
            u_psi = u_psi - (self._p_psi_t @ mb).T
            if r_amp is not None:
                u_amp = u_amp - (self._p_amp_t @ mb).T
        return u_psi, u_amp

    def apply_pi(self, r_psi, r_amp=None):
        """``Pi r``: the precision of the residuals with every nuisance
        marginalised, applied to (W, N) phase and amplitude residuals.
        ``-(r . Pi r) / 2`` is :meth:`log_likelihood`."""
        u_psi, u_amp = self._c_inv(r_psi, r_amp if self.use_amplitudes else None)
        if self.use_amplitudes:
            coef = self._group_fit(u_amp)
            c_psi, c_amp = self._c_inv(np.zeros_like(r_psi), coef[:, self._g] * self._s0)
            u_psi, u_amp = u_psi - c_psi, u_amp - c_amp
        return u_psi, u_amp

    def residuals(self, params):
        """Phase and amplitude residuals of the model, each (W, N)."""
        r_psi, profile, _ = self.model(params)
        r_amp = self._amp - self._c_ref[self._g] * profile if self.use_amplitudes else None
        return r_psi, r_amp

    def log_prior(self, params):
        theta, offsets = self.split(params)
        return self.priors.log_prior(theta / ARCSEC, offsets / ARCSEC, self.gauge)

    def __call__(self, params):
        params = np.asarray(params, dtype=float)
        single = params.ndim == 1
        lp = self.log_prior(params) + self.log_likelihood(params)
        lp = np.where(np.isfinite(lp), lp, -np.inf)
        return lp[0] if single else lp
