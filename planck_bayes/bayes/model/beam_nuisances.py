"""The beam nuisances of the posterior: what the detections can see of
each detector's beam that the instrument model does not know exactly.

Three per-detector nuisances, each Gaussian with the width that
``[priors.beams]`` (:class:`~planck_bayes.config.BeamPriorsConfig`)
gives, each entering the residuals linearly at the reference point and
marginalised with the groups' amplitudes by the noise operator
(:class:`~planck_bayes.bayes.noise.RingNoise`, ``extra_*``):

* the beam's width scale ``w``: the cross-scan
  profile's width, seen in the amplitudes. At Jupiter's signal-to-noise
  (4e5) a 1 % width error moves amplitudes by thousands of sigma, far
  beyond a linearisation about the nominal width; so the posterior fits
  each detector's width at the reference and linearises about that fit
  (:class:`~planck_bayes.bayes.posterior.density.Posterior`), the prior staying
  centred on the nominal width;
* ``kappa``: the along-scan drift of the peak per unit
  cross-scan distance (``Sigma_ac / Sigma_cc``: a tilted elliptical beam's
  orientation and ellipticity), seen in the phases as ``kappa eta /
  sin(alpha_d)``, exactly linear;

  the prior widths of ``w`` and ``kappa`` are each detector's, propagated
  from the FWHM's, the ellipticity's and the orientation's uncertainties
  (:func:`beam_prior_sd`; a 5 deg orientation error gives kappa an sd of
  0.03 for a beam of ellipticity 1.2);
* the time constant's fractional error (``tau_frac_sd``), seen in the
  phases as a constant per detector: for a mission that always scans in
  the same sense it is degenerate with the detector's along-scan offset,
  so what the transits measure is the offset plus the time constant's lag
  (``v tau``, about 90 arcsec at 217 GHz); with the nuisance the offset's
  posterior carries the time constant's uncertainty.
"""

from __future__ import annotations

import numpy as np
from scipy import sparse

__all__ = ["BeamNuisances", "beam_nuisances", "beam_prior_sd"]


def beam_prior_sd(beams, priors, step=1e-4):
    """Each detector's prior sd of its width scale and of kappa, linear
    propagation of ``priors``' FWHM, ellipticity and orientation sds.

    Returns
    -------
    width_sd, kappa_sd : ndarray, shape (n_det,)
    """
    from planck_bayes.model.beams import beam_covariance
    from planck_bayes.units import DEG, FWHM_TO_SIGMA

    base = (beams.fwhm * FWHM_TO_SIGMA, beams.ellipticity, beams.angle)

    def features(sigma, e, angle):
        _, s_ac, s_cc = beam_covariance(sigma, e, angle)
        return 0.5 * np.log(s_cc), s_ac / s_cc

    sds = (priors.fwhm_frac_sd * base[0], priors.ellipticity_sd, priors.angle_sd_deg * DEG)
    var_w = np.zeros(len(beams.fwhm))
    var_k = np.zeros(len(beams.fwhm))
    for k, sd in enumerate(sds):
        if np.all(np.asarray(sd) == 0):
            continue
        h = step * (base[0] if k == 0 else 1.0)
        up = list(base)
        down = list(base)
        up[k] = base[k] + h
        down[k] = np.maximum(base[k] - h, 1.0) if k == 1 else base[k] - h
        fu, fd = features(*up), features(*down)
        width = (fu[0] - fd[0]) / (up[k] - down[k])
        kappa = (fu[1] - fd[1]) / (up[k] - down[k])
        var_w += (width * sd) ** 2
        var_k += (kappa * sd) ** 2
    return np.sqrt(var_w), np.sqrt(var_k)


class BeamNuisances:
    """The columns, prior variances and prior means of the beam nuisances.

    Attributes
    ----------
    e_psi, e_amp : scipy.sparse.csr_matrix, shape (N, Q)
        Responses of the phase and amplitude residuals.
    var : ndarray, shape (Q,)
        Prior variances.
    mean : ndarray, shape (Q,)
        Prior means relative to the reference (non-zero for the widths,
        fitted at the reference).
    width_columns : ndarray of int, shape (D_w,)
        Which columns are the widths; ``width_detectors`` their detectors.
    """

    def __init__(self, e_psi, e_amp, var, mean, width_columns, width_detectors):
        self.e_psi, self.e_amp = e_psi, e_amp
        self.var, self.mean = var, mean
        self.width_columns, self.width_detectors = width_columns, width_detectors

    def shift(self):
        """``E mean``: what the prior means contribute to the residuals,
        (phase (N,), amplitude (N,))."""
        return self.e_psi @ self.mean, self.e_amp @ self.mean


def beam_nuisances(expansion, peak, groups, priors, width_scale):
    """The beam nuisances of a posterior, or None when there are none.

    Parameters
    ----------
    expansion : ForwardExpansion
        Built with ``beams``.
    peak : ndarray, shape (G,)
        The groups' peak amplitudes [K].
    groups : ndarray of int, shape (N,)
    priors : BeamPriorsConfig
    width_scale : ndarray, shape (n_det,)
        The widths at the reference (the prior's mean is 1).
    """
    resp = expansion.beam_responses()
    if resp is None or priors is None:
        return None
    width, kappa, tau = resp
    det = expansion.obs.det
    seen = np.unique(det)
    local = np.searchsorted(seen, det)
    n, d = len(det), len(seen)
    var, mean = [], []
    rows = np.arange(n)
    width_sd, kappa_sd = (v[seen] for v in beam_prior_sd(expansion.beams, priors))
    has_tau = np.bincount(local, weights=np.abs(tau), minlength=d) > 0
    blocks = [
        ("width", np.zeros(n), peak[groups] * width, width_sd, 1.0 - width_scale[seen],
         width_sd > 0),
        ("kappa", kappa, np.zeros(n), kappa_sd, np.zeros(d), kappa_sd > 0),
        ("tau", tau, np.zeros(n), np.full(d, priors.tau_frac_sd), np.zeros(d),
         has_tau & (priors.tau_frac_sd > 0)),
    ]
    blocks = [b for b in blocks if b[-1].any()]
    if not blocks:
        return None
    q = 0
    r_all, c_all, v_psi, v_amp = [], [], [], []
    width_columns = np.zeros(0, dtype=np.int64)
    width_detectors = seen[:0]
    for name, psi, amp, sd, mu, keep in blocks:
        on = keep[local]
        col = q + (np.cumsum(keep) - 1)[local[on]]
        r_all.append(rows[on])
        c_all.append(col)
        v_psi.append(psi[on])
        v_amp.append(amp[on])
        k = int(keep.sum())
        var.append(sd[keep] ** 2)
        mean.append(mu[keep])
        if name == "width":
            width_columns, width_detectors = q + np.arange(k), seen[keep]
        q += k
    r_all, c_all = np.concatenate(r_all), np.concatenate(c_all)
    e_psi = sparse.csr_matrix((np.concatenate(v_psi), (r_all, c_all)), shape=(n, q))
    e_amp = sparse.csr_matrix((np.concatenate(v_amp), (r_all, c_all)), shape=(n, q))
    return BeamNuisances(e_psi, e_amp, np.concatenate(var), np.concatenate(mean),
                         width_columns, width_detectors)
