"""The linear nuisances of the residuals: the groups' peak amplitudes (flat
prior, ``S``) and the Gaussian-prior nuisances (``E``, ``y ~ N(0, V)``),
marginalised jointly through ``G = K^T C^-1 K + diag(0, V^-1)``, ``K = [S,
E]``: the transit blocks of ``S^T C^-1 S`` and the Schur complement of the
``E`` block."""

import numpy as np
from scipy import sparse

__all__ = ["LinearNuisances", "group_blocks", "extra_schur"]


def group_blocks(groups, s0, w_a, group_block, z, gram):
    """``S^T C^-1 S`` transit block by transit block, as a list of
    (group indices, dense block): ``S^T N^-1 S`` less, with ring nuisances,
    the ring part ``gram(z[:, idx])`` of the ring factor (``z`` its image of
    ``S``, sparse (rings * m, G); None: white noise alone)."""
    n_g = len(group_block)
    diag = np.bincount(groups, weights=w_a * s0 * s0, minlength=n_g)
    z = None if z is None else sparse.csc_matrix(z)
    out = []
    for b in np.unique(group_block):
        idx = np.nonzero(group_block == b)[0]
        block = np.diag(diag[idx])
        if z is not None:
            block = block - gram(z[:, idx])
        out.append((idx, block))
    return out


def extra_schur(c_inv, k_groups, solve_groups, e_psi, e_amp):
    """The data's part of the Gaussian-prior nuisances' Schur complement,
    ``E'^T C^-1 E'`` with ``E' = E - S m`` and ``m = (S^T C^-1 S)^-1 S^T
    C^-1 E``: the columns are projected off the amplitudes first, since the
    difference ``D - B^T A^-1 B`` of matrices loses all its digits where a
    nuisance is nearly an amplitude (a width seen by detections near the
    peak only) and the data fix both to 1e-10 of the prior.

    Parameters
    ----------
    c_inv : callable
        ``C^-1 r`` for (W, N) residuals, ``c_inv(r_psi, r_amp, phases=...)``.
    k_groups : sparse matrix, shape (N, G), or None
        ``S`` (None: no amplitude groups).
    solve_groups : callable
        ``(S^T C^-1 S)^-1`` of (G, W) columns.
    e_psi, e_amp : sparse matrix, shape (N, Q)
        ``E`` (``e_amp`` None: phases only).

    Returns
    -------
    d : ndarray, shape (Q, Q)
    m_t : ndarray, shape (Q, G), or None
    """
    f_psi = e_psi.T.toarray()
    f_amp = None if e_amp is None else e_amp.T.toarray()
    m_t = None
    if k_groups is not None:
        u_amp = c_inv(f_psi, f_amp, phases=False)[1]
        m_t = solve_groups(k_groups.T @ u_amp.T).T  # (Q, G)
        f_amp = f_amp - (k_groups @ m_t.T).T
    u_psi, u_amp = c_inv(f_psi, f_amp)
    d = f_psi @ u_psi.T
    if f_amp is not None:
        d = d + f_amp @ u_amp.T
    return d, m_t


class LinearNuisances:
    """The factors of ``G`` and the fit ``g = G^-1 K^T C^-1 r``.

    Parameters
    ----------
    n_groups : int
        ``G``, the flat-prior amplitudes (0: none).
    blocks : list of (ndarray of int, ndarray)
        ``S^T C^-1 S`` block by block (:func:`group_blocks`), or None.
    extra : tuple (d, m_t, var), optional
        The Gaussian-prior nuisances: their data part ``E'^T C^-1 E'`` and
        coupling ``m_t`` (:func:`extra_schur`) and their prior variances.

    Raises
    ------
    numpy.linalg.LinAlgError
        Where a block of ``G`` is not positive definite.
    """

    def __init__(self, n_groups, blocks=None, extra=None):
        self.n_groups = n_groups
        self.logdet = 0.0
        self._blocks = None
        if blocks is not None:
            self._blocks = []
            for idx, block in blocks:
                chol = np.linalg.cholesky(block)
                self.logdet += 2.0 * np.sum(np.log(np.diag(chol)))
                self._blocks.append((idx, np.linalg.inv(chol)))
        self.var = self._m_t = None
        if extra is not None:
            self.add_extra(*extra)

    def add_extra(self, d, m_t, var):
        """Factorise the Gaussian-prior nuisances' block of ``G`` (``d``,
        ``m_t`` of :func:`extra_schur`, ``var`` their prior variances)."""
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
        self.var, self._linv = var, np.linalg.inv(chol)
        self.logdet += 2.0 * np.sum(np.log(np.diag(chol))) + np.sum(np.log(var))
        if m_t is not None:
            # the coupling lives within the transits that see each detector:
            # 9 in 10 of its entries are exact zeros
            self._m_t = sparse.csr_matrix(m_t)  # (Q, G)
            self._m = self._m_t.T.tocsr()

    @property
    def grouped(self) -> bool:
        """True with flat-prior amplitudes."""
        return self._blocks is not None

    @property
    def n_extra(self) -> int:
        return 0 if self.var is None else len(self.var)

    def solve_groups(self, y):
        """``(S^T C^-1 S)^-1 y`` for (G, W) columns, through the transit blocks."""
        coef = np.zeros_like(y)
        for idx, linv in self._blocks:
            coef[idx] = linv.T @ (linv @ y[idx])
        return coef

    def fit(self, kc):
        """``g = G^-1 kc`` for ``kc = K^T C^-1 r``, (G + Q, W): the
        amplitudes' rows, then the Gaussian-prior nuisances'; and their
        prior penalty ``y^T V^-1 y``, shape (W,) (0.0 without them)."""
        n_g = self.n_groups
        su = kc[:n_g]
        a = None if self._blocks is None else self.solve_groups(su)
        if self.var is None:
            return a, 0.0
        v = kc[n_g:]
        if a is not None:
            v = v - self._m_t @ su
        y = self._linv.T @ (self._linv @ v)  # (Q, W)
        penalty = (1.0 / self.var) @ (y * y)
        if a is None:
            return y, penalty
        a -= self._m @ y
        return np.concatenate([a, y]), penalty

    def split(self, g):
        """The amplitudes (W, G) or None and the Gaussian-prior nuisances
        (W, Q) or None of a fit ``g``."""
        n_g = self.n_groups
        return (None if self._blocks is None else g[:n_g].T,
                None if self.var is None else g[n_g:].T)
