"""The ring-error widths as hyperparameters, marginalised by quadrature.

The star tracker's and the nutation's widths ``sigma`` are not taken as
known: each free width has a log-normal prior, ``h = log(sigma / sigma0)
~ N(0, s^2)`` (``sigma0`` the ``[noise]`` value, ``s`` =
``priors.width_log_sd``). The calibration's posterior is the integral over
them,

    p(theta | d) ∝ p(theta) ∫ p(h) p(d | theta, h) dh,
    log p(d | theta, h) = -r^T Pi_h r / 2 - logdet_h / 2,

where the ring-noise operator's log-determinant now matters. The data fix
the widths far better than the prior (hundreds of rings see a planet), so
the integrand is close to Gaussian in ``h``: it is integrated by
Gauss-Hermite quadrature about its Laplace approximation,

    ∫ f(h) dh ≈ sum_k w_k f(h_k) / N(h_k; h_hat, Sigma_h),

``h_hat`` the mode of ``log p(h) + log p(d | theta_hat, h)`` at the
posterior's mode ``theta_hat`` and ``Sigma_h`` its inverse
finite-difference Hessian there,
the nodes ``h_k`` fixed once. The quadrature is then an exact mixture over
``K`` noise operators for every ``theta``: ``K`` times the cost of one
likelihood (the stand-in of the forward model is evaluated once per call
and shared). ``tests/test_hyper.py`` checks it against a brute-force
integral on a fine grid of widths.

To first order the star tracker and the nutation move a detection alike
(both shift the scan circle at the crossing; their priors are isotropic):
the data fix ``sigma_st^2 + sigma_nut^2 / 2`` best; the split between
them only through the second-order terms and the nutation's fixed
amplitude. With both widths free the log-evidence is a curved ridge in
``h`` (not concave away from it: the mode is found by Nelder-Mead), and
the quadrature needs more nodes than along one width (docs/noise.md).

The widths' own interval is not the Laplace curvature's. The ring errors'
second-order effect on the amplitudes is a sum of squares, ``c
(deta^2 - E deta^2)``, which the model takes as Gaussian nuisances of the
same covariance (:func:`~planck_bayes.bayes.noise.second_order_columns`):
right for the calibration, whose information is in the first and second
moments, but not for the widths, whose information in those terms is in
the fourth moments, and the sum of squares' exceed the Gaussian's
(docs/validation.md: the Laplace interval of the log-width 1.4 times too
narrow). The likelihood's curvature is corrected by the sandwich
(Godambe) information: with ``H`` the curvature above (the prior's
``1 / s^2`` included), ``H_l = H - 1 / s^2`` the likelihood's and ``J``
the covariance of the log-likelihood's score in ``h`` over replicates of
the data drawn at ``(theta_hat, h_hat)`` with the ring errors' exact
quadratic effect (Gaussian star tracker, white and AR(1); the nutation of
fixed amplitude and random phase; the white noise, the ring gain and the
beam nuisances as the model has them;
:meth:`WidthMarginal.score_covariance`), the likelihood's Gaussian about
its maximum ``m`` is given the curvature ``A = H_l J^-1 H_l`` (a
curvature-adjusted likelihood: its own sandwich ``H_l^-1 J H_l^-1`` as
covariance), and the reported posterior is that adjusted likelihood times
the prior,

    cov(h) = (A + 1 / s^2)^-1,    mean(h) = cov(h) A m,    H_l m = H h_marg,

``h_marg`` the mode of the widths' posterior with the calibration
integrated out (its Laplace approximation at each width, one Newton step
from ``h_hat``: :meth:`WidthMarginal.calibration_marginal_gradient`),
not held at its mode: holding it there takes the residuals of a fit for
the errors themselves and puts a weakly fixed width low. Where ``J =
H_l`` (a Gaussian likelihood) this is ``N(h_marg, H^-1)``. The
quadrature's nodes keep ``h_hat`` and ``H^-1``: the calibration's
posterior does not depend on this report. The score's variance cannot be
read off the data's own rings: a ring's score goes as the fourth power of
its ring error, so the sum of its squares over the rings of one data set
is far from its expectation (its median 0.5 of its mean on the short
mission).
"""

from __future__ import annotations

import itertools

import numpy as np
from scipy.special import logsumexp

from planck_bayes.bayes.posterior.density import LogPosterior, Posterior
from planck_bayes.errors import InputError

__all__ = ["WidthMarginal", "WIDTHS"]

