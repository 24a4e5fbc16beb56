"""The ring nuisances' latent precision when a correlated (AR(1)) part of
some of them couples the rings: block-tridiagonal over rings, factorised
by block elimination of the white nuisances and a banded Cholesky factor of
the correlated components' Schur complement, segment by segment."""

import numpy as np
from scipy.linalg import cho_solve_banded, cholesky_banded
from scipy.linalg.lapack import dtbtrs

__all__ = ["AR1Chain"]


def _segments(rings, r, length, span):
    """Cut the AR(1) chain where consecutive rings' correlation is below
    1e-16 and no amplitude block (``span``: each detection's block, or
    None) spans the gap: the correlations of consecutive rings (zero at the
    cuts) and the segments' first ring indices."""
    n_r = len(rings)
    rho = np.exp(-np.diff(rings.astype(float)) / length)
    cut = rho < 1e-16
    if span is not None and n_r > 1:
        # a block's rings from its first to its last stay in one segment
        first = np.full(span.max() + 1, n_r, dtype=np.int64)
        last = np.full(span.max() + 1, -1, dtype=np.int64)
        np.minimum.at(first, span, r)
        np.maximum.at(last, span, r)
        ok = last >= 0
        cover = np.zeros(n_r, dtype=np.int64)
        np.add.at(cover, first[ok], 1)
        np.add.at(cover, last[ok], -1)
        cut &= np.cumsum(cover)[:-1] == 0
    return np.where(cut, 0.0, rho), np.concatenate([[0], np.nonzero(cut)[0] + 1])


