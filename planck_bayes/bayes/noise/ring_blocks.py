"""The ring nuisances' latent precision when the rings are independent:
one ``m x m`` block ``M_r = P^-1 + J_r^T N_r^-1 J_r`` per ring, factorised
once (``M_r = L_r L_r^T``)."""

import functools

import numpy as np
from scipy import sparse

from planck_bayes.bayes.noise.layout import Layout

__all__ = ["RingBlocks"]


@functools.lru_cache(maxsize=8)
def _block_layout(n_r, m):
    """The :class:`Layout` of the block-diagonal sparse matrix of ``n_r``
    dense ``m x m`` blocks, from their values ring by ring, row by row."""
    rows = np.repeat(np.arange(n_r * m), m)
    cols = (np.arange(n_r)[:, None, None] * m + np.arange(m)[None, None, :]
            + np.zeros((1, m, 1), dtype=np.int64)).ravel()
    return Layout(lambda v: sparse.csr_matrix((v, (rows, cols)), shape=(n_r * m,) * 2),
                  n_r * m * m)


class RingBlocks:
    """The ring blocks' Cholesky factors and what the operator asks of
    them: solves, half solves, the prior's quadratic form and draws.

    Latent vectors are (rings * m, W): ring-major, walkers across.

    Parameters
    ----------
    mat : ndarray, shape (R, m, m)
        ``M_r`` of each ring (the prior's precision included).
    prior_var : ndarray, shape (m,)
        Prior variances of the ring nuisances ``P``.

    Raises
    ------
    numpy.linalg.LinAlgError
        Where a block is not positive definite.
    """

    #: the rings are independent: the likelihood has per-ring terms
    coupled = False

    def __init__(self, mat, prior_var):
        self.n_rings, self.m = mat.shape[0], mat.shape[1]
        chol = np.linalg.cholesky(mat)
        #: per ring: log det M_r + log det P (the determinant lemma's ring part)
        self.ring_logdets = (2.0 * np.sum(np.log(np.diagonal(chol, axis1=1, axis2=2)), axis=1)
                             + np.sum(np.log(prior_var)))
        #: log det of the latent precision times the prior covariance
        self.logdet = float(np.sum(self.ring_logdets))
        self.linv = np.linalg.inv(chol)  # (R, m, m)
        self._p_white = 1.0 / prior_var
        self._p_inv = np.tile(1.0 / prior_var, self.n_rings)[:, None]

    def half(self, b):
        """``s = L^-1 b``, ring by ring: the coordinates the closed form
        reduces (:meth:`close`), in which :meth:`image` is formed."""
        return np.matmul(self.linv, b.reshape(-1, self.m, b.shape[1])).reshape(b.shape)

    def dual(self, s):
        """``M^-1 b`` from ``s = L^-1 b``: ``L^-T s``."""
        return np.matmul(np.swapaxes(self.linv, 1, 2), s.reshape(-1, self.m, s.shape[1])
                         ).reshape(s.shape)

    def solve(self, b):
        """``M^-1 b`` as ``L^-T (L^-1 b)``: an explicit ``M^-1`` loses digits
        that the cancellations in ``C^-1 r`` (terms 1e7 times the result)
        expose."""
        return self.dual(self.half(b))

    #: :meth:`image` pairs with :meth:`half`'s coordinates
    image_pairs_with_half = True

    def image(self, pk):
        """The linear nuisances' image ``L^-1 J^T N^-1 K`` in those
        coordinates, for their sparse (rings * m, G + Q) ``J^T N^-1 K``."""
        linv = _block_layout(self.n_rings, self.m).fill(self.linv.ravel())
        z = (linv @ pk).tocsr()
        z.eliminate_zeros()
        return z

    @staticmethod
    def gram(z):
        """``K^T N^-1 J M^-1 J^T N^-1 K`` from the image ``z`` of
        :meth:`image` (some of its columns), dense."""
        return (z.T @ z).toarray()

    @staticmethod
    def close(s):
        """``b^T M^-1 b`` from ``s = L^-1 b`` (:meth:`half`), shape (W,); overwrites ``s``."""
        s *= s
        return np.ones(s.shape[0]) @ s

    def prior_quad(self, u, per_ring=False):
        """``u^T P^-1 u`` for latent vectors ``u``: shape (W,), or (W, R)
        ring by ring (``per_ring``)."""
        if per_ring:
            return (u * u * self._p_inv).reshape(self.n_rings, self.m, -1).sum(axis=1).T
        return np.sum(u * u * self._p_inv, axis=0)

    def draw(self, rng, size):
        """``size`` draws of the ring nuisances from their prior, (size, rings * m)."""
        z = rng.standard_normal((size, self.n_rings * self.m))
        return z * np.sqrt(np.tile(1.0 / self._p_white, self.n_rings))
