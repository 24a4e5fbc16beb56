"""The truth of a simulation, kept apart from its observations: the
calibration, the detector offsets, the drawn ring perturbations and true
beams, and the random streams they come from."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from planck_bayes.errors import InputError
from planck_bayes.config import Config
from planck_bayes.mission.focalplane import FocalPlane
from planck_bayes.model.beams import nominal_beams
from planck_bayes.model.geometry import CalibrationParameters
from planck_bayes.units import ARCSEC, DEG

__all__ = ["Truth", "TrueBeams", "make_truth", "seeds", "beam_stream", "noise_streams", "tod_stream",
           "true_beams",
           "offsets_from_file", "true_drift"]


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
    beams : TrueBeams or None
        The true beams and detector response, when ``[beams]`` is not
        all defaults; None otherwise.
    drift : ndarray, shape (3, m) [rad]
        The non-linear drift coefficients of the ``[drift]`` model
        (:mod:`planck_bayes.model.drift`), rows psi_ref, alpha_frp, rho;
        m = 0 for the linear model.
    """

    calibration: CalibrationParameters
    detectors: np.ndarray
    dx: np.ndarray
    dy: np.ndarray
    star_tracker: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    nutation_phase: np.ndarray = field(default_factory=lambda: np.zeros(0))
    beams: "TrueBeams | None" = None
    drift: np.ndarray = field(default_factory=lambda: np.zeros((3, 0)))

    def offsets_arcsec(self) -> dict:
        """``{detector: (dx_arcsec, dy_arcsec)}``."""
        return {
            str(n): (float(a / ARCSEC), float(b / ARCSEC))
            for n, a, b in zip(self.detectors, self.dx, self.dy)
        }


@dataclass(frozen=True)
class TrueBeams:
    """The beams and response of each detector in one realisation.

    Attributes
    ----------
    fwhm : ndarray, shape (n_det,) [rad]
        Geometric-mean FWHM.
    ellipticity : ndarray, shape (n_det,)
        Max / min FWHM (1 for ``beams.model = "circular"``).
    angle : ndarray, shape (n_det,) [rad]
        Major axis from +along towards +cross (as ``FocalPlane.beam_angle``).
    tau_bol : ndarray, shape (n_det,) [s]
        Time constant (0: instantaneous).
    a_sat : ndarray, shape (n_det,) [K]
        Nonlinearity scale (inf: linear).
    """

    fwhm: np.ndarray
    ellipticity: np.ndarray
    angle: np.ndarray
    tau_bol: np.ndarray
    a_sat: np.ndarray

    def as_dict(self, names) -> dict:
        """``{detector: {fwhm_arcmin, ellipticity, angle_deg, tau_bol_s, a_sat_k}}``
        (a_sat None where linear)."""
        return {
            str(n): {"fwhm_arcmin": float(f / (DEG / 60)), "ellipticity": float(e),
                     "angle_deg": float(a / DEG), "tau_bol_s": float(t),
                     "a_sat_k": None if not np.isfinite(s) else float(s)}
            for n, f, e, a, t, s in zip(names, self.fwhm, self.ellipticity, self.angle,
                                        self.tau_bol, self.a_sat)
        }

    @classmethod
    def from_dict(cls, data: dict, names) -> "TrueBeams":
        rows = [data[str(n)] for n in names]
        return cls(
            fwhm=np.array([r["fwhm_arcmin"] for r in rows]) * (DEG / 60),
            ellipticity=np.array([r["ellipticity"] for r in rows], dtype=float),
            angle=np.array([r["angle_deg"] for r in rows]) * DEG,
            tau_bol=np.array([r["tau_bol_s"] for r in rows], dtype=float),
            a_sat=np.array([np.inf if r["a_sat_k"] is None else r["a_sat_k"] for r in rows]),
        )


