"""The Laplace posterior of a whole focal plane's crossings, block-sparse,
and the globals' posterior with every offset marginalised.

A crossing depends on the six globals, on its own detector's offsets
``(dx, dy)`` and on the linear nuisances the noise operator marginalises
(:class:`~planck_bayes.bayes.noise.RingNoise`): its pass's attitude
errors (the ring nuisances, with their second-order columns) and its
(detector, transit) group's peak amplitude. With the nuisances ``n`` held
explicitly, the Gauss-Newton system of the posterior is sparse::

    minimise  |W^1/2 (r + J dp - K n)|^2 + (p + dp)^T Lambda (p + dp) + n^T P^-1 n

``W`` the white weights, ``J`` the residuals' Jacobian (six dense
columns; two columns a crossing for its detector's offsets), ``K`` the
nuisances' responses, ``P`` their prior variances (the groups' flat). Its
Schur complement over ``n`` is the dense posterior's ``J^T Pi J +
Lambda`` exactly (``Pi`` the noise operator: the nuisances marginalised
in another order). The unknowns are split into

* local blocks, one per detector: its two offsets and its groups'
  amplitudes (a few unknowns; block-diagonal);
* the border: the passes' nuisances, the six globals and three auxiliary
  unknowns that carry the gauge prior (``[[H, U], [U^T, -I]]`` has Schur
  complement ``H + U U^T``, ``U`` the gauge rows over its sd).

The local blocks are inverted at once; the border's Schur complement
``S = E - X^T A^-1 X`` is dense, of the border's size (six per pass with
attitude errors, plus nine): never the offsets' ``2 D x 2 D``. The
covariance of the globals is ``S^-1``'s; each detector's 2 x 2 block is
``A_d^-1 + Y_d S^-1 Y_d^T`` (``Y = A^-1 X``).

:class:`MarginalCrossings` is :class:`~planck_bayes.bayes.posterior.marginal.MarginalOffsets`'
method on this system: for each walker's globals the offsets' conditional
mode by Gauss-Newton from their conditional mean under the Laplace
approximation (the gradient at each step's own point, the Laplace
Hessian without the globals as the metric), and ``log p(theta) = log p0(theta) - chi2 / 2 + b^T H^-1 b / 2``
there (the offsets' Jacobian by differentiating the stand-in's series,
:func:`own_offset_slopes`; ``Pi r`` by :class:`NuisanceProjection`, the
nuisances of the sparse system, not the noise operator's dense block of a
transit's groups). :class:`PolynomialMarginal` stands in for it: a
polynomial in the whitened globals fitted to its log p near the mode, for
emcee at a cost that does not grow with the crossings. What is not modelled: a non-linear drift, the correlated star
tracker, the beams' nuisances, a ring gain (refused).
"""

from __future__ import annotations

import numpy as np
import scipy.linalg
from scipy import sparse

__all__ = ["SparseLaplace", "LaplaceFactors", "MarginalCrossings", "NuisanceProjection",
           "PolynomialMarginal", "own_offset_slopes"]

#: Crossing-evaluations of the residuals per chunk of parameter vectors:
#: the series' (N, 14, W) products stay near 2e8 bytes.
CHUNK_ELEMENTS = 2**21

#: The noise operator's keywords this module reproduces.
_SUPPORTED = {"j_psi", "j_amp", "prior_var", "groups", "profile", "group_block"}


