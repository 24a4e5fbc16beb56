"""The stand-in of the forward model: local expansions of
:func:`planck_bayes.model.geometry.transit` and of the disc-in-beam profile
(:func:`planck_bayes.model.photometry.disc_beam_response`), built once at a
reference point, evaluated for many walkers at once.

The exact counterpart, :meth:`ForwardExpansion.exact`, calls the forward
model itself; tests/test_surrogate.py measures the distance between the two.

1. Detector geometry: each detector's opening angle and phase lead, as
   functions of its rolled focal-plane position and of the boresight, to
   second order about its nominal position
   (:func:`~planck_bayes.model.geometry.detector_expansion`; error below
   1e-10 rad for offsets, boresight changes and roll-induced displacements
   up to 10 arcmin). The planet's own angle and phase about the reported
   spin axis are data, computed exactly once.
2. With the detectors at nominal the series is a polynomial in the roll
   and the boresight, so phase residual and ordinate are quadratic in the
   six globals: one matrix product over their 17 monomials for all walkers
   (the roll's third-order terms, below 1e-11 rad for ``|rho| < 1e-3``,
   are dropped). Only the sampled detectors' detections go through the
   general series.
3. Amplitude profile: the response of each detection to third order in the
   ordinate about its reference value, within 5 arcsec of it (error below
   1e-6 of the peak); beyond, the exact response.

The beam: by default each detector's circular Gaussian of the table's
FWHM (the paper's assumption, :func:`~planck_bayes.model.photometry.disc_beam_response`).
Given ``beams`` (:class:`~planck_bayes.model.beams.Beams`, the
instrument's nominal beams), the profile and the phase come from
:func:`~planck_bayes.model.beams.detection_response`, the simulator's
function: an elliptical beam tilted against the scan moves the peak along
the scan by ``kappa eta`` (``kappa = Sigma_ac / Sigma_cc``), a time
constant delays it by a constant; both enter the phase exactly, as a
constant plus a term linear in the ordinate. The nonlinearity is not
modelled (the posterior leaves the affected detections out:
:class:`~planck_bayes.config.BeamPriorsConfig`). ``width_scale``
scales each detector's beam (the cross-scan width the data fit,
:class:`~planck_bayes.bayes.posterior.density.Posterior`).
"""

from __future__ import annotations

import copy

import numpy as np

from planck_bayes.model.beams import BeamResponse
from planck_bayes.model.geometry import detector_expansion, spin_frame, transit
from planck_bayes.model.perturbations import ring_error_responses
from planck_bayes.model.photometry import disc_beam_response
from planck_bayes.units import ARCSEC, FWHM_TO_SIGMA

__all__ = ["ForwardExpansion", "PROFILE_RANGE"]

_H_GEOM = 1e-4  # step of the geometry expansion [rad]
_H_RING = 1e-7  # step of the ring-error responses [rad]
#: Beyond this distance from the reference ordinate, the exact profile [rad].
PROFILE_RANGE = 5 * ARCSEC
_FAST_LIMIT = 1e-3  # |rho| [rad] below which the monomial path holds


def _wrap(a):
    return (a + np.pi) % (2.0 * np.pi) - np.pi


def _series_coefficients(value, grad, hess, det):
    """Per-detection coefficients of the second-order series in
    (dx, dy, db, dx^2, dy^2, db^2, dx dy, dx db, dy db)."""
    g, h = grad[det], hess[det]
    return (value[det], g[:, 0], g[:, 1], g[:, 2], 0.5 * h[:, 0, 0], 0.5 * h[:, 1, 1],
            0.5 * h[:, 2, 2], h[:, 0, 1], h[:, 0, 2], h[:, 1, 2])


def _monomials(theta):
    """The globals' monomials, (W, 17): 1, p0, p1, a0, a1, r0, r1, r0^2,
    r0 r1, r1^2, r0 a0, r0 a1, r1 a0, r1 a1, a0^2, a0 a1, a1^2."""
    p0, p1, a0, a1, r0, r1 = theta.T
    return np.stack([np.ones_like(p0), p0, p1, a0, a1, r0, r1, r0 * r0, r0 * r1, r1 * r1,
                     r0 * a0, r0 * a1, r1 * a0, r1 * a1, a0 * a0, a0 * a1, a1 * a1], axis=1)


