"""The whole focal plane: sample the globals with the detector offsets
marginalised analytically, then draw the offsets from their conditional.

The model is linear in the detector offsets: a detector moved by
(dx, dy) arcsec changes its phase lead and opening angle linearly to
1e-10 rad (the second-order terms are products of arcsec offsets). With
the residuals ``r(theta, delta) = r0(theta) - A delta``, ``A`` built once at
the reference point (the posterior's mode), and the Gaussian prior
``Lambda`` on the offsets (with the gauge prior when every detector is
sampled), the offsets integrate out exactly::

    log p(theta) = log p0(theta) - r0.Pi r0 / 2 + b.H^-1 b / 2
    b = A^T Pi r0,   H = A^T Pi A + Lambda     (constant)

and ``delta | theta ~ N(H^-1 b, H^-1)``. The expansion is about the
reference offsets (the posterior's mode), and ``b`` is re-evaluated at the
first step's offsets (:meth:`MarginalOffsets._conditional`): the amplitudes
are not linear in the ordinate. emcee then samples six
parameters instead of 154; every retained sample of the globals gets one
conditional draw of the offsets. The approximation is that ``A`` is taken
at the reference point (its change within the posterior is a relative
1e-5); `tests/test_marginal.py` validates the result against plain emcee over
all parameters on a reduced focal plane.
"""

from __future__ import annotations

import numpy as np

from planck_bayes.bayes.posterior import Posterior

__all__ = ["MarginalOffsets"]


class MarginalOffsets:
    """The globals' posterior with ``post``'s detector offsets marginalised.

    Parameters
    ----------
    post : Posterior
        Built with the detectors whose offsets are to be marginalised.
    refine : int
        Gauss-Newton refinements of the offsets' conditional mode after the
        first step from the reference offsets (see :meth:`_conditional`).

    Call it with globals of shape (W, 6) [arcsec]; :meth:`draw_offsets`
    gives the conditional draws.
    """

    def __init__(self, post: Posterior, *, refine: int = 2):
        self.post = post
        self.refine = int(refine)
        self.ndim = 6
        self.names = list(post.names[:6])
        d2 = post.ndim - 6
        if d2 == 0:
            raise ValueError("the posterior has no detector offsets to marginalise")
        ref = post.reference_params
        h = 1.0  # arcsec: the model is linear in the offsets to 1e-10 rad
        cols = np.tile(ref, (d2, 1))
        cols[:, 6:] += h * np.eye(d2)
        base_psi, base_amp = post.residuals(ref[None])
        r_psi, r_amp = post.residuals(cols)
        self._a_psi = -(r_psi - base_psi) / h  # (2D, N): d model / d offset
        self._a_amp = None if r_amp is None else -(r_amp - base_amp) / h
        p_psi, p_amp = post.apply_pi(self._a_psi, self._a_amp)
        big_h = self._a_psi @ p_psi.T
        if p_amp is not None:
            big_h = big_h + self._a_amp @ p_amp.T
        big_h = 0.5 * (big_h + big_h.T)
        lam = np.eye(d2) / post.priors.offset_sd_arcsec**2
        if post.gauge is not None:
            lam = lam + post.gauge.T @ post.gauge / post.priors.gauge_sd_arcsec**2
        self._lam = lam
        self._ref_offsets = ref[6:]
        self._h = big_h + lam
        self._chol = np.linalg.cholesky(self._h)
        self._hinv = np.linalg.inv(self._h)

    def _b(self, theta, offsets):
        """``b = A^T Pi r - Lambda delta`` and ``r.Pi r + delta.Lambda delta``,
        with ``r`` the residuals at ``(theta, delta = offsets)``."""
        r_psi, r_amp = self.post.residuals(np.concatenate([theta, offsets], axis=1))
        p_psi, p_amp = self.post.apply_pi(r_psi, r_amp)
        lam_d = offsets @ self._lam
        b = p_psi @ self._a_psi.T - lam_d
        chi2 = np.sum(r_psi * p_psi, 1) + np.sum(offsets * lam_d, 1)
        if p_amp is not None:
            b = b + p_amp @ self._a_amp.T
            chi2 = chi2 + np.sum(r_amp * p_amp, 1)
        return b, chi2

    def _conditional(self, theta):
        """The offsets' conditional mode given ``theta``, and ``b`` and the
        chi-square there.

        Gauss-Newton with the constant ``H``, from the reference offsets
        (the posterior's mode): the model is linear in the offsets, but the
        amplitudes are not linear in the ordinate, so the first step from
        the reference is refined by ``refine`` more. An arcsec offset moves
        Jupiter's amplitudes by ``S'' dy^2 / 2``, several times their noise
        at 217 GHz (tests/test_marginal.py measures what is left).
        """
        delta = np.tile(self._ref_offsets, (len(theta), 1))
        for _ in range(1 + self.refine):
            b, chi2 = self._b(theta, delta)
            step = b @ self._hinv
            delta = delta + step
        return delta - step, b, chi2

    def __call__(self, theta):
        theta = np.atleast_2d(np.asarray(theta, dtype=float))
        _, b, chi2 = self._conditional(theta)
        quad = np.sum(b * (b @ self._hinv), axis=1)
        lp = -0.5 * np.sum((theta / self.post.priors.global_sd_arcsec) ** 2, 1) - 0.5 * chi2 + 0.5 * quad
        lp = np.where(np.isfinite(lp), lp, -np.inf)
        return lp

    def conditional(self, theta):
        """The offsets' conditional mean [arcsec] given each row of
        ``theta``, shape (len(theta), 2 D), and their conditional covariance
        ``H^-1`` [arcsec^2], shape (2 D, 2 D), the same for every row."""
        theta = np.atleast_2d(theta)
        parts = []
        for i in range(0, len(theta), 256):
            delta, b, _ = self._conditional(theta[i:i + 256])
            parts.append(delta + b @ self._hinv)
        return np.concatenate(parts), self._hinv

    def conditional_mean(self, theta):
        """The offsets' conditional mean [arcsec], shape (len(theta), 2 D)."""
        return self.conditional(theta)[0]

    def draw_offsets(self, theta, rng):
        """One draw of the offsets [arcsec] given each row of ``theta``.

        Returns
        -------
        ndarray, shape (len(theta), 2 D), in the posterior's order
        (dx, dy of each detector).
        """
        mean = self.conditional_mean(theta)
        z = rng.standard_normal(mean.shape)
        # H = L L^T: a draw with covariance H^-1 is L^-T z
        return mean + np.linalg.solve(self._chol.T, z.T).T