class AR1Chain:
    """The coupled latent precision ``Q = [[A, B], [B^T, D]]`` per ring
    (``A`` the white nuisances, ``D`` the ``k`` correlated components, with
    the AR(1) prior's tridiagonal precision over rings added): ``A``
    factorised ring by ring, the Schur complement ``S = D - B^T A^-1 B``
    (bandwidth ``k`` in ring-major order) by a banded Cholesky per segment.

    Parameters
    ----------
    mat : ndarray, shape (R, m, m)
        ``J_r^T N_r^-1 J_r`` per ring with the white prior's precision on
        the first ``m - k`` diagonal entries; overwritten.
    prior_var : ndarray, shape (m - k,)
        Prior variances of the white nuisances.
    rings : ndarray of int, shape (R,)
        The ring numbers, sorted.
    r : ndarray of int, shape (N,)
        Ring index of each detection.
    k, var, length : int, float, float
        The correlated components, their stationary variance and
        correlation length (in ring numbers).
    span : ndarray of int, shape (N,), or None
        Each detection's amplitude block: no block is cut.
    """

    #: the rings are coupled: the likelihood has no per-ring terms
    coupled = True

    def __init__(self, mat, prior_var, rings, r, k, var, length, span):
        n_r, m = mat.shape[0], mat.shape[1]
        self.n_rings, self.m, self.k = n_r, m, k
        m0 = m - k
        self.rho, self.seg_start = rho, starts = _segments(rings, r, length, span)
        self.segments = list(zip(starts, np.concatenate([starts[1:], [n_r]])))
        g = rho**2 / (1.0 - rho**2)  # (n_r - 1,)
        # AR(1) precision over the observed rings: diagonal and first off-diagonal
        diag = np.ones(n_r)
        diag[1:] += g
        diag[:-1] += g
        off = -rho / (1.0 - rho**2)
        for c in range(k):
            mat[:, m0 + c, m0 + c] += diag / var
        self._p_white = 1.0 / prior_var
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
        for a, z in self.segments:
            cb = cholesky_banded(ab[:, a * k:z * k], lower=False)
            logdet += 2.0 * np.sum(np.log(cb[u]))
            self._bands.append((a * k, z * k, cb))
        prior_logdet = n_r * np.sum(np.log(prior_var)) + k * (
            n_r * np.log(var) + np.sum(np.log1p(-rho**2)))
        #: log det of the latent precision times the prior covariance
        self.logdet = logdet + prior_logdet

    def segment_of(self, r):
        """The segment of each ring index ``r``."""
        return np.searchsorted(self.seg_start, r, side="right") - 1

    def _a_solve(self, x):
        """``A^-1 x`` ring by ring, (n_r, m0, W), as ``L^-T (L^-1 x)``."""
        return np.matmul(self._linv_a_t, np.matmul(self._linv_a, x))

    def _split(self, b):
        """``b`` per ring, its white part and the correlated part's right-hand
        side ``b_c - B^T A^-1 b_A`` (ring-major)."""
        m0 = self.m - self.k
        bb = b.reshape(-1, self.m, b.shape[1])
        return bb, (bb[:, m0:] - np.matmul(self._ainv_b_t, bb[:, :m0])).reshape(-1, b.shape[1])

    def solve(self, b):
        """``Q^-1 b`` for (rings * m, W) ``b``: block elimination of the
        white nuisances and the Schur complement's banded factors."""
        k, m0, w = self.k, self.m - self.k, b.shape[1]
        bb, rc = self._split(b)
        y = self._a_solve(bb[:, :m0])
        xc = np.empty_like(rc)
        for a, z, cb in self._bands:
            xc[a:z] = cho_solve_banded((cb, False), rc[a:z])
        xc = xc.reshape(-1, k, w)
        out = np.empty_like(bb)
        out[:, :m0] = y - np.matmul(self._ainv_b, xc)
        out[:, m0:] = xc
        return out.reshape(b.shape)

    def close(self, b):
        """``b^T Q^-1 b``, shape (W,), by half solves: ``|L_A^-1 b_A|^2 +
        |U^-T (b_c - B^T A^-1 b_A)|^2`` (``A = L_A L_A^T``, ``U^T U`` the
        banded Schur complement)."""
        bb, rc = self._split(b)
        la = np.matmul(self._linv_a, bb[:, :self.m - self.k])
        out = np.einsum("rkw,rkw->w", la, la)
        for a, z, cb in self._bands:
            y, info = dtbtrs(cb, rc[a:z], uplo="U", trans="T")
            if info != 0:
                raise np.linalg.LinAlgError(f"dtbtrs: info {info}")
            out += np.einsum("iw,iw->w", y, y)
        return out

    @staticmethod
    def half(b):
        """The coordinates the closed form reduces (:meth:`close`): ``b`` itself."""
        return b

    def dual(self, s):
        """``Q^-1 b`` from :meth:`half`'s coordinates: :meth:`solve`."""
        return self.solve(s)

    #: :meth:`image` pairs with :meth:`dual`'s vectors
    image_pairs_with_half = False

    @staticmethod
    def image(pk):
        """The linear nuisances' image in those coordinates: ``J^T N^-1 K`` itself."""
        return pk

    def gram(self, z):
        """``K^T N^-1 J Q^-1 J^T N^-1 K`` from (some columns of) ``J^T N^-1 K``, dense."""
        z = z.toarray()
        return z.T @ self.solve(z)

    def prior_quad(self, u, per_ring=False):
        """``u^T Q_prior u`` for latent vectors ``u``, shape (W,).

        Raises
        ------
        ValueError
            For ``per_ring``: the coupled prior has no per-ring terms.
        """
        if per_ring:
            raise ValueError("the AR(1) prior couples the rings")
        k, w = self.k, u.shape[1]
        uu = u.reshape(-1, self.m, w)
        m0 = self.m - k
        out = np.sum(uu[:, :m0] ** 2 * self._p_white[:, None], axis=(0, 1))
        c = uu[:, m0:]  # (n_r, k, W)
        out = out + np.sum(c * c * self._ar_diag[:, None, None], axis=(0, 1))
        out = out + 2.0 * np.sum(c[1:] * c[:-1] * self._ar_off[:, None, None], axis=(0, 1))
        return out
