"""The truth of a simulation, kept apart from its observations: the
calibration, the detector offsets and the drawn ring perturbations, and
the random streams they come from."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from planck_bayes.mission.config import Config
from planck_bayes.mission.focalplane import FocalPlane
from planck_bayes.model.geometry import CalibrationParameters
from planck_bayes.units import ARCSEC

__all__ = ["Truth", "make_truth", "seeds"]


@dataclass(frozen=True)
class Truth:
    """The true parameters of a simulation, kept apart from the observations.

    Attributes
    ----------
    calibration : CalibrationParameters
    detectors : ndarray of str, shape (n_det,)
    dx, dy : ndarray, shape (n_det,) [rad]
        Detector offsets from nominal, nominal scan / cross-scan frame.
    star_tracker : ndarray, shape (n_rings, 2) [rad]
        Reported minus true spin axis: (dlon cos lat, dlat).
    nutation_phase : ndarray, shape (n_rings,) [rad]
    """

    calibration: CalibrationParameters
    detectors: np.ndarray
    dx: np.ndarray
    dy: np.ndarray
    star_tracker: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    nutation_phase: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def offsets_arcsec(self) -> dict:
        """``{detector: (dx_arcsec, dy_arcsec)}``."""
        return {
            str(n): (float(a / ARCSEC), float(b / ARCSEC))
            for n, a, b in zip(self.detectors, self.dx, self.dy)
        }


def seeds(seed) -> list[np.random.Generator]:
    """Independent streams: detector offsets, star tracker, nutation, detections.

    Parameters
    ----------
    seed : int or numpy.random.SeedSequence

    Returns
    -------
    list of 4 numpy.random.Generator
    """
    if isinstance(seed, np.random.SeedSequence):
        # a fresh copy: spawning must not depend on what was spawned before
        ss = np.random.SeedSequence(seed.entropy, spawn_key=seed.spawn_key)
    else:
        ss = np.random.SeedSequence(seed)
    return [np.random.default_rng(s) for s in ss.spawn(4)]


def make_truth(config: Config, focal_plane: FocalPlane) -> Truth:
    """The truth of ``config`` (calibration and detector offsets).

    Random offsets (``truth.detector_offsets = "random"``) come from the
    first stream of :func:`seeds` of ``config.seed``.
    """
    t = config.truth
    calibration = CalibrationParameters.from_arcsec(
        psi_ref0=t.psi_ref0_arcsec, psi_ref1=t.psi_ref1_arcsec,
        alpha_frp0=t.alpha_frp0_arcsec, alpha_frp1=t.alpha_frp1_arcsec,
        rho0=t.rho0_arcsec, rho1=t.rho1_arcsec,
    )
    n = len(focal_plane)
    dx = np.zeros(n)
    dy = np.zeros(n)
    if "focal-length" in t.detector_offsets:
        dx += t.focal_length_fraction * focal_plane.x
        dy += t.focal_length_fraction * focal_plane.y
    for name, ox, oy in t.offsets:
        k = focal_plane.index(name)
        dx[k] += ox * ARCSEC
        dy[k] += oy * ARCSEC
    rng = seeds(config.seed)[0]
    if "random" in t.detector_offsets:
        d = rng.standard_normal((n, 2)) * t.offset_sigma_arcsec * ARCSEC
        dx += d[:, 0]
        dy += d[:, 1]
    return Truth(calibration=calibration, detectors=np.asarray(focal_plane.names), dx=dx, dy=dy)