def _fresh(seed) -> np.random.SeedSequence:
    if isinstance(seed, np.random.SeedSequence):
        # a fresh copy: spawning must not depend on what was spawned before
        return np.random.SeedSequence(seed.entropy, spawn_key=seed.spawn_key)
    return np.random.SeedSequence(seed)


def beam_stream(seed) -> np.random.Generator:
    """The fifth stream of ``seed``: the true beams' scatter.

    ``SeedSequence.spawn(5)[4]``; the four streams of :func:`seeds` are
    ``spawn(5)[:4]`` = ``spawn(4)``, so they draw what they drew before.
    """
    return np.random.default_rng(_fresh(seed).spawn(5)[4])


def noise_streams(seed) -> tuple[np.random.Generator, np.random.Generator]:
    """The sixth and seventh streams of ``seed``: the correlated star
    tracker and the gain drift (``SeedSequence.spawn(7)[5:]``; the first
    five are those of :func:`seeds` and :func:`beam_stream`, unchanged)."""
    children = _fresh(seed).spawn(7)
    return np.random.default_rng(children[5]), np.random.default_rng(children[6])


def tod_stream(seed) -> np.random.SeedSequence:
    """The eighth child of ``seed``: the time-ordered data's noise
    (:mod:`planck_bayes.tod.simulate`), ``SeedSequence.spawn(8)[7]``.

    A SeedSequence, not a Generator: the TOD simulator spawns one child per
    ring from it, so a ring's samples do not depend on which other rings
    are simulated. The first seven children are those of :func:`seeds`,
    :func:`beam_stream` and :func:`noise_streams`, unchanged, so the
    detection list ``simulate`` writes is unchanged too.
    """
    return _fresh(seed).spawn(8)[7]


def true_beams(config: Config, focal_plane: FocalPlane, rng: np.random.Generator) -> TrueBeams:
    """The true beams of one realisation (``config.beams``).

    Table values (FWHM; ellipticity and ``beam_angle`` for the elliptical
    model; ``tau_bol`` with time constants), per-channel replacements,
    then Gaussian per-detector scatter from ``rng``: FWHM times
    ``1 + N(0, fwhm_scatter_percent / 100)``, ellipticity ``1 + |e - 1 +
    N(0, ellipticity_scatter)|``, angle plus ``N(0, angle_scatter_deg)``,
    time constant times ``|1 + N(0, tau_scatter_percent / 100)|``.
    The three draws are made (as one (n_det, 3) array) whatever the model,
    so a change of model does not change the other draws.
    """
    b = config.beams
    n = len(focal_plane)
    fwhm, ell, angle, tau, a_sat = nominal_beams(b, focal_plane)
    elliptical = b.model == "elliptical"
    z = rng.standard_normal((n, 3))
    fwhm = fwhm * (1.0 + b.fwhm_scatter_percent / 100.0 * z[:, 0])
    if elliptical:
        ell = 1.0 + np.abs(ell - 1.0 + b.ellipticity_scatter * z[:, 1])
        angle = np.mod(angle + b.angle_scatter_deg * DEG * z[:, 2], np.pi)
    if b.tau_scatter_percent > 0:  # drawn after the three above: they stay as they were
        tau = np.abs(tau * (1.0 + b.tau_scatter_percent / 100.0 * rng.standard_normal(n)))
    if np.any(fwhm <= 0):
        raise InputError("beams.fwhm_scatter_percent", b.fwhm_scatter_percent,
                         "too large: a detector's true FWHM came out non-positive")
    return TrueBeams(fwhm=fwhm, ellipticity=ell, angle=angle, tau_bol=tau, a_sat=a_sat)


def seeds(seed) -> list[np.random.Generator]:
    """Independent streams: detector offsets, star tracker, nutation, detections.

    Parameters
    ----------
    seed : int or numpy.random.SeedSequence

    Returns
    -------
    list of 4 numpy.random.Generator
    """
    return [np.random.default_rng(s) for s in _fresh(seed).spawn(4)]


