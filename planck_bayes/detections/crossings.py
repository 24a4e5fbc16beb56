"""Crossings as arrays ready for an estimator: the detection list of a scan
without rings.

A :class:`CrossingList` holds, per crossing of a planet by a detector, the
reconstructed attitude about it (:mod:`planck_bayes.model.local_attitude`),
the planet there, and what the pipeline measured: the crossing's time and
its amplitude, with errors. The crossing's model
(:func:`~planck_bayes.model.local_attitude.crossing_observables`) turns
the calibration into the on-board phase at the closest approach, so the
time is fitted as that phase: ``phase = attitude.phase(time_s)``, its
error ``rate * time_err_s``.

A scan without rings: :meth:`CrossingList.from_table` reads a crossing
list (each crossing's detector, planet, observed time as an astropy
``Time``, errors, amplitude) and builds its attitude from the scan law
and its planet from the ephemeris (:func:`scan_geometry`, the
simulator's function too); :meth:`CrossingList.to_table` writes one.

A ring's detections are crossings too (:meth:`CrossingList.from_observations`:
each detection's attitude the ring's, its time zero at the observed
phase), and a crossing list is also an
:class:`~planck_bayes.detections.observations.Observations`
(:meth:`CrossingList.observations`: the phase, the spin axis at the
crossing, the pass as the ring), for the noise operator and the
least-squares tables.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

import astropy.units as u
from astropy.table import Table
from astropy.time import Time

from planck_bayes.detections.observations import Observations
from planck_bayes.detections.transits import transit_labels
from planck_bayes.errors import InputError
from planck_bayes.mission import ephemeris as _eph
from planck_bayes.mission.focalplane import FocalPlane
from planck_bayes.mission.rings import mission_days
from planck_bayes.model.clock import MissionClock
from planck_bayes.model.local_attitude import LinearPlanet, PrecessingAttitude, RingAttitude
from planck_bayes.units import ARCSEC, DEG

__all__ = ["CrossingList", "scan_geometry", "CROSSING_COLUMNS"]

#: The columns of a crossing table (:meth:`CrossingList.from_table`).
CROSSING_COLUMNS = ("detector", "planet", "time", "time_err_s", "amplitude_k", "amplitude_err_k")
_RATE_STEP_S = 600.0  # half-step of the anti-Sun line's and the planets' rates [s]


def scan_geometry(scan, planets, planet, epoch_jd, *, start, aberration=True, observer=None):
    """The attitude and the planets of a spinning scan about epochs.

    Parameters
    ----------
    scan : SpinningScan
        Its time zero at ``start``.
    planets : tuple of str
    planet : ndarray of int, shape (N,)
        Index into ``planets`` of each crossing.
    epoch_jd : (ndarray, ndarray), shape (N,) each
        Two-part TDB Julian dates of the epochs.
    start : astropy.time.Time
    aberration, observer
        As :func:`~planck_bayes.mission.ephemeris.apparent_vectors`'s.

    Returns
    -------
    attitude : PrecessingAttitude
        About each epoch; the anti-Sun longitude (the geometric Sun from
        the observer, plus pi) and its rate from the ephemeris at the
        epoch and 600 s either side.
    planet_track : LinearPlanet
        The apparent planet at the epoch, its rate from 600 s either side.
    radius : ndarray, shape (N,) [rad]
        The planet disc's angular radius.
    """
    e1, e2 = (np.asarray(e, dtype=float) for e in epoch_jd)
    j1, j2 = _eph.to_jd_tdb(start, split=True)
    t0 = ((e1 - float(j1)) + (e2 - float(j2))) * 86400.0  # [s from start]
    h = _RATE_STEP_S

    def anti_sun(shift):
        times = Time(e1, e2 + shift / 86400.0, format="jd", scale="tdb")
        return _eph.sun_longitude(times, observer=observer) * DEG + np.pi

    lon, plus, minus = anti_sun(0.0), anti_sun(h), anti_sun(-h)
    rate = np.angle(np.exp(1j * (plus - minus))) / (2 * h)
    attitude = PrecessingAttitude.from_scan(scan, t0, lon, rate)
    sel = (np.asarray(planet), np.arange(len(e1)))
    vecs = [_eph.apparent_vectors(planets, e1 + (e2 + shift / 86400.0), aberration=aberration,
                                  observer=observer) for shift in (0.0, h, -h)]
    p0, pp, pm = (v[0][sel] for v in vecs)
    radius = np.stack([0.5 * _eph.angular_diameter(name, vecs[0][1][j])
                       for j, name in enumerate(planets)])[sel]
    return attitude, LinearPlanet(p0, (pp - pm) / (2 * h)), radius

_ARRAYS = ("ring", "det", "planet", "day", "time_s", "time_err_s", "amp", "amp_err", "radius")


@dataclass(frozen=True)
class CrossingList:
    """One entry per crossing, radians and seconds throughout.

    Attributes
    ----------
    ring : ndarray of int, shape (N,)
        The pass (a ring, or one spin period of a continuous scan): the
        crossings that share an attitude error.
    det, planet : ndarray of int, shape (N,)
        Index into ``focal_plane``; into ``planets``.
    day : ndarray, shape (N,)
        The epoch of the drift [days of TT from the mission's start]: the
        crossing's (a ring's detection: its ring's mid-epoch).
    attitude : RingAttitude or PrecessingAttitude
        The reconstructed attitude about each crossing, ``t_rel`` [s] from
        its epoch.
    planet_track : LinearPlanet
        The planet's apparent direction about each crossing.
    radius : ndarray, shape (N,) [rad]
        The planet disc's angular radius.
    time_s, time_err_s : ndarray, shape (N,) [s]
        The observed crossing time from the crossing's epoch, and its error.
    amp, amp_err : ndarray, shape (N,) [K]
        The observed peak amplitude and its error.
    focal_plane : FocalPlane
    planets : tuple of str
    clock : MissionClock
        The mission's first and last epochs (the drift's ``t``).
    epoch_jd : (ndarray, ndarray), optional
        Each crossing's epoch as a two-part TDB Julian date.
    sigma_star_tracker, sigma_nutation : float [rad]
        The attitude errors per pass (default none). On rings the ring
        model's (the spin axis's error per coordinate, the nutation's
        amplitude); on a scan without rings ``sigma_star_tracker`` is the
        sd of the pass's attitude error about each ecliptic axis and
        ``sigma_nutation`` the amplitude of each pass's body tilt against
        its spin axis, fixed in the spinning frame, its direction random
        (:class:`~planck_bayes.model.local_attitude.TiltedAttitude`).
    sigma_attitude_corr : float [rad]
        On a scan without rings, a correlated attitude error beside it
        (default none): about each ecliptic axis an AR(1) process over the
        passes of this stationary sd, constant over a pass, its
        correlation ``exp(-|dt| / attitude_corr_s)`` between passes
        ``dt`` apart (``ring`` numbering the spin periods from the start,
        as the simulator and :meth:`from_table` number them).
    attitude_corr_s : float [s]
        Its correlation time; > 0.
    """

    ring: np.ndarray
    det: np.ndarray
    planet: np.ndarray
    day: np.ndarray
    attitude: object
    planet_track: LinearPlanet
    radius: np.ndarray
    time_s: np.ndarray
    time_err_s: np.ndarray
    amp: np.ndarray
    amp_err: np.ndarray
    focal_plane: FocalPlane
    planets: tuple
    clock: MissionClock
    epoch_jd: tuple | None = None
    sigma_star_tracker: float = 0.0
    sigma_nutation: float = 0.0
    sigma_attitude_corr: float = 0.0
    attitude_corr_s: float = 86400.0

    def __post_init__(self):
        n = len(self.ring)
        for name in _ARRAYS:
            if np.shape(getattr(self, name)) != (n,):
                raise ValueError(f"{name} has shape {np.shape(getattr(self, name))}, expected ({n},)")
        if len(self.attitude) != n or np.shape(self.planet_track.direction) != (n, 3):
            raise ValueError("the attitude and the planet track must have one entry per crossing")
        if not np.all(np.asarray(self.time_err_s) > 0) or not np.all(np.asarray(self.amp_err) > 0):
            raise ValueError("time_err_s and amp_err must be positive")
        if n and (np.min(self.det) < 0 or np.max(self.det) >= len(self.focal_plane)):
            raise ValueError("det must index the focal plane")
        if not (self.sigma_nutation >= 0 and self.sigma_attitude_corr >= 0
                and self.attitude_corr_s > 0):
            raise ValueError("sigma_nutation and sigma_attitude_corr must be >= 0, "
                             "attitude_corr_s > 0")
        if self.sigma_attitude_corr and isinstance(self.attitude, RingAttitude):
            raise ValueError("on rings the correlated star tracker is the ring model's "
                             "(PosteriorOptions.star_tracker_corr): sigma_attitude_corr must be 0")

    def __len__(self) -> int:
        return len(self.ring)

    @property
    def rate(self) -> float:
        """The spin rate [rad/s]."""
        return float(self.attitude.rate)

    @property
    def phase(self) -> np.ndarray:
        """The on-board phase at the observed crossing time [rad], unwrapped."""
        return self.attitude.phase(self.time_s)

    @property
    def phase_err(self) -> np.ndarray:
        """Its error [rad of spin phase]."""
        return self.rate * np.asarray(self.time_err_s, dtype=float)

    @property
    def boresight(self) -> float:
        """The nominal boresight angle the attitude assumes [rad]."""
        return float(self.attitude.boresight)

    def subset(self, index) -> "CrossingList":
        """The crossings ``index`` selects (a boolean mask or indices)."""
        index = np.asarray(index)
        if index.dtype == bool:
            index = np.flatnonzero(index)
        arrays = {name: np.asarray(getattr(self, name))[index] for name in _ARRAYS}
        epoch = None if self.epoch_jd is None else tuple(np.asarray(e)[index] for e in self.epoch_jd)
        return CrossingList(attitude=self.attitude.subset(index),
                            planet_track=self.planet_track.subset(index),
                            focal_plane=self.focal_plane, planets=self.planets, clock=self.clock,
                            epoch_jd=epoch, sigma_star_tracker=self.sigma_star_tracker,
                            sigma_nutation=self.sigma_nutation,
                            sigma_attitude_corr=self.sigma_attitude_corr,
                            attitude_corr_s=self.attitude_corr_s, **arrays)

    def observations(self) -> Observations:
        """The crossings as :class:`Observations`: the phase and its error
        as :attr:`phase`, :attr:`phase_err`; the spin axis at the crossing;
        the pass as the ring; transits grouped by gaps in ``day``
        (:func:`~planck_bayes.detections.transits.transit_labels`)."""
        names = np.asarray(self.planets)[self.planet]
        labels = transit_labels(self.day, names)
        n_transits = labels.max() + 1 if len(labels) else 0
        transit_planet = tuple(str(names[labels == k][0]) for k in range(n_transits))
        sigma_pointing = np.hypot(self.sigma_star_tracker, self.sigma_nutation / np.sqrt(2))
        return Observations(
            ring=np.asarray(self.ring, dtype=np.int64), det=np.asarray(self.det, dtype=np.int64),
            planet=np.asarray(self.planet, dtype=np.int64), transit=labels,
            t=self.clock.t(self.day), day=np.asarray(self.day, dtype=float),
            spin=self.attitude.spin_axis(), planet_vec=self.planet_track(np.zeros(len(self))),
            radius=np.asarray(self.radius, dtype=float),
            phase=np.mod(self.phase, 2 * np.pi), phase_err=self.phase_err,
            amp=np.asarray(self.amp, dtype=float), amp_err=np.asarray(self.amp_err, dtype=float),
            focal_plane=self.focal_plane, planets=tuple(self.planets),
            transit_planet=transit_planet, ring_max=int(np.max(self.ring)) if len(self) else 0,
            clock=self.clock, boresight=self.boresight, sigma_pointing=float(sigma_pointing),
            sigma_star_tracker=float(self.sigma_star_tracker),
            sigma_nutation=float(self.sigma_nutation), spin_rpm=self.rate * 60.0 / (2 * np.pi))

    def to_table(self) -> Table:
        """The crossing table (:data:`CROSSING_COLUMNS`): each crossing's
        detector and planet, its observed time (an astropy ``Time``, TDB,
        two-part: the epoch plus ``time_s``; written to ECSV as its two
        parts), the time's error [s], the amplitude and its error [K].

        Raises
        ------
        ValueError
            A list without epochs (a ring's detections).
        """
        if self.epoch_jd is None:
            raise ValueError("the crossings have no epochs (a ring's detections): no time to write")
        table = Table()
        table["detector"] = np.asarray(self.focal_plane.names)[self.det]
        table["planet"] = np.asarray(self.planets)[self.planet]
        e1, e2 = self.epoch_jd
        table["time"] = Time(e1, e2 + np.asarray(self.time_s) / 86400.0, format="jd", scale="tdb")
        # ECSV keeps both parts (its default, the formatted value, is 40 us coarse)
        table["time"].info.serialize_method["ecsv"] = "jd1_jd2"
        table["time_err_s"] = np.asarray(self.time_err_s, dtype=float) * u.s
        table["amplitude_k"] = np.asarray(self.amp, dtype=float) * u.K
        table["amplitude_err_k"] = np.asarray(self.amp_err, dtype=float) * u.K
        return table

    @classmethod
    def from_table(cls, table: Table, *, scan, focal_plane: FocalPlane, planets, start,
                   duration_days, aberration=True, observer=None,
                   sigma_attitude_arcsec=0.0, sigma_attitude_corr_arcsec=0.0,
                   attitude_corr_hours=24.0) -> "CrossingList":
        """A crossing table of a spinning scan as a crossing list.

        Each crossing's epoch is its observed time (``time_s`` zero), its
        attitude the scan law's about it and its planet the ephemeris'
        (:func:`scan_geometry`); its pass the spin period it falls in from
        ``start``; the drift's clock from day 0 to ``duration_days``.

        Parameters
        ----------
        table : astropy.table.Table
            Columns :data:`CROSSING_COLUMNS`; ``time`` an astropy ``Time``
            column (any scale).
        scan : SpinningScan
        focal_plane : FocalPlane
        planets : sequence of str
        start : astropy.time.Time
            The scan's time zero and the mission's start.
        duration_days : float
            The mission's span [days].
        aberration, observer
            As :func:`~planck_bayes.mission.ephemeris.apparent_vectors`'s.
        sigma_attitude_arcsec : float
            Each pass's attitude error about each ecliptic axis [arcsec].
        sigma_attitude_corr_arcsec, attitude_corr_hours : float
            The correlated attitude error's sd [arcsec] and correlation
            time [h] (``sigma_attitude_corr``, ``attitude_corr_s``).

        Raises
        ------
        InputError
            A missing column, a ``time`` that is not a ``Time``, a detector
            not in the focal plane, a planet not among ``planets``.
        """
        missing = [c for c in CROSSING_COLUMNS if c not in table.colnames]
        if missing:
            raise InputError("crossings: columns", ", ".join(missing), "missing")
        if not isinstance(table["time"], Time):
            raise InputError("crossings: column time", type(table["time"]).__name__,
                             "must be an astropy Time (two-part: a float JD is 40 us coarse)")
        planets = tuple(str(p).lower() for p in planets)
        lookup = {str(n): i for i, n in enumerate(focal_plane.names)}
        names = np.asarray(table["detector"]).astype(str)
        unknown = sorted(set(names) - set(lookup))
        if unknown:
            raise InputError("crossings: detector", unknown[0], "not in the focal plane")
        planet_names = np.char.lower(np.asarray(table["planet"]).astype(str))
        extra = sorted(set(planet_names) - set(planets))
        if extra:
            raise InputError("crossings: planet", extra[0], "not among the mission's planets")
        det = np.array([lookup[n] for n in names], dtype=np.int64)
        planet = np.array([planets.index(p) for p in planet_names], dtype=np.int64)
        tdb = table["time"].tdb
        epoch = (np.asarray(tdb.jd1, dtype=float), np.asarray(tdb.jd2, dtype=float))
        attitude, track, radius = scan_geometry(scan, planets, planet, epoch, start=start,
                                                aberration=aberration, observer=observer)
        t0 = (tdb - start.tdb).to_value(u.s)
        n = len(table)
        return cls(ring=np.floor(t0 / scan.spin_period_s).astype(np.int64), det=det,
                   planet=planet, day=mission_days(epoch[0] + epoch[1], start),
                   attitude=attitude, planet_track=track, radius=radius, time_s=np.zeros(n),
                   time_err_s=np.asarray(table["time_err_s"], dtype=float),
                   amp=np.asarray(table["amplitude_k"], dtype=float),
                   amp_err=np.asarray(table["amplitude_err_k"], dtype=float),
                   focal_plane=focal_plane, planets=planets,
                   clock=MissionClock(0.0, float(duration_days)), epoch_jd=epoch,
                   sigma_star_tracker=float(sigma_attitude_arcsec) * ARCSEC,
                   sigma_attitude_corr=float(sigma_attitude_corr_arcsec) * ARCSEC,
                   attitude_corr_s=float(attitude_corr_hours) * 3600.0)

    @classmethod
    def from_observations(cls, obs: Observations) -> "CrossingList":
        """A ring's detections as crossings: each on its ring's attitude
        (the reported spin axis, the phase at the observed crossing at
        ``t_rel = 0``, the spin rate), the planet still at its direction,
        the observed time zero with the phase's error over the spin rate."""
        rate = 2 * np.pi * obs.spin_rpm / 60.0
        n = len(obs)
        return cls(ring=obs.ring, det=obs.det, planet=obs.planet, day=obs.day,
                   attitude=RingAttitude(np.asarray(obs.spin, float), np.asarray(obs.phase, float),
                                         rate, float(obs.boresight)),
                   planet_track=LinearPlanet(np.asarray(obs.planet_vec, float)),
                   radius=obs.radius, time_s=np.zeros(n), time_err_s=obs.phase_err / rate,
                   amp=obs.amp, amp_err=obs.amp_err, focal_plane=obs.focal_plane,
                   planets=tuple(obs.planets), clock=obs.clock,
                   sigma_star_tracker=obs.sigma_star_tracker, sigma_nutation=obs.sigma_nutation)
