"""Sparse matrices of a fixed pattern, refilled with new values: where
each value lands is found once, by building the matrix from the values'
labels, so that a rebuild (the ring-error widths' nodes) places its values
without scipy's construction, in the order that construction gives."""

import numpy as np
from scipy import sparse

__all__ = ["Layout"]


class Layout:
    """Where the values of a sparse matrix built by ``build`` land.

    Parameters
    ----------
    build : callable
        ``build(values)``, values shape (n,), returns a CSR matrix whose
        stored entries are the values rearranged: no two added, none
        dropped (a construction from (row, column) pairs that do not
        repeat, a transpose, a stack; not a product, which drops zeros).
    n : int
        Number of values.

    Raises
    ------
    ValueError
        Where ``build`` adds or drops values.
    """

    def __init__(self, build, n: int):
        mat = sparse.csr_matrix(build(np.arange(1.0, n + 1.0)))
        order = mat.data.astype(np.int64) - 1
        if len(order) != n or not np.array_equal(np.sort(order), np.arange(n)):
            raise ValueError("the construction adds or drops values: no fixed layout")
        self.order, self.shape = order, mat.shape
        self._indices, self._indptr = mat.indices, mat.indptr

    def fill(self, values) -> sparse.csr_matrix:
        """The matrix ``build(values)`` would give, shape :attr:`shape`:
        the same stored entries in the same order (its own copy of the
        pattern, which scipy may sort in place)."""
        return sparse.csr_matrix((np.asarray(values, dtype=float)[self.order],
                                  self._indices.copy(), self._indptr.copy()), shape=self.shape)
