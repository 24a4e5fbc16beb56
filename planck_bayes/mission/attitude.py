"""A mission's attitude table: the pointing periods and their spin axes.

What a mission's flight dynamics delivers as its pointing-period list:
per pointing period (a "ring") its start and end epochs and the spin
axis held during it. Chosen in the TOML by ``[attitude] file = ...``; the
ring epochs (mid-period) and the spin axes of a simulation then come from
it (:func:`planck_bayes.simulation.simulator.mission_geometry`), and its
ring table (:meth:`AttitudeTable.ring_table`) is what the estimators join
the detections with.

Columns (CSV, ECSV or a FITS binary table; names case-insensitive):

``start``, ``end``
    Start and end of the pointing period: ISO 8601 strings, or numbers as
    modified Julian dates, in the time scale ``[attitude] time_scale``
    (``"utc"`` by default; ``"tt"``, ``"tdb"``, ``"tai"``); astropy
    ``Time`` columns (ECSV) carry their own scale.
``spin_lon_deg``, ``spin_lat_deg``
    The spin axis: ecliptic longitude and latitude, J2000 mean ecliptic
    and equinox, degrees (a column unit, if any, must be an angle; it is
    converted). Longitude in [-180, 360], latitude in [-90, 90].

Row k is ring k (rings are numbered from 0 in the order of the file);
periods must be in time order and must not overlap (gaps are allowed).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path

import astropy.units as u
import numpy as np
from astropy.table import Table
from astropy.time import Time

from planck_bayes.errors import InputError
from planck_bayes.mission.rings import RingTable, _rows
from planck_bayes.units import DEG

__all__ = ["AttitudeTable", "read_attitude", "write_attitude", "ATTITUDE_COLUMNS", "TIME_SCALES",
           "attitude_from_table"]

#: The attitude table's columns.
ATTITUDE_COLUMNS = ("start", "end", "spin_lon_deg", "spin_lat_deg")
#: Time scales accepted for the ``start`` and ``end`` columns.
TIME_SCALES = ("utc", "tt", "tdb", "tai")

_FORMATS = {".csv": "ascii.csv", ".ecsv": "ascii.ecsv", ".fits": "fits", ".fit": "fits",
            ".fits.gz": "fits"}


@dataclass(frozen=True)
class AttitudeTable:
    """Pointing periods, one per ring.

    Attributes
    ----------
    start_jd_tdb, end_jd_tdb : ndarray, shape (n_rings,)
        Start and end of each period, TDB Julian dates.
    spin_lon, spin_lat : ndarray, shape (n_rings,) [rad]
        Spin axis, J2000 mean ecliptic longitude and latitude.
    """

    start_jd_tdb: np.ndarray
    end_jd_tdb: np.ndarray
    spin_lon: np.ndarray
    spin_lat: np.ndarray

    def __len__(self) -> int:
        return len(self.start_jd_tdb)

    @property
    def mid_jd_tdb(self) -> np.ndarray:
        """Mid-period epochs, TDB Julian dates, shape (n_rings,): the ring epochs."""
        return 0.5 * (np.asarray(self.start_jd_tdb) + np.asarray(self.end_jd_tdb))

    @property
    def start_time(self) -> Time:
        """Start of the first period (TDB)."""
        return Time(float(self.start_jd_tdb[0]), format="jd", scale="tdb")

    def head(self, n: int) -> "AttitudeTable":
        """The first ``n`` periods.

        Raises
        ------
        InputError
            ``n`` larger than the table (field ``mission.n_rings``).
        """
        if n > len(self):
            raise InputError("mission.n_rings", n,
                             f"the attitude table has only {len(self)} pointing periods")
        return AttitudeTable(*(np.asarray(a)[:n] for a in
                               (self.start_jd_tdb, self.end_jd_tdb, self.spin_lon, self.spin_lat)))

    def ring_table(self) -> RingTable:
        """The ring table: ring k at the middle of period k, its spin axis."""
        n = len(self)
        return RingTable(ring=np.arange(n, dtype=np.int64), jd_tdb=self.mid_jd_tdb,
                         spin_lon=np.mod(np.asarray(self.spin_lon, dtype=float), 2 * np.pi),
                         spin_lat=np.asarray(self.spin_lat, dtype=float))

    def validate(self, *, source: str = "attitude") -> None:
        """Check epochs and angles.

        Raises
        ------
        InputError
            Fewer than two rows; a NaN or infinite value; a period that ends before
            it starts; periods out of time order or overlapping; a
            longitude outside [-180, 360] or a latitude outside [-90, 90]
            degrees. The message names the column, the rows and the value.
        """
        n = len(self.start_jd_tdb)
        if n < 2:
            raise InputError(f"{source}: rows", n, "the attitude table needs at least two pointing "
                                                   "periods (a drift over the mission needs two rings)")
        for name, data, scale in (("start", self.start_jd_tdb, 1.0), ("end", self.end_jd_tdb, 1.0),
                                  ("spin_lon_deg", self.spin_lon, 1 / DEG),
                                  ("spin_lat_deg", self.spin_lat, 1 / DEG)):
            bad = ~np.isfinite(data)
            if bad.any():
                raise InputError(f"{source}: column {name}, rows {_rows(bad)}",
                                 float(np.asarray(data)[bad][0]), "must be a finite number")
        lon = np.asarray(self.spin_lon) / DEG
        lat = np.asarray(self.spin_lat) / DEG
        bad = (lon < -180.0) | (lon > 360.0)
        if bad.any():
            raise InputError(f"{source}: column spin_lon_deg, rows {_rows(bad)}", float(lon[bad][0]),
                             "must be in [-180, 360] degrees")
        bad = np.abs(lat) > 90.0
        if bad.any():
            raise InputError(f"{source}: column spin_lat_deg, rows {_rows(bad)}", float(lat[bad][0]),
                             "must be in [-90, 90] degrees")
        start, end = np.asarray(self.start_jd_tdb), np.asarray(self.end_jd_tdb)
        bad = end <= start
        if bad.any():
            k = int(np.nonzero(bad)[0][0])
            raise InputError(f"{source}: column end, rows {_rows(bad)}", _iso(end[k]),
                             f"must be later than the period's start ({_iso(start[k])})")
        back = np.diff(start) <= 0
        if back.any():
            k = int(np.nonzero(back)[0][0])
            raise InputError(f"{source}: column start, row {k + 2}", _iso(start[k + 1]),
                             f"periods not in time order (row {k + 1} starts at {_iso(start[k])})")
        overlap = start[1:] < end[:-1]
        if overlap.any():
            k = int(np.nonzero(overlap)[0][0])
            raise InputError(f"{source}: column start, row {k + 2}", _iso(start[k + 1]),
                             f"overlaps the previous period (row {k + 1} ends at {_iso(end[k])})")

    def to_table(self, *, time_scale: str = "utc") -> Table:
        """The table with ISO epochs in ``time_scale`` (as :func:`write_attitude` writes it)."""
        t = Table()
        for name, jd in (("start", self.start_jd_tdb), ("end", self.end_jd_tdb)):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                t[name] = getattr(Time(np.asarray(jd), format="jd", scale="tdb"), time_scale).isot
        t["spin_lon_deg"] = np.mod(np.asarray(self.spin_lon) / DEG, 360.0)
        t["spin_lat_deg"] = np.asarray(self.spin_lat) / DEG
        t["spin_lon_deg"].unit = "deg"
        t["spin_lat_deg"].unit = "deg"
        t.meta["TIMESYS"] = time_scale.upper()  # the FITS keyword of the time scale
        return t


def _iso(jd) -> str:
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return Time(float(jd), format="jd", scale="tdb").utc.isot + " UTC"
    except Exception:
        return f"JD {float(jd)!r} TDB"


def _format_of(path: Path) -> str:
    name = path.name.lower()
    for suffix, fmt in _FORMATS.items():
        if name.endswith(suffix):
            return fmt
    raise InputError("attitude.file", str(path),
                     f"unknown format; use one of {', '.join(sorted(_FORMATS))}")


def _read_table(path, what: str) -> Table:
    path = Path(path)
    fmt = _format_of(path)
    if not path.is_file():
        raise InputError(f"{what}.file", str(path), "file not found")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # astropy's unit warnings of foreign FITS files
            table = Table.read(path, format=fmt)
    except Exception as exc:
        raise InputError(f"{what}.file", str(path), f"not a readable table ({exc})") from None
    first = table.colnames[0] if table.colnames else ""
    if first.startswith("\ufeff"):  # a UTF-8 byte-order mark, as spreadsheets write CSV
        table.rename_column(first, first[1:])
    return table


def _column(table: Table, name: str, source: str):
    lookup = {c.lower(): c for c in table.colnames}
    if name not in lookup:
        raise InputError(f"{source}: column", name,
                         f"missing (the columns are {', '.join(table.colnames) or 'none'})")
    return table[lookup[name]]


def _epochs(col, name: str, scale: str, source: str) -> np.ndarray:
    """A column of epochs (Time, ISO strings or MJD numbers) -> TDB JD."""
    if isinstance(col, Time):
        return np.asarray(col.tdb.jd, dtype=float)
    data = np.asarray(col)
    if np.issubdtype(data.dtype, np.number):
        mjd = data.astype(float)
        bad = ~np.isfinite(mjd)
        if bad.any():
            raise InputError(f"{source}: column {name}, rows {_rows(bad)}", float(mjd[bad][0]),
                             "must be a finite date")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            t = Time(mjd, format="mjd", scale=scale)
            return np.asarray(t.tdb.jd, dtype=float)
    text = np.char.strip(data.astype(str))
    out = np.empty(len(text))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:  # ISO 8601 with "T" or a space
            return np.asarray(Time(list(text), scale=scale).tdb.jd, dtype=float)
        except ValueError:
            pass
        for i, s in enumerate(text):  # find the row that is not a date
            try:
                out[i] = Time(str(s), scale=scale).tdb.jd
            except ValueError:
                raise InputError(f"{source}: column {name}, row {i + 1}", str(s),
                                 "not a date (ISO 8601, e.g. 2009-08-12T00:00:00, or an MJD "
                                 "number)") from None
    return out


def _angle_deg(col, name: str, source: str) -> np.ndarray:
    data = np.asarray(col)
    if not np.issubdtype(data.dtype, np.number):
        raise InputError(f"{source}: column {name}", str(data.dtype), "must be numeric (degrees)")
    unit = getattr(col, "unit", None)
    data = data.astype(float)
    if unit is not None and str(unit) not in ("", "deg"):
        try:
            return (data * u.Unit(unit)).to_value(u.deg)
        except (u.UnitConversionError, ValueError, TypeError):
            raise InputError(f"{source}: column {name} unit", str(unit),
                             "must be an angle (deg)") from None
    return data


def attitude_from_table(table: Table, *, time_scale: str = "utc",
                        source: str = "attitude") -> AttitudeTable:
    """An :class:`AttitudeTable` from an astropy Table of :data:`ATTITUDE_COLUMNS`.

    Parameters
    ----------
    table : astropy.table.Table
    time_scale : str
        Scale of string or numeric ``start`` and ``end`` (one of :data:`TIME_SCALES`).
    source : str
        Named in errors (e.g. the file).

    Raises
    ------
    InputError
        A missing column, a value that is not a date or not an angle, or
        any failure of :meth:`AttitudeTable.validate`.
    """
    if time_scale not in TIME_SCALES:
        raise InputError("attitude.time_scale", time_scale, f"must be one of {', '.join(TIME_SCALES)}")
    cols = {n: _column(table, n, source) for n in ATTITUDE_COLUMNS}
    att = AttitudeTable(
        start_jd_tdb=_epochs(cols["start"], "start", time_scale, source),
        end_jd_tdb=_epochs(cols["end"], "end", time_scale, source),
        spin_lon=_angle_deg(cols["spin_lon_deg"], "spin_lon_deg", source) * DEG,
        spin_lat=_angle_deg(cols["spin_lat_deg"], "spin_lat_deg", source) * DEG,
    )
    att.validate(source=source)
    return att


def read_attitude(path, *, time_scale: str = "utc") -> AttitudeTable:
    """Read an attitude table from CSV, ECSV or FITS (by the file's suffix).

    Parameters
    ----------
    path : str or Path
        ``.csv``, ``.ecsv``, ``.fits`` or ``.fit`` (a FITS file: its first
        binary-table extension).
    time_scale : str
        Scale of the ``start`` and ``end`` columns (:data:`TIME_SCALES`).

    Returns
    -------
    AttitudeTable

    Raises
    ------
    InputError
        An unknown suffix, a missing or unreadable file, or a bad table
        (see :func:`attitude_from_table`).
    """
    return attitude_from_table(_read_table(path, "attitude"), time_scale=time_scale,
                               source=str(path))


def write_attitude(attitude: AttitudeTable, path, *, time_scale: str = "utc") -> Path:
    """Write ``attitude`` as CSV, ECSV or FITS (by the suffix), atomically.

    Epochs are ISO strings in ``time_scale``.
    """
    from planck_bayes._io import atomic_path

    path = Path(path)
    fmt = _format_of(path)
    table = attitude.to_table(time_scale=time_scale)
    with atomic_path(path) as tmp:
        table.write(tmp, format=fmt, overwrite=True)
    return path
