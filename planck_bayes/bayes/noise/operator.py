"""The ring-noise operator: the covariance of the residuals with the ring
errors and the groups' amplitudes marginalised, factorised once and
applied many times (as celerite2's ``GaussianProcess.compute`` then
``apply_inverse``).

The residuals are the phases and the amplitudes of N detections. Their
covariance is

    C = N + J P J^T,

``N`` the white noise (diagonal), ``J`` the residuals' responses to ``m``
nuisances per ring and ``P`` their prior variances (diagonal): the ring
blocks are independent, and each is inverted by the Woodbury identity
through the Cholesky factor of ``M = P^-1 + J^T N^-1 J`` (m x m per ring).

The peak amplitude of each group (detector, transit) enters the amplitude
residuals linearly through its profile ``S`` and has a flat prior; it is
projected out:

    Pi = C^-1 - C^-1 S (S^T C^-1 S)^-1 S^T C^-1,

with ``S^T C^-1 S`` block-diagonal over transits (groups of different
transits share no ring).

Further linear nuisances ``y`` with Gaussian priors ``y ~ N(0, V)``
(for example each detector's beam parameters, which span all its transits)
enter the residuals as ``E y`` and are marginalised jointly with the
amplitudes: with ``K = [S, E]`` and ``G = K^T C^-1 K + diag(0, V^-1)``,
``Pi = C^-1 - C^-1 K G^-1 K^T C^-1``, solved through the transit blocks
and the Schur complement of the ``E`` block. ``-r^T Pi r / 2 - logdet / 2`` is the marginal
log-likelihood up to a constant. The second-order effect of the ring
errors on the amplitudes enters as more ring nuisances
(:func:`second_order_columns`).

A slowly correlated part of some ring nuisances (the star tracker's
AR(1) error over rings, ``ar1=``) couples the ring blocks: its ``k``
components per ring are more latent variables with the responses of the
columns they share, and an AR(1) prior across rings, correlation
``exp(-|dring| / length)``, whose precision is tridiagonal. The latent
precision ``Q = P^-1 + J^T N^-1 J`` is then block-tridiagonal over rings;
the white nuisances are eliminated ring by ring, and the correlated
components' Schur complement, banded (bandwidth ``k`` in ring-major
order), is factorised by a banded Cholesky
(:func:`scipy.linalg.cholesky_banded`): the cost stays linear in the
number of rings. Where consecutive observed rings are so far apart that
their correlation is below 1e-16 (and no amplitude group spans the gap),
the chain is cut there: the independent segments are factorised one by
one and the amplitudes' blocks follow the segments.
"""

from __future__ import annotations

import numpy as np
from scipy import sparse
from scipy.linalg import cho_solve_banded, cholesky_banded
from scipy.linalg.lapack import dtbtrs

__all__ = ["RingNoise", "second_order_columns"]


