"""Detections as arrays ready for an estimator.

The estimators (least squares, the likelihood) do not read files: they
take an :class:`Observations`, which joins the detection list, the ring
table (each ring's epoch and the spin axis as the star tracker reports
it) and the planets at each ring's own epoch
(:mod:`planck_bayes.mission.rings`) into one set of arrays, one entry per
detection. Nothing here comes from the simulator: a real detection list
and ring table are read the same way.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from astropy.table import Table

from planck_bayes.detections.transits import transit_labels
from planck_bayes.errors import InputError
from planck_bayes.config import Config
from planck_bayes.mission.focalplane import FocalPlane
from planck_bayes.mission.focalplane_io import focal_plane_of
from planck_bayes.mission.orbit import observer_of
from planck_bayes.mission.rings import MJD_TO_JD, RingTable, mission_days
from planck_bayes.model.clock import MissionClock
from planck_bayes.model.geometry import transit
from planck_bayes.units import ARCSEC, DEG

__all__ = ["Observations", "NOT_SEEN"]

NOT_SEEN = 1.0 * DEG
"""A detection whose planet lies farther than this from its detector's
scan circle on its ring (nominal pointing) is refused: no calibration
error, beam or star-tracker error moves a planet by a degree, so the
detection names the wrong planet, ring or detector."""


def _check_planets_seen(spin, planet_vec, fp, det, boresight, planet_names, ring) -> None:
    """Refuse detections of a planet that is not on the detector's scan
    circle at that ring (:data:`NOT_SEEN`)."""
    if not len(det):
        return
    _, eta = transit(spin, planet_vec, fp.x[det], fp.y[det], boresight=boresight)
    bad = np.abs(eta) > NOT_SEEN
    if bad.any():
        k = int(np.nonzero(bad)[0][0])
        rows = np.nonzero(bad)[0] + 1
        listed = ", ".join(str(r) for r in rows[:10]) + (f" and {len(rows) - 10} more"
                                                         if len(rows) > 10 else "")
        raise InputError(f"detections: rows {listed}", str(planet_names[k]),
                         f"no transit there: on ring {int(ring[k])} the planet is "
                         f"{abs(eta[k]) / DEG:.1f} deg from detector {fp.names[det[k]]}'s scan "
                         "circle (a wrong planet, ring or detector?)")


#: How far a detection's ``mjd_tdb`` may lie from its ring's epoch [days]:
#: a pointing period lasts at most a few hours.
MAX_EPOCH_OFFSET_DAYS = 1.0

@dataclass(frozen=True)
class Observations:
    """One entry per detection, radians throughout.

    Attributes
    ----------
    ring, det, planet, transit : ndarray of int, shape (N,)
        Ring number; index into ``focal_plane``; index into ``planets``;
        transit number (see :func:`~planck_bayes.detections.transits.transit_labels`).
    t : ndarray, shape (N,)
        Mission time of eq. (1): ``clock.t(day)``.
    day : ndarray, shape (N,)
        The detection's ring mid-epoch [days of TT from ``mission.start``:
        :func:`~planck_bayes.mission.rings.mission_days`].
    spin : ndarray, shape (N, 3)
        Spin axis of the ring as reported (ecliptic unit vectors).
    planet_vec : ndarray, shape (N, 3)
        Apparent direction of the planet at the ring's epoch.
    radius : ndarray, shape (N,)
        Angular radius of the planet's disc.
    phase, phase_err, amp, amp_err : ndarray, shape (N,)
        Observed phase and its error [rad]; amplitude and its error [K].
    focal_plane : FocalPlane
        Nominal positions, beams.
    planets : tuple of str
    transit_planet : tuple of str
        Planet of each transit.
    ring_max : int
        The ring table's last ring number.
    clock : MissionClock
        The ring table's first and last epochs: the drift's time
        (:mod:`planck_bayes.model.clock`).
    boresight : float
        Nominal boresight angle [rad].
    sigma_pointing : float
        Per-ring error of the spin axis in each coordinate (star tracker
        and nutation added in quadrature) [rad], for the effective
        variance of the cross-scan fits.
    spin_rpm : float
        Spin rate [rpm] (the scan speed, for time constants).
    sigma_star_tracker, sigma_nutation : float
        The two apart [rad]: star-tracker error per coordinate, nutation
        amplitude.
    """

    ring: np.ndarray
    det: np.ndarray
    planet: np.ndarray
    transit: np.ndarray
    t: np.ndarray
    day: np.ndarray
    spin: np.ndarray
    planet_vec: np.ndarray
    radius: np.ndarray
    phase: np.ndarray
    phase_err: np.ndarray
    amp: np.ndarray
    amp_err: np.ndarray
    focal_plane: FocalPlane
    planets: tuple
    transit_planet: tuple
    ring_max: int
    clock: MissionClock
    boresight: float
    sigma_pointing: float
    sigma_star_tracker: float = 0.0
    sigma_nutation: float = 0.0
    spin_rpm: float = 1.0

    def __len__(self) -> int:
        return len(self.ring)

    @property
    def n_transits(self) -> int:
        return len(self.transit_planet)

    @property
    def x(self) -> np.ndarray:
        """Nominal scan offset of each detection's detector [rad]."""
        return self.focal_plane.x[self.det]

    @property
    def y(self) -> np.ndarray:
        """Nominal cross-scan offset of each detection's detector [rad]."""
        return self.focal_plane.y[self.det]

    @property
    def sigma_beam(self) -> np.ndarray:
        return self.focal_plane.sigma_beam[self.det]

    @classmethod
    def from_simulation(cls, sim, config: Config | None = None, *,
                        focal_plane: FocalPlane | None = None) -> "Observations":
        """From a simulation (anything with ``detections``, ``rings`` and
        ``config``, e.g. :func:`~planck_bayes.simulation.storage.read_simulation`'s):
        :meth:`from_tables` with the simulation's configuration unless
        ``config`` is given."""
        return cls.from_tables(sim.detections, sim.rings, sim.config if config is None else config,
                               focal_plane=focal_plane)

    @classmethod
    def from_tables(cls, detections: Table, rings: Table, config: Config, *,
                    focal_plane: FocalPlane | None = None) -> "Observations":
        """Join a detection list and its ring table.

        Each detection's planet direction and disc radius are computed at
        its ring's epoch (the ring table's ``mjd_tdb``; with
        ``noise.planet_at_crossing``, at the detection's crossing time
        from that epoch, its phase and the spin rate) by the mission
        layer (:class:`~planck_bayes.mission.rings.RingTable`); the spin
        axis is the ring table's; the mission time ``t`` of eq. (1) is
        the ring's epoch scaled to the ring table's first and last epochs
        (:class:`~planck_bayes.model.clock.MissionClock`, days of TT from
        ``mission.start``, :func:`~planck_bayes.mission.rings.mission_days`); transits are grouped by gaps in time
        (:func:`~planck_bayes.detections.transits.transit_labels`).

        Parameters
        ----------
        detections : astropy.table.Table
            Columns ring, detector, planet, phase_deg, phase_err_arcsec,
            amplitude_k, amplitude_err_k (as
            :func:`~planck_bayes.detections.files.read_detections` checks).
        rings : astropy.table.Table
            The ring table: ring, mjd_tdb, spin_lon_deg, spin_lat_deg.
        config : Config
            The mission: focal-plane selection, boresight, planets,
            aberration, observer distance, noise widths. (An object with
            ``config`` and ``focal_plane`` attributes, such as a
            simulator's geometry, is accepted for both; its planet
            positions are not used.)
        focal_plane : FocalPlane, optional
            Default: the one ``config`` selects.

        Raises
        ------
        InputError
            A bad ring table (see :meth:`RingTable.from_table`), a detector
            not in the focal plane, a planet not in the mission, a ring
            missing from the ring table; an epoch outside the ephemeris.
        """
        if not isinstance(config, Config) and hasattr(config, "config"):
            focal_plane = config.focal_plane if focal_plane is None else focal_plane
            config = config.config
        fp = focal_plane_of(config) if focal_plane is None else focal_plane
        m = config.mission
        table = RingTable.from_table(rings)
        planets = tuple(str(p).lower() for p in m.planets)
        names = np.asarray(detections["detector"]).astype(str)
        lookup = {str(n): i for i, n in enumerate(fp.names)}
        unknown = sorted(set(names) - set(lookup))
        if unknown:
            raise InputError("detections: detector", unknown[0], "not in the mission's focal plane")
        det = np.array([lookup[n] for n in names], dtype=np.int64)
        planet_names = np.char.lower(np.asarray(detections["planet"]).astype(str))
        plookup = {p: i for i, p in enumerate(planets)}
        missing = sorted(set(planet_names) - set(plookup))
        if missing:
            raise InputError("detections: planet", missing[0], "not among the mission's planets")
        planet = np.array([plookup[p] for p in planet_names], dtype=np.int64)
        ring = np.asarray(detections["ring"], dtype=np.int64)
        pos = table.index(ring)
        if "mjd_tdb" in detections.colnames:  # a detection's epoch is its ring's
            off = np.abs(np.asarray(detections["mjd_tdb"], dtype=float) - (table.jd_tdb[pos] - MJD_TO_JD))
            bad = off > MAX_EPOCH_OFFSET_DAYS
            if bad.any():
                rows = ", ".join(str(r) for r in (np.nonzero(bad)[0] + 1)[:10])
                raise InputError(f"detections: column mjd_tdb, rows {rows}",
                                 float(np.asarray(detections["mjd_tdb"])[bad][0]),
                                 f"{off[bad][0]:.3g} days from its ring's epoch in the ring table "
                                 f"(at most {MAX_EPOCH_OFFSET_DAYS:g}): the detections and the ring "
                                 f"table do not belong together")
        observer = observer_of(config)  # the [orbit] the simulator used
        phase = np.asarray(detections["phase_deg"], dtype=float) * DEG
        crossing = dict(phase=phase, spin_rpm=config.noise.spin_rpm) if config.noise.planet_at_crossing else {}
        planet_vec, _, radius = table.planets_at(planets, planet, ring,
                                                 aberration=m.aberration, observer=observer, **crossing)
        _check_planets_seen(table.spin_axis[pos], planet_vec, fp, det, m.boresight_deg * DEG,
                            planet_names, ring)
        days = mission_days(table.jd_tdb, config.start_time)
        clock = MissionClock(float(days[0]), float(days[-1]))
        day = days[pos]
        labels = transit_labels(day, planet_names)
        n_transits = labels.max() + 1 if len(labels) else 0
        transit_planet = tuple(str(planet_names[labels == k][0]) for k in range(n_transits))
        noise = config.noise
        sigma_pointing = np.hypot(noise.star_tracker_arcsec, noise.nutation_arcsec / np.sqrt(2)) * ARCSEC
        return cls(
            ring=ring, det=det, planet=planet, transit=labels,
            t=clock.t(day), day=day,
            spin=table.spin_axis[pos], planet_vec=planet_vec, radius=radius,
            phase=phase,
            phase_err=np.asarray(detections["phase_err_arcsec"], dtype=float) * ARCSEC,
            amp=np.asarray(detections["amplitude_k"], dtype=float),
            amp_err=np.asarray(detections["amplitude_err_k"], dtype=float),
            focal_plane=fp, planets=planets, transit_planet=transit_planet,
            ring_max=table.ring_max, clock=clock, boresight=m.boresight_deg * DEG,
            sigma_pointing=float(sigma_pointing),
            sigma_star_tracker=noise.star_tracker_arcsec * ARCSEC,
            sigma_nutation=noise.nutation_arcsec * ARCSEC,
            spin_rpm=float(noise.spin_rpm),
        )

    def subset(self, mask) -> "Observations":
        """The detections where ``mask`` holds (a boolean mask, or an index
        array, which also reorders), transits renumbered."""
        mask = np.asarray(mask)
        kept = np.unique(self.transit[mask])
        renumber = np.full(max(self.n_transits, 1), -1, dtype=np.int64)
        renumber[kept] = np.arange(len(kept))
        arrays = {
            name: getattr(self, name)[mask]
            for name in ("ring", "det", "planet", "t", "day", "spin", "planet_vec", "radius",
                         "phase", "phase_err", "amp", "amp_err")
        }
        return replace(
            self, transit=renumber[self.transit[mask]],
            transit_planet=tuple(self.transit_planet[k] for k in kept), **arrays,
        )