def _chunked(f, post, params):
    """``f(post, params)`` in chunks of rows of at most
    :data:`CHUNK_ELEMENTS` crossing-evaluations (one row at least)."""
    rows = max(1, CHUNK_ELEMENTS // max(len(post.obs), 1))
    parts = [f(post, params[a:a + rows]) for a in range(0, len(params), rows)]
    return tuple(np.concatenate(v) for v in zip(*parts))


def _residuals(post, params):
    """``post.residuals(params)``, chunked (:func:`_chunked`)."""
    return _chunked(lambda p, x: p.residuals(x), post, params)


def own_offset_slopes(post, params):
    """d(phase residual, amplitude residual) / d(dx, dy) of each crossing's
    own detector at ``params`` (W, ndim) [arcsec], from the stand-in's
    series differentiated (the phase and the ordinate are quadratics in
    the local variables, the rolled position linear in the offsets) and
    the profile's series differentiated (the exact profile's central
    difference beyond its range): (W, 2, N) each, per arcsec; zero for
    the crossings of detectors not sampled.

    Raises
    ------
    ValueError
        A stand-in without a crossing series (the ring posterior's).
    """
    from planck_bayes.bayes.model.crossing_surrogate import _PAIRS
    from planck_bayes.bayes.model.surrogate import PROFILE_RANGE
    from planck_bayes.units import ARCSEC

    e = post.expansion
    if not hasattr(e, "series"):
        raise ValueError("own_offset_slopes needs a crossing posterior's stand-in")
    theta, offsets = post.split(params)
    v = e._local(theta, offsets)  # (N, 4, W)
    c = e.series.coef  # (N, 2, 14)
    grad = c[:, :, :4, None] + 2.0 * c[:, :, 4:8, None] * v[:, None]  # (N, 2, 4, W)
    for k, (i, j) in enumerate(_PAIRS):
        grad[:, :, i] += c[:, :, 8 + k, None] * v[:, None, j]
        grad[:, :, j] += c[:, :, 8 + k, None] * v[:, None, i]
    rho = e.values(theta)[2].T  # (N, W)
    cr, sr = np.cos(rho)[:, None], np.sin(rho)[:, None]
    d_dx = grad[:, :, 2] * cr - grad[:, :, 3] * sr  # (N, 2, W): (phase, ordinate)
    d_dy = grad[:, :, 2] * sr + grad[:, :, 3] * cr
    # the ordinate itself, for the profile's slope
    eta = e._eta0[:, None] + e.series.evaluate(v)[:, 1]  # (N, W)
    de = eta - e.eta_ref[:, None]
    slope = e.s1[:, None] + e.s2[:, None] * de + 0.5 * e.s3[:, None] * de**2
    far = np.abs(de) > PROFILE_RANGE
    if np.any(far):
        rows = np.nonzero(far)[0]
        h = 1e-3 * ARCSEC
        slope[far] = (e.exact_profile(eta[far] + h, rows) - e.exact_profile(eta[far] - h, rows)) / (2 * h)
    scale = -post.peak_amplitudes[post.groups][:, None] * slope  # d r_amp / d eta
    own = np.isin(post.obs.det, post.sampled)[:, None]
    j_psi = np.stack([-d_dx[:, 0] * own, -d_dy[:, 0] * own], axis=1)  # (N, 2, W)
    j_amp = np.stack([scale * d_dx[:, 1] * own, scale * d_dy[:, 1] * own], axis=1)
    return j_psi.transpose(2, 1, 0) * ARCSEC, j_amp.transpose(2, 1, 0) * ARCSEC


class SparseLaplace:
    """The posterior's mode and Laplace covariance with all the sampled
    detectors' offsets free, by the block-sparse system of the module notes.

    Parameters
    ----------
    post : Posterior
        Usually a :class:`~planck_bayes.bayes.posterior.crossing_density.CrossingPosterior`
        with every detector sampled; amplitudes used, the six globals of
        the linear drift.
    step : float
        Central-difference step of the Jacobian [arcsec] (:meth:`Posterior.mode`'s).

    Raises
    ------
    ValueError
        A noise model or parameters this module does not reproduce.
    """

    def __init__(self, post, *, step: float = 0.01):
        if post.n_globals != 6:
            raise ValueError("a non-linear drift is not supported by the sparse Laplace")
        if not post.use_amplitudes:
            raise ValueError("the sparse Laplace needs the amplitudes (use_amplitudes=True)")
        ring, phase_var, amp_var, kw = post._noise_terms(post.peak_amplitudes)
        extra = set(kw) - _SUPPORTED
        if extra:
            raise ValueError(f"noise terms not supported by the sparse Laplace: {sorted(extra)}")
        self.post, self.step = post, float(step)
        obs = post.obs
        self.n = len(obs)
        self._w = np.concatenate([1.0 / phase_var, 1.0 / amp_var])  # (2N,)
        d_sampled = len(post.sampled)
        slot = np.full(len(obs.focal_plane), -1)
        slot[post.sampled] = np.arange(d_sampled)
        self._slot = slot[obs.det]  # (N,) the crossing's detector's slot, -1 unsampled
        groups = np.asarray(kw["groups"])
        n_groups = int(groups.max()) + 1
        rings, r = np.unique(ring, return_inverse=True)
        j_psi, j_amp = kw.get("j_psi"), kw.get("j_amp")
        m = 0 if j_psi is None else j_psi.shape[1]
        gauge = post.gauge
        # unknowns: offsets (2 D), groups (G) | rings' nuisances (m R), globals (6), gauge (3)
        self.n_off, self.n_loc = 2 * d_sampled, 2 * d_sampled + n_groups
        self.n_ring = m * len(rings)
        self.i_glob = self.n_loc + self.n_ring + np.arange(6)
        self.n_aux = 0 if gauge is None else 3
        self.n_unknowns = self.n_loc + self.n_ring + 6 + self.n_aux
        self._groups, self._r, self._m = groups, r, m
        self._j_psi, self._j_amp = j_psi, j_amp
        self._profile = np.asarray(kw["profile"], dtype=float)
        # the local blocks: each group's detector (a group is one detector's)
        group_det = np.zeros(n_groups, dtype=np.int64)
        group_det[groups] = obs.det
        own = slot[group_det]
        block = np.concatenate([np.repeat(np.arange(d_sampled), 2),
                                np.where(own >= 0, own, d_sampled + group_det)]).astype(np.int64)
        _, self._block = np.unique(block, return_inverse=True)
        pri = post.priors
        prior = np.zeros(self.n_unknowns)
        prior[:self.n_off] = 1.0 / pri.offset_sd_arcsec**2
        if m:
            prior[self.n_loc:self.n_loc + self.n_ring] = np.tile(1.0 / kw["prior_var"], len(rings))
        prior[self.i_glob] = 1.0 / pri.global_sd_arcsec**2
        prior[self.n_loc + self.n_ring + 6:] = -1.0  # the gauge's auxiliary unknowns
        self._prior = prior
        self._u = None if gauge is None else gauge.T / pri.gauge_sd_arcsec  # (2 D, 3)
        self.factor = None

    # ------------------------------------------------------------------
    def _jacobian(self, p):
        """Residuals (2, N) at ``p`` [arcsec], their Jacobian in the
        globals (2, 6, N) and in each crossing's own detector's offsets
        (2, 2, N): the offsets of every detector moved at once, each
        crossing depending on its own detector's only."""
        h, nd = self.step, self.post.ndim
        kick = np.zeros((16, nd))
        for k in range(6):
            kick[2 * k, k], kick[2 * k + 1, k] = h, -h
        kick[12, 6::2], kick[13, 6::2] = h, -h
        kick[14, 7::2], kick[15, 7::2] = h, -h
        r_psi, r_amp = _residuals(self.post, np.concatenate([p[None], p + kick]))
        r = np.stack([r_psi, r_amp])  # (2, 17, N)
        diff = (r[:, 1::2] - r[:, 2::2]) / (2 * h)  # (2, 8, N)
        return r[:, 0], diff[:, :6], diff[:, 6:]

    def _design(self, j_glob, j_off):
        """The sparse design matrix (2N, unknowns): the linearised
        residuals are ``r + D z``."""
        n, rows, cols, vals = self.n, [], [], []
        obs_rows = np.arange(2 * n)
        for k in range(6):
            rows.append(obs_rows)
            cols.append(np.full(2 * n, self.i_glob[k]))
            vals.append(np.concatenate([j_glob[0, k], j_glob[1, k]]))
        own = np.flatnonzero(self._slot >= 0)
        for c in range(2):
            for o in range(2):
                rows.append(o * n + own)
                cols.append(2 * self._slot[own] + c)
                vals.append(j_off[o, c, own])
        rows.append(n + np.arange(n))
        cols.append(self.n_off + self._groups)
        vals.append(-self._profile)
        for k in range(self._m):
            col = self.n_loc + self._r * self._m + k
            for o, j in enumerate((self._j_psi, self._j_amp)):
                rows.append(o * n + np.arange(n))
                cols.append(col)
                vals.append(-j[:, k])
        return sparse.csr_matrix((np.concatenate(vals), (np.concatenate(rows),
                                                         np.concatenate(cols))),
                                 shape=(2 * n, self.n_unknowns))

    def nuisance_columns(self):
        """The nuisances' columns of the design, sparse (2N, G + m R): each
        group's peak amplitude (``-S`` on its amplitudes' rows), then each
        pass's attitude errors (``-J`` on its crossings' rows); constant."""
        n, g = self.n, self.n_off
        rows = [n + np.arange(n)]
        cols = [self._groups]
        vals = [-self._profile]
        for k in range(self._m):
            for o, j in enumerate((self._j_psi, self._j_amp)):
                rows.append(o * n + np.arange(n))
                cols.append(self.n_loc - g + self._r * self._m + k)
                vals.append(-j[:, k])
        return sparse.csr_matrix((np.concatenate(vals), (np.concatenate(rows),
                                                         np.concatenate(cols))),
                                 shape=(2 * n, self.n_loc - g + self.n_ring))

    def _hessian(self, design):
        """``D^T W D`` plus the priors, and the gauge's coupling."""
        h = (design.T @ sparse.diags(self._w) @ design).tocsr()
        h = h + sparse.diags(self._prior)
        if self._u is not None:
            a = self.n_unknowns - 3
            coupling = sparse.vstack([sparse.csr_matrix(self._u),
                                      sparse.csr_matrix((self.n_unknowns - self.n_off, 3))])
            c = sparse.hstack([sparse.csr_matrix((self.n_unknowns, a)), coupling]).tocsr()
            h = h + c + c.T
        return h.tocsr()

    def _factorise(self, h, border):
        """The local blocks' inverse (sparse), ``Y = A^-1 X`` and the LU of
        the Schur complement over the border unknowns ``border`` (indices)."""
        n_loc = self.n_loc
        a = h[:n_loc, :n_loc].tocoo()
        b = self._block
        sizes = np.bincount(b)
        k = int(sizes.max())
        order = np.argsort(b, kind="stable")
        start = np.concatenate([[0], np.cumsum(sizes)[:-1]])
        pos = np.empty(n_loc, dtype=np.int64)
        pos[order] = np.arange(n_loc) - start[b[order]]
        inside = np.arange(k)[None] < sizes[:, None]  # (B, k)
        blocks = np.zeros((len(sizes), k, k))
        blocks[:, np.arange(k), np.arange(k)] = np.where(inside, 0.0, 1.0)  # padding: identity
        np.add.at(blocks, (b[a.row], pos[a.row], pos[a.col]), a.data)
        inv = np.linalg.inv(blocks)
        loc_of = np.full((len(sizes), k), -1)
        loc_of[b, pos] = np.arange(n_loc)
        q, i, j = np.nonzero(inside[:, :, None] & inside[:, None, :])
        a_inv = sparse.csr_matrix((inv[q, i, j], (loc_of[q, i], loc_of[q, j])),
                                  shape=(n_loc, n_loc))
        x = h[:n_loc][:, border].tocsc()
        y = (a_inv @ x).tocsc()
        # S formed from the sparse difference and factorised in place: the
        # border's one dense matrix held once
        s = (h[border][:, border] - x.T @ y).toarray()
        return _Factor(a_inv, y, scipy.linalg.lu_factor(s, overwrite_a=True, check_finite=False))

    def build(self, p):
        """The system at ``p`` [arcsec]: residuals, design and factors."""
        r, j_glob, j_off = self._jacobian(np.asarray(p, dtype=float))
        design = self._design(j_glob, j_off)
        self.h = h = self._hessian(design)
        border = np.arange(self.n_loc, self.n_unknowns)
        return r, design, h, self._factorise(h, border)

    def _rhs(self, p, r, design):
        """Minus the gradient of the joint objective at ``p`` with the
        nuisances at zero (the auxiliary rows: ``-U^T dx``)."""
        g = -(design.T @ (self._w * np.concatenate(r)))
        g[self.i_glob] -= p[:6] / self.post.priors.global_sd_arcsec**2
        g[:self.n_off] -= p[6:] / self.post.priors.offset_sd_arcsec**2
        if self._u is not None:
            g[self.n_unknowns - 3:] = -self._u.T @ p[6:]
        return g

    def _params(self, z):
        """The parameters' part of unknowns ``z`` (..., unknowns), in the
        posterior's order (globals, then (dx, dy) pairs)."""
        return np.concatenate([z[..., self.i_glob], z[..., :self.n_off]], axis=-1)

    def mode(self, start=None, *, iterations: int = 4):
        """The mode by Gauss-Newton on the sparse system, as
        :meth:`Posterior.mode` (its step halved while the log posterior
        drops), and the Laplace factors there.

        Returns
        -------
        x : ndarray, shape (ndim,) [arcsec]
        laplace : LaplaceFactors
            The covariance's pieces (:meth:`LaplaceFactors.globals_covariance`,
            :meth:`LaplaceFactors.offsets_covariance`, :meth:`LaplaceFactors.covariance`).
        """
        post = self.post
        x = post.reference_params.copy() if start is None else np.array(start, dtype=float)
        if x.shape != (post.ndim,):
            raise ValueError(f"start must have {post.ndim} parameters, got shape {x.shape}")
        f = None
        for _ in range(int(iterations)):
            r, design, _, factor = self.build(x)
            dx = self._params(factor.solve(self._rhs(x, r, design)[None])[0])
            f = post(x) if f is None else f
            for _ in range(30):
                f_new = post(x + dx)
                if f_new >= f - 1e-6:
                    break
                dx = 0.5 * dx
            x, f = x + dx, f_new
        self.factor, self.x = factor, x
        return x, LaplaceFactors(self, factor)


class MarginalCrossings:
    """The globals' posterior with every sampled detector's offsets
    marginalised (module notes), vectorised over walkers. Each walker's
    offsets start at their conditional mean under the Laplace
    approximation (linear in the globals), then ``1 + refine``
    Gauss-Newton steps.

    Parameters
    ----------
    laplace : SparseLaplace
        After :meth:`SparseLaplace.mode`: its mode and covariance give
        each walker's start, its Hessian there (the globals left out) the
        metric.
    refine : int
        Gauss-Newton refinements after the first step
        (:class:`~planck_bayes.bayes.posterior.marginal.MarginalOffsets`').
        The metric being the mode's, the steps converge linearly. On
        tests/test_crossing_laplace.py's case (4 detectors), against eight
        refinements: none, log p within 2.3e-7 nat at 1 sd of the globals,
        2.9e-6 at 2 sd; one, 6e-10 at 2 sd. On benchmarks/bench_scale.py's
        4500 detectors over 3 days (11628 crossings), against six, log p
        less its mean over 32 directions at 1 and 2 sd: none, 2.0e-4 and
        5.3e-4 nat; one, 5.2e-5 and 5.3e-5; two, 2.5e-5 and 1.5e-5
        (MarginalOffsets' default, two, 1.3e-2 at 2 sd on its case). ``benchmarks/bench_scale.py`` prints
        the default's difference from two refinements.
    slopes : {"series", "differences"}
        The offsets' Jacobian at each step's point: the stand-in's series
        differentiated (:func:`own_offset_slopes`: one evaluation of the
        residuals and one of the slopes a step) or central differences
        (four more evaluations; the two agree to 1e-10 of the slopes,
        tests/test_crossing_laplace.py).


    Call it with globals (W, 6) [arcsec]; it returns log p (W,), up to a
    constant: ``-chi2 / 2`` at Gauss-Newton's predicted minimum, or, where
    that prediction is below the chi-square reached at the last step's
    point by more than 1 (far from the mode, where it can run below zero
    and log p would grow without bound), the chi-square reached (one more
    evaluation of the residuals a call).
    """

    def __init__(self, laplace: SparseLaplace, *, refine: int = 1, slopes: str = "series"):
        if laplace.factor is None:
            raise ValueError("call laplace.mode() first: the metric is its Hessian at the mode")
        if slopes not in ("series", "differences"):
            raise ValueError(f"slopes must be 'series' or 'differences', got {slopes!r}")
        self.slopes = slopes

        self.lap, self.post, self.refine = laplace, laplace.post, int(refine)
        self.ndim, self.names = 6, list(self.post.names[:6])
        lap = laplace
        glob = set(lap.i_glob.tolist())
        border = np.array([i for i in range(lap.n_loc, lap.n_unknowns) if i not in glob])
        self._factor = lap._factorise(lap.h, border)
        self._n_sub = lap.n_loc + len(border)
        self._aux = slice(self._n_sub - lap.n_aux, self._n_sub)
        own = lap._slot >= 0
        self._select = sparse.csr_matrix((np.ones(own.sum()), (np.flatnonzero(own),
                                                               lap._slot[own])),
                                         shape=(lap.n, lap.n_off // 2))
        # the offsets' conditional mean given the globals under the Laplace
        # approximation, linear in them: each walker's start
        e = np.zeros((6, lap.n_unknowns))
        e[np.arange(6), lap.i_glob] = 1.0
        cross = lap.factor.solve(e)  # (6, unknowns): the globals' columns of the covariance
        self._slope = np.linalg.solve(cross[:, lap.i_glob], cross[:, :lap.n_off])  # (6, 2 D)
        self._x = lap.x
        self._pi = NuisanceProjection(lap)

    def _point(self, theta, delta):
        """At offsets ``delta`` (W, 2 D): ``b`` (minus the gradient of
        ``chi2 / 2`` in the offsets), the Gauss-Newton step ``H^-1 b`` and
        ``chi2``."""
        lap, post = self.lap, self.post
        w, h = len(theta), lap.step
        params = np.concatenate([theta, delta], axis=1)
        if self.slopes == "series":
            r_psi, r_amp = _residuals(post, params)
            j_psi, j_amp = _chunked(own_offset_slopes, post, params)
        else:
            kick = np.zeros((4, post.ndim))
            kick[0, 6::2], kick[1, 6::2], kick[2, 7::2], kick[3, 7::2] = h, -h, h, -h
            every = np.concatenate([params[:, None], params[:, None] + kick], axis=1)
            r_psi, r_amp = _residuals(post, every.reshape(5 * w, -1))
            r_psi, r_amp = r_psi.reshape(w, 5, -1), r_amp.reshape(w, 5, -1)
            j_psi = (r_psi[:, 1::2] - r_psi[:, 2::2]) / (2 * h)  # (W, 2, N)
            j_amp = (r_amp[:, 1::2] - r_amp[:, 2::2]) / (2 * h)
            r_psi, r_amp = r_psi[:, 0], r_amp[:, 0]
        u_psi, u_amp = self._pi.apply(r_psi, r_amp)
        grad = np.empty_like(delta)
        for c in range(2):  # d chi2/2 / d(dx | dy) of each detector
            grad[:, c::2] = (u_psi * j_psi[:, c] + u_amp * j_amp[:, c]) @ self._select
        grad += delta / post.priors.offset_sd_arcsec**2
        rhs = np.zeros((w, self._n_sub))
        rhs[:, :lap.n_off] = -grad
        chi2 = (np.sum(r_psi * u_psi, 1) + np.sum(r_amp * u_amp, 1)
                + np.sum(delta**2, 1) / post.priors.offset_sd_arcsec**2)
        b = -grad
        if lap._u is not None:
            ud = delta @ lap._u  # (W, 3)
            rhs[:, self._aux] = -ud
            b = b - ud @ lap._u.T
            chi2 = chi2 + np.sum(ud**2, 1)
        bad = ~np.all(np.isfinite(rhs), axis=1)  # far outside the stand-in's range
        rhs[bad] = 0.0
        step = self._factor.solve(rhs)[:, :lap.n_off]
        chi2[bad] = np.inf
        return b, step, chi2

    def _chi2(self, theta, delta):
        """``chi2`` (:meth:`_point`'s) at offsets ``delta``, evaluated."""
        post = self.post
        r_psi, r_amp = _residuals(post, np.concatenate([theta, delta], axis=1))
        u_psi, u_amp = self._pi.apply(r_psi, r_amp)
        chi2 = (np.sum(r_psi * u_psi, 1) + np.sum(r_amp * u_amp, 1)
                + np.sum(delta**2, 1) / post.priors.offset_sd_arcsec**2)
        if self.lap._u is not None:
            chi2 = chi2 + np.sum((delta @ self.lap._u) ** 2, 1)
        return np.where(np.isfinite(chi2), chi2, np.inf)

    def conditional(self, theta):
        """The offsets' conditional mode given each row of ``theta``
        [arcsec], (W, 2 D), and ``b``, the step and ``chi2`` at the last
        point evaluated."""
        theta = np.atleast_2d(np.asarray(theta, dtype=float))
        delta = self._x[6:] + (theta - self._x[:6]) @ self._slope
        for _ in range(1 + self.refine):
            b, step, chi2 = self._point(theta, delta)
            delta = delta + step
        return delta, b, step, chi2

    def __call__(self, theta):
        theta = np.atleast_2d(np.asarray(theta, dtype=float))
        with np.errstate(all="ignore"):
            delta, b, step, chi2 = self.conditional(theta)
            predicted = chi2 - np.sum(b * step, 1)  # Gauss-Newton's minimum
            # where the last step's model mispredicts the chi-square it
            # reaches by more than 1 (far from the mode, where the metric
            # is not the Hessian and the prediction can run below zero),
            # the chi-square reached, an upper bound of the minimum
            reached = self._chi2(theta, delta)
            chi2 = np.where(reached - predicted > 1.0, reached, predicted)
            lp = -0.5 * np.sum((theta / self.post.priors.global_sd_arcsec) ** 2, 1) - 0.5 * chi2
        return np.where(np.isfinite(lp), lp, -np.inf)


def _monomial_plan(n_var, degree):
    """Each monomial of degree <= ``degree`` in ``n_var`` variables as
    (parent, variable): the monomial is its parent's (an earlier one)
    times that variable; the first, 1, has parent -1. Graded order, each
    degree's monomials by non-decreasing variable indices."""
    plan, last = [(-1, -1)], {0: -1}  # last variable of each monomial
    previous = [0]
    for _ in range(degree):
        current = []
        for parent in previous:
            for v in range(max(last[parent], 0), n_var):
                last[len(plan)] = v
                current.append(len(plan))
                plan.append((parent, v))
        previous = current
    return plan


def _monomials(u, plan):
    """The monomials of ``plan`` (:func:`_monomial_plan`) at ``u`` (W, n), (W, M)."""
    out = np.empty((len(u), len(plan)))
    out[:, 0] = 1.0
    for k, (parent, v) in enumerate(plan[1:], start=1):
        np.multiply(out[:, parent], u[:, v], out=out[:, k])
    return out


class PolynomialMarginal:
    """A stand-in of the globals' marginal log p: a polynomial in the
    whitened globals fitted to a reference marginal (:class:`MarginalCrossings`)
    near its mode, whose cost does not depend on the crossings.

    With ``u = L^-1 (theta - centre)`` (``L L^T`` the globals' Laplace
    covariance), the reference's log p is evaluated at ``n_design``
    points within ``|u| <= radius`` (directions uniform on the sphere, the
    radius uniform in ``[0, radius]``, and the centre), and a polynomial of
    ``degree`` in ``u`` (210 monomials at degree 4 in six globals) fitted
    to them by least squares. A call evaluates the polynomial where
    ``|u| <= radius``; beyond, where the fit is not held to anything, the
    polynomial at the point's projection on the sphere less ``(|u|^2 -
    radius^2) / 2``, the Laplace approximation's fall continued (a
    Gaussian in six dimensions has ``P(|u| > 5) = 3.7e-4``: the tail there
    is the Laplace's, not the reference's). This is an approximation of
    the reference: its error against the reference is measured by
    :meth:`error` at points not in the design.

    Parameters
    ----------
    reference : callable
        log p of globals (W, 6) [arcsec] -> (W,), e.g. :class:`MarginalCrossings`.
    centre : array_like, shape (6,) [arcsec]
        The globals' mode.
    covariance : array_like, shape (6, 6) [arcsec^2]
        Their Laplace covariance (:meth:`LaplaceFactors.globals_covariance`).
    degree : int
        The polynomial's degree (at least 2).
    radius : float
        The fit's reach in whitened globals (sd).
    n_design : int, optional
        Design points; default three times the monomials.
    seed : int
        Seed of the design's Generator.
    chunk : int
        Design points a call of the reference.

    Raises
    ------
    ValueError
        A degree below 2, fewer design points than monomials, a covariance
        not positive definite, or a reference not finite at a design point.
    """

    def __init__(self, reference, centre, covariance, *, degree: int = 4, radius: float = 5.0,
                 n_design: int | None = None, seed: int = 0, chunk: int = 64):
        centre = np.asarray(centre, dtype=float)
        n = len(centre)
        if int(degree) < 2:
            raise ValueError(f"degree must be at least 2, got {degree}")
        self._plan = _monomial_plan(n, int(degree))
        n_terms = len(self._plan)
        n_design = 3 * n_terms if n_design is None else int(n_design)
        if n_design < n_terms:
            raise ValueError(f"{n_design} design points for {n_terms} monomials")
        self.reference, self.centre, self.radius = reference, centre, float(radius)
        self.ndim, self.names = n, list(getattr(reference, "names", [])) or None
        self._l = np.linalg.cholesky(np.asarray(covariance, dtype=float))
        self._l_inv = np.linalg.inv(self._l)
        rng = np.random.default_rng(seed)
        u = rng.standard_normal((n_design - 1, n))
        radii = self.radius * rng.uniform(size=(n_design - 1, 1))
        u *= radii / np.linalg.norm(u, axis=1)[:, None]
        u = np.concatenate([np.zeros((1, n)), u])
        theta = self.theta(u)
        y = np.concatenate([np.asarray(reference(theta[a:a + chunk]), dtype=float)
                            for a in range(0, n_design, chunk)])
        if not np.all(np.isfinite(y)):
            raise ValueError("the reference's log p is not finite at a design point")
        self._y0 = y[0]
        a = _monomials(u, self._plan)
        self.coef, *_ = np.linalg.lstsq(a, y - self._y0, rcond=None)
        fit = a @ self.coef
        #: The fit's largest residual at the design points [nat].
        self.design_error = float(np.max(np.abs(fit - (y - self._y0))))
        self.n_design, self.n_terms = n_design, n_terms

    def theta(self, u):
        """Globals [arcsec] (W, 6) of whitened globals ``u`` (W, 6)."""
        return self.centre + np.asarray(u, dtype=float) @ self._l.T

    def whitened(self, theta):
        """Whitened globals ``u`` (W, 6) of globals ``theta`` [arcsec] (W, 6)."""
        return (np.asarray(theta, dtype=float) - self.centre) @ self._l_inv.T

    def __call__(self, theta):
        theta = np.atleast_2d(np.asarray(theta, dtype=float))
        u = self.whitened(theta)
        r2 = np.sum(u * u, axis=1)
        far = r2 > self.radius**2
        tail = np.zeros(len(u))
        if np.any(far):
            u = u.copy()
            u[far] *= self.radius / np.sqrt(r2[far])[:, None]
            tail[far] = 0.5 * (r2[far] - self.radius**2)
        lp = self._y0 + _monomials(u, self._plan) @ self.coef - tail
        return np.where(np.isfinite(lp), lp, -np.inf)

    def error(self, radii=(1.0, 2.0, 3.0), *, n: int = 32, seed: int = 1):
        """The fit against the reference at ``n`` random directions at each
        whitened radius (not the design's points): the largest difference of
        log p, each less its value at the centre [nat], one per radius."""
        rng = np.random.default_rng(seed)
        out = []
        top = self.reference(self.centre[None])[0] - self(self.centre[None])[0]
        for k in radii:
            u = rng.standard_normal((n, self.ndim))
            u *= k / np.linalg.norm(u, axis=1)[:, None]
            theta = self.theta(u)
            out.append(float(np.max(np.abs(self.reference(theta) - self(theta) - top))))
        return np.array(out)


class NuisanceProjection:
    """``Pi r``, the noise operator's projection
    (:meth:`~planck_bayes.bayes.posterior.density.Posterior.apply_pi`),
    through the sparse system's nuisances: ``Pi r = W (r + K a)`` with
    ``a = -(K^T W K + P)^-1 K^T W r`` the nuisances' conditional minimum
    (``K`` :meth:`SparseLaplace.nuisance_columns`, ``P`` their prior
    precision, zero for the groups' flat amplitudes). The groups' block of
    ``K^T W K`` is diagonal (a crossing is in one group); its Schur
    complement over the passes' attitude errors is dense, ``m R`` square,
    factorised once. The noise operator marginalises the passes first,
    which leaves the groups of a transit one dense block (``G`` square, a
    ``G^2`` product a walker); here a walker costs the ``K`` products and
    one ``(m R)^2`` solve.

    Parameters
    ----------
    laplace : SparseLaplace
    """

    def __init__(self, laplace: SparseLaplace):
        lap = laplace
        self.n, self._w = lap.n, lap._w
        k = lap.nuisance_columns().tocsc()
        self._k, self._kt = k.tocsr(), k.T.tocsr()
        n_g = k.shape[1] - lap.n_ring
        self.n_groups = n_g
        kwk = (k.T @ sparse.diags(self._w) @ k).tocsr()
        d = kwk.diagonal()[:n_g]
        if np.any(d <= 0):
            raise ValueError("a group without weight in the amplitudes")
        self._d_inv = 1.0 / d
        self._schur = None
        if lap.n_ring:
            b = kwk[:n_g, n_g:].toarray()  # (G, m R)
            e = kwk[n_g:, n_g:].toarray() + np.diag(lap._prior[lap.n_loc:lap.n_loc + lap.n_ring])
            self._b = sparse.csr_matrix(b)
            s = e - b.T @ (self._d_inv[:, None] * b)
            self._schur = scipy.linalg.cho_factor(0.5 * (s + s.T), lower=True)

    def nuisances(self, r):
        """The nuisances' conditional minimum ``a`` (W, G + m R) for
        stacked residuals ``r`` (W, 2N) (phases, then amplitudes)."""
        g = (self._kt @ (self._w * r).T)  # (G + m R, W)
        n_g = self.n_groups
        y = self._d_inv[:, None] * g[:n_g]
        if self._schur is None:
            return -y.T
        z = scipy.linalg.cho_solve(self._schur, g[n_g:] - self._b.T @ y)
        return -np.concatenate([y - self._d_inv[:, None] * (self._b @ z), z]).T

    def apply(self, r_psi, r_amp):
        """``Pi r`` of (W, N) phase and amplitude residuals: (u_psi, u_amp)."""
        r = np.concatenate([r_psi, r_amp], axis=1)
        u = self._w * (r + (self._k @ self.nuisances(r).T).T)
        return u[:, :self.n], u[:, self.n:]


class _Factor:
    """``A^-1`` (sparse), ``Y = A^-1 X`` (sparse) and the LU of ``S``."""

    def __init__(self, a_inv, y, lu):
        self.a_inv, self.y, self.lu = a_inv, y, lu
        self.n_loc, self.n_border = a_inv.shape[0], len(lu[1])

    def solve(self, g):
        """``H^-1 g`` for right-hand sides ``g`` (W, unknowns)."""
        g_l, g_b = g[:, :self.n_loc], g[:, self.n_loc:]
        z_b = scipy.linalg.lu_solve(self.lu, (g_b - (self.y.T @ g_l.T).T).T).T
        z_l = (self.a_inv @ g_l.T).T - (self.y @ z_b.T).T
        return np.concatenate([z_l, z_b], axis=1)


class LaplaceFactors:
    """The Laplace covariance of a :class:`SparseLaplace`, by pieces."""

    def __init__(self, laplace, factor):
        self._lap, self._f = laplace, factor

    def globals_covariance(self):
        """The six globals' covariance [arcsec^2], (6, 6): ``S^-1``'s block."""
        lap = self._lap
        g = lap.i_glob - lap.n_loc
        e = np.zeros((self._f.n_border, 6))
        e[g, np.arange(6)] = 1.0
        return scipy.linalg.lu_solve(self._f.lu, e)[g]

    def offsets_covariance(self, *, chunk: int = 1024):
        """Each sampled detector's 2 x 2 covariance of (dx, dy) [arcsec^2],
        (D, 2, 2): ``A_d^-1 + Y_d S^-1 Y_d^T``, in chunks of detectors."""
        f, n_off = self._f, self._lap.n_off
        a_inv = f.a_inv[:n_off][:, :n_off].toarray() if n_off <= 2 * chunk else None
        out = np.empty((n_off // 2, 2, 2))
        for a in range(0, n_off, 2 * chunk):
            rows = np.arange(a, min(a + 2 * chunk, n_off))
            y = f.y[rows].toarray()  # (k, border)
            z = scipy.linalg.lu_solve(f.lu, y.T, trans=1).T  # (S^-T y^T)^T = y S^-1
            yy = z.reshape(-1, 2, z.shape[1]) @ y.reshape(-1, 2, y.shape[1]).transpose(0, 2, 1)
            blk = f.a_inv[rows][:, rows].toarray() if a_inv is None else a_inv[rows][:, rows]
            idx = np.arange(len(rows) // 2)
            diag = np.stack([blk[2 * idx, 2 * idx], blk[2 * idx, 2 * idx + 1],
                             blk[2 * idx + 1, 2 * idx], blk[2 * idx + 1, 2 * idx + 1]],
                            axis=1).reshape(-1, 2, 2)
            out[a // 2:a // 2 + len(idx)] = diag + yy
        return out

    def covariance(self, index):
        """The covariance [arcsec^2] of the parameters ``index`` (posterior
        order), (k, k), by ``k`` solves (a small subset, or a small case's all)."""
        lap = self._lap
        index = np.asarray(index, dtype=np.int64)
        unknown = np.where(index < 6, lap.i_glob[np.minimum(index, 5)], index - 6)
        e = np.zeros((len(index), lap.n_unknowns))
        e[np.arange(len(index)), unknown] = 1.0
        return self._f.solve(e)[:, unknown]
