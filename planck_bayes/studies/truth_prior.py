"""The prior each validation realisation draws its truth from (the
``[validation]`` section of the configuration).

* the six globals: uniform within ``+- global_halfwidth_arcsec`` of the
  configured ``[truth]`` values;
* every detector's offsets (dx, dy): normal with ``offset_sd_arcsec``,
  conditioned on the three gauge combinations (mean dx, mean dy, mean
  rotation; :func:`~planck_bayes.bayes.model.priors.gauge_matrix`) being normal
  with the posterior's ``gauge_sd_arcsec``: the posterior that samples
  the whole focal plane holds the gauge by that prior, so the truth must
  be drawn with the same one (otherwise the mean focal plane's offset
  would be counted twice, in the globals and in the offsets). Such a
  truth is in the posterior's gauge as drawn; a truth from outside is
  carried into it by :func:`~planck_bayes.bayes.model.gauge.to_posterior_gauge`.

* the ring-error widths the model takes as hyperparameters (``[priors]
  hyper_widths``), from their own prior: log-normal, median the
  ``[noise]`` value, log-sd ``width_log_sd`` (planck_bayes/bayes/posterior/hyper.py);
  the data are simulated with the drawn widths, the fit is told the
  nominal ones;
* the beams, where ``[beams]`` scatters them: each realisation's truth
  draws its own true beams about the table (planck_bayes/simulation/truth.py).
* a non-linear drift model's coefficients (``[drift]`` model ``piecewise``
  or ``bspline``: the changes of slope, jumps or B-spline weights of each
  of psi_ref, alpha_frp and rho), from the posterior's own prior on them:
  normal, mean zero, sd ``[priors] drift_sd_arcsec``. Between the
  transits the data may say little of them, so the truth must come from
  the prior the posterior uses (the SBC's premise; ``[truth]``
  ``drift_arcsec`` is then not used). For a linear drift nothing is drawn,
  and the draws of the globals and offsets are those of a linear model.

The posterior's own priors are far wider (10 arcmin on the globals,
1 arcmin on the offsets) than this truth prior, and the data constrain
every checked parameter to well under an arcsec: the posterior is then the
likelihood's, and calibrated for any truth in the prior's range, which is
what a simulation-based calibration checks.
"""

from __future__ import annotations

import numpy as np

from planck_bayes.bayes.model.priors import gauge_matrix
from planck_bayes.config import Config
from planck_bayes.mission.focalplane import FocalPlane
from planck_bayes.model.drift import DriftModel
from planck_bayes.model.geometry import CalibrationParameters
from planck_bayes.simulation.truth import Truth
from planck_bayes.units import ARCSEC

__all__ = ["draw_truth", "draw_widths"]


def draw_truth(config: Config, focal_plane: FocalPlane, rng: np.random.Generator) -> Truth:
    """One truth from the configuration's validation prior (module docstring).

    Parameters
    ----------
    config : Config
        ``[truth]`` gives the globals' centres, ``[validation]`` the widths,
        ``[priors]`` the gauge's width.
    focal_plane : FocalPlane
        The detectors (D of them) whose offsets are drawn.
    rng : numpy.random.Generator

    Returns
    -------
    Truth
        Calibration, offsets ``dx``, ``dy`` (shape (D,), rad) and the
        non-linear drift coefficients (shape (3, m), rad; m = 0 for a
        linear drift).
    """
    v, t = config.validation, config.truth
    centre = np.array([t.psi_ref0_arcsec, t.psi_ref1_arcsec, t.alpha_frp0_arcsec,
                       t.alpha_frp1_arcsec, t.rho0_arcsec, t.rho1_arcsec])
    theta = centre + rng.uniform(-1.0, 1.0, 6) * v.global_halfwidth_arcsec
    calibration = CalibrationParameters.from_vector(theta * ARCSEC)
    d = len(focal_plane)
    flat = rng.standard_normal(2 * d) * v.offset_sd_arcsec
    gauge_draw = rng.standard_normal(3) * config.priors.gauge_sd_arcsec
    if d > 1:
        g = gauge_matrix(focal_plane.x, focal_plane.y)
        pinv = g.T @ np.linalg.inv(g @ g.T)  # (2D, 3): G pinv = I
        flat = flat - pinv @ (g @ flat) + pinv @ gauge_draw
    offsets = flat.reshape(d, 2) * ARCSEC
    m = DriftModel.from_config(config.drift, config.mission,
                               mission_days=config.drift_span_days).n_extra
    drift = np.zeros((3, 0))
    if m:  # after the offsets: a linear model's draws are unchanged
        drift = rng.standard_normal((3, m)) * config.priors.drift_sd_arcsec * ARCSEC
    return Truth(calibration=calibration, detectors=np.asarray(focal_plane.names),
                 dx=offsets[:, 0], dy=offsets[:, 1], drift=drift)


def draw_widths(config: Config, rng: np.random.Generator) -> dict:
    """The true ring-error widths of one realisation: for each width in
    ``[priors] hyper_widths``, ``sigma0 exp(s z)`` with ``sigma0`` its
    ``[noise]`` value, ``s`` = ``width_log_sd`` and ``z`` standard normal
    (the model's prior); {} without hyperparameters.

    Returns
    -------
    dict
        ``{width: sigma [arcsec]}``, e.g. ``{"star_tracker": 1.3}``.
    """
    p = config.priors
    out = {}
    for w in p.hyper_widths:
        sigma0 = getattr(config.noise, f"{w}_arcsec")
        out[w] = float(sigma0 * np.exp(p.width_log_sd * rng.standard_normal()))
    return out