#: The widths that can be hyperparameters, as :class:`Posterior` attributes.
WIDTHS = ("star_tracker", "nutation")


class WidthMarginal(LogPosterior):
    """The calibration's log-posterior with ring-error widths marginalised.

    Parameters
    ----------
    post : Posterior
        Built (and recentred) at the widths' prior medians.
    widths : sequence of str
        Free widths, from :data:`WIDTHS`.
    log_sd : float
        Sd of each width's log-normal prior (natural log).
    nodes : int
        Gauss-Hermite nodes per width.
    iterations : int
        Bounds the search for the widths' mode (60 evaluations per width
        per iteration).
    step : float
        Finite-difference step in log width, for the Hessian at the mode.
    replicates : int
        Replicates of the data for the score's covariance ``J`` (module
        notes); 0: no adjustment (the reported posterior is ``h_hat``,
        ``h_cov``).
    seed : int
        Seeds the replicates (the same data give the same interval).

    Call it with (W, ndim) parameters [arcsec] (as ``post``); it returns
    the log-posterior, shape (W,).

    Attributes
    ----------
    h_hat : ndarray, shape (d,)
        Mode of the log widths ``log(sigma / sigma0)``.
    h_cov : ndarray, shape (d, d)
        Their Laplace covariance (the quadrature's).
    h_cov_sandwich : ndarray, shape (d, d)
        The sandwich ``H^-1 J H^-1`` at the mode (module notes; not the
        reported interval's).
    h_reported, h_cov_reported : ndarray, shape (d,), (d, d)
        The reported posterior of the log widths: the curvature-adjusted
        likelihood, the calibration integrated out, times the prior
        (module notes); ``h_hat`` and ``h_cov`` without replicates.
    node_widths : ndarray, shape (K, d) [rad]
    log_weights : ndarray, shape (K,)
    """

    def __init__(self, post: Posterior, widths=("star_tracker",), *, log_sd=0.5, nodes=3,
                 iterations=4, step=0.1, replicates=1024, seed=0):
        widths = tuple(widths)
        for w in widths:
            if w not in WIDTHS:
                raise InputError("hyper_widths", w, f"unknown width; known: {', '.join(WIDTHS)}")
        if not widths:
            raise InputError("hyper_widths", [], "no width to marginalise")
        if not log_sd > 0:
            raise InputError("width_log_sd", log_sd, "must be positive")
        self.post, self.widths, self.log_sd = post, widths, float(log_sd)
        self.names, self.ndim = post.names, post.ndim
        self.sigma0 = np.array([getattr(post, f"sigma_{w}") for w in widths])
        if np.any(self.sigma0 <= 0):
            raise InputError("hyper_widths", list(widths), "a free width needs a positive prior median")
        self.theta_hat = post.mode()[0]
        self.h_hat, self.h_cov = self._laplace(int(iterations), float(step))
        self.h_cov_sandwich = self.h_cov
        self.h_reported, self.h_cov_reported = self.h_hat, self.h_cov
        if replicates:
            h_inv = np.linalg.inv(self.h_cov)
            j = self.score_covariance(int(replicates), np.random.default_rng(seed))
            self.h_cov_sandwich = self.h_cov @ j @ self.h_cov
            self.h_cov_sandwich = 0.5 * (self.h_cov_sandwich + self.h_cov_sandwich.T)
            self.score_ratio = np.diag(j) / np.diag(h_inv)  # J / H per width (1: Gaussian)
            self.h_reported, self.h_cov_reported = self._adjusted_posterior(j)
        x, w = np.polynomial.hermite.hermgauss(int(nodes))
        d = len(widths)
        root = np.linalg.cholesky(self.h_cov)
        grid = np.array(list(itertools.product(x, repeat=d)))  # (K, d)
        wgrid = np.prod(np.array(list(itertools.product(w, repeat=d))), axis=1)
        h = self.h_hat + np.sqrt(2.0) * grid @ root.T
        # w_k / pi^(d/2) is the N(h_hat, Sigma) measure; divide by that density
        # (the Gaussian's exponent at h_k is -|grid_k|^2)
        log_norm = -0.5 * d * np.log(2 * np.pi) - np.sum(np.log(np.diag(root)))
        self.node_widths = self.sigma0 * np.exp(h)
        self.nodes = [self._at(s) for s in self.node_widths]
        self.log_weights = np.array([
            np.log(wk) - 0.5 * d * np.log(np.pi) + self._log_hprior(hk) - (log_norm - np.sum(g * g))
            - 0.5 * node.noise.logdet()
            for wk, hk, g, node in zip(wgrid, h, grid, self.nodes)])

    # ------------------------------------------------------------------
    def _at(self, sigma) -> Posterior:
        return self.post.with_widths(**{f"sigma_{w}": s for w, s in zip(self.widths, sigma)})

    def _log_hprior(self, h) -> float:
        return float(-0.5 * np.sum(h * h) / self.log_sd**2)

    def log_evidence_h(self, h, theta=None) -> float:
        """``log p(h) + log p(d | theta, h)`` (default ``theta``: the mode),
        up to a constant."""
        theta = self.theta_hat if theta is None else theta
        node = self._at(self.sigma0 * np.exp(np.asarray(h, dtype=float)))
        return float(self._log_hprior(np.asarray(h)) + node.log_likelihood(np.asarray(theta)[None])[0]
                     - 0.5 * node.noise.logdet())

    def _laplace(self, iterations, step):
        """Mode (Nelder-Mead: the log-evidence is not concave far from
        its ridge) and the finite-difference Hessian there."""
        from scipy.optimize import minimize

        d = len(self.widths)
        res = minimize(lambda h: -self.log_evidence_h(h), np.zeros(d), method="Nelder-Mead",
                       options=dict(xatol=1e-3, fatol=1e-3, maxfev=60 * d * int(iterations),
                                    initial_simplex=np.vstack([np.zeros(d), 0.3 * np.eye(d)])))
        h = res.x
        f0 = -res.fun
        eye = np.eye(d) * step
        fp = np.array([self.log_evidence_h(h + e) for e in eye])
        fm = np.array([self.log_evidence_h(h - e) for e in eye])
        hess = np.diag((fp - 2 * f0 + fm) / step**2)
        for i, j in itertools.combinations(range(d), 2):
            fpp = self.log_evidence_h(h + eye[i] + eye[j])
            fmm = self.log_evidence_h(h - eye[i] - eye[j])
            hess[i, j] = hess[j, i] = (fpp - fp[i] - fp[j] + 2 * f0 - fm[i] - fm[j] + fmm) / (2 * step**2)
        w, v = np.linalg.eigh(-hess)
        if np.any(w <= 0):
            raise np.linalg.LinAlgError("the widths' marginal likelihood is not concave at its mode")
        return h, (v / w) @ v.T

    def calibration_marginal_gradient(self, step=0.05) -> np.ndarray:
        """Gradient at ``h_hat`` of what integrating the calibration out adds
        to the widths' log-evidence, shape (d,): in the Laplace
        approximation ``log p(theta_h) + log p(d | theta_h, h) + logdet
        Sigma_theta(h) / 2 - log p(theta_hat) - log p(d | theta_hat, h)``,
        ``theta_h`` and ``Sigma_theta(h)`` the calibration's mode and
        covariance at the widths ``h`` (:meth:`Posterior.mode` from
        ``theta_hat``); central differences of ``step`` in log width."""
        def added(h):
            node = self._at(self.sigma0 * np.exp(h))
            x, cov = node.mode(self.theta_hat)
            both = np.vstack([x, self.theta_hat])
            lp = node.log_prior(both) + node.log_likelihood(both)
            return float(lp[0] - lp[1] + 0.5 * np.linalg.slogdet(cov)[1])

        return np.array([(added(self.h_hat + e) - added(self.h_hat - e)) / (2 * step)
                         for e in np.eye(len(self.widths)) * step])

    def _adjusted_posterior(self, j):
        """The widths' reported posterior (module notes): the log-evidence
        with the calibration integrated out, its likelihood's curvature
        adjusted to ``H_l J^-1 H_l``, times the prior; Gaussian, one Newton
        step from ``h_hat``. Returns its mean (d,) and covariance (d, d)."""
        hess = np.linalg.inv(self.h_cov)  # H, the prior's 1 / s^2 included
        h_marg = self.h_hat + self.h_cov @ self.calibration_marginal_gradient()
        prior = np.eye(len(self.widths)) / self.log_sd**2
        h_lik = hess - prior
        # the likelihood ~ N(m, H_l^-1) with H_l m = H h_marg; adjusted: N(m, A^-1)
        adjusted = h_lik @ np.linalg.solve(j, h_lik)
        cov = np.linalg.inv(adjusted + prior)
        cov = 0.5 * (cov + cov.T)
        return cov @ (h_lik @ np.linalg.solve(j, hess @ h_marg)), cov

    # ------------------------------------------------------------------
    def log_likelihood(self, params):
        """``log sum_k w_k exp(-r^T Pi_k r / 2)``, shape (W,), up to a constant."""
        post = self.post
        r_psi, profile, _ = post.model(params)
        r_psi = r_psi - post._shift[0]
        base = profile - post.blur  # the stand-in's profile without any node's blur
        terms = []
        for lw, node in zip(self.log_weights, self.nodes):
            r_amp = None
            if node.use_amplitudes:
                r_amp = node.obs.amp - node.peak_amplitudes[node.groups] * (base + node.blur) - node._shift[1]
            terms.append(lw - 0.5 * node.noise.quad(r_psi, r_amp))
        return logsumexp(np.stack(terms), axis=0)

    def log_prior(self, params):
        return self.post.log_prior(params)


    def laplace(self):
        """The mixture of the nodes' Laplace approximations: mean (ndim,)
        and covariance (ndim, ndim) [arcsec, arcsec^2] of the calibration."""
        modes, covs, logw = [], [], []
        for lw, node in zip(self.log_weights, self.nodes):
            x, cov = node.mode(self.theta_hat)
            lp = node.log_prior(x[None])[0] + node.log_likelihood(x[None])[0]
            modes.append(x)
            covs.append(cov)
            logw.append(lw + lp + 0.5 * np.linalg.slogdet(cov)[1])
        p = np.exp(np.array(logw) - logsumexp(logw))
        modes = np.array(modes)
        mean = p @ modes
        dev = modes - mean
        cov = np.einsum("k,kij->ij", p, np.array(covs)) + (dev * p[:, None]).T @ dev
        return mean, cov

    # ------------------------------------------------------------------
    def replicate_residuals(self, rng, size: int, *, node=None):
        """Replicates of the residuals at ``(theta_hat, h_hat)``, drawn with
        the ring errors' exact quadratic effect on the amplitudes (module
        notes; the third and higher orders left out).

        ``node``: the posterior at ``h_hat``, when already built.

        Returns
        -------
        node : Posterior
            The posterior at ``h_hat``.
        d_psi, d_amp : ndarray, shape (size, N)
            Phase [rad] and amplitude [K] errors about that node's model
            (its blur, ``E deta^2``, subtracted; the amplitude's None
            without amplitudes).
        """
        node = self._at(self.sigma0 * np.exp(self.h_hat)) if node is None else node
        obs, n = node.obs, len(node.obs.ring)
        d_psi = rng.standard_normal((size, n)) * obs.phase_err
        d_amp = rng.standard_normal((size, n)) * obs.amp_err if node.use_amplitudes else None
        peak = node.peak_amplitudes[node.groups] if node.use_amplitudes else None
        if node.responses is not None:
            j_psi, j_eta, prior_var, nutation = node.responses
            rings, r = np.unique(obs.ring, return_inverse=True)
            z = np.empty((size, len(rings), len(prior_var)))
            st = ~nutation
            z[:, :, st] = rng.standard_normal((size, len(rings), int(st.sum()))) * np.sqrt(prior_var[st])
            if nutation.any():  # a tilt of fixed amplitude towards a random direction
                amp = np.sqrt(2.0 * prior_var[nutation][0])
                phi = rng.uniform(0.0, 2.0 * np.pi, (size, len(rings)))
                z[:, :, nutation] = amp * np.stack([np.cos(phi), np.sin(phi)], axis=2)
            total = prior_var.copy()
            if node.star_tracker_corr is not None:  # the AR(1) part, over the ring numbers
                sd, length = node.star_tracker_corr
                rho = np.exp(-np.diff(rings) / length)
                c = rng.standard_normal((size, len(rings), int(st.sum()))) * sd
                for i in range(1, len(rings)):
                    c[:, i] = rho[i - 1] * c[:, i - 1] + np.sqrt(1.0 - rho[i - 1]**2) * c[:, i]
                z[:, :, st] += c
                total[st] += sd**2
            zd = z[:, r]  # (size, N, m)
            d_psi += np.einsum("nm,snm->sn", j_psi, zd)
            if d_amp is not None:
                deta = np.einsum("nm,snm->sn", j_eta, zd)
                e_deta2 = j_eta**2 @ total
                d_amp += peak * (node.expansion.s1 * deta + 0.5 * node.expansion.s2 * (deta**2 - e_deta2))
        if node.ring_gain > 0 and d_amp is not None:
            rings, r = np.unique(obs.ring, return_inverse=True)
            d_amp += rng.standard_normal((size, len(rings)))[:, r] * node.ring_gain * peak * node.expansion.s0
        bn = node.beam_nuisances
        if bn is not None:
            y = rng.standard_normal((size, len(bn.var))) * np.sqrt(bn.var)
            d_psi += np.asarray(bn.e_psi @ y.T).T
            if d_amp is not None:
                d_amp += np.asarray(bn.e_amp @ y.T).T
        return node, d_psi, d_amp

    @staticmethod
    def _quad_at(at, node, d_psi, d_amp):
        """``r^T Pi r`` at the node ``at`` of errors ``d`` about ``node``'s
        model: the residuals there differ by the blur's and the prior
        means' shift between the two."""
        r_psi = d_psi + (node._shift[0] - at._shift[0])
        r_amp = None
        if d_amp is not None:
            r_amp = d_amp + node.peak_amplitudes[node.groups] * (node.blur - at.blur) + (
                node._shift[1] - at._shift[1])
        return at.noise.quad(r_psi, r_amp)

    def score_covariance(self, replicates: int, rng, *, step=0.02, draws=None,
                         chunk=128) -> np.ndarray:
        """``J``: the covariance of the log-likelihood's score in ``h``
        over replicates of the data, shape (d, d); central differences of
        ``-r^T Pi_h r / 2`` (the log-determinant, the same for every
        replicate, left out).

        Parameters
        ----------
        replicates : int
        rng : numpy.random.Generator
        step : float
            Finite-difference step in log width.
        draws : (d_psi, d_amp), optional
            The replicates' errors about the model at ``(theta_hat,
            h_hat)``, each (replicates, N); default
            :meth:`replicate_residuals`'s (the exact quadratic effect). The
            model's own Gaussian, ``node.noise.draw``, gives ``J`` equal to
            the curvature on average (the test's control).
        chunk : int
            Replicates drawn at a time.
        """
        node = self._at(self.sigma0 * np.exp(self.h_hat))
        pairs = [tuple(self._at(self.sigma0 * np.exp(self.h_hat + sign * e)) for sign in (1, -1))
                 for e in np.eye(len(self.widths)) * step]
        scores = []
        for start in range(0, replicates, chunk):  # memory: chunk x N x (ring errors)
            size = min(chunk, replicates - start)
            if draws is None:
                _, d_psi, d_amp = self.replicate_residuals(rng, size, node=node)
            else:
                d_psi = draws[0][start:start + size]
                d_amp = None if draws[1] is None else draws[1][start:start + size]
            scores.append(np.array([-0.25 * (self._quad_at(at[0], node, d_psi, d_amp)
                                             - self._quad_at(at[1], node, d_psi, d_amp)) / step
                                    for at in pairs]))
        scores = np.concatenate(scores, axis=1)  # (d, replicates)
        return np.atleast_2d(np.cov(np.array(scores)))

    def width_summary(self, *, sandwich=True) -> dict:
        """``{width: (median, sd)}`` of each free width's posterior [arcsec]
        (log-normal: median ``sigma0 exp(h)``, sd of log; ``h_reported``
        and ``h_cov_reported``, or with ``sandwich=False`` the Laplace
        mode ``h_hat`` and curvature ``h_cov``)."""
        from planck_bayes.units import ARCSEC

        h, cov = (self.h_reported, self.h_cov_reported) if sandwich else (self.h_hat, self.h_cov)
        return {w: (float(s0 * np.exp(hw) / ARCSEC), float(np.sqrt(c)))
                for w, s0, hw, c in zip(self.widths, self.sigma0, h, np.diag(cov))}

    def width_posterior(self) -> dict:
        """Each free width's posterior as reported [arcsec]: ``{width:
        {"median", "mean", "sd", "low_68", "high_68", "sd_log", "sd_log_laplace",
        "method"}}`` of the log-normal of the reported posterior (the
        68 % interval central, ``median exp(-+sd_log)``)."""
        out = {}
        laplace = self.width_summary(sandwich=False)
        for w, (med, sd) in self.width_summary().items():
            out[w] = {"median": med, "mean": med * float(np.exp(0.5 * sd**2)),
                      "sd": med * float(np.sqrt(np.expm1(sd**2)) * np.exp(0.5 * sd**2)),
                      "low_68": med * float(np.exp(-sd)), "high_68": med * float(np.exp(sd)),
                      "sd_log": sd, "sd_log_laplace": laplace[w][1],
                      "method": "adjusted" if self.h_cov_reported is not self.h_cov else "laplace"}
        return out