class ForwardExpansion:
    """Phase residuals, ordinates and profiles of every detection, by local
    expansions of the forward model.

    Parameters
    ----------
    obs : Observations
    sampled : ndarray of int, shape (D,)
        Focal-plane indices of the detectors whose offsets vary.
    reference : CalibrationParameters
        Where the profile is expanded (its ordinates).
    reference_offsets : ndarray, shape (D, 2) [rad]
        The sampled detectors' offsets at the reference.
    model_diameter : bool
        Each ring's disc of the planet (True), or the transit's mean disc
        for every ring of a (detector, transit) group (the assumption
        behind the least squares' cross-scan bias).
    groups : ndarray of int, shape (N,)
        (detector, transit) group of each detection, for ``model_diameter``.
    beams : Beams, optional
        The detectors' nominal beams (default: circular, the table's FWHM).
    width_scale : ndarray, shape (n_det,), optional
        Factor on each detector's beam width (default 1).

    Attributes
    ----------
    eta_ref : ndarray, shape (N,) [rad]
        Ordinates at the reference.
    s0, s1, s2, s3 : ndarray, shape (N,)
        The profile per unit brightness and its first three derivatives in
        the ordinate at ``eta_ref`` [1, rad^-1, rad^-2, rad^-3].
    """

    def __init__(self, obs, *, sampled, reference, reference_offsets, model_diameter=True,
                 groups=None, beams=None, width_scale=None, drift=None, reference_drift=None):
        self.obs = obs
        fp = obs.focal_plane
        self.sampled = np.asarray(sampled, dtype=np.int64)
        self.reference = reference
        self.drift = None if drift is None or drift.is_linear else drift
        self._extra = None  # (N, m): the drift's non-linear columns
        self.reference_drift = np.zeros((3, 0))
        if self.drift is not None:
            self._extra = self.drift.extra_basis(obs.day, clock=obs.clock)
            self.reference_drift = (np.zeros((3, self.drift.n_extra)) if reference_drift is None
                                    else np.asarray(reference_drift, float).reshape(3, -1))
        self.reference_offsets = np.asarray(reference_offsets, dtype=float).reshape(-1, 2)
        self._t, self._det = obs.t, obs.det
        self._x, self._y = fp.x[obs.det], fp.y[obs.det]
        # data-only geometry: the planet about the reported spin axis
        s, q = obs.spin, obs.planet_vec
        e_n, e_t = spin_frame(s)
        q_s, q_n, q_t = (np.sum(q * s, 1), np.sum(q * e_n, 1), np.sum(q * e_t, 1))
        self._alpha_p = np.arctan2(np.hypot(q_n, q_t), q_s)
        self._dpsi = _wrap(obs.phase - np.arctan2(q_t, q_n))
        value, grad, hess = detector_expansion(fp.x, fp.y, obs.boresight, step=_H_GEOM, order=2)
        self._alpha_coef = _series_coefficients(value[:, 0], grad[..., 0], hess[..., 0], obs.det)
        self._lead_coef = _series_coefficients(value[:, 1], grad[..., 1], hess[..., 1], obs.det)
        # both series' coefficients per detection, (N, 2, 10): opening angle, lead
        self._series_matrix = np.stack([np.stack(self._alpha_coef, axis=-1),
                                        np.stack(self._lead_coef, axis=-1)], axis=1)
        self._fast_matrix = self._monomial_matrix()
        self._rb_lead = self._roll_boresight(self._lead_coef)
        self._rb_alpha = self._roll_boresight(self._alpha_coef)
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
        _, self.eta_ref = transit(s, q, self._x_ref, self._y_ref, boresight=obs.boresight + d_alpha,
                                  psi_ref=psi_ref, roll=rho)
        self.beams = beams
        self._opening_angle = obs.boresight + d_alpha + self._y_ref
        self._set_beams(np.ones(len(fp)) if width_scale is None else width_scale)

    def with_width_scale(self, width_scale) -> "ForwardExpansion":
        """The same expansion with other beam widths (``width_scale``): the
        geometry shared, the beams' phase shift and profile series
        evaluated again (:class:`~planck_bayes.bayes.posterior.density.Posterior`'s
        refits of the widths at one reference)."""
        out = copy.copy(self)
        out._stacked_key = None  # the hot path's matrix holds the phase shift
        out._set_beams(width_scale)
        return out

    def _set_beams(self, width_scale):
        """The beams' phase shift and the profile's series at the reference
        ordinates, for beams of ``width_scale`` (n_det,) times their width."""
        obs = self.obs
        beams = self.beams
        self.width_scale = np.asarray(width_scale, float)
        self.sigma_beam = obs.sigma_beam
        self._phase0 = self._phase1 = 0.0
        if beams is not None:
            d = obs.det
            self._beam = dict(sigma=beams.fwhm[d] * FWHM_TO_SIGMA * self.width_scale[d],
                              ellipticity=beams.ellipticity[d], angle=beams.angle[d],
                              tau=beams.tau_bol[d], opening_angle=self._opening_angle)
            # the response at these beams, its time constants' peaks solved once
            self._response = self._beam_response()
            # the phase shift is exactly linear in the ordinate
            self._phase0 = self._response.phase(np.zeros(len(d)))
            self._phase1 = (self._response.phase(np.full(len(d), ARCSEC)) - self._phase0) / ARCSEC
            self.sigma_beam = self._beam["sigma"]
        hs = self.sigma_beam / 200.0
        vals = [self.exact_profile(self.eta_ref + k * hs) for k in (-2, -1, 0, 1, 2)]
        self.s0 = vals[2]
        self.s1 = (vals[3] - vals[1]) / (2 * hs)
        self.s2 = (vals[3] - 2 * vals[2] + vals[1]) / hs**2
        self.s3 = (vals[4] - 2 * vals[3] + 2 * vals[1] - vals[0]) / (2 * hs**3)

    def __len__(self):
        return len(self._t)

    # -- the stand-in ------------------------------------------------------
    def __call__(self, theta, offsets, *, path="auto", scale=None, offset=None, phase_offset=0.0):
        """Phase residuals, profiles and ordinates for W parameter sets.

        Parameters
        ----------
        theta : ndarray, shape (W, 6 + 3 m) [rad]
            The globals: the paper's six, then the drift's non-linear
            coefficients (:class:`~planck_bayes.model.drift.DriftModel`).
        offsets : ndarray, shape (W, D, 2) [rad]
            The sampled detectors' offsets.
        path : {"auto", "series"}
            "auto" takes the monomial product for the detectors at nominal
            where the roll allows; "series" the general series everywhere.
        scale, offset : ndarray, shape (N,), optional
            Return ``offset + scale * profile`` instead of the profile (see
            :meth:`profile`).
        phase_offset : float or ndarray, shape (N,)
            Subtracted from the phase residuals.

        Returns
        -------
        r_psi : ndarray, shape (W, N) [rad]
            Observed minus model phase.
        profile : ndarray, shape (W, N)
            Disc-in-beam response per unit brightness at the model ordinate.
        eta : ndarray, shape (W, N) [rad]
        """
        r_psi, eta = self.phase_and_ordinate(theta, offsets, path=path)
        if self.beams is not None:  # in place: r_psi is this call's own array
            r_psi -= self._phase1 * eta
        shift = self._phase0 + phase_offset
        if np.any(shift):
            r_psi -= shift
        return r_psi, self.profile(eta, scale, offset), eta

    def _paths(self, theta, offsets, path):
        """``(moved, every, fast)``: any sampled offset is nonzero; every
        detection is a sampled detector's; the monomial product holds."""
        if path not in ("auto", "series"):
            raise ValueError(f"path must be 'auto' or 'series', got {path!r}")
        t = self._t
        moved = bool(offsets.shape[1]) and bool(np.any(offsets))
        every = moved and len(self.offset_rows) == len(t)  # nothing left at nominal
        rho_max = np.max(np.abs(theta[:, 4]) + np.abs(theta[:, 5]) * np.max(np.abs(t)))
        return moved, every, path == "auto" and not every and rho_max < _FAST_LIMIT

    def stacked(self, theta, offsets, *, weight, scale, offset, phase_offset=0.0):
        """The posterior's hot path: ``[(r_psi - phase_offset) w_psi,
        (offset + scale profile) w_amp]`` stacked, (2N, W): detections
        down, walkers across (:meth:`~planck_bayes.bayes.noise.RingNoise.quad_whitened`'s
        layout), for ``weight = [w_psi, w_amp]`` (2N,).

        On the monomial path the phases' weight, the beams' phase shift and
        ``phase_offset`` are folded into the product's matrix, and so is the
        reference ordinate: one product gives the weighted phase residuals
        and the ordinates' distance from the reference, in this layout.
        Elsewhere (a non-linear drift, a large roll, every detector
        sampled) it is :meth:`__call__`, weighted and stacked."""
        n = len(self._t)
        moved, every, fast = self._paths(theta, offsets, "auto")
        x = np.empty((2 * n, theta.shape[0]))
        if self._extra is not None or not fast:
            r_psi, r_amp, _ = self(theta, offsets, scale=scale, offset=offset,
                                   phase_offset=phase_offset)
            np.multiply(r_psi.T, weight[:n, None], out=x[:n])
            np.multiply(r_amp.T, weight[n:, None], out=x[n:])
            return x
        matrix = self._stacked_matrix(weight, phase_offset)  # (2N, 17)
        mono = _monomials(theta).T
        np.matmul(matrix[:n], mono, out=x[:n])
        de = matrix[n:] @ mono  # (N, W)
        if moved:
            rows = self.offset_rows
            alpha_d, lead = self._general(theta, offsets, rows)
            eta = self._alpha_p[rows, None] - alpha_d.T
            r_psi = lead.T + (self._dpsi[rows, None] - theta[:, 0])
            r_psi -= np.multiply.outer(self._t[rows], theta[:, 1])
            if self.beams is not None:
                r_psi -= self._phase1[rows, None] * eta
            r_psi -= np.broadcast_to(self._phase0 + phase_offset, (n,))[rows, None]
            x[rows] = r_psi * weight[rows, None]
            de[rows] = eta - self.eta_ref[rows, None]
        w_a = weight[n:]
        c = (offset + scale * self.s0, scale * self.s1, scale * self.s2 / 2, scale * self.s3 / 6)
        c = [(v * w_a)[:, None] for v in c]
        amp = x[n:]
        np.multiply(de, c[3], out=amp)  # Horner's rule in place
        amp += c[2]
        amp *= de
        amp += c[1]
        amp *= de
        amp += c[0]
        if de.max() > PROFILE_RANGE or de.min() < -PROFILE_RANGE:
            far = np.abs(de) > PROFILE_RANGE
            det = np.nonzero(far)[0]
            exact = self.exact_profile(de[far] + self.eta_ref[det], det)
            amp[far] = w_a[det] * (offset[det] + scale[det] * exact)
        return x

    def _stacked_matrix(self, weight, phase_offset):
        """:meth:`stacked`'s product matrix (2N, 17), kept for the last
        ``weight`` and ``phase_offset`` (the same values call after call,
        whichever of the hyperparameters' nodes asks)."""
        key = getattr(self, "_stacked_key", None)
        if key is None or not all(a is b or np.array_equal(a, b)
                                  for a, b in zip(key, (weight, phase_offset))):
            n = len(self._t)
            psi, eta = self._fast_matrix[:, :n].copy(), self._fast_matrix[:, n:].copy()
            if self.beams is not None:
                psi -= self._phase1 * eta
            psi[0] -= self._phase0 + phase_offset
            psi *= weight[:n]
            eta[0] -= self.eta_ref
            self._stacked_key = (weight, phase_offset)
            self._stacked = np.ascontiguousarray(np.concatenate([psi, eta], axis=1).T)
        return self._stacked

    def phase_and_ordinate(self, theta, offsets, *, path="auto"):
        """``(r_psi, eta)``, each (W, N) [rad]: see :meth:`__call__`."""
        t = self._t
        moved, every, fast = self._paths(theta, offsets, path)
        if self._extra is not None:
            return self._drift_phase_and_ordinate(theta, offsets, moved, every, path)
        if fast:
            out = _monomials(theta) @ self._fast_matrix
            r_psi, eta = out[:, :len(t)], out[:, len(t):]
            if moved:
                rows = self.offset_rows
                alpha_d, lead = self._general(theta, offsets, rows)
                psi_ref = theta[:, 0:1] + theta[:, 1:2] * t[rows]
                r_psi[:, rows] = self._dpsi[rows] + lead - psi_ref
                eta[:, rows] = self._alpha_p[rows] - alpha_d
            return r_psi, eta
        psi_ref = theta[:, 0:1] + theta[:, 1:2] * t
        alpha_d, lead = self._general(theta, offsets if moved else offsets[:, :0], slice(None))
        return self._dpsi + lead - psi_ref, self._alpha_p - alpha_d

    def values(self, theta):
        """``(psi_ref, d_alpha, rho)`` of every detection, each (W, N) [rad],
        for globals (W, 6 + 3 m)."""
        t = self._t
        out = [theta[:, 2 * k:2 * k + 1] + theta[:, 2 * k + 1:2 * k + 2] * t for k in range(3)]
        if self._extra is not None:
            extra = theta[:, 6:].reshape(len(theta), 3, -1)
            out = [v + extra[:, k] @ self._extra.T for k, v in enumerate(out)]
        return out

    def reference_values(self):
        """``(psi_ref, d_alpha, rho)`` at the reference, each (N,) [rad]."""
        theta = np.concatenate([self.reference.as_vector(), self.reference_drift.ravel()])
        if self._extra is None:
            return self.reference.at(self._t)
        return tuple(v[0] for v in self.values(theta[None]))

    def _drift_phase_and_ordinate(self, theta, offsets, moved, every, path):
        """:meth:`phase_and_ordinate` with a non-linear drift: the same
        series as the monomial product, evaluated on each detection's
        (psi_ref, d_alpha, rho)."""
        psi_ref, d_alpha, rho = self.values(theta)
        if path == "auto" and not every and np.max(np.abs(rho)) < _FAST_LIMIT:

            def poly(rb):
                v0, c_r, c_a, c_rr, c_ra, c_aa = rb
                return v0 + rho * (c_r + c_rr * rho + c_ra * d_alpha) + d_alpha * (c_a + c_aa * d_alpha)

            r_psi = self._dpsi + poly(self._rb_lead) - psi_ref
            eta = self._alpha_p - poly(self._rb_alpha)
            if moved:
                rows = self.offset_rows
                alpha_d, lead = self._general(theta, offsets, rows, values=(d_alpha, rho))
                r_psi[:, rows] = self._dpsi[rows] + lead - psi_ref[:, rows]
                eta[:, rows] = self._alpha_p[rows] - alpha_d
            return r_psi, eta
        alpha_d, lead = self._general(theta, offsets if moved else offsets[:, :0], slice(None),
                                      values=(d_alpha, rho))
        return self._dpsi + lead - psi_ref, self._alpha_p - alpha_d

    def profile(self, eta, scale=None, offset=None):
        """The profile per unit brightness at ordinates ``eta`` (W, N):
        the third-order series within :data:`PROFILE_RANGE` of the
        reference ordinate, the exact response beyond. Given ``scale`` and
        ``offset`` (N,), ``offset + scale * profile``, formed in the same
        passes (the amplitudes' residuals)."""
        de = eta - self.eta_ref
        c = (self.s0, self.s1, self.s2 / 2, self.s3 / 6)
        if scale is not None:
            c = (offset + scale * c[0],) + tuple(scale * v for v in c[1:])
        # Horner's rule in place: one (W, N) array besides ``de``
        profile = de * c[3]
        profile += c[2]
        profile *= de
        profile += c[1]
        profile *= de
        profile += c[0]
        if de.size and (de.max() > PROFILE_RANGE or de.min() < -PROFILE_RANGE):
            far = np.abs(de) > PROFILE_RANGE
            cols = np.nonzero(far)[1]
            exact = self.exact_profile(eta[far], cols)
            profile[far] = exact if scale is None else offset[cols] + scale[cols] * exact
        return profile

    def exact_profile(self, eta, rows=slice(None)):
        """The exact profile per unit brightness of the detections ``rows``
        at ordinates ``eta`` (same shape as ``rows`` selects)."""
        if self.beams is None:
            return disc_beam_response(eta, self.radius[rows], self.sigma_beam[rows], 1.0)
        if isinstance(rows, slice) and rows == slice(None):
            return self._response.amplitude(eta, 1.0)
        return self._response.subset(rows).amplitude(eta, 1.0)

    def _beam_response(self, rows=slice(None), **change):
        """The detections' (``rows``) :class:`~planck_bayes.model.beams.BeamResponse`
        at these beams, or with ``change`` (``sigma=``, ``tau=``: every
        detection's) instead."""
        kw = {k: v[rows] for k, v in dict(self._beam, **change).items()}
        return BeamResponse(self.radius[rows], spin_rpm=self.obs.spin_rpm, **kw)

    def beam_responses(self):
        """The beam nuisances' effect at the reference, per detection:
        d(profile)/d(width scale), d(phase residual)/d(kappa) [rad] and
        d(phase residual)/d(ln tau) [rad] (zero without a time constant).
        None without ``beams``."""
        if self.beams is None:
            return None
        h = 1e-4
        b = self._beam
        up = self._beam_response(sigma=b["sigma"] * (1 + h)).amplitude(self.eta_ref, 1.0)
        down = self._beam_response(sigma=b["sigma"] * (1 - h)).amplitude(self.eta_ref, 1.0)
        width = (up - down) / (2 * h)
        kappa = self.eta_ref / np.sin(b["opening_angle"])
        tau = -(self._beam_response(tau=b["tau"] * (1 + h)).phase(self.eta_ref)
                - self._beam_response(tau=b["tau"] * (1 - h)).phase(self.eta_ref)) / (2 * h)
        return width, kappa, tau

    # -- the exact counterpart --------------------------------------------
    def positions(self, offsets, rows=slice(None)):
        """The detections' (``rows``, default all) detector positions,
        nominal plus offset, (W, n) each [rad], for offsets (W, D, 2)."""
        n_det = len(self.obs.focal_plane)
        full = np.zeros((offsets.shape[0], n_det, 2))
        full[:, self.sampled] = offsets
        det = self._det[rows]
        return self._x[rows] + full[:, det, 0], self._y[rows] + full[:, det, 1]

    def exact(self, theta, offsets):
        """What the stand-in stands for: :func:`~planck_bayes.model.geometry.transit`
        and :func:`~planck_bayes.model.photometry.disc_beam_response`,
        walker by walker. Same arguments and returns as :meth:`__call__`."""
        o = self.obs
        x, y = self.positions(offsets)
        out = []
        values = self.values(theta) if self._extra is not None else None
        for w in range(theta.shape[0]):
            psi_ref = theta[w, 0] + theta[w, 1] * o.t
            d_alpha = theta[w, 2] + theta[w, 3] * o.t
            rho = theta[w, 4] + theta[w, 5] * o.t
            if values is not None:
                psi_ref, d_alpha, rho = (v[w] for v in values)
            phase, eta = transit(o.spin, o.planet_vec, x[w], y[w], boresight=o.boresight + d_alpha,
                                 psi_ref=psi_ref, roll=rho)
            r_psi = _wrap(o.phase - phase)
            if self.beams is not None:
                r_psi = r_psi - self._response.phase(eta)
            out.append((r_psi, self.exact_profile(eta), eta))
        return tuple(np.stack(v) for v in zip(*out))

    def ring_error_responses(self):
        """d(observed phase, ordinate) / d(ring errors) at the reference,
        each (N, 4) (:func:`~planck_bayes.model.perturbations.ring_error_responses`)."""
        psi_ref, d_alpha, rho = self.reference_values()
        return ring_error_responses(self.obs.spin, self.obs.planet_vec, self._x_ref, self._y_ref,
                                    boresight=self.obs.boresight + d_alpha, psi_ref=psi_ref,
                                    roll=rho, step=_H_RING)

    # -- the series ---------------------------------------------------------
    def _general(self, theta, offsets, rows, values=None):
        """Opening angle and lead of the detections ``rows`` by the
        second-order series in the rolled offsets and the boresight
        (``values``: every detection's (d_alpha, rho), (W, N) each, for a
        non-linear drift); each (W, n).

        The work is done detections down, walkers across: the nine products
        of the series stacked as (n, 9, W), both series are one batched
        product with the detections' (2, 9) coefficients."""
        t = self._t[rows]
        if values is None:
            d_alpha = theta[:, 2] + np.multiply.outer(t, theta[:, 3])  # (n, W)
            rho = theta[:, 4] + np.multiply.outer(t, theta[:, 5])
        else:
            d_alpha, rho = values[0][:, rows].T, values[1][:, rows].T
        x0, y0 = self._x[rows][:, None], self._y[rows][:, None]
        x, y = x0, y0
        if offsets.shape[1]:
            x, y = (v.T for v in self.positions(offsets, rows))  # only the rows' (not all N)
        if np.max(np.abs(rho)) < 1e-2:
            r2 = rho * rho
            cr = 1.0 - r2 / 2 + r2 * r2 / 24
            sr = rho * (1.0 - r2 / 6 + r2 * r2 / 120)
        else:
            cr, sr = np.cos(rho), np.sin(rho)
        prods = np.empty((len(t), 9, theta.shape[0]))  # dx, dy, db, their squares, cross products
        dx, dy = prods[:, 0], prods[:, 1]
        np.multiply(x, cr, out=dx)
        dx += y * sr
        dx -= x0
        np.multiply(y, cr, out=dy)
        dy -= x * sr
        dy -= y0
        prods[:, 2] = d_alpha
        np.multiply(prods[:, :3], prods[:, :3], out=prods[:, 3:6])
        np.multiply(dx, dy, out=prods[:, 6])
        np.multiply(prods[:, :2], prods[:, 2:3], out=prods[:, 7:9])
        coef = self._series_matrix[rows]  # (n, 2, 10)
        out = coef[:, :, 1:] @ prods  # (n, 2, W)
        out += coef[:, :, :1]
        return out[:, 0].T, out[:, 1].T

    def _roll_boresight(self, coef):
        """The series with the detectors at nominal as a polynomial in the
        roll and the boresight change: dx = y rho - x rho^2/2,
        dy = -x rho - y rho^2/2, db = d_alpha."""
        v0, gx, gy, gb, hxx, hyy, hbb, hxy, hxb, hyb = coef  # h_ii are H_ii / 2
        x, y = self._x, self._y
        return (v0, gx * y - gy * x, gb,
                -(gx * x + gy * y) / 2 + hxx * y * y + hyy * x * x - hxy * x * y,
                hxb * y - hyb * x, hbb)

    def _monomial_matrix(self):
        """B such that ``_monomials(theta) @ B`` is ``[r_psi, eta]`` with the
        detectors at nominal, ``rho = rho0 + rho1 t``, ``d_alpha = a0 + a1 t``."""
        t = self._t
        one, zero = np.ones_like(t), np.zeros_like(t)

        def rows(coef, sign):
            v0, c_r, c_a, c_rr, c_ra, c_aa = self._roll_boresight(coef)
            return sign * np.stack([v0, zero, zero, c_a, c_a * t, c_r, c_r * t,
                                    c_rr, 2 * c_rr * t, c_rr * t * t, c_ra, c_ra * t, c_ra * t,
                                    c_ra * t * t, c_aa, 2 * c_aa * t, c_aa * t * t])

        psi = rows(self._lead_coef, 1.0)
        psi[0] += self._dpsi
        psi[1] -= one
        psi[2] -= t
        eta = rows(self._alpha_coef, -1.0)
        eta[0] += self._alpha_p
        return np.concatenate([psi, eta], axis=1)