class RingNoise:
    """``C`` and ``Pi`` of the module notes, built once.

    Parameters
    ----------
    ring : ndarray of int, shape (N,)
        Ring of each detection (any labels).
    phase_var : ndarray, shape (N,) [rad^2]
        White-noise variance of the phases.
    amp_var : ndarray, shape (N,) [K^2], optional
        White-noise variance of the amplitudes; None: phases only.
    j_psi, j_amp : ndarray, shape (N, m), optional
        Responses of the phase and amplitude residuals to the ring
        nuisances; None: no ring nuisances (C = N).
    prior_var : ndarray, shape (m,)
        Prior variances of the ring nuisances.
    groups : ndarray of int, shape (N,), optional
        Amplitude group of each detection, ``0 .. G - 1``; None: no
        amplitude projection.
    profile : ndarray, shape (N,)
        Each detection's response to its group's peak amplitude (``S``).
    group_block : ndarray of int, shape (G,)
        Block (transit) of each group: groups of different blocks share no ring.
    extra_psi, extra_amp : array_like or sparse matrix, shape (N, Q), optional
        Responses of the phase and amplitude residuals to ``Q`` linear
        nuisances with Gaussian priors (either may be None: no response).
    extra_var : ndarray, shape (Q,)
        Their prior variances.
    ar1 : tuple (columns, var, length), optional
        A correlated part of the ring nuisances ``columns`` (indices into
        the columns of ``j_psi``): an AR(1) process over ring labels of
        stationary variance ``var`` and correlation length ``length``
        (in ring labels), on top of their white part (module notes).
        The ring labels must then be ring numbers.
    """

    def __init__(self, ring, phase_var, amp_var=None, *, j_psi=None, j_amp=None, prior_var=None,
                 groups=None, profile=None, group_block=None, extra_psi=None, extra_amp=None,
                 extra_var=None, ar1=None):
        self._rings, self._r = np.unique(np.asarray(ring), return_inverse=True)
        self.n = len(self._r)
        self._w_psi = 1.0 / np.asarray(phase_var, dtype=float)
        self.use_amplitudes = amp_var is not None
        self._w_a = None if amp_var is None else 1.0 / np.asarray(amp_var, dtype=float)
        self._white_logdet = -np.sum(np.log(self._w_psi))
        if self.use_amplitudes:
            self._white_logdet -= np.sum(np.log(self._w_a))
        self._linv = None
        self._segments = None
        if j_psi is not None:
            j_psi = np.asarray(j_psi, float)
            j_amp = None if j_amp is None else np.asarray(j_amp, float)
            if ar1 is not None:
                cols, var, length = ar1
                if not (var > 0 and length > 0):
                    raise ValueError("ar1: var and length must be positive")
                cols = np.asarray(cols, dtype=np.int64)
                j_psi = np.concatenate([j_psi, j_psi[:, cols]], axis=1)
                if j_amp is not None:
                    j_amp = np.concatenate([j_amp, j_amp[:, cols]], axis=1)
                span = None
                if groups is not None and self.use_amplitudes:
                    span = np.asarray(group_block)[np.asarray(groups)]
                self._ar1 = (len(cols), float(var), float(length))
                self._segments = self._ar1_segments(span)
            self._build_rings(j_psi, j_amp, np.asarray(prior_var, dtype=float))
        self._blocks = None
        if groups is not None and self.use_amplitudes:
            groups = np.asarray(groups)
            group_block = np.asarray(group_block)
            if self._segments is not None:  # the blocks follow the AR(1) segments
                group_block = np.zeros(len(group_block), dtype=np.int64)
                group_block[groups] = np.searchsorted(self._seg_start, self._r, side="right") - 1
            self._build_projection(groups, np.asarray(profile, dtype=float), group_block)
        self._extra = None
        if extra_var is not None:
            self._build_extra(extra_psi, extra_amp, np.asarray(extra_var, dtype=float))

    # -- construction --------------------------------------------------------
    def _ar1_segments(self, span):
        """Cut the AR(1) chain where consecutive rings' correlation is below
        1e-16 and no amplitude block (``span``: each detection's block, or
        None) spans the gap; returns the segments as (start, stop) ring
        indices and keeps the correlations of consecutive rings."""
        _, _, length = self._ar1
        n_r = len(self._rings)
        rho = np.exp(-np.diff(self._rings.astype(float)) / length)
        cut = rho < 1e-16
        if span is not None and n_r > 1:
            # a block's rings from its first to its last stay in one segment
            first = np.full(span.max() + 1, n_r, dtype=np.int64)
            last = np.full(span.max() + 1, -1, dtype=np.int64)
            np.minimum.at(first, span, self._r)
            np.maximum.at(last, span, self._r)
            ok = last >= 0
            cover = np.zeros(n_r, dtype=np.int64)
            np.add.at(cover, first[ok], 1)
            np.add.at(cover, last[ok], -1)
            cut &= np.cumsum(cover)[:-1] == 0
        rho = np.where(cut, 0.0, rho)
        self._rho = rho
        starts = np.concatenate([[0], np.nonzero(cut)[0] + 1])
        self._seg_start = starts
        return list(zip(starts, np.concatenate([starts[1:], [n_r]])))

    def _build_rings(self, j_psi, j_amp, prior_var):
        n_r, m, r = len(self._rings), j_psi.shape[1], self._r
        mat = np.zeros((n_r, m, m))
        np.add.at(mat, r, j_psi[:, :, None] * j_psi[:, None, :] * self._w_psi[:, None, None])
        if self.use_amplitudes:
            np.add.at(mat, r, j_amp[:, :, None] * j_amp[:, None, :] * self._w_a[:, None, None])
        m0 = len(prior_var)
        mat[:, np.arange(m0), np.arange(m0)] += 1.0 / prior_var
        self._m = m
        self._p_white = 1.0 / prior_var
        self._ring_logdets = None
        if self._segments is None:
            chol = np.linalg.cholesky(mat)
            # per ring: log det M_r + log det P (the determinant lemma's ring part)
            self._ring_logdets = (2.0 * np.sum(np.log(np.diagonal(chol, axis1=1, axis2=2)), axis=1)
                                  + np.sum(np.log(prior_var)))
            self._ring_logdet = float(np.sum(self._ring_logdets))
            self._linv = np.linalg.inv(chol)  # (n_r, m, m)
            self._minv = np.einsum("rki,rkj->rij", self._linv, self._linv)
        else:
            self._build_ar1(mat, prior_var)
        # sparse (ring x component, detection): b = P r sums each ring's
        # weighted residuals; Q maps ring nuisances to detections
        rows = (r[:, None] * m + np.arange(m)).ravel()
        cols = np.repeat(np.arange(self.n), m)
        shape = (n_r * m, self.n)
        self._p_psi = sparse.csr_matrix(((j_psi * self._w_psi[:, None]).ravel(), (rows, cols)), shape=shape)
        self._q_psi = sparse.csr_matrix((j_psi.ravel(), (cols, rows)), shape=shape[::-1])
        self._p_psi_t = self._p_psi.T.tocsr()
        for mat in (self._p_psi, self._q_psi, self._p_psi_t):
            mat.eliminate_zeros()  # the phases do not see the second-order columns
        if self.use_amplitudes:
            self._p_amp = sparse.csr_matrix(((j_amp * self._w_a[:, None]).ravel(), (rows, cols)),
                                            shape=shape)
            self._q_amp = sparse.csr_matrix((j_amp.ravel(), (cols, rows)), shape=shape[::-1])
            self._p_amp_t = self._p_amp.T.tocsr()
            self._kw_amp = j_amp * self._w_a[:, None]
        if self._segments is None:
            self._p_inv = np.tile(1.0 / prior_var, n_r)[:, None]
        else:
            self._p_inv = None  # the prior term u^T Q_prior u: see _prior_quad

    def _build_ar1(self, mat, prior_var):
        """The latent precision with the AR(1) prior, ``Q = [[A, B], [B^T,
        D]]`` per ring (``A`` the white nuisances, ``D`` the correlated
        components): ``A`` block-diagonal over rings, factorised ring by
        ring; the Schur complement ``S = D - B^T A^-1 B``, tridiagonal
        over rings (bandwidth ``k`` in ring-major order), factorised per
        segment by a banded Cholesky."""
        k, var, _ = self._ar1
        n_r, m = mat.shape[0], mat.shape[1]
        m0 = m - k
        rho = self._rho
        g = rho**2 / (1.0 - rho**2)  # (n_r - 1,)
        # AR(1) precision over the observed rings: diagonal and first off-diagonal
        diag = np.ones(n_r)
        diag[1:] += g
        diag[:-1] += g
        off = -rho / (1.0 - rho**2)
        for c in range(k):
            mat[:, m0 + c, m0 + c] += diag / var
        self._ar_diag, self._ar_off = diag / var, off / var
        chol_a = np.linalg.cholesky(mat[:, :m0, :m0])
        self._linv_a = np.linalg.inv(chol_a)  # (n_r, m0, m0)
        self._linv_a_t = np.ascontiguousarray(np.swapaxes(self._linv_a, 1, 2))
        b = mat[:, :m0, m0:]
        self._ainv_b = self._a_solve(b)  # (n_r, m0, k)
        self._ainv_b_t = np.ascontiguousarray(np.swapaxes(self._ainv_b, 1, 2))
        schur = mat[:, m0:, m0:] - np.swapaxes(b, 1, 2) @ self._ainv_b  # (n_r, k, k)
        u = k
        ab = np.zeros((u + 1, n_r * k))
        for i in range(k):
            for j in range(i, k):
                ab[u + i - j, np.arange(n_r) * k + j] = schur[:, i, j]
        for c in range(k):
            ab[0, np.arange(1, n_r) * k + c] = self._ar_off
        self._bands = []
        logdet = 2.0 * np.sum(np.log(np.diagonal(chol_a, axis1=1, axis2=2)))
        for a, z in self._segments:
            cb = cholesky_banded(ab[:, a * k:z * k], lower=False)
            logdet += 2.0 * np.sum(np.log(cb[u]))
            self._bands.append((a * k, z * k, cb))
        prior_logdet = n_r * np.sum(np.log(prior_var)) + k * (
            n_r * np.log(var) + np.sum(np.log1p(-rho**2)))
        self._ring_logdet = logdet + prior_logdet

    def _a_solve(self, x):
        """``A^-1 x`` ring by ring, (n_r, m0, W), as ``L^-T (L^-1 x)``."""
        return np.matmul(self._linv_a_t, np.matmul(self._linv_a, x))

    def _solve(self, b):
        """``Q^-1 b`` for (rings * m, W) ``b``: the ring blocks' ``M^-1``, or,
        with the AR(1) coupling, block elimination of the white nuisances
        and the Schur complement's banded factors."""
        w = b.shape[1]
        if self._segments is None:
            return np.matmul(self._minv, b.reshape(-1, self._m, w)).reshape(b.shape)
        k = self._ar1[0]
        m0 = self._m - k
        bb = b.reshape(-1, self._m, w)
        y = self._a_solve(bb[:, :m0])
        rc = (bb[:, m0:] - np.matmul(self._ainv_b_t, bb[:, :m0])).reshape(-1, w)
        xc = np.empty_like(rc)
        for a, z, cb in self._bands:
            xc[a:z] = cho_solve_banded((cb, False), rc[a:z])
        xc = xc.reshape(-1, k, w)
        out = np.empty_like(bb)
        out[:, :m0] = y - np.matmul(self._ainv_b, xc)
        out[:, m0:] = xc
        return out.reshape(b.shape)

    def _prior_quad(self, u):
        """``u^T Q_prior u`` for (rings * m, W) latent vectors, shape (W,)."""
        if self._segments is None:
            return np.sum(u * u * self._p_inv, axis=0)
        k, _, _ = self._ar1
        w = u.shape[1]
        uu = u.reshape(-1, self._m, w)
        m0 = self._m - k
        out = np.sum(uu[:, :m0] ** 2 * self._p_white[:, None], axis=(0, 1))
        c = uu[:, m0:]  # (n_r, k, W)
        out = out + np.sum(c * c * self._ar_diag[:, None, None], axis=(0, 1))
        out = out + 2.0 * np.sum(c[1:] * c[:-1] * self._ar_off[:, None, None], axis=(0, 1))
        return out

    def _build_projection(self, groups, s0, group_block):
        """Cholesky factors of ``S^T C^-1 S``, one block per transit."""
        self._g, self._s0 = groups, s0
        n_g = len(group_block)
        self.n_groups = n_g
        gram = np.bincount(groups, weights=self._w_a * s0 * s0, minlength=n_g)
        if self._linv is not None:
            v = np.einsum("nk,nlk->nl", self._kw_amp * s0[:, None], self._linv[self._r])
        blocks, logdet = [], 0.0
        if self._segments is not None:
            group_block = np.asarray(group_block)
        for b in np.unique(group_block):
            idx = np.nonzero(group_block == b)[0]
            block = np.diag(gram[idx])
            if self._segments is not None:
                # S_b^T N^-1 J Q^-1 J^T N^-1 S_b (the block's rows only are nonzero)
                det_in = np.nonzero(np.isin(groups, idx))[0]
                local = -np.ones(n_g, dtype=np.int64)
                local[idx] = np.arange(len(idx))
                x = np.zeros((len(self._rings) * self._m, len(idx)))
                rows = self._r[det_in][:, None] * self._m + np.arange(self._m)
                np.add.at(x, (rows, np.repeat(local[groups[det_in]][:, None], self._m, axis=1)),
                          self._kw_amp[det_in] * s0[det_in, None])
                block = block - x.T @ self._solve(x)
            elif self._linv is not None:
                local = -np.ones(n_g, dtype=np.int64)
                local[idx] = np.arange(len(idx))
                det_in = np.nonzero(np.isin(groups, idx))[0]
                for r in np.unique(self._r[det_in]):
                    members = det_in[self._r[det_in] == r]
                    gl = local[groups[members]]
                    vv = v[members]
                    np.add.at(block, (gl[:, None], gl[None, :]), -(vv @ vv.T))
            chol = np.linalg.cholesky(block)
            logdet += 2.0 * np.sum(np.log(np.diag(chol)))
            blocks.append((idx, np.linalg.inv(chol)))
        self._blocks = blocks
        self._gram_logdet = logdet
        # S^T as a (G, N) sparse matrix: the hot path's group sums in (N, W) layout
        self._s_mat = sparse.csr_matrix((s0, (groups, np.arange(len(groups)))),
                                        shape=(n_g, len(groups)))

    def _build_extra(self, e_psi, e_amp, var):
        """The Schur complement of the Gaussian-prior nuisances' block."""
        q = len(var)
        if np.any(var <= 0):
            raise ValueError("extra_var must be positive")
        e_psi = sparse.csr_matrix((self.n, q)) if e_psi is None else sparse.csr_matrix(e_psi)
        e_amp = None if not self.use_amplitudes else (
            sparse.csr_matrix((self.n, q)) if e_amp is None else sparse.csr_matrix(e_amp))
        f_psi = e_psi.T.toarray()
        f_amp = None if e_amp is None else e_amp.T.toarray()
        m_t = None
        if self._blocks is not None:
            # project the columns off the amplitudes first (E - S A^-1 S^T C^-1 E),
            # then form E'^T C^-1 E': the Schur complement D - B^T A^-1 B as a
            # difference of matrices loses all its digits where a nuisance is
            # nearly an amplitude (a width seen by detections near the peak
            # only) and the data fix both to 1e-10 of the prior
            u_amp = self._c_inv(f_psi, f_amp, phases=False)[1]
            m_t = self._block_solve(self._group_sums(u_amp))  # (Q, G)
            f_amp = f_amp - m_t[:, self._g] * self._s0
        u_psi, u_amp = self._c_inv(f_psi, f_amp)
        d = f_psi @ u_psi.T
        if f_amp is not None:
            d = d + f_amp @ u_amp.T
        # the data's part is positive semi-definite: clip the rounding's
        # negative eigenvalues, then add the prior's precision. Where it has
        # a Cholesky factor, what clipping would remove is within its
        # rounding (the factor is exact for a matrix within rounding of it):
        # the eigen-decomposition, a third of the cost, is left out there
        d = 0.5 * (d + d.T)
        try:
            np.linalg.cholesky(d)
        except np.linalg.LinAlgError:
            w, v = np.linalg.eigh(d)
            d = (v * np.clip(w, 0.0, None)) @ v.T
        d = d + np.diag(1.0 / var)
        d = 0.5 * (d + d.T)
        chol = np.linalg.cholesky(d)
        self._extra = (e_psi, e_amp, var, m_t, np.linalg.inv(chol))
        self._extra_logdet = 2.0 * np.sum(np.log(np.diag(chol))) + np.sum(np.log(var))

    @property
    def has_hot_path(self) -> bool:
        """True when :meth:`quad_whitened` applies: ring nuisances and amplitudes."""
        return self._blocks is not None and self._has_rings

    @property
    def _has_rings(self) -> bool:
        return self._linv is not None or self._segments is not None

    # -- the operator ----------------------------------------------------------
    def logdet(self) -> float:
        """``log det C + log det G + log det V``: the marginal likelihood's
        normalisation, ``-logdet / 2`` (with the flat amplitude prior's
        constant left out; ``G`` as in the module notes)."""
        out = self._white_logdet
        if self._has_rings:
            out += self._ring_logdet
        if self._blocks is not None:
            out += self._gram_logdet
        if self._extra is not None:
            out += self._extra_logdet
        return float(out)

    def apply_inverse(self, r_psi, r_amp=None, *, project=True):
        """``Pi r`` (``project``) or ``C^-1 r`` for (W, N) residuals.

        Returns
        -------
        u_psi : ndarray, shape (W, N)
        u_amp : ndarray, shape (W, N), or None without amplitudes
        """
        r_amp = r_amp if self.use_amplitudes else None
        u_psi, u_amp = self._c_inv(r_psi, r_amp)
        if project and (self._blocks is not None or self._extra is not None):
            f_psi, f_amp, _ = self._linear_fit(u_psi, u_amp)
            c_psi, c_amp = self._c_inv(f_psi, f_amp)
            u_psi = u_psi - c_psi
            u_amp = None if u_amp is None else u_amp - c_amp
        return u_psi, u_amp

    def quad(self, r_psi, r_amp=None):
        """``r^T Pi r`` for (W, N) residuals, shape (W,).

        The linear nuisances (the groups' amplitudes, the Gaussian-prior
        ones) at their generalised-least-squares values, then the ring
        nuisances' minimum: in general as a sum of positive terms, ``(r -
        J u)^T N^-1 (r - J u) + u^T P^-1 u`` at their conditional mean ``u =
        M^-1 J^T N^-1 r``; on the likelihood's hot path (ring nuisances and
        amplitudes) in closed form (:meth:`_quad_amplitudes`)."""
        r_amp = r_amp if self.use_amplitudes else None
        if self.has_hot_path:
            return self._quad_amplitudes(r_psi, r_amp)
        return self._quad_general(r_psi, r_amp)

    def _quad_general(self, r_psi, r_amp):
        """:meth:`quad` by the general operations: the linear nuisances'
        fit, then the sum of positive terms (:meth:`_stable_quad`). The
        reference the hot path is tested against."""
        penalty = 0.0
        if self._blocks is not None or self._extra is not None:
            f_psi, f_amp, penalty = self._linear_fit(*self._c_inv(r_psi, r_amp))
            r_psi = r_psi - f_psi
            r_amp = None if r_amp is None else r_amp - f_amp
        return self._stable_quad(r_psi, r_amp) + penalty

    def _quad_amplitudes(self, r_psi, r_amp):
        """:meth:`quad` with ring nuisances and amplitudes (and any
        Gaussian-prior nuisances), the likelihood's hot path: the residuals
        whitened and stacked (:meth:`whitening`), then :meth:`quad_whitened`."""
        n = self.n
        x = np.empty((2 * n, r_psi.shape[0]))
        np.multiply(r_psi.T, self._hot_operators()["root_w"][:n, None], out=x[:n])
        np.multiply(r_amp.T, self._hot["root_w"][n:, None], out=x[n:])
        return self.quad_whitened(x)

    def whitening(self):
        """``N^-1/2`` (2N,): what :meth:`quad_whitened` wants the phase
        residuals, then the amplitude residuals, multiplied by."""
        return self._hot_operators()["root_w"]

    def quad_whitened(self, x):
        """:meth:`quad` for residuals whitened by :meth:`whitening` and
        stacked, (2N, W): the phases' rows, then the amplitudes'
        (detections down, walkers across); overwrites ``x``. Needs ring
        nuisances and amplitudes.

        The stacked layout is the sparse products' own (no strided arrays
        enter the element-wise work), and each product with the whitened
        ring sums ``P = J^T N^-1/2``, their transpose and the whitened
        Gaussian-prior responses ``E`` is one sparse product.

        The linear nuisances (the groups' amplitudes, the Gaussian-prior
        ones) are fitted first and the chi-square is evaluated at that fit
        (``x' = x - S a - E y``), so an error ``d`` in the fit moves it by
        ``d^T H d`` only: ``M^-1`` may then be applied as one product, whose
        rounding is far below the likelihood's needs. The ring nuisances are
        then minimised in closed form, ``|x'|^2 - |L^-1 P x'|^2`` (``M = L
        L^T``): the terms are up to 1e5 times the result (the ring errors'
        signature in Jupiter's amplitudes), and the form agrees with the sum
        of positive terms ``|x' - Q z|^2 + z^T P^-1 z`` to 1e-6 in the
        chi-square across the posterior of the default and the real-beam
        missions (tests/test_noise.py), at half its cost; with the AR(1)
        coupling likewise, through the banded factor's half solve
        (:meth:`_inverse_quad`)."""
        if not self.has_hot_path:
            raise ValueError("quad_whitened needs ring nuisances and amplitudes")
        h = self._hot_operators()
        n, w = self.n, x.shape[1]
        b = h["p"] @ x
        penalty = 0.0
        if self._extra is None and self._segments is None:
            # with lb = L^-1 P x: S^T C^-1 r as S^T N^-1/2 x_amp - (L^-1 P S)^T
            # lb, and L^-1 P (x - S a) as lb - (L^-1 P S) a
            lb = np.matmul(self._linv, b.reshape(-1, self._m, w)).reshape(b.shape)
            su = h["sw"] @ x[n:]
            su -= h["lps_t"] @ lb
            a = self._block_solve_columns(su)  # (G, W)
            x[n:] -= h["s"] @ a
            lb -= h["lps"] @ a
            x *= x
            lb *= lb
            return h["ones_x"] @ x - h["ones"] @ lb  # |x'|^2 - |L^-1 P x'|^2
        mb = self._solve(b)
        if self._extra is None:
            # S^T C^-1 r as S^T N^-1/2 x_amp - (P S)^T M^-1 b, and
            # P (x - S a) as b - (P S) a
            su = h["sw"] @ x[n:]
            su -= h["ps_t"] @ mb
            a = self._block_solve_columns(su)  # (G, W)
            x[n:] -= h["s"] @ a
            b -= h["ps"] @ a
        else:
            # the Gaussian-prior nuisances jointly with the amplitudes (:meth:`_fit`)
            u = h["p_t"] @ mb
            np.subtract(x, u, out=u)  # N^1/2 C^-1 r
            su = h["sw"] @ u[n:]  # S^T C^-1 r, (G, W)
            a = self._block_solve_columns(su)
            _, _, var, _, linv = self._extra
            v = h["e_t"] @ u
            v -= h["m_t"] @ su
            y = linv.T @ (linv @ v)  # (Q, W)
            a -= h["m"] @ y
            x -= h["e"] @ y
            penalty = (1.0 / var) @ (y * y)
            x[n:] -= h["s"] @ a
            b = h["p"] @ x
        x *= x
        return h["ones_x"] @ x - self._inverse_quad(b) + penalty

    def _inverse_quad(self, b):
        """``b^T Q^-1 b`` for (rings * m, W) ``b``, shape (W,), by half
        solves: ``|L^-1 b|^2`` with the ring blocks' factors, or, with the
        AR(1) coupling, ``|L_A^-1 b_A|^2 + |U^-T (b_c - B^T A^-1 b_A)|^2``
        (``A = L_A L_A^T`` the white nuisances' blocks, ``U^T U`` the
        banded Schur complement of :meth:`_build_ar1`)."""
        w = b.shape[1]
        if self._segments is None:
            lb = np.matmul(self._linv, b.reshape(-1, self._m, w))
            lb *= lb
            return lb.reshape(-1, w).sum(axis=0)
        k = self._ar1[0]
        m0 = self._m - k
        bb = b.reshape(-1, self._m, w)
        la = np.matmul(self._linv_a, bb[:, :m0])
        rc = (bb[:, m0:] - np.matmul(self._ainv_b_t, bb[:, :m0])).reshape(-1, w)
        out = np.einsum("rkw,rkw->w", la, la)
        for a, z, cb in self._bands:
            y, info = dtbtrs(cb, rc[a:z], uplo="U", trans="T")
            if info != 0:
                raise np.linalg.LinAlgError(f"dtbtrs: info {info}")
            out += np.einsum("iw,iw->w", y, y)
        return out

    def _hot_operators(self) -> dict:
        """The whitened, stacked operators of :meth:`quad_whitened`, built once."""
        if getattr(self, "_hot", None) is None:
            root_w = np.sqrt(np.concatenate([self._w_psi, self._w_a]))
            sd = sparse.diags(1.0 / root_w)
            sd_amp = sparse.diags(1.0 / root_w[self.n:])
            hot = {"root_w": root_w, "ones_x": np.ones(2 * self.n)}
            hot["p"] = (sparse.hstack([self._p_psi, self._p_amp]) @ sd).tocsr()  # J^T N^-1/2
            hot["p_t"] = hot["p"].T.tocsr()
            s_w = self._s_mat @ sparse.diags(root_w[self.n:])  # S^T N_amp^-1/2
            hot["sw"] = s_w.tocsr()
            hot["s"] = s_w.T.tocsr()  # N_amp^-1/2 S: (N, G)
            hot["ps"] = (self._p_amp @ self._s_mat.T).tocsr()  # P_amp S: (rings * m, G)
            hot["ps_t"] = hot["ps"].T.tocsr()
            hot["ones"] = np.ones(hot["p"].shape[0])
            if self._linv is not None:  # L^-1 P_amp S, L the ring blocks' Cholesky factors
                m, n_r = self._m, len(self._rings)
                rows = np.repeat(np.arange(n_r * m), m)
                cols = (np.arange(n_r)[:, None, None] * m + np.arange(m)[None, None, :]
                        + np.zeros((1, m, 1), dtype=np.int64)).ravel()
                linv = sparse.csr_matrix((self._linv.ravel(), (rows, cols)), shape=(n_r * m,) * 2)
                hot["lps"] = (linv @ hot["ps"]).tocsr()
                hot["lps"].eliminate_zeros()
                hot["lps_t"] = hot["lps"].T.tocsr()
            if self._extra is not None:
                e_psi, e_amp = self._extra[:2]
                hot["e"] = (sparse.diags(root_w) @ sparse.vstack([e_psi, e_amp])).tocsr()
                hot["e_t"] = hot["e"].T.tocsr()
                # the coupling of the Gaussian-prior nuisances to the
                # amplitudes lives within the transits that see each
                # detector: 9 in 10 of its entries are exact zeros
                hot["m_t"] = sparse.csr_matrix(self._extra[3])  # (Q, G)
                hot["m"] = hot["m_t"].T.tocsr()
            self._hot = hot
        return self._hot

    def _stable_quad(self, r_psi, r_amp):
        """``r^T C^-1 r`` as a sum of positive terms."""
        if not self._has_rings:
            chi2 = np.sum(r_psi**2 * self._w_psi, axis=1)
            if r_amp is not None:
                chi2 = chi2 + np.sum(r_amp**2 * self._w_a, axis=1)
            return chi2
        u = self._ring_means(r_psi, r_amp)
        e_psi = r_psi - (self._q_psi @ u).T
        chi2 = np.sum(e_psi**2 * self._w_psi, axis=1) + self._prior_quad(u)
        if r_amp is not None:
            e_amp = r_amp - (self._q_amp @ u).T
            chi2 = chi2 + np.sum(e_amp**2 * self._w_a, axis=1)
        return chi2

    def amplitude_fit(self, r_psi, r_amp):
        """The groups' peak amplitudes that best fit the residuals (jointly
        with the Gaussian-prior nuisances), shape (W, G) [K]."""
        return self._fit(*self._c_inv(r_psi, r_amp))[0]

    def linear_fit(self, r_psi, r_amp=None):
        """Both fits at once: the groups' amplitudes (W, G) or None, and the
        Gaussian-prior nuisances' conditional mean (W, Q) or None."""
        return self._fit(*self._c_inv(r_psi, r_amp if self.use_amplitudes else None))

    def nuisance_fit(self, r_psi, r_amp=None):
        """The Gaussian-prior nuisances' conditional mean given the
        residuals, shape (W, Q)."""
        return self._fit(*self._c_inv(r_psi, r_amp if self.use_amplitudes else None))[1]

    def _fit(self, u_psi, u_amp):
        """``G^-1 K^T u`` for ``u = C^-1 r``: the groups' part (W, G) or
        None, and the Gaussian-prior part (W, Q) or None."""
        a = None if self._blocks is None else self._block_solve(self._group_sums(u_amp))
        if self._extra is None:
            return a, None
        e_psi, e_amp, _, m_t, linv = self._extra
        v = (e_psi.T @ u_psi.T).T
        if e_amp is not None:
            v = v + (e_amp.T @ u_amp.T).T
        if a is not None:
            v = v - self._group_sums(u_amp) @ m_t.T
        y = (v @ linv.T) @ linv
        if a is not None:
            a = a - y @ m_t
        return a, y

    def _linear_fit(self, u_psi, u_amp):
        """The fitted linear nuisances' contribution to the residuals
        (phase, amplitude) and their prior penalty ``y^T V^-1 y``."""
        a, y = self._fit(u_psi, u_amp)
        f_psi = np.zeros_like(u_psi)
        f_amp = None if u_amp is None else np.zeros_like(u_amp)
        penalty = 0.0
        if a is not None:
            f_amp = f_amp + a[:, self._g] * self._s0
        if y is not None:
            e_psi, e_amp, var = self._extra[:3]
            f_psi = f_psi + (e_psi @ y.T).T
            if e_amp is not None:
                f_amp = f_amp + (e_amp @ y.T).T
            penalty = np.sum(y * y / var, axis=1)
        return f_psi, f_amp, penalty

    # -- per ring ---------------------------------------------------------------
    @property
    def rings(self) -> np.ndarray:
        """The ring labels, sorted: the columns of :meth:`ring_quad`."""
        return self._rings

    def ring_sizes(self) -> np.ndarray:
        """Detections per ring, shape (R,)."""
        return np.bincount(self._r, minlength=len(self._rings))

    def ring_logdet(self) -> np.ndarray:
        """``log det C_r`` of each ring block, shape (R,): the white noise
        of its detections plus (determinant lemma) ``log det M_r + log det P``."""
        self._check_ring_blocks()
        white = -np.log(self._w_psi)
        if self.use_amplitudes:
            white = white - np.log(self._w_a)
        out = np.bincount(self._r, weights=white, minlength=len(self._rings))
        if self._linv is not None:
            out = out + self._ring_logdets
        return out

    def shared_logdet(self) -> float:
        """What :meth:`logdet` holds beyond the ring blocks: ``log det G +
        log det V``, the linear nuisances' part (zero without them)."""
        return float(self.logdet() - np.sum(self.ring_logdet()))

    def n_flat(self) -> int:
        """Number of flat-prior nuisances (the groups' peak amplitudes)."""
        return 0 if self._blocks is None else int(self.n_groups)

    def ring_quad(self, r_psi, r_amp=None):
        """:meth:`quad` split by ring, for (W, N) residuals.

        The linear nuisances (the groups' amplitudes and the Gaussian-prior
        ones) are set to their conditional mean given all the residuals;
        the residuals left, ``e = r - K g``, are independent across rings
        under ``C``.

        Returns
        -------
        chi2 : ndarray, shape (W, R)
            ``e_r^T C_r^-1 e_r`` of each ring block (columns: :attr:`rings`).
        penalty : ndarray, shape (W,)
            The Gaussian-prior nuisances' ``y^T V^-1 y`` (zero without them).
            ``chi2.sum(1) + penalty`` is :meth:`quad`.
        """
        self._check_ring_blocks()
        r_amp = r_amp if self.use_amplitudes else None
        penalty = np.zeros(r_psi.shape[0])
        if self._blocks is not None or self._extra is not None:
            f_psi, f_amp, pen = self._linear_fit(*self._c_inv(r_psi, r_amp))
            r_psi = r_psi - f_psi
            r_amp = None if r_amp is None else r_amp - f_amp
            penalty = penalty + pen
        if self._linv is None:
            chi2 = self._ring_sums(r_psi**2 * self._w_psi)
            if r_amp is not None:
                chi2 = chi2 + self._ring_sums(r_amp**2 * self._w_a)
            return chi2, penalty
        u = self._ring_means(r_psi, r_amp)  # (R * m, W)
        e_psi = r_psi - (self._q_psi @ u).T
        chi2 = self._ring_sums(e_psi**2 * self._w_psi)
        if r_amp is not None:
            e_amp = r_amp - (self._q_amp @ u).T
            chi2 = chi2 + self._ring_sums(e_amp**2 * self._w_a)
        prior = (u * u * self._p_inv).reshape(len(self._rings), self._m, -1).sum(axis=1).T
        return chi2 + prior, penalty

    @property
    def coupled_rings(self) -> bool:
        """True when the AR(1) star tracker couples the rings: the
        likelihood has no per-ring terms then."""
        return self._segments is not None

    def _check_ring_blocks(self):
        if self.coupled_rings:
            raise ValueError("the per-ring terms are not defined when the correlated (AR(1)) "
                             "star tracker couples the rings")

    def _ring_sums(self, x):
        """Sums of (W, N) values over each ring's detections, (W, R)."""
        if getattr(self, "_ring_order", None) is None:
            order = np.argsort(self._r, kind="stable")
            starts = np.searchsorted(self._r[order], np.arange(len(self._rings)))
            self._ring_order = (None if np.all(order == np.arange(self.n)) else order, starts)
        order, starts = self._ring_order
        return np.add.reduceat(x if order is None else x[:, order], starts, axis=1)

    # -- pieces --------------------------------------------------------------
    def _ring_means(self, r_psi, r_amp):
        """``M^-1 J^T N^-1 r``, (rings * m, W)."""
        b = self._p_psi @ r_psi.T
        if r_amp is not None:
            b = b + self._p_amp @ r_amp.T
        return self._solve(b)

    def draw(self, rng, size: int):
        """``size`` draws of the detections' errors from ``C``: the white
        part, and the ring nuisances from their priors, mapped onto the
        detections (the linear nuisances -- the groups' amplitudes and the
        Gaussian-prior ones -- are not drawn: they are the data's own).

        Returns
        -------
        d_psi : ndarray, shape (size, N) [rad]
        d_amp : ndarray, shape (size, N) [K], or None (phases only)

        Raises
        ------
        ValueError
            Where the AR(1) star tracker couples the rings (not drawn here).
        """
        self._check_ring_blocks()
        d_psi = rng.standard_normal((size, self.n)) / np.sqrt(self._w_psi)
        d_amp = None
        if self.use_amplitudes:
            d_amp = rng.standard_normal((size, self.n)) / np.sqrt(self._w_a)
        if self._has_rings:
            z = rng.standard_normal((size, len(self._rings) * self._m))
            z = z * np.sqrt(np.tile(1.0 / self._p_white, len(self._rings)))
            d_psi = d_psi + (self._q_psi @ z.T).T
            if self.use_amplitudes:
                d_amp = d_amp + (self._q_amp @ z.T).T
        return d_psi, d_amp

    def linear_part(self, r_psi, r_amp=None):
        """The linear nuisances' fitted contribution to residuals ``r``
        (phase, amplitude; each (W, N), the amplitude None without
        amplitudes): ``K g`` with ``g`` their conditional mean."""
        f_psi, f_amp, _ = self._linear_fit(*self._c_inv(r_psi, r_amp if self.use_amplitudes
                                                         else None))
        return f_psi, f_amp

    def _c_inv(self, r_psi, r_amp, *, phases=True):
        """``C^-1 r`` for (W, N) residuals: (phases, amplitudes); the
        phases' None where not wanted (``phases=False``)."""
        u_psi = r_psi * self._w_psi if phases else None
        u_amp = None if r_amp is None else r_amp * self._w_a
        if self._has_rings:
            b = self._p_psi @ r_psi.T
            if r_amp is not None:
                b = b + self._p_amp @ r_amp.T
            w = r_psi.shape[0]
            if self._segments is None:
                # M^-1 b as L^-T (L^-1 b): the explicit M^-1 loses digits that
                # the cancellations in C^-1 r (terms 1e7 times the result) expose
                lb = np.matmul(self._linv, b.reshape(-1, self._m, w))
                mb = np.matmul(np.swapaxes(self._linv, 1, 2), lb).reshape(b.shape)
            else:  # the banded factors' triangular solves
                mb = self._solve(b)
            if phases:
                u_psi = u_psi - (self._p_psi_t @ mb).T
            if r_amp is not None:
                u_amp = u_amp - (self._p_amp_t @ mb).T
        return u_psi, u_amp

    def _group_sums(self, u_amp):
        """``S^T u`` for (W, N) amplitude vectors, (W, G)."""
        w, n_g = u_amp.shape[0], self.n_groups
        gi = (self._g + n_g * np.arange(w)[:, None]).ravel()
        return np.bincount(gi, weights=(u_amp * self._s0).ravel(), minlength=w * n_g).reshape(w, n_g)

    def _block_solve_columns(self, y):
        """:meth:`_block_solve` for (G, W) columns."""
        coef = np.zeros_like(y)
        for idx, linv in self._blocks:
            coef[idx] = linv.T @ (linv @ y[idx])
        return coef

    def _block_solve(self, y):
        """``(S^T C^-1 S)^-1 y`` for (W, G) rows, through the transit blocks."""
        coef = np.zeros_like(y)
        for idx, linv in self._blocks:
            coef[:, idx] = (y[:, idx] @ linv.T) @ linv
        return coef


