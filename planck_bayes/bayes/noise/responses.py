"""The residuals' responses ``J`` to the ring nuisances, as sparse maps
between the detections and the (ring, component) latent vectors."""

import copy

import numpy as np
from scipy import sparse

from planck_bayes.bayes.noise.grouping import sum_by_ring
from planck_bayes.bayes.noise.layout import Layout

__all__ = ["RingResponses"]


class RingResponses:
    """``J`` and ``J^T N^-1`` of the phases and (optionally) the amplitudes.

    Latent vectors are (rings * m, W), ring-major; residuals (W, N).

    Parameters
    ----------
    r : ndarray of int, shape (N,)
        Ring index of each detection, ``0 .. R - 1``.
    n_rings : int
    j_psi, j_amp : ndarray, shape (N, m)
        Responses of the phase and amplitude residuals (``j_amp`` None:
        phases only).
    w_psi, w_a : ndarray, shape (N,)
        White-noise weights ``N^-1`` of the phases and amplitudes.
    """

    def __init__(self, r, n_rings, j_psi, j_amp, w_psi, w_a):
        n, m = j_psi.shape
        self.m, self.n_rings = m, n_rings
        self._r, self._n = r, n
        #: J^T N^-1 J per ring of the phases alone, (R, m, m)
        self._normal_psi = sum_by_ring(j_psi[:, :, None] * j_psi[:, None, :] * w_psi[:, None, None],
                                       r, n_rings)
        rows = (r[:, None] * m + np.arange(m)).ravel()
        cols = np.repeat(np.arange(n), m)
        shape = (n_rings * m, n)
        self._pairs = rows, cols, shape
        self.p_psi = sparse.csr_matrix(((j_psi * w_psi[:, None]).ravel(), (rows, cols)),
                                       shape=shape)
        self.q_psi = sparse.csr_matrix((j_psi.ravel(), (cols, rows)), shape=shape[::-1])
        self.p_psi_t = self.p_psi.T.tocsr()
        for mat in (self.p_psi, self.q_psi, self.p_psi_t):
            mat.eliminate_zeros()  # the phases do not see the second-order columns
        #: the sparse maps' :class:`Layout`, found at the first
        #: :meth:`with_amplitudes` and shared by every rebuild
        self._layouts = {}
        self._placed = False
        self._set_amplitudes(j_amp, w_a, build=True)

    def _set_amplitudes(self, j_amp, w_a, *, build):
        """The amplitudes' parts: ``J^T N^-1 J`` per ring (the phases' sums
        continued ring by ring: the sums of the phases' and the amplitudes'
        terms in one, in the same order) and the sparse maps, built by scipy
        or (not ``build``) placed by their :class:`Layout`."""
        self.normal = self._normal_psi.copy()
        self.p_amp = None
        if j_amp is None:
            return
        terms = j_amp[:, :, None] * j_amp[:, None, :] * w_a[:, None, None]
        self.normal = sum_by_ring(terms, self._r, self.n_rings, initial=self._normal_psi)
        p_values, q_values = (j_amp * w_a[:, None]).ravel(), j_amp.ravel()
        if build:
            rows, cols, shape = self._pairs
            self.p_amp = sparse.csr_matrix((p_values, (rows, cols)), shape=shape)
            self.q_amp = sparse.csr_matrix((q_values, (cols, rows)), shape=shape[::-1])
            self.p_amp_t = self.p_amp.T.tocsr()
        else:
            if "p_amp" not in self._layouts:
                rows, cols, shape = self._pairs
                n = len(rows)
                self._layouts.update(
                    p_amp=Layout(lambda v: sparse.csr_matrix((v, (rows, cols)), shape=shape), n),
                    q_amp=Layout(lambda v: sparse.csr_matrix((v, (cols, rows)), shape=shape[::-1]),
                                 n),
                    p_amp_t=Layout(lambda v: sparse.csr_matrix((v, (rows, cols)), shape=shape)
                                   .T.tocsr(), n))
            lay = self._layouts
            self.p_amp, self.q_amp, self.p_amp_t = (lay["p_amp"].fill(p_values),
                                                    lay["q_amp"].fill(q_values),
                                                    lay["p_amp_t"].fill(p_values))

    def with_amplitudes(self, j_amp, w_a) -> "RingResponses":
        """The same responses with other amplitude responses ``j_amp`` (N, m)
        and weights ``w_a`` (N,): the phases' parts shared, the amplitudes'
        placed in the patterns found once (:class:`Layout`), each value
        where scipy's construction puts it.

        Raises
        ------
        ValueError
            Where ``j_amp`` is not (N, m).
        """
        j_amp = np.asarray(j_amp, dtype=float)
        if j_amp.shape != (self._n, self.m):
            raise ValueError(f"j_amp must be ({self._n}, {self.m}), got {j_amp.shape}")
        out = copy.copy(self)
        out._placed = True
        out._set_amplitudes(j_amp, np.asarray(w_a, dtype=float), build=False)
        return out

    def stacked(self):
        """``J^T N^-1`` of the stacked residuals (phases, then amplitudes),
        sparse (rings * m, N or 2N); after :meth:`with_amplitudes`, placed by
        its :class:`Layout` (found once)."""
        if self.p_amp is None:
            return self.p_psi
        if not self._placed:
            return sparse.hstack([self.p_psi, self.p_amp]).tocsr()
        if "stacked" not in self._layouts:
            psi, amp = self.p_psi, self.p_amp
            n_psi = psi.nnz

            def build(v):
                return sparse.hstack([
                    sparse.csr_matrix((v[:n_psi], psi.indices, psi.indptr), shape=psi.shape),
                    sparse.csr_matrix((v[n_psi:], amp.indices, amp.indptr), shape=amp.shape)]).tocsr()

            self._layouts["stacked"] = Layout(build, n_psi + amp.nnz)
        return self._layouts["stacked"].fill(np.concatenate([self.p_psi.data, self.p_amp.data]))

    def project(self, r_psi, r_amp):
        """``J^T N^-1 r`` for (W, N) residuals (``r_amp`` None: phases only),
        (rings * m, W)."""
        b = self.p_psi @ r_psi.T
        if r_amp is not None:
            b = b + self.p_amp @ r_amp.T
        return b

    def spread(self, u, amplitudes=True):
        """``J u`` for (rings * m, W) latent vectors: phases and amplitudes
        (None where not ``amplitudes``), each (W, N)."""
        return (self.q_psi @ u).T, (self.q_amp @ u).T if amplitudes else None

    def weighted(self, u, phases=True, amplitudes=True):
        """``N^-1 J u``: phases and amplitudes (None where not wanted), each (W, N)."""
        return ((self.p_psi_t @ u).T if phases else None,
                (self.p_amp_t @ u).T if amplitudes else None)
