"""A configuration with a continuous scan (``[scanning] law = "spinning"``)
as the crossing simulator's inputs, and its simulation.

:func:`crossing_mission` reads the scan
(:func:`~planck_bayes.mission.scanning.spinning_scan_of`), the focal plane
as the configuration selects it (``mission.detectors``,
``mission.channels``), the planets, the span (``mission.n_rings *
ring_hours``, from ``mission.start``), the observer (``[orbit]``) and the
noise: ``noise.snr_min``, ``sigma_nu_arcsec`` and ``phase_coefficient``
(eq. 9), ``star_tracker_arcsec`` as each pass's attitude error about each
ecliptic axis (white between passes), and ``star_tracker_corr_arcsec``
as a correlated one beside it, its correlation time
``star_tracker_corr_rings * mission.ring_hours`` hours (a "ring" of a
continuous scan is a unit of time; docs/crossings.md). The planets'
brightness temperatures are Table 1 with the ``[brightness]``
replacements, every channel it lacks interpolated linearly in log
frequency (:func:`~planck_bayes.model.photometry.interpolated_brightness_table`:
an assumption, docs/litebird.md).

The truth of ``simulate`` is the configuration's ``[truth]``
(:func:`~planck_bayes.simulation.truth.make_truth`: the globals, the
offsets, a non-linear drift's coefficients); the noise is drawn from
the second child of ``SeedSequence(config.seed)``.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from astropy.table import Table

from planck_bayes._io import companion
from planck_bayes.config import Config
from planck_bayes.detections.crossings import CrossingList
from planck_bayes.errors import InputError
from planck_bayes.mission.focalplane import FocalPlane
from planck_bayes.mission.focalplane_io import focal_plane_of
from planck_bayes.mission.orbit import observer_of
from planck_bayes.mission.scanning import spinning_scan_of
from planck_bayes.model.drift import DriftModel
from planck_bayes.model.photometry import interpolated_brightness_table
from planck_bayes.simulation.crossings import CrossingTruth, find_crossings, simulate_crossings
from planck_bayes.simulation.storage import _atomic_write_table, _common_meta
from planck_bayes.simulation.truth import make_truth
from planck_bayes.units import ARCSEC

__all__ = ["CrossingMission", "crossing_mission", "config_truth", "simulate_mission",
           "write_crossings", "read_crossings"]


@dataclass(frozen=True)
class CrossingMission:
    """What the crossing simulator needs of a configuration (module notes).

    Attributes
    ----------
    scan : SpinningScan
    focal_plane : FocalPlane
    planets : tuple of str
    start : astropy.time.Time
    duration_days : float
    brightness : dict
        ``{planet: {GHz: K}}``, every channel of the focal plane.
    snr_min, sigma_nu_arcsec, phase_coefficient, sigma_attitude_arcsec : float
    sigma_attitude_corr_arcsec, attitude_corr_hours : float
        The correlated attitude error's sd [arcsec] (0: none) and
        correlation time [h].
    aberration : bool
    observer : object
        :func:`~planck_bayes.mission.orbit.observer_of`'s.
    drift : DriftModel or None
        The ``[drift]`` model (None: linear).
    """

    scan: object
    focal_plane: FocalPlane
    planets: tuple
    start: object
    duration_days: float
    brightness: dict
    snr_min: float
    sigma_nu_arcsec: float
    phase_coefficient: float
    sigma_attitude_arcsec: float
    aberration: bool
    observer: object
    drift: object
    sigma_attitude_corr_arcsec: float = 0.0
    attitude_corr_hours: float = 24.0

    def find(self, *, duration_days=None, planets=None):
        """:func:`~planck_bayes.simulation.crossings.find_crossings` of the
        mission (or of its first ``duration_days``, or of ``planets``)."""
        with warnings.catch_warnings():  # ERFA's "dubious year" for leap seconds after 2030
            warnings.filterwarnings("ignore", message=".*dubious year.*")
            return find_crossings(self.scan, self.focal_plane, self.planets if planets is None
                                  else planets, start=self.start,
                                  duration_days=self.duration_days if duration_days is None
                                  else duration_days,
                                  aberration=self.aberration, observer=self.observer)


def crossing_mission(config: Config) -> CrossingMission:
    """The crossing simulator's inputs of ``config`` (module notes).

    Raises
    ------
    InputError
        A configuration whose scan is not ``spinning``, or a channel
        outside the brightness table's range.
    """
    if config.scanning.law != "spinning":
        raise InputError("scanning.law", config.scanning.law,
                         "the crossing simulator takes a continuous scan (law = \"spinning\")")
    m, n = config.mission, config.noise
    fp = focal_plane_of(config)
    days = m.n_rings * m.ring_hours / 24.0
    drift = DriftModel.from_config(config.drift, m, mission_days=config.drift_span_days)
    return CrossingMission(
        scan=spinning_scan_of(config), focal_plane=fp, planets=tuple(m.planets),
        start=config.start_time, duration_days=float(days),
        brightness=interpolated_brightness_table(config.brightness_table(), fp.channel_ghz),
        snr_min=float(n.snr_min), sigma_nu_arcsec=float(n.sigma_nu_arcsec),
        phase_coefficient=float(n.phase_coefficient),
        sigma_attitude_arcsec=float(n.star_tracker_arcsec), aberration=bool(m.aberration),
        observer=observer_of(config), drift=None if drift.n_extra == 0 else drift,
        sigma_attitude_corr_arcsec=float(n.star_tracker_corr_arcsec),
        attitude_corr_hours=float(n.star_tracker_corr_rings * m.ring_hours))


def config_truth(config: Config, focal_plane: FocalPlane) -> CrossingTruth:
    """The ``[truth]`` of ``config`` as a :class:`CrossingTruth`."""
    t = make_truth(config, focal_plane)
    drift = DriftModel.from_config(config.drift, config.mission,
                                   mission_days=config.drift_span_days)
    return CrossingTruth(t.calibration, np.asarray(t.dx), np.asarray(t.dy),
                         drift=None if drift.n_extra == 0 else drift,
                         drift_extra=t.drift if drift.n_extra else None)


def simulate_mission(mission: CrossingMission, truth: CrossingTruth, *, seed, found=None,
                     search_days=None, planets=None, noise_free=False):
    """:func:`~planck_bayes.simulation.crossings.simulate_crossings` of the
    mission with ``truth``: the crossings of its first ``search_days``
    (default all) of ``planets`` (default the mission's; ``found``, the
    search's result for them), the drift's clock always the whole
    mission's, so a shorter span measures the same parameters. ERFA's
    "dubious year" warnings (UTC beyond its leap-second table: the scan's
    epochs a few seconds off in TDB, the same for the simulator and the
    fit) are not shown."""
    planets = mission.planets if planets is None else tuple(planets)
    if found is None:
        found = mission.find(duration_days=search_days, planets=planets)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*dubious year.*")
        return simulate_crossings(
            mission.scan, mission.focal_plane, truth, planets=planets, start=mission.start,
            duration_days=mission.duration_days, seed=seed, snr_min=mission.snr_min,
            sigma_nu_arcsec=mission.sigma_nu_arcsec, phase_coefficient=mission.phase_coefficient,
            sigma_attitude_arcsec=mission.sigma_attitude_arcsec,
            sigma_attitude_corr_arcsec=mission.sigma_attitude_corr_arcsec,
            attitude_corr_hours=mission.attitude_corr_hours, brightness_table=mission.brightness,
            aberration=mission.aberration, observer=mission.observer, found=found,
            noise_free=noise_free)


def write_crossings(sim, config: Config, path) -> list:
    """Write a crossing simulation: ``path`` (``.ecsv`` added when it has
    no suffix) the crossing table
    (:meth:`~planck_bayes.detections.crossings.CrossingList.to_table`, the
    configuration, seed and version in its metadata, ``kind =
    "crossings"``) and beside it ``STEM.truth.ecsv``: per crossing its
    true time [s from its epoch], ordinate [arcsec] and pass's attitude
    error [arcsec], the true globals and offsets in its metadata. Each
    written atomically; returns the paths."""
    path = Path(path)
    path = path if path.suffix else path.with_name(path.name + ".ecsv")
    truth_path = companion(path, "truth", ".ecsv")
    meta = _common_meta(config)
    table = sim.crossings.to_table()
    table.meta = dict(meta, kind="crossings", truth_file=truth_path.name)
    t = sim.truth
    names = np.asarray(sim.crossings.focal_plane.names).astype(str)
    truth = Table()
    truth["detector"] = table["detector"]
    truth["planet"] = table["planet"]
    truth["true_time_s"] = np.asarray(sim.true_time_s, float)
    truth["true_eta_arcsec"] = np.asarray(sim.true_eta, float) / ARCSEC
    for k, axis in enumerate("xyz"):
        truth[f"attitude_error_{axis}_arcsec"] = sim.attitude_error[:, k] / ARCSEC
    truth.meta = dict(meta, kind="crossing truth", calibration_arcsec=t.calibration.as_arcsec(),
                      detector_offsets_arcsec={str(n): [float(a / ARCSEC), float(b / ARCSEC)]
                                               for n, a, b in zip(names, t.dx, t.dy)})
    for tab, p in ((table, path), (truth, truth_path)):
        _atomic_write_table(tab, p)
    return [path, truth_path]


def read_crossings(path, config: Config | None = None):
    """A crossing table written by :func:`write_crossings` as a crossing
    list: the mission from its metadata (or ``config``), the attitude from
    the scan law and the planets from the ephemeris
    (:meth:`~planck_bayes.detections.crossings.CrossingList.from_table`).

    Returns
    -------
    crossings : CrossingList
    config : Config
    truth : dict or None
        ``calibration_arcsec`` and ``detector_offsets_arcsec`` of the truth
        file beside it, when it is there.

    Raises
    ------
    InputError
        A file that is not a crossing table, or has no configuration and
        none is given.
    """
    path = Path(path)
    try:
        table = Table.read(path, format="ascii.ecsv")
    except Exception as exc:  # noqa: BLE001 - any unreadable file is the user's input
        raise InputError("CROSSINGS", str(path), f"not a readable ECSV crossing table ({exc})")
    if config is None:
        if table.meta.get("kind") != "crossings" or "config" not in table.meta:
            raise InputError("CROSSINGS", str(path), "has no crossing simulation's metadata "
                             "(kind = crossings, config): give --config")
        config = Config.from_dict(table.meta["config"])
    mission = crossing_mission(config)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*dubious year.*")
        crossings = CrossingList.from_table(
            table, scan=mission.scan, focal_plane=mission.focal_plane, planets=mission.planets,
            start=mission.start, duration_days=mission.duration_days,
            aberration=mission.aberration, observer=mission.observer,
            sigma_attitude_arcsec=mission.sigma_attitude_arcsec,
            sigma_attitude_corr_arcsec=mission.sigma_attitude_corr_arcsec,
            attitude_corr_hours=mission.attitude_corr_hours)
    truth = None
    truth_path = path.with_name(table.meta["truth_file"]) if "truth_file" in table.meta else \
        companion(path, "truth", ".ecsv")
    if truth_path.exists():
        meta = Table.read(truth_path, format="ascii.ecsv").meta
        truth = {k: meta[k] for k in ("calibration_arcsec", "detector_offsets_arcsec") if k in meta}
    return crossings, config, truth