def second_order_columns(j_eta, prior_var, nutation, weight, ring, n_rings, rank=1):
    """The second-order effect of the ring errors on the ordinate, as
    unit-variance ring nuisances.

    With ``z`` the ring errors in units of their sd, detection ``d`` of a
    ring sees ``deta_d = jh_d . z`` (``jh = j_eta sd``). Split ``jh_d`` into
    the ring's weighted mean ``jbar`` and the deviation ``dj_d``, written on
    the ring's ``rank`` principal directions ``e_k`` as ``t_dk``; then,
    with ``v = jbar . z`` and ``w_k = e_k . z``,

        deta_d^2 = v^2 + 2 sum_k t_dk v w_k + O(dj^2),

    the dropped terms being quadratic in the detections' spread of response
    over the ring (tests/test_noise.py measures their size against the
    amplitude noise). The features ``v^2`` and ``v w_k`` are quadratic forms
    ``z^T A z``; their covariance follows from the fourth moments of ``z``:
    Gaussian for the star tracker, and for the nutation -- a tilt of fixed
    amplitude towards a uniformly random direction, ``z = sqrt(2) (cos phi,
    sin phi)`` -- half the Gaussian fourth moments, so that

        cov(z^T A z, z^T B z) = 2 tr(A B)
                                - (tr A_nn tr B_nn + 2 tr(A_nn B_nn)) / 2

    (``_nn``: the nutation block). The features are uncorrelated with the
    first-order terms (odd moments vanish). Their covariance per ring,
    ``U diag(lam) U^T``, gives the columns ``features U sqrt(lam)``.

    Parameters
    ----------
    j_eta : ndarray, shape (N, m)
        d(ordinate)/d(ring error) per detection.
    prior_var : ndarray, shape (m,)
        Variances of the ring errors [rad^2].
    nutation : ndarray of bool, shape (m,)
        Which ring errors are the nutation's components.
    weight : ndarray, shape (N,)
        Importance of each detection's second-order term (its squared
        coefficient over its amplitude variance), for the ring's mean and
        principal directions.
    ring : ndarray of int, shape (N,)
        Ring index of each detection, in ``0 .. n_rings - 1``.

    Returns
    -------
    ndarray, shape (N, q)
        Each detection's ``deta^2`` response to ``q = 1 + rank``
        unit-variance nuisances of its ring [rad^2].
    """
    m = j_eta.shape[1]
    rank = min(rank, m)
    jh = j_eta * np.sqrt(prior_var)
    wsum = np.bincount(ring, weights=weight, minlength=n_rings)
    wsum = np.where(wsum > 0, wsum, 1.0)
    jbar = np.stack([np.bincount(ring, weights=weight * jh[:, k], minlength=n_rings)
                     for k in range(m)], axis=1) / wsum[:, None]
    dj = jh - jbar[ring]
    scatter = np.zeros((n_rings, m, m))
    np.add.at(scatter, ring, weight[:, None, None] * dj[:, :, None] * dj[:, None, :])
    e = np.linalg.eigh(scatter)[1][:, :, ::-1][:, :, :rank]  # (n_rings, m, rank)
    t = np.einsum("nk,nkl->nl", dj, e[ring])
    features = np.concatenate([np.ones((len(ring), 1)), 2.0 * t], axis=1)  # (N, q)
    a = [jbar[:, :, None] * jbar[:, None, :]]
    for k in range(rank):
        ev = e[:, :, k]
        a.append(0.5 * (jbar[:, :, None] * ev[:, None, :] + ev[:, :, None] * jbar[:, None, :]))
    a = np.stack(a, axis=1)  # (n_rings, q, m, m)
    cov = 2.0 * np.einsum("raij,rbji->rab", a, a)
    if nutation.any():
        ann = a[:, :, nutation][:, :, :, nutation]
        tr = np.einsum("raii->ra", ann)
        cov -= 0.5 * (tr[:, :, None] * tr[:, None, :] + 2.0 * np.einsum("raij,rbji->rab", ann, ann))
    lam, u = np.linalg.eigh(cov)
    root = u * np.sqrt(np.clip(lam, 0.0, None))[:, None, :]  # (n_rings, q, q)
    return np.einsum("nq,nqp->np", features, root[ring])
