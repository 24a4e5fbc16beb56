"""The ring table and the planets seen on each ring, at the ring's own epoch.

A ring table is what a mission delivers besides its detection list: per
ring (one pointing period), its number, its mid-ring epoch and the spin
axis as the star tracker reports it. Pointing periods need not be regular
(Planck's lasted 35 to 75 minutes, with gaps), so every quantity that
moves with time -- the planets' apparent directions, distances and disc
radii -- is computed at each ring's own epoch, from the ephemeris
(:mod:`planck_bayes.mission.ephemeris`). The simulator and the estimators
both come here for the planets, so what is simulated is what is fitted.

The ECSV columns (as :meth:`RingTable.to_table` writes them and
:meth:`RingTable.from_table` reads them):

``ring`` (int), ``mjd_tdb`` [d], ``spin_lon_deg``, ``spin_lat_deg`` [deg].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from astropy.table import Table

from planck_bayes.errors import InputError
from planck_bayes.mission import ephemeris as _eph
from planck_bayes.model.geometry import lonlat_to_vector
from planck_bayes.units import DEG

__all__ = ["mission_days", "RingTable", "PlanetGeometry", "planet_geometry", "crossing_epochs", "planets_at_epochs",
           "RING_COLUMNS", "MJD_TO_JD"]

#: The ring table's columns, in order.
RING_COLUMNS = ("ring", "mjd_tdb", "spin_lon_deg", "spin_lat_deg")
#: Julian date minus modified Julian date [d].
MJD_TO_JD = 2400000.5


@dataclass(frozen=True)
class PlanetGeometry:
    """Apparent planets on a set of epochs.

    Attributes
    ----------
    planets : tuple of str
        Lower-case names, the first axis of the arrays.
    jd_tdb : ndarray, shape (n,)
        The epochs (TDB Julian dates).
    vectors : ndarray, shape (n_planets, n, 3)
        Apparent directions, J2000 mean ecliptic unit vectors.
    distance_au : ndarray, shape (n_planets, n) [au]
        Light-time-corrected distances.
    radius : ndarray, shape (n_planets, n) [rad]
        Angular radius of each planet's disc (half the equatorial diameter).
    """

    planets: tuple
    jd_tdb: np.ndarray
    vectors: np.ndarray
    distance_au: np.ndarray
    radius: np.ndarray


def planet_geometry(planets, jd_tdb, *, aberration: bool = True, observer=None) -> PlanetGeometry:
    """The planets' apparent directions, distances and disc radii at epochs.

    Parameters
    ----------
    planets : sequence of str
        Names from :data:`~planck_bayes.mission.ephemeris.PLANETS`
        (case-insensitive).
    jd_tdb : array_like, shape (n,)
        TDB Julian dates.
    aberration : bool
        Apply stellar aberration (apparent directions) or not.
    observer : object, optional
        An observer with ``posvel(jd_tdb)``; default
        :class:`~planck_bayes.mission.ephemeris.L2Observer`.

    Returns
    -------
    PlanetGeometry

    Raises
    ------
    InputError
        An unknown planet; an epoch outside DE421 or the observer's table.
    """
    names = tuple(str(p).lower() for p in planets)
    jd = np.atleast_1d(np.asarray(jd_tdb, dtype=float))
    vectors, dist = _eph.apparent_vectors(names, jd, aberration=aberration, observer=observer)
    radius = np.stack([0.5 * _eph.angular_diameter(p, d) for p, d in zip(names, dist)])
    return PlanetGeometry(planets=names, jd_tdb=jd, vectors=vectors, distance_au=dist,
                          radius=radius.reshape(dist.shape))


def crossing_epochs(jd_mid, phase, spin_rpm):
    """The epoch at which a detection's ring saw the planet.

    A ring bins the circles of one pointing period, centred on the ring's
    mid epoch; circle ``k`` crosses the planet at ``t_k + psi / (2 pi f)``
    (``t_k`` the circle's start, ``f`` the spin rate, ``psi`` in [0, 2 pi)
    the detection's phase), so the binned detection sees the planet at the
    circles' mean crossing time,

        t = t_mid + (psi / (2 pi) - 1/2) / f,

    to first order in the planet's motion (the motion also smears the
    ring's profile along it by ``ring_hours`` times the planet's rate: not
    modelled).

    Parameters
    ----------
    jd_mid : ndarray, shape (N,)
        Mid-ring epochs (TDB Julian dates).
    phase : ndarray, shape (N,) [rad]
        The detections' phases (any branch: reduced to [0, 2 pi)).
    spin_rpm : float
        Spin rate [revolutions per minute].

    Returns
    -------
    ndarray, shape (N,)
        TDB Julian dates.
    """
    frac = np.mod(np.asarray(phase, dtype=float), 2.0 * np.pi) / (2.0 * np.pi)
    return np.asarray(jd_mid, dtype=float) + (frac - 0.5) / (spin_rpm * 1440.0)


def planets_at_epochs(planets, planet, jd_tdb, *, aberration: bool = True, observer=None):
    """The planet ``planet[i]`` at its own epoch ``jd_tdb[i]``.

    Parameters
    ----------
    planets : sequence of str
    planet : array_like of int, shape (N,)
        Index into ``planets``.
    jd_tdb : array_like, shape (N,)
        TDB Julian dates.
    aberration, observer
        As for :func:`planet_geometry`.

    Returns
    -------
    vectors : ndarray, shape (N, 3)
    distance_au, radius : ndarray, shape (N,)
    """
    planet = np.asarray(planet, dtype=np.int64)
    jd = np.asarray(jd_tdb, dtype=float)
    vec, dist, radius = np.zeros((len(jd), 3)), np.zeros(len(jd)), np.zeros(len(jd))
    for k in np.unique(planet):
        sel = planet == k
        geo = planet_geometry([planets[k]], jd[sel], aberration=aberration, observer=observer)
        vec[sel], dist[sel], radius[sel] = geo.vectors[0], geo.distance_au[0], geo.radius[0]
    return vec, dist, radius


def _rows(mask, limit=10) -> str:
    """The 1-based rows where ``mask`` holds, for an error message: the
    first ``limit``, then how many more."""
    rows = np.nonzero(mask)[0] + 1
    text = ", ".join(str(r) for r in rows[:limit])
    return text + (f" and {len(rows) - limit} more" if len(rows) > limit else "")


def mission_days(jd_tdb, start) -> np.ndarray:
    """Ring epochs as days of TT from the mission's start: the drift's clock.

    The drift is a process on board, timed by the clocks near the Earth:
    TT, not TDB, which runs ahead and behind TT by a periodic 1.7 ms over
    the year. Equal rings (equal in UTC, TAI and TT) are then equal in these
    days, to the 40 microseconds of a float JD, and the mission time of
    :class:`~planck_bayes.model.clock.MissionClock` is the paper's
    ring-number ``t`` to 1e-12 (in TDB days, to 7e-11 on a 456-day mission).

    Parameters
    ----------
    jd_tdb : array_like, shape (n,)
        Epochs, TDB Julian dates.
    start : astropy.time.Time
        The mission's start (``mission.start``), any scale.

    Returns
    -------
    ndarray, shape (n,) [days]
    """
    from astropy.time import Time

    tt = Time(np.asarray(jd_tdb, dtype=float), format="jd", scale="tdb").tt
    t0 = start.tt
    return (tt.jd1 - t0.jd1) + (tt.jd2 - t0.jd2)


@dataclass(frozen=True)
class RingTable:
    """One entry per ring: number, mid-ring epoch and reported spin axis.

    Build it with :meth:`from_table` (validated) or directly from arrays
    (then call :meth:`validate`).

    Attributes
    ----------
    ring : ndarray of int, shape (n_rings,)
        Ring numbers, strictly increasing (gaps allowed).
    jd_tdb : ndarray, shape (n_rings,)
        Mid-ring epochs, TDB Julian dates, strictly increasing (one
        float each: a resolution of 40 microseconds, as the ephemeris's
        fast core takes them).
    spin_lon, spin_lat : ndarray, shape (n_rings,) [rad]
        Spin axis as reported (ecliptic J2000 longitude and latitude).
    """

    ring: np.ndarray
    jd_tdb: np.ndarray
    spin_lon: np.ndarray
    spin_lat: np.ndarray

    @classmethod
    def from_table(cls, table: Table, *, source: str = "rings") -> "RingTable":
        """Read and validate a ring table (as the simulator writes it).

        Parameters
        ----------
        table : astropy.table.Table
            Columns :data:`RING_COLUMNS`; ``mjd_tdb`` in days (TDB),
            ``spin_*_deg`` in degrees.
        source : str
            Named in error messages (e.g. the file).

        Raises
        ------
        InputError
            A missing column; a non-integer, negative, unsorted or
            repeated ring number; a NaN or infinite epoch or axis; a
            latitude outside [-90, 90] deg; epochs not increasing with the
            ring number.
        """
        for col in RING_COLUMNS:
            if col not in table.colnames:
                raise InputError(f"{source}: column", col, "missing")
        raw = {c: np.asarray(table[c]) for c in RING_COLUMNS}
        for col, data in raw.items():
            if not np.issubdtype(data.dtype, np.number):
                raise InputError(f"{source}: column {col}", str(data.dtype), "must be numeric")
            bad = ~np.isfinite(data.astype(float))
            if bad.any():
                raise InputError(f"{source}: column {col}, rows {_rows(bad)}", data[bad][0],
                                 "must be a finite number")
        ring = raw["ring"]
        if not np.issubdtype(ring.dtype, np.integer):
            bad = ring != np.round(ring)
            if bad.any():
                raise InputError(f"{source}: column ring, rows {_rows(bad)}", ring[bad][0],
                                 "must be an integer")
        rings = cls(ring=ring.astype(np.int64),
                    jd_tdb=raw["mjd_tdb"].astype(float) + MJD_TO_JD,
                    spin_lon=raw["spin_lon_deg"].astype(float) * DEG,
                    spin_lat=raw["spin_lat_deg"].astype(float) * DEG)
        rings.validate(source=source)
        return rings

    def validate(self, *, source: str = "rings") -> None:
        """Check the ring numbers, epochs and axes; see :meth:`from_table`."""
        ring = np.asarray(self.ring)
        n = len(ring)
        if n == 0:
            raise InputError(f"{source}: column ring", [], "the ring table has no rows")
        if not all(len(a) == n for a in (self.jd_tdb, self.spin_lon, self.spin_lat)):
            raise InputError(source, n, "ring, epoch and axis arrays differ in length")
        for name, data in (("mjd_tdb", self.jd_tdb), ("spin_lon_deg", self.spin_lon),
                           ("spin_lat_deg", self.spin_lat)):
            bad = ~np.isfinite(data)
            if bad.any():
                raise InputError(f"{source}: column {name}, rows {_rows(bad)}", float(data[bad][0]),
                                 "must be a finite number")
        if (ring < 0).any():
            bad = ring < 0
            raise InputError(f"{source}: column ring, rows {_rows(bad)}", int(ring[bad][0]),
                             "must be >= 0")
        step = np.diff(ring)
        if (step == 0).any():
            k = int(np.nonzero(step == 0)[0][0])
            raise InputError(f"{source}: column ring, rows {k + 1} and {k + 2}", int(ring[k]),
                             "repeated ring")
        if (step < 0).any():
            k = int(np.nonzero(step < 0)[0][0])
            raise InputError(f"{source}: column ring, row {k + 2}", int(ring[k + 1]),
                             f"ring numbers not sorted (follows ring {int(ring[k])})")
        bad = np.abs(self.spin_lat) > 0.5 * np.pi
        if bad.any():
            raise InputError(f"{source}: column spin_lat_deg, rows {_rows(bad)}",
                             float(self.spin_lat[bad][0] / DEG), "must be in [-90, 90]")
        back = np.diff(self.jd_tdb) <= 0
        if back.any():
            k = int(np.nonzero(back)[0][0])
            raise InputError(f"{source}: column mjd_tdb, row {k + 2}",
                             float(self.jd_tdb[k + 1] - MJD_TO_JD),
                             f"epochs must increase with the ring number (ring {int(ring[k + 1])} "
                             f"is not later than ring {int(ring[k])})")

    def __len__(self) -> int:
        return len(self.ring)

    @property
    def ring_max(self) -> int:
        """The last ring number: eq. (1)'s ``ring_max``."""
        return int(self.ring[-1])

    @property
    def spin_axis(self) -> np.ndarray:
        """Reported spin axes, ecliptic unit vectors, shape (n_rings, 3)."""
        return lonlat_to_vector(self.spin_lon, self.spin_lat)

    def index(self, rings, *, source: str = "detections") -> np.ndarray:
        """Rows of the ring numbers ``rings`` (shape (N,)) in this table.

        Raises
        ------
        InputError
            A ring number not in the table.
        """
        rings = np.asarray(rings, dtype=np.int64)
        pos = np.searchsorted(self.ring, rings)
        bad = (pos >= len(self.ring)) | (self.ring[np.minimum(pos, len(self.ring) - 1)] != rings)
        if bad.any():
            raise InputError(f"{source}: ring", int(rings[bad][0]), "not in the ring table")
        return pos

    def planet_geometry(self, planets, *, rings=None, aberration: bool = True,
                        observer=None) -> PlanetGeometry:
        """The planets at the epochs of ``rings`` (default: every ring).

        Parameters
        ----------
        planets : sequence of str
        rings : array_like of int, shape (n,), optional
            Ring numbers present in the table.
        aberration, observer
            As for :func:`planet_geometry`.

        Returns
        -------
        PlanetGeometry
            Arrays of shape (n_planets, n[, 3]) in the order of ``rings``.
        """
        jd = self.jd_tdb if rings is None else self.jd_tdb[self.index(rings)]
        return planet_geometry(planets, jd, aberration=aberration, observer=observer)

    def planets_at(self, planets, planet, rings, *, aberration: bool = True, observer=None,
                   phase=None, spin_rpm: float = 1.0):
        """The planet ``planet[i]`` on ring ``rings[i]``, each at its ring's epoch
        (or, with ``phase``, at the detection's crossing time,
        :func:`crossing_epochs`).

        Parameters
        ----------
        planets : sequence of str
            The planets ``planet`` indexes.
        planet : array_like of int, shape (N,)
            Index into ``planets``.
        rings : array_like of int, shape (N,)
            Ring numbers present in the table.
        aberration, observer
            As for :func:`planet_geometry`.
        phase : array_like, shape (N,) [rad], optional
            The detections' phases: each planet at its crossing time.
        spin_rpm : float
            Spin rate, with ``phase``.

        Returns
        -------
        vectors : ndarray, shape (N, 3)
            Apparent directions.
        distance_au : ndarray, shape (N,) [au]
        radius : ndarray, shape (N,) [rad]
            Disc radii.
        """
        planet = np.asarray(planet, dtype=np.int64)
        pos = self.index(rings)
        if phase is not None:
            return planets_at_epochs(planets, planet, crossing_epochs(self.jd_tdb[pos], phase, spin_rpm),
                                     aberration=aberration, observer=observer)
        unique, inverse = np.unique(pos, return_inverse=True)
        geo = planet_geometry(planets, self.jd_tdb[unique], aberration=aberration,
                              observer=observer)
        return (geo.vectors[planet, inverse], geo.distance_au[planet, inverse],
                geo.radius[planet, inverse])

    def to_table(self) -> Table:
        """The ECSV table: columns :data:`RING_COLUMNS` with units."""
        t = Table()
        t["ring"] = np.asarray(self.ring).astype(np.int32)
        t["mjd_tdb"] = np.asarray(self.jd_tdb) - MJD_TO_JD
        t["spin_lon_deg"] = np.asarray(self.spin_lon) / DEG
        t["spin_lat_deg"] = np.asarray(self.spin_lat) / DEG
        t["mjd_tdb"].unit = "d"
        t["spin_lon_deg"].unit = "deg"
        t["spin_lat_deg"].unit = "deg"
        return t
