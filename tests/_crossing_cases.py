"""A LiteBIRD-like crossing case shared by the crossing tests: LiteBIRD's
scan (SpinningScan's defaults), four detectors of 30 arcmin beams up to
3 deg from the boresight, Jupiter over two weeks of March 2030 (51 deg
from the anti-Sun line, within the scan's reach of 95 deg)."""

from __future__ import annotations

import warnings
from functools import lru_cache

import numpy as np
from astropy.time import Time

from planck_bayes.mission.focalplane import FocalPlane
from planck_bayes.mission.scanning import SpinningScan
from planck_bayes.model.geometry import CalibrationParameters
from planck_bayes.units import ARCMIN, ARCSEC, DEG

START = Time("2030-03-15", scale="tt")
DAYS = 14.0
PLANETS = ("jupiter",)
#: The detectors whose offsets the tests sample (the others stay nominal).
SAMPLED = ("d1", "d3")


def spinning_config(start: str, n_rings: int, focal_plane_path, extra: str = "") -> str:
    """A mission configuration of LiteBIRD's scan (SpinningScan's defaults)
    from ``start`` over ``n_rings`` hours, Jupiter only, no nutation, the
    focal plane at ``focal_plane_path``; ``extra`` is TOML appended."""
    return f"""
[mission]
start = "{start}"
n_rings = {n_rings}
planets = ["jupiter"]
boresight_deg = 50.0
focal_plane = "{focal_plane_path}"
[scanning]
law = "spinning"
[noise]
spin_rpm = 0.05
sigma_nu_arcsec = 0.0
snr_min = 5.0
""" + extra


def focal_plane() -> FocalPlane:
    """Four 143 GHz detectors (the paper's brightness table), NET 50 uK s^0.5."""
    return FocalPlane(names=["d0", "d1", "d2", "d3"], instrument=["HFI"] * 4,
                      channel_ghz=[143] * 4, x=np.array([0.0, 2.0, -2.0, 1.5]) * DEG,
                      y=np.array([0.0, 0.0, 0.5, -3.0]) * DEG, fwhm=np.full(4, 30 * ARCMIN),
                      net_k_sqrt_s=np.full(4, 50e-6))


@lru_cache(maxsize=1)
def found():
    """find_crossings of the case (about a second)."""
    from planck_bayes.simulation.crossings import find_crossings

    with warnings.catch_warnings():  # ERFA's "dubious year" for leap seconds after 2030
        warnings.simplefilter("ignore")
        return find_crossings(SpinningScan(), focal_plane(), PLANETS, start=START,
                              duration_days=DAYS)


def random_truth(rng, globals_sd_arcsec=30.0, offset_sd_arcsec=10.0):
    """Globals N(0, 30 arcsec); the sampled detectors' offsets N(0, 10 arcsec)."""
    from planck_bayes.simulation.crossings import CrossingTruth

    fp = focal_plane()
    cal = CalibrationParameters.from_arcsec(
        **dict(zip(CalibrationParameters.NAMES, rng.normal(0, globals_sd_arcsec, 6))))
    on = np.isin(fp.names, SAMPLED)
    dx, dy = (on * rng.normal(0, offset_sd_arcsec, len(fp)) * ARCSEC for _ in range(2))
    return CrossingTruth(cal, dx, dy)


def truth_params(truth) -> np.ndarray:
    """The truth in the posterior's parameters [arcsec]: globals, then the
    sampled detectors' (dx, dy)."""
    fp = focal_plane()
    idx = [fp.index(d) for d in SAMPLED]
    offs = np.stack([truth.dx[idx], truth.dy[idx]], axis=1).ravel()
    return np.concatenate([truth.calibration.as_vector(), offs]) / ARCSEC


def simulate(seed, truth, **kw):
    """simulate_crossings of the case (``kw``: its noise options)."""
    from planck_bayes.simulation.crossings import simulate_crossings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return simulate_crossings(SpinningScan(), focal_plane(), truth, planets=PLANETS,
                                  start=START, duration_days=DAYS, seed=seed, found=found(), **kw)


#: The Planck pair's detectors whose offsets are sampled.
PLANCK_DETECTORS = ("217-1", "LFI-27M")
_PLANCK_PAIRS = {}


def planck_pair(short_mission):
    """(ring posterior, crossing posterior) of conftest's short mission, the
    detections taken as crossings, both at the least-squares reference:
    built once for the crossing tests (the crossing series costs 0.7 s)."""
    from planck_bayes.bayes.posterior.crossing_density import CrossingPosterior
    from planck_bayes.bayes.posterior.density import Posterior
    from planck_bayes.detections.crossings import CrossingList

    _, obs, lsq = short_mission
    key = id(obs)
    if key not in _PLANCK_PAIRS:
        ring = Posterior(obs, detectors=PLANCK_DETECTORS, reference=lsq.calibration)
        cross = CrossingPosterior(CrossingList.from_observations(obs),
                                  detectors=PLANCK_DETECTORS, reference=lsq.calibration)
        _PLANCK_PAIRS[key] = (obs, ring, cross)
    return _PLANCK_PAIRS[key][1:]
