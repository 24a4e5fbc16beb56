"""The evidence of a posterior by the Laplace approximation, and the
ranking of drift models (:mod:`planck_bayes.model.drift`) for one data set
(``planck-bayes compare DETECTIONS --drift ...``).

With the mode ``x`` and the Laplace covariance ``Sigma`` of
:meth:`~planck_bayes.bayes.posterior.density.Posterior.mode` (Gauss-Newton; the
inverse of the Hessian of minus the log posterior there) and the
Gaussian prior of precision ``Lambda``
(:func:`~planck_bayes.bayes.model.priors.prior_precision`), ::

    log p(D | M) ~ log L(x) + log pi(x) + (k / 2) log 2 pi + log det(Sigma) / 2
                 = log L(x) - x^T Lambda x / 2 + log det(Lambda) / 2 + log det(Sigma) / 2

with ``k`` parameters (globals, the drift's coefficients, sampled detector
offsets). ``L`` is the posterior's likelihood, normalised:
``-r^T Pi r / 2 - logdet / 2 - n log(2 pi) / 2`` over the ``n`` phases and
amplitudes (:class:`~planck_bayes.bayes.noise.RingNoise`), which is the
marginal likelihood of the detections with the nuisances integrated out:
the ring errors (star tracker, nutation, linearised at the reference;
their second-order amplitude terms), the beam nuisances of the extended
model, and the peak amplitude of every (detector, transit) under a flat
prior, whose constant is left out (the same for every model of the same
detections). So the evidence is that of the marginal model, and two
values are comparable on the same detections with the same ``[priors]``,
beam model and detectors. The Laplace approximation is exact for a
posterior that is Gaussian; the residuals are nearly linear in the
parameters (docs/validation.md).
"""

from __future__ import annotations

import numpy as np

__all__ = ["laplace_evidence", "compare_drift_models"]


def laplace_evidence(post, mode=None, cov=None) -> dict:
    """The Laplace approximation of ``log p(D | M)`` of a Posterior.

    Parameters
    ----------
    post : Posterior
    mode, cov : ndarray, optional
        Its mode (ndim,) [arcsec] and Laplace covariance (ndim, ndim)
        [arcsec^2]; default :meth:`Posterior.mode` from its reference.

    Returns
    -------
    dict
        ``log_evidence``, ``log_likelihood`` (at the mode, normalised),
        ``log_prior`` (at the mode, normalised), ``occam``
        (``(k/2) log 2 pi + log det(Sigma) / 2``), ``k``, ``n_data``.
    """
    from planck_bayes.bayes.model.priors import prior_precision

    if mode is None or cov is None:
        mode, cov = post.mode()
    mode = np.asarray(mode, dtype=float)
    k = len(mode)
    n = len(post.obs) * (2 if post.use_amplitudes else 1)
    quad = float(post.noise.quad(*post.residuals(mode[None]))[0])
    log_like = -0.5 * quad - 0.5 * post.noise.logdet() - 0.5 * n * np.log(2 * np.pi)
    lam = prior_precision(post.priors, len(post.detectors), post.gauge, n_globals=post.n_globals)
    sign_l, logdet_lam = np.linalg.slogdet(lam)
    sign_s, logdet_cov = np.linalg.slogdet(cov)
    if sign_l <= 0 or sign_s <= 0:
        raise np.linalg.LinAlgError("the prior precision or the Laplace covariance is not positive")
    log_prior = -0.5 * mode @ lam @ mode + 0.5 * logdet_lam - 0.5 * k * np.log(2 * np.pi)
    occam = 0.5 * k * np.log(2 * np.pi) + 0.5 * logdet_cov
    return {"log_evidence": float(log_like + log_prior + occam), "log_likelihood": float(log_like),
            "log_prior": float(log_prior), "occam": float(occam), "k": k, "n_data": n}


def compare_drift_models(sim, models: dict, *, detectors=(), config=None, beams="auto") -> list[dict]:
    """Fit each drift model to the same detections; rank by the Laplace evidence.

    Parameters
    ----------
    sim : planck_bayes.detections.dataset.Dataset
        Detections, ring table and mission (:func:`~planck_bayes.bayes.job.build_posterior`).
    models : dict
        ``{label: DriftModel}``.
    detectors, config, beams
        As :func:`~planck_bayes.bayes.job.build_posterior`.

    Returns
    -------
    list of dict
        Best first: ``model`` (label), ``kind``, ``k``, ``log_evidence``,
        ``delta`` (log evidence minus the best's, <= 0), ``log_likelihood``,
        ``log_prior``, ``occam``; a model whose mode was not found has
        ``log_evidence`` -inf and ``error``.
    """
    from planck_bayes.bayes.job import build_posterior
    from planck_bayes.errors import FitError

    rows = []
    for label, drift in models.items():
        try:
            post = build_posterior(sim, detectors=detectors, config=config, beams=beams,
                                   drift=drift).posterior
            row = laplace_evidence(post)
        except (FitError, np.linalg.LinAlgError) as exc:
            row = {"log_evidence": -np.inf, "k": None, "error": str(exc)}
        rows.append({"model": label, "kind": drift.model, **row})
    rows.sort(key=lambda r: -r["log_evidence"])
    best = rows[0]["log_evidence"]
    for r in rows:
        r["delta"] = r["log_evidence"] - best
    return rows
