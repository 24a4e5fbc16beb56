"""The linear nuisances' fit and the quadratic form in the whitened, stacked
layout: the residuals times ``N^-1/2``, the phases' rows then the
amplitudes' (detections down, walkers across), the layout of the sparse
products (no strided arrays enter the element-wise work)."""

import copy

import numpy as np
from scipy import sparse

from planck_bayes.bayes.noise.layout import Layout

__all__ = ["Whitened"]


class Whitened:
    """The whitened operators: ``P = J^T N^-1/2`` (the ring sums),
    ``N^-1/2 K`` (the linear nuisances' responses) and ``K``'s image in
    the ring factor's coordinates, built once.

    Parameters
    ----------
    root_w : ndarray, shape (N,) or (2N,)
        ``N^-1/2`` of the stacked residuals.
    responses : RingResponses, or None
        ``J`` (None: no ring nuisances).
    factor : RingBlocks or AR1Chain, or None
        The ring nuisances' latent precision.
    k : sparse matrix, shape (N or 2N, G + Q)
        ``K = [S, E]`` of the stacked residuals (unwhitened).
    amplitudes_only : bool
        ``K`` has no phase rows (no Gaussian-prior nuisances): its products
        take the amplitudes' rows alone.
    """

    def __init__(self, root_w, responses, factor, k, amplitudes_only):
        n = len(root_w) // 2 if amplitudes_only else 0
        self.root_w = root_w
        self.rows = slice(n, None)
        self._ones = np.ones(len(root_w))
        self.k_stacked = k = sparse.csr_matrix(k)  # K, unwhitened
        kw = (sparse.diags(root_w[n:]) @ k[n:]).tocsr()
        self.k, self.k_t = kw, kw.T.tocsr()
        self._layouts = {}
        self._set_rings(responses, factor)

    def refilled(self, responses, factor) -> "Whitened":
        """The same ``K`` and white noise with other ring responses and
        factor: ``K``'s operators shared, ``J^T N^-1/2`` placed in its
        pattern (found once) where no entry of it is zero (otherwise scipy's
        product, which drops the zeros)."""
        out = copy.copy(self)
        out._set_rings(responses, factor, refill=True)
        return out

    def _whitened_responses(self, p, refill):
        """``J^T N^-1/2`` from ``J^T N^-1`` (``p``): scipy's product by the
        diagonal, or (``refill``) each entry ``p_ij / root_w_j`` placed where
        that product puts it."""
        inv = 1.0 / self.root_w
        if refill:
            values = p.data * inv[p.indices]
            if np.all(values != 0):  # the product keeps every entry
                if "p" not in self._layouts:
                    self._layouts["p"] = (p.indices, p.indptr, Layout(lambda v: sparse.csr_matrix(
                        (v, p.indices, p.indptr), shape=p.shape) @ sparse.diags(np.ones(len(inv))),
                        p.nnz))
                indices, indptr, lay = self._layouts["p"]
                if np.array_equal(indptr, p.indptr) and np.array_equal(indices, p.indices):
                    return lay.fill(values)
        return (p @ sparse.diags(inv)).tocsr()

    def _set_rings(self, responses, factor, refill=False):
        """What depends on the ring responses and factor: ``J^T N^-1/2`` and
        ``K``'s image (``refill``: :meth:`refilled`'s)."""
        self.factor = factor
        self.p = self.z = self.image = None
        k = self.k_stacked
        if responses is not None:
            p = responses.stacked()
            self.p = self._whitened_responses(p, refill)  # J^T N^-1/2
            #: K's image in the ring factor's coordinates, (rings * m, G + Q)
            self.image = factor.image((p @ k).tocsr())
            # formed for the products where it is no denser than P (the
            # amplitudes, each within its transit); not where the
            # Gaussian-prior nuisances span all of a detector's transits --
            # the products then go through P
            if self.image.nnz <= self.p.nnz:
                self.z, self.z_t = self.image, self.image.T.tocsr()
            else:
                self.p_t = self.p.T.tocsr()

    def fit(self, x):
        """``K^T C^-1 r`` for whitened, stacked residuals ``x`` (N or 2N, W),
        shape (G + Q, W), and the ring side ``s``: ``b = P x`` in the ring
        factor's ``half`` coordinates (None without ring nuisances).

        With ``z`` the factor's image of ``K``, ``K^T C^-1 r = (N^-1/2 K)^T
        x - z^T t``, ``t`` the vectors it pairs with (``s``, or ``Q^-1 b``);
        where the image is not formed, ``(N^-1/2 K)^T (x - P^T Q^-1 b)``."""
        if self.p is None:
            return self.k_t @ x[self.rows], None
        factor = self.factor
        s = factor.half(self.p @ x)
        if self.z is None:
            u = self.p_t @ factor.dual(s)
            np.subtract(x, u, out=u)  # N^1/2 C^-1 r
            return self.k_t @ u[self.rows], s
        kc = self.k_t @ x[self.rows]
        kc -= self.z_t @ (s if factor.image_pairs_with_half else factor.dual(s))
        return kc, s

    def quad(self, x, linear):
        """``r^T Pi r`` for whitened, stacked residuals ``x``, shape (W,);
        overwrites ``x``.

        The linear nuisances (``linear``, a LinearNuisances) are fitted
        first and the chi-square is evaluated at that fit (``x' = x - N^-1/2
        K g``, ``s' = s - z g``), so an error ``d`` in the fit moves it by
        ``d^T H d`` only (``s'`` formed afresh from ``P x'`` where the image
        is not formed). The ring nuisances are then minimised in closed
        form, ``|x'|^2 - b'^T Q^-1 b'`` (the ring factor's ``close``): the
        terms are up to 1e5 times the result (the ring errors' signature in
        Jupiter's amplitudes), and the form agrees with the sum of positive
        terms (:meth:`~planck_bayes.bayes.noise.RingNoise.quad`'s general
        route) to 1e-6 in the chi-square across the posterior of the
        default and the real-beam missions (tests/test_noise.py)."""
        kc, s = self.fit(x)
        g, penalty = linear.fit(kc)
        x[self.rows] -= self.k @ g
        if self.z is None:
            s = self.factor.half(self.p @ x)
        else:
            s -= self.z @ g
        x *= x
        return self._ones @ x - self.factor.close(s) + penalty
