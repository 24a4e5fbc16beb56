"""The ring-noise operator: the covariance ``C`` with the linear
nuisances projected out, ``Pi`` (the package notes:
:mod:`planck_bayes.bayes.noise`)."""

import copy

import numpy as np
from scipy import sparse

from planck_bayes.bayes.noise.covariance import RingCovariance
from planck_bayes.bayes.noise.linear import LinearNuisances, extra_schur, group_blocks
from planck_bayes.bayes.noise.whitened import Whitened

__all__ = ["RingNoise"]


class RingNoise(RingCovariance):
    """``C`` and ``Pi`` of the module notes, built once.

    Residuals are (W, N) arrays (walkers down, detections across), except
    in :meth:`quad_whitened`'s stacked layout.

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

    Raises
    ------
    ValueError
        Where ``ar1``'s variance or length, or ``extra_var``, is not positive.
    """

    def __init__(self, ring, phase_var, amp_var=None, *, j_psi=None, j_amp=None, prior_var=None,
                 groups=None, profile=None, group_block=None, extra_psi=None, extra_amp=None,
                 extra_var=None, ar1=None):
        grouped = groups is not None and amp_var is not None
        super().__init__(ring, phase_var, amp_var, j_psi=j_psi, j_amp=j_amp, prior_var=prior_var,
                         ar1=ar1, span=np.asarray(group_block)[np.asarray(groups)] if grouped
                         else None)
        self._linear = self._linear_args = None
        if grouped or extra_var is not None:
            self._linear_args = (groups if grouped else None, profile, group_block, extra_psi,
                                 extra_amp, extra_var)
            self._build_linear(*self._linear_args)

    def with_ring_amplitudes(self, j_amp, prior_var) -> "RingNoise":
        """The same operator with other amplitude responses of the ring
        nuisances ``j_amp`` (N, m) and other prior variances ``prior_var``
        (m,): the white noise, the phases' responses, the AR(1) part, the
        groups and the Gaussian-prior nuisances as they are (the
        ring-error widths' nodes). Equal to ``RingNoise(..., j_amp=j_amp,
        prior_var=prior_var)`` with this operator's other arguments, value
        for value: the sparse maps that do not depend on ``j_amp`` are
        shared, those that do are refilled in their patterns, found once
        (:class:`~planck_bayes.bayes.noise.layout.Layout`).

        Raises
        ------
        ValueError
            Without ring nuisances and amplitudes, or where ``j_amp`` or
            ``prior_var`` has another shape than this operator's.
        """
        out = copy.copy(self)
        out._refill_rings(j_amp, prior_var)
        if self._linear_args is not None:
            out._build_linear(*self._linear_args, like=self._white)
        return out

    def _build_linear(self, groups, profile, group_block, e_psi, e_amp, var, like=None):
        """``K = [S, E]`` of the stacked residuals, its whitened operators,
        and the factors of ``G``: the groups' transit blocks (with the AR(1)
        coupling, its segments), then the Gaussian-prior nuisances' Schur
        complement. ``like``: the :class:`Whitened` of an operator with the
        same ``K`` and white noise, whose ``K`` is taken as it is."""
        n, amp = self.n, self.use_amplitudes
        n_g = 0 if groups is None else len(group_block)
        var = None if var is None else np.asarray(var, dtype=float)
        blocks = None
        if like is None:
            columns, s, e = [], None, None
            if groups is not None:
                self._g, self._s0, self.n_groups = np.asarray(groups), np.asarray(profile, float), n_g
                s = sparse.csr_matrix((self._s0, (np.arange(n), self._g)), shape=(n, n_g))
                columns.append(sparse.vstack([sparse.csr_matrix((n, n_g)), s]))
            if var is not None:
                if np.any(var <= 0):
                    raise ValueError("extra_var must be positive")
                e = [sparse.csr_matrix((n, len(var))) if x is None else sparse.csr_matrix(x)
                     for x in (e_psi, e_amp)][:1 + amp]
                columns.append(sparse.vstack(e))
            self._k_parts = s, e
            root_w = np.sqrt(np.concatenate([self._w_psi, self._w_a]) if amp else self._w_psi)
            self._white = Whitened(root_w, self._j, self._factor, sparse.hstack(columns).tocsr(),
                                   amplitudes_only=var is None)
        else:  # S, E and K of the operator copied
            s, e = self._k_parts
            self._white = like.refilled(self._j, self._factor)
        if groups is not None:
            group_block = np.asarray(group_block)
            if self.coupled_rings:  # the blocks follow the AR(1) segments
                group_block = np.zeros(n_g, dtype=np.int64)
                group_block[self._g] = self._factor.segment_of(self._r)
            z = None if self._j is None else self._white.image[:, :n_g]
            blocks = group_blocks(self._g, self._s0, self._w_a, group_block, z,
                                  None if z is None else self._factor.gram)
        self._linear = LinearNuisances(n_g, blocks)
        if var is not None:
            self._linear.add_extra(*extra_schur(self._c_inv, s, self._linear.solve_groups,
                                                e[0], e[1] if amp else None), var)

    @property
    def has_hot_path(self) -> bool:
        """True when :meth:`quad_whitened` applies: ring nuisances and amplitudes."""
        return self._j is not None and self._linear is not None and self._linear.grouped

    def logdet(self) -> float:
        """``log det C + log det G + log det V``: the marginal likelihood's
        normalisation, ``-logdet / 2`` (with the flat amplitude prior's
        constant left out; ``G`` as in the module notes)."""
        return float(self._c_logdet() + (0.0 if self._linear is None else self._linear.logdet))

    def apply_inverse(self, r_psi, r_amp=None, *, project=True):
        """``Pi r`` (``project``) or ``C^-1 r`` for (W, N) residuals.

        Returns
        -------
        u_psi : ndarray, shape (W, N)
        u_amp : ndarray, shape (W, N), or None without amplitudes
        """
        r_amp = r_amp if self.use_amplitudes else None
        u_psi, u_amp = self._c_inv(r_psi, r_amp)
        if project and self._linear is not None:
            c_psi, c_amp = self._c_inv(*self._linear_fit(r_psi, r_amp)[:2])
            u_psi = u_psi - c_psi
            u_amp = None if u_amp is None else u_amp - c_amp
        return u_psi, u_amp

    def quad(self, r_psi, r_amp=None):
        """``r^T Pi r`` for (W, N) residuals, shape (W,).

        The linear nuisances (the groups' amplitudes, the Gaussian-prior
        ones) at their generalised-least-squares values, then the ring
        nuisances' minimum: on the likelihood's hot path (ring nuisances and
        amplitudes) in closed form (:meth:`quad_whitened`), otherwise as a
        sum of positive terms, ``(r - J u)^T N^-1 (r - J u) + u^T P^-1 u``
        at their conditional mean ``u = M^-1 J^T N^-1 r``
        (:meth:`_quad_general`)."""
        r_amp = r_amp if self.use_amplitudes else None
        if self.has_hot_path:
            return self.quad_whitened(self._stack(r_psi, r_amp))
        return self._quad_general(r_psi, r_amp)

    def _quad_general(self, r_psi, r_amp, *, per_ring=False):
        """:meth:`quad` as the linear nuisances' fit and the sum of positive
        terms: the reference the hot path is tested against; with
        ``per_ring``, :meth:`ring_quad`'s (chi2, penalty)."""
        penalty = 0.0
        if self._linear is not None:
            f_psi, f_amp, penalty = self._linear_fit(r_psi, r_amp)
            r_psi = r_psi - f_psi
            r_amp = None if r_amp is None else r_amp - f_amp
        chi2 = self._positive_terms(r_psi, r_amp, per_ring=per_ring)
        return (chi2, np.zeros(r_psi.shape[0]) + penalty) if per_ring else chi2 + penalty

    def whitening(self):
        """``N^-1/2`` (2N,): what :meth:`quad_whitened` wants the phase
        residuals, then the amplitude residuals, multiplied by.

        Raises
        ------
        ValueError
            Without ring nuisances and amplitudes (:attr:`has_hot_path`).
        """
        if not self.has_hot_path:
            raise ValueError("quad_whitened needs ring nuisances and amplitudes")
        return self._white.root_w

    def quad_whitened(self, x):
        """:meth:`quad` for residuals whitened by :meth:`whitening` and
        stacked, (2N, W): the phases' rows, then the amplitudes'
        (detections down, walkers across); overwrites ``x``. The linear
        nuisances' fit, then the ring nuisances' minimum in closed form
        (:meth:`~planck_bayes.bayes.noise.whitened.Whitened.quad`). Raises
        ValueError as :meth:`whitening` does."""
        self.whitening()
        return self._white.quad(x, self._linear)

    def amplitude_fit(self, r_psi, r_amp):
        """The groups' peak amplitudes that best fit the residuals (jointly
        with the Gaussian-prior nuisances), shape (W, G) [K]."""
        return self.linear_fit(r_psi, r_amp)[0]

    def linear_fit(self, r_psi, r_amp=None):
        """Both fits at once: the groups' amplitudes (W, G) or None, and the
        Gaussian-prior nuisances' conditional mean (W, Q) or None."""
        if self._linear is None:
            return None, None
        return self._linear.split(self._fit(r_psi, r_amp if self.use_amplitudes else None)[0])

    def nuisance_fit(self, r_psi, r_amp=None):
        """The Gaussian-prior nuisances' conditional mean given the
        residuals, shape (W, Q)."""
        return self.linear_fit(r_psi, r_amp)[1]

    def linear_part(self, r_psi, r_amp=None):
        """The linear nuisances' fitted contribution to residuals ``r``
        (phase, amplitude; each (W, N), the amplitude None without
        amplitudes): ``K g`` with ``g`` their conditional mean."""
        r_amp = r_amp if self.use_amplitudes else None
        if self._linear is None:
            return np.zeros_like(r_psi), None if r_amp is None else np.zeros_like(r_amp)
        return self._linear_fit(r_psi, r_amp)[:2]

    def _linear_fit(self, r_psi, r_amp):
        """The fitted linear nuisances' contribution ``K g`` to the residuals
        (phase, amplitude) and their prior penalty ``y^T V^-1 y``."""
        g, penalty = self._fit(r_psi, r_amp)
        f = self._white.k_stacked @ g
        return f[:self.n].T, None if r_amp is None else f[self.n:].T, penalty

    def _fit(self, r_psi, r_amp):
        """The linear nuisances' fit ``g`` (G + Q, W) and prior penalty: the
        hot path's (:meth:`~planck_bayes.bayes.noise.whitened.Whitened.fit`)."""
        return self._linear.fit(self._white.fit(self._stack(r_psi, r_amp))[0])

    def _stack(self, r_psi, r_amp):
        """Residuals whitened and stacked, (N or 2N, W) (:meth:`quad_whitened`)."""
        n, root_w = self.n, self._white.root_w
        x = np.empty((len(root_w), r_psi.shape[0]))
        np.multiply(r_psi.T, root_w[:n, None], out=x[:n])
        if r_amp is not None:
            np.multiply(r_amp.T, root_w[n:, None], out=x[n:])
        return x

    def shared_logdet(self) -> float:
        """What :meth:`logdet` holds beyond the ring blocks: ``log det G +
        log det V``, the linear nuisances' part (zero without them)."""
        return float(self.logdet() - np.sum(self.ring_logdet()))

    def n_flat(self) -> int:
        """Number of flat-prior nuisances (the groups' peak amplitudes)."""
        return 0 if self._linear is None else self._linear.n_groups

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

        Raises
        ------
        ValueError
            Where the AR(1) star tracker couples the rings.
        """
        self._check_ring_blocks()
        return self._quad_general(r_psi, r_amp if self.use_amplitudes else None, per_ring=True)
