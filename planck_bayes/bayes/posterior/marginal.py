"""The whole focal plane: sample the globals with the detector offsets
marginalised analytically, then draw the offsets from their conditional.

A detector moved by (dx, dy) arcsec changes its phase lead and opening
angle linearly to 1e-10 rad. Were the residuals linear in the offsets,
``r(theta, delta) = r0(theta) - A delta``, with the Gaussian prior
``Lambda`` on the offsets (with the gauge prior when every detector is
sampled) the offsets would integrate out exactly::

    log p(theta) = log p0(theta) - r0.Pi r0 / 2 + b.H^-1 b / 2
    b = A^T Pi r0,   H = A^T Pi A + Lambda     (constant)

and ``delta | theta ~ N(H^-1 b, H^-1)``. The phases are linear in the
offsets; the amplitudes are not (Jupiter's move by ``S'' dy^2 / 2`` for an
offset ``dy``), so the conditional mode is found by Gauss-Newton from the
reference offsets (:meth:`MarginalOffsets._conditional`) with ``b``, the
log-posterior's gradient, taken with the Jacobian at each step's own
point (two columns a detection: a detection depends on its own detector's
offsets only), and the constant ``H`` as the step's metric. A Jacobian
fixed at the reference (the first version, by 1 arcsec forward
differences) stopped short of the mode: on the short mission with 1 arcsec
random offsets (tests/test_marginal.py's ``arcsec_offsets``), 1 sd out in
the globals, the amplitudes' Jacobian there differs from the reference's by
a relative 1.6e-3 and the forward difference's by 7.5e-3; its fixed point
was up to 0.23 arcsec (dy[545-2]) from the conditional maximum and 0.06-0.30
below it in log p (1.0 at 2 sd). emcee samples six parameters instead of
154; every retained sample of the globals gets one conditional draw.

What is left, on that fixture against the full posterior maximised over
the offsets by brute force (``test_marginal_equals_the_full_posterior_with_arcsec_offsets``):
the marginal's spread across 8 draws of the globals is 1.1e-3 at 1 sd and
1.3e-2 at 2 sd with the default ``refine=2`` (1.8e-6 and 1.9e-5 with
``refine=8``; 0.12 and 0.32 with ``refine=0``), and the conditional mean is
within 1.4e-3 arcsec of the brute-force maximum. The approximation is the
constant ``H``: the Laplace marginal has ``-log det H(theta) / 2`` more, and
``H`` at the conditional point changes with ``theta`` (through the
amplitudes' slopes): that term spreads by 0.042 across the 1 sd draws and
0.105 across the 2 sd draws, and is left out. The cost: five evaluations of
the residuals a Gauss-Newton step (0.4 s for 64 walkers of the short
mission at ``refine=2``, against 0.04 s with the fixed Jacobian), and
one more a call: far from the mode the constant metric mispredicts the
minimum (on that fixture, below the chi-square reached by up to 741 at
10 sd, and log p +4e14 above the mode's at 30 sd), so where the prediction
and the chi-square reached at its point differ by more than 1, log p takes
the chi-square reached (``test_far_from_the_mode_log_p_falls``).
`tests/test_marginal.py` also validates the result against plain emcee over
all parameters on a reduced focal plane.
"""

from __future__ import annotations

import numpy as np

from planck_bayes.bayes.posterior.density import Posterior

__all__ = ["MarginalOffsets"]

