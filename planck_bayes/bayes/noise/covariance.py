"""The covariance ``C = N + J P J^T`` of the residuals: the white noise
and the ring nuisances (independent ring blocks, or the AR(1) chain), and
what needs ``C`` alone: ``C^-1 r``, ``r^T C^-1 r`` as a sum of positive
terms, the per-ring terms and draws."""

import numpy as np

from planck_bayes.bayes.noise.ar1 import AR1Chain
from planck_bayes.bayes.noise.responses import RingResponses
from planck_bayes.bayes.noise.ring_blocks import RingBlocks

__all__ = ["RingCovariance"]


class RingCovariance:
    """``C`` of the package notes (:mod:`planck_bayes.bayes.noise`), built
    once; :class:`~planck_bayes.bayes.noise.RingNoise` adds the linear
    nuisances. Residuals are (W, N) arrays (walkers down, detections across).

    Parameters
    ----------
    ring, phase_var, amp_var, j_psi, j_amp, prior_var, ar1
        As :class:`~planck_bayes.bayes.noise.RingNoise`'s.
    span : ndarray of int, shape (N,), optional
        Each detection's amplitude block, which the AR(1) chain is not cut within.

    Raises
    ------
    ValueError
        Where ``ar1``'s variance or length is not positive.
    """

    def __init__(self, ring, phase_var, amp_var=None, *, j_psi=None, j_amp=None, prior_var=None,
                 ar1=None, span=None):
        self._rings, self._r = np.unique(np.asarray(ring), return_inverse=True)
        self.n = len(self._r)
        self._w_psi = 1.0 / np.asarray(phase_var, dtype=float)
        self.use_amplitudes = amp_var is not None
        self._w_a = None if amp_var is None else 1.0 / np.asarray(amp_var, dtype=float)
        self._white_logdet = -np.sum(np.log(self._w_psi))
        if self.use_amplitudes:
            self._white_logdet -= np.sum(np.log(self._w_a))
        self._j = self._factor = None
        if j_psi is not None:
            self._build_rings(np.asarray(j_psi, float), None if j_amp is None else
                              np.asarray(j_amp, float), np.asarray(prior_var, dtype=float), ar1,
                              span)

    def _build_rings(self, j_psi, j_amp, prior_var, ar1, span):
        n_r = len(self._rings)
        self._ar1 = None
        if ar1 is not None:  # the correlated components: more latent columns
            cols, var, length = ar1
            if not (var > 0 and length > 0):
                raise ValueError("ar1: var and length must be positive")
            self._ar1 = (np.asarray(cols, dtype=np.int64), float(var), float(length), span)
            cols = self._ar1[0]
            j_psi = np.concatenate([j_psi, j_psi[:, cols]], axis=1)
            if j_amp is not None:
                j_amp = np.concatenate([j_amp, j_amp[:, cols]], axis=1)
        self._j = RingResponses(self._r, n_r, j_psi, j_amp if self.use_amplitudes else None,
                                self._w_psi, self._w_a)
        self._factorise(prior_var)

    def _factorise(self, prior_var):
        """The latent precision's factor from the responses' ``J^T N^-1 J``
        (overwritten) and the prior variances."""
        mat = self._j.normal
        m0 = len(prior_var)
        mat[:, np.arange(m0), np.arange(m0)] += 1.0 / prior_var
        if self._ar1 is None:
            self._factor = RingBlocks(mat, prior_var)
        else:
            cols, var, length, span = self._ar1
            self._factor = AR1Chain(mat, prior_var, self._rings, self._r, len(cols), var, length,
                                    span)

    def _refill_rings(self, j_amp, prior_var):
        """The ring nuisances with other amplitude responses ``j_amp`` and
        prior variances ``prior_var`` (the phases' responses kept): the
        responses' values placed in their patterns, the factor rebuilt.

        Raises
        ------
        ValueError
            Without ring nuisances and amplitudes, or where ``j_amp`` or
            ``prior_var`` has another shape than the operator's.
        """
        if self._j is None or not self.use_amplitudes:
            raise ValueError("no ring nuisances' amplitude responses to replace")
        j_amp = np.asarray(j_amp, dtype=float)
        prior_var = np.asarray(prior_var, dtype=float)
        if self._ar1 is not None:
            j_amp = np.concatenate([j_amp, j_amp[:, self._ar1[0]]], axis=1)
        if prior_var.shape != (self._j.m - (0 if self._ar1 is None else len(self._ar1[0])),):
            raise ValueError(f"prior_var has shape {prior_var.shape}, not the operator's")
        self._j = self._j.with_amplitudes(j_amp, self._w_a)
        self._factorise(prior_var)

    @property
    def coupled_rings(self) -> bool:
        """True when the AR(1) star tracker couples the rings: the
        likelihood has no per-ring terms then."""
        return self._factor is not None and self._factor.coupled

    def _c_logdet(self):
        """``log det C``."""
        return self._white_logdet + (0.0 if self._factor is None else self._factor.logdet)

    def _c_inv(self, r_psi, r_amp, *, phases=True):
        """``C^-1 r`` for (W, N) residuals: (phases, amplitudes); the
        phases' None where not wanted (``phases=False``)."""
        u_psi = r_psi * self._w_psi if phases else None
        u_amp = None if r_amp is None else r_amp * self._w_a
        if self._j is not None:
            c_psi, c_amp = self._j.weighted(self._factor.solve(self._j.project(r_psi, r_amp)),
                                            phases, r_amp is not None)
            u_psi = u_psi - c_psi if phases else None
            u_amp = None if r_amp is None else u_amp - c_amp
        return u_psi, u_amp

    def _positive_terms(self, r_psi, r_amp, *, per_ring=False):
        """``r^T C^-1 r`` as a sum of positive terms, ``(r - J u)^T N^-1 (r -
        J u) + u^T P^-1 u`` at the ring nuisances' conditional mean ``u``:
        shape (W,), or (W, R) ring by ring (``per_ring``)."""
        total = self._ring_sums if per_ring else (lambda v: np.sum(v, axis=1))
        prior = 0.0
        if self._j is not None:
            u = self._factor.solve(self._j.project(r_psi, r_amp))
            j_psi, j_amp = self._j.spread(u, r_amp is not None)
            r_psi = r_psi - j_psi
            r_amp = None if r_amp is None else r_amp - j_amp
            prior = self._factor.prior_quad(u, per_ring)
        chi2 = total(r_psi**2 * self._w_psi)
        if r_amp is not None:
            chi2 = chi2 + total(r_amp**2 * self._w_a)
        return chi2 + prior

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
        return out if self._factor is None else out + self._factor.ring_logdets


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
        if self._factor is not None:
            j_psi, j_amp = self._j.spread(self._factor.draw(rng, size).T, self.use_amplitudes)
            d_psi = d_psi + j_psi
            d_amp = None if d_amp is None else d_amp + j_amp
        return d_psi, d_amp