def offsets_from_file(path, focal_plane: FocalPlane, format: str = "auto"):
    """Offsets that move ``focal_plane``'s detectors onto a true focal plane
    given as a file (``[truth] offsets_file``).

    Parameters
    ----------
    path : str or path-like
    focal_plane : FocalPlane
        The nominal positions.
    format : str
        ``"flown-j12"``, ``"flown-j34"`` (:mod:`planck_bayes.mission.flown`),
        ``"table"``, ``"rimo"``, ``"levels"``
        (:mod:`planck_bayes.mission.focalplane_io`) or ``"auto"``
        (flown-j12 when a header line names ``theta_uv_j12``, else by
        extension).

    Returns
    -------
    dx, dy : ndarray, shape (len(focal_plane),) [rad]
        File position minus nominal position; 0 where the file lacks the
        detector.

    Raises
    ------
    InputError
        An unreadable file, an unknown format, no detector in common.
    """
    from pathlib import Path

    from planck_bayes.mission import flown, focalplane_io

    path = Path(path)
    if format == "auto":
        format = "table" if path.suffix.lower() in (".ecsv", ".csv") else None
        if format is None and path.suffix.lower() not in (".fits", ".fit", ".gz"):
            try:
                head = path.read_text(encoding="utf-8", errors="replace")[:20000]
            except OSError as exc:
                raise InputError("truth.offsets_file", str(path), f"cannot read: {exc}") from None
            format = "flown-j12" if "theta_uv_j12" in head else "levels"
        format = format or "rimo"
    if format.startswith("flown-"):
        return flown.flown_offsets(flown.read_flown_focal_plane(path), focal_plane,
                                   pair=format.split("-", 1)[1])
    if format not in focalplane_io.FORMATS:
        raise InputError("truth.offsets_format", format, "unknown format")
    true_fp = focalplane_io.read_focal_plane(path, format)
    where = {str(n): k for k, n in enumerate(true_fp.names)}
    common = [i for i, n in enumerate(focal_plane.names) if str(n) in where]
    if not common:
        raise InputError("truth.offsets_file", str(path),
                         "no detector in common with the mission's focal plane")
    dx = np.zeros(len(focal_plane))
    dy = np.zeros(len(focal_plane))
    for i in common:
        k = where[str(focal_plane.names[i])]
        dx[i] = true_fp.x[k] - focal_plane.x[i]
        dy[i] = true_fp.y[k] - focal_plane.y[i]
    return dx, dy


def true_drift(config: Config) -> np.ndarray:
    """The non-linear drift coefficients of ``[truth] drift_arcsec``, (3, m) [rad]."""
    from planck_bayes.model.drift import CALIBRATION, DriftModel

    m = DriftModel.from_config(config.drift, config.mission,
                               mission_days=config.drift_span_days).n_extra
    out = np.zeros((3, m))
    for name, coef in config.truth.drift_arcsec:
        out[CALIBRATION.index(name)] = np.asarray(coef, dtype=float) * ARCSEC
    return out


def make_truth(config: Config, focal_plane: FocalPlane) -> Truth:
    """The truth of ``config`` (calibration and detector offsets).

    Random offsets (``truth.detector_offsets = "random"``) come from the
    first stream of :func:`seeds` of ``config.seed``; the offsets of
    ``truth.offsets_file`` (:func:`offsets_from_file`) add to the others.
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
    if t.offsets_file:
        fdx, fdy = offsets_from_file(t.offsets_file, focal_plane, t.offsets_format)
        dx += fdx
        dy += fdy
    rng = seeds(config.seed)[0]
    if "random" in t.detector_offsets:
        d = rng.standard_normal((n, 2)) * t.offset_sigma_arcsec * ARCSEC
        dx += d[:, 0]
        dy += d[:, 1]
    return Truth(calibration=calibration, detectors=np.asarray(focal_plane.names), dx=dx, dy=dy,
                 drift=true_drift(config))
