"""Priors of the posterior, and the gauge.

Every prior is Gaussian and centred on zero (the nominal calibration and
layout), with a standard deviation in arcsec:

* ``global_sd_arcsec = 600`` on each of the six calibration offsets and
  drifts: 10 arcmin, wider than any plausible pre-launch misalignment, so
  the data dominate;
* ``offset_sd_arcsec = 60`` on each sampled detector offset: 1 arcmin,
  wide against the arcsec-level offsets the transits measure;
* ``drift_sd_arcsec = 600`` on each non-linear drift coefficient
  (:mod:`planck_bayes.model.drift`; none with the default linear model).

The gauge. The six global parameters are degenerate with the mean and the
rotation of the detector offsets: moving every detector by the same
``(dx, dy)`` is a change of ``psi_ref0`` and ``alpha_frp0``; turning them
all about the FRP is a change of ``rho0``. When every detector of the
mission is sampled the degeneracy is exact, and the gauge is fixed by a
Gaussian prior of width ``gauge_sd_arcsec = 0.01`` on the three
combinations (mean dx, mean dy, mean rotation ``x dy - y dx`` over
``r^2``) of the sampled detectors: the globals then describe the mean
focal plane, as the least-squares method's do. When only some detectors
are sampled, the others hold their nominal positions and fix the gauge;
no gauge prior is applied (``gauge="auto"``).
"""

from __future__ import annotations

import numpy as np

from planck_bayes.config import PriorsConfig

__all__ = ["Priors", "log_prior", "prior_precision", "gauge_matrix"]

#: The prior widths: the configuration's ``[priors]`` section, used as it is.
Priors = PriorsConfig


def log_prior(priors, theta_arcsec, offsets_arcsec, gauge=None):
    """Log prior density (up to a constant).

    Parameters
    ----------
    priors : PriorsConfig
        The widths [arcsec].
    theta_arcsec : ndarray, shape (W, 6 + 3 m)
        The six globals, then a non-linear drift's coefficients.
    offsets_arcsec : ndarray, shape (W, D, 2)
    gauge : ndarray, shape (3, 2 D), optional
        Gauge combinations (:func:`gauge_matrix`), constrained to zero.
    """
    lp = -0.5 * np.sum((theta_arcsec[..., :6] / priors.global_sd_arcsec) ** 2, axis=-1)
    if theta_arcsec.shape[-1] > 6:  # a non-linear drift's coefficients
        lp = lp - 0.5 * np.sum((theta_arcsec[..., 6:] / priors.drift_sd_arcsec) ** 2, axis=-1)
    if offsets_arcsec.shape[-2]:
        lp = lp - 0.5 * np.sum((offsets_arcsec / priors.offset_sd_arcsec) ** 2, axis=(-1, -2))
        if gauge is not None:
            flat = offsets_arcsec.reshape(offsets_arcsec.shape[0], -1)
            lp = lp - 0.5 * np.sum((flat @ gauge.T / priors.gauge_sd_arcsec) ** 2, axis=-1)
    return lp


def prior_precision(priors, n_detectors, gauge=None, *, n_globals=6):
    """The prior's precision matrix [arcsec^-2] over the ``n_globals``
    globals (six, plus a non-linear drift's coefficients) and
    ``n_detectors`` (dx, dy) pairs: minus the Hessian of :func:`log_prior`,
    which is exactly quadratic."""
    g = int(n_globals)
    n = g + 2 * int(n_detectors)
    lam = np.zeros((n, n))
    lam[:6, :6] = np.eye(6) / priors.global_sd_arcsec**2
    lam[6:g, 6:g] = np.eye(g - 6) / priors.drift_sd_arcsec**2
    if n > g:
        lam[g:, g:] = np.eye(n - g) / priors.offset_sd_arcsec**2
        if gauge is not None:
            lam[g:, g:] += gauge.T @ gauge / priors.gauge_sd_arcsec**2
    return lam


def gauge_matrix(x, y):
    """The three gauge combinations of detector offsets, shape (3, 2 D).

    Rows: mean dx, mean dy, mean rotation ``(x dy - y dx) / r_rms`` (an
    angle times r_rms, in the units of the offsets), for offsets laid out
    as ``[dx_0, dy_0, dx_1, dy_1, ...]``.

    Parameters
    ----------
    x, y : ndarray, shape (D,) [rad]
        Nominal positions of the sampled detectors.
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    d = len(x)
    g = np.zeros((3, 2 * d))
    g[0, 0::2] = 1.0 / d
    g[1, 1::2] = 1.0 / d
    r_rms = np.sqrt(np.mean(x**2 + y**2)) or 1.0
    g[2, 0::2] = -y / (d * r_rms)
    g[2, 1::2] = x / (d * r_rms)
    return g