#: Central-difference step of the offsets' Jacobian [arcsec].
STEP_ARCSEC = 1e-3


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
        # each detection depends on its own detector's offsets only: the
        # Jacobian is two columns a detection (d/d dx, d/d dy of its detector)
        slot = np.full(len(post.obs.focal_plane), -1)
        slot[post.sampled] = np.arange(len(post.sampled))
        own = slot[post.obs.det]
        self._onehot = (own[:, None] == np.arange(len(post.sampled))).astype(float)  # (N, D)
        j_psi, j_amp = self._slopes(ref[None])
        self._a_psi = self._dense(j_psi[0])  # (2D, N): d model / d offset at the reference
        self._a_amp = None if j_amp is None else self._dense(j_amp[0])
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

    def _slopes(self, params):
        """d model / d (dx, dy) of each detection's own detector at each
        row of ``params`` [arcsec], by central differences of
        :data:`STEP_ARCSEC`: (W, 2, N) for the phases and the amplitudes
        (None without them)."""
        h = STEP_ARCSEC
        w, n = len(params), self.post.ndim - 6
        kick = np.zeros((4, self.post.ndim))
        kick[0, 6::2] = kick[2, 7::2] = h
        kick[1, 6::2] = kick[3, 7::2] = -h
        r_psi, r_amp = self.post.residuals((params[:, None, :] + kick).reshape(4 * w, -1))

        def slope(r):
            r = r.reshape(w, 2, 2, -1)  # (walker, dx|dy, +|-, N)
            return -(r[:, :, 0] - r[:, :, 1]) / (2 * h)

        return slope(r_psi), None if r_amp is None else slope(r_amp)

    def _dense(self, j):
        """The (2D, N) matrix of one row's slopes (2, N): detection ``i``'s
        in its own detector's two rows, zero elsewhere."""
        out = np.zeros((2, self._onehot.shape[1], j.shape[-1]))
        out[:] = self._onehot.T[None] * j[:, None, :]
        return out.transpose(1, 0, 2).reshape(-1, j.shape[-1])

    def _grad(self, p, j):
        """``A(theta, delta)^T p`` for weighted residuals ``p`` (W, N) and
        slopes ``j`` (W, 2, N), shape (W, 2 D) in (dx, dy) pairs."""
        return ((p[:, None, :] * j) @ self._onehot).transpose(0, 2, 1).reshape(len(p), -1)

    def _b(self, theta, offsets):
        """The log-posterior's gradient in the offsets at ``(theta, delta =
        offsets)``, ``b = A(theta, delta)^T Pi r - Lambda delta`` with the
        Jacobian ``A`` taken there, and ``r.Pi r + delta.Lambda delta``."""
        params = np.concatenate([theta, offsets], axis=1)
        r_psi, r_amp = self.post.residuals(params)
        p_psi, p_amp = self.post.apply_pi(r_psi, r_amp)
        j_psi, j_amp = self._slopes(params)
        lam_d = offsets @ self._lam
        b = self._grad(p_psi, j_psi) - lam_d
        chi2 = np.sum(r_psi * p_psi, 1) + np.sum(offsets * lam_d, 1)
        if p_amp is not None:
            b = b + self._grad(p_amp, j_amp)
            chi2 = chi2 + np.sum(r_amp * p_amp, 1)
        return b, chi2

    def _conditional(self, theta):
        """The offsets' conditional mode given ``theta``, and ``b`` and the
        chi-square there.

        Gauss-Newton from the reference offsets (the posterior's mode),
        ``1 + refine`` steps of ``H^-1 b`` with ``b`` the exact gradient at
        each step's point (:meth:`_b`) and ``H`` the constant metric: the
        fixed point is the conditional maximum whatever ``H``; ``H``'s
        error (the amplitudes' slopes change with the ordinate) only slows
        the convergence (see the module's notes for what is left).
        """
        delta = np.tile(self._ref_offsets, (len(theta), 1))
        for _ in range(1 + self.refine):
            b, chi2 = self._b(theta, delta)
            step = b @ self._hinv
            delta = delta + step
        return delta - step, b, chi2

    def _chi2(self, theta, offsets):
        """``r.Pi r + delta.Lambda delta`` at ``(theta, delta = offsets)``,
        evaluated (no slopes)."""
        r_psi, r_amp = self.post.residuals(np.concatenate([theta, offsets], axis=1))
        p_psi, p_amp = self.post.apply_pi(r_psi, r_amp)
        chi2 = np.sum(r_psi * p_psi, 1) + np.sum(offsets * (offsets @ self._lam), 1)
        if p_amp is not None:
            chi2 = chi2 + np.sum(r_amp * p_amp, 1)
        return np.where(np.isfinite(chi2), chi2, np.inf)

    def __call__(self, theta):
        """log p of each row of ``theta`` (W, 6) [arcsec], up to a constant:
        ``-chi2 / 2`` at Gauss-Newton's predicted minimum over the offsets;
        where that prediction and the chi-square reached at the predicted
        point differ by more than 1 (far from the mode, where the constant
        metric is not the Hessian, the prediction can run far below zero
        and log p would grow without bound), the chi-square reached, which
        bounds the minimum from above. One more evaluation of the
        residuals a call."""
        theta = np.atleast_2d(np.asarray(theta, dtype=float))
        with np.errstate(all="ignore"):
            point, b, chi2 = self._conditional(theta)
            step = b @ self._hinv
            predicted = chi2 - np.sum(b * step, axis=1)
            reached = self._chi2(theta, point + step)
            chi2 = np.where(np.abs(reached - predicted) > 1.0, reached, predicted)
            lp = -0.5 * np.sum((theta / self.post.priors.global_sd_arcsec) ** 2, 1) - 0.5 * chi2
        return np.where(np.isfinite(lp), lp, -np.inf)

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


