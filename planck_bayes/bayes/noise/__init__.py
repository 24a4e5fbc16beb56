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

The modules follow the parts: :mod:`.responses` (``J``), :mod:`.ring_blocks`
and :mod:`.ar1` (the latent precision: independent rings, or the AR(1)
chain), :mod:`.linear` (the amplitudes and the Gaussian-prior nuisances),
:mod:`.whitened` (the linear nuisances' fit and the closed-form quadratic
form in the stacked layout of the likelihood's hot path), :mod:`.covariance`
and :mod:`.operator` (``C``, then :class:`RingNoise`, which composes them)
and :mod:`.second_order`. The two latent factors offer the same operations:
``solve`` (``Q^-1 b``), ``half`` (the coordinates ``s`` of ``b`` that the
closed form reduces, ``close(s) = b^T Q^-1 b``: ``L^-1 b`` for the ring
blocks, ``b`` itself for the chain), ``dual`` (``Q^-1 b`` from ``s``),
``image`` (the linear nuisances' ``J^T N^-1 K`` in those coordinates),
``gram`` (``K^T N^-1 J Q^-1 J^T N^-1 K`` from it), ``prior_quad`` and
``logdet``: the hot path and the general path call the same ones.
"""

from planck_bayes.bayes.noise.operator import RingNoise
from planck_bayes.bayes.noise.second_order import second_order_columns

__all__ = ["RingNoise", "second_order_columns"]
