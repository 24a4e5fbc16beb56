"""Detection lists as plain CSV: the columns a real data set provides.

One row per detection (one detector crossing one planet on one ring),
with a header line naming the columns (any order; lines starting ``#``
are comments).  Required columns (:data:`CSV_REQUIRED`):

==================  ======  ==================================================
ring                int     ring (pointing period) number, >= 0; its epoch
                            and spin axis come from the ring table
detector            str     detector name, as in the focal plane
planet              str     mars, jupiter, saturn, uranus or neptune
phase_deg           float   phase of the transit's peak [deg]
phase_err_arcsec    float   its error [arcsec], > 0
amplitude_k         float   peak amplitude [K]
amplitude_err_k     float   its error [K], > 0
==================  ======  ==================================================

Optional (:data:`CSV_OPTIONAL`): ``channel_ghz`` (checked against the
detector's channel in the focal plane; default: that channel), ``mjd_tdb``
(the detection's epoch, MJD TDB; default: the ring's epoch from ``rings``,
else NaN is refused) and ``snr`` (default ``amplitude_k /
amplitude_err_k``).  Other columns are kept as they are.

:func:`read_detections_csv` returns the same table as the package's ECSV
(:data:`~planck_bayes.simulation.storage.DETECTION_COLUMNS`), checked by
:func:`~planck_bayes.detections.files.check_detections` and further for
unknown detectors, a channel that disagrees with its detector and repeated
detections (the same ring, detector and planet twice).
"""

from __future__ import annotations

import csv as _csv
import math
from pathlib import Path

import numpy as np
from astropy.table import Table

from planck_bayes._io import atomic_path
from planck_bayes.detections.files import check_channels, check_detections
from planck_bayes.errors import InputError
from planck_bayes.mission.ephemeris import PLANETS

__all__ = ["CSV_REQUIRED", "CSV_OPTIONAL", "read_detections_csv", "write_detections_csv",
           ]

CSV_REQUIRED = ("ring", "detector", "planet", "phase_deg", "phase_err_arcsec",
                "amplitude_k", "amplitude_err_k")
"""Columns every detection CSV must have."""
CSV_OPTIONAL = ("channel_ghz", "mjd_tdb", "snr")
"""Columns filled in when absent (see the module notes)."""

_ORDER = ("ring", "mjd_tdb", "detector", "channel_ghz", "planet", "phase_deg",
          "phase_err_arcsec", "amplitude_k", "amplitude_err_k", "snr")
_INT = ("ring", "channel_ghz")
_STR = ("detector", "planet")


def _rows_text(rows, limit=10):
    rows = np.asarray(rows) + 1
    text = ", ".join(str(int(r)) for r in rows[:limit])
    return text + (f" and {len(rows) - limit} more" if len(rows) > limit else "")


def _parse(source, header, records):
    """Columns as arrays; numbers parsed, naming the row and column of a bad one."""
    out = {}
    for j, name in enumerate(header):
        cells = [rec[j] if j < len(rec) else "" for rec in records]
        if name in _STR or name not in (*_ORDER,):
            out[name] = np.array([c.strip() for c in cells], dtype=str)
            continue
        vals = np.empty(len(cells))
        for i, c in enumerate(cells):
            text = c.strip()
            if text == "":
                raise InputError(f"{source}: column {name}, row {i + 1}", c, "missing value")
            try:
                vals[i] = float(text)
            except ValueError:
                raise InputError(f"{source}: column {name}, row {i + 1}", c, "not a number") from None
            if not math.isfinite(vals[i]):
                raise InputError(f"{source}: column {name}, row {i + 1}", text,
                                 "must be a finite number")
            if name in _INT and vals[i] != round(vals[i]):
                raise InputError(f"{source}: column {name}, row {i + 1}", text, "must be an integer")
        out[name] = vals.astype(np.int64) if name in _INT else vals
    return out


def read_detections_csv(path, *, focal_plane=None, rings=None, planets=PLANETS) -> Table:
    """Read and check a detection CSV (columns in the module notes).

    Parameters
    ----------
    path : str or path-like
    focal_plane : FocalPlane, optional
        The mission's detectors (default: the shipped table of 74).
    rings : astropy.table.Table, optional
        The ring table (columns ring, mjd_tdb): fills ``mjd_tdb`` when the
        file has none, and every ring must be in it.
    planets : sequence of str
        The planets allowed (default: all five).

    Returns
    -------
    astropy.table.Table
        Columns :data:`~planck_bayes.simulation.storage.DETECTION_COLUMNS`
        first, then any others of the file.

    Raises
    ------
    InputError
        Unreadable or empty file; a missing column; a missing, non-numeric,
        NaN or infinite value; a non-integer ring or channel; a negative
        ring; a non-positive error; an unknown detector or planet; a
        channel that disagrees with its detector; a repeated detection; a
        ring not in ``rings``.  The message names the column, the 1-based
        data rows and the value.
    """
    from planck_bayes.mission.focalplane import default_focal_plane

    path = Path(path)
    source = str(path)
    try:
        text = path.read_text(encoding="utf-8-sig")  # a byte-order mark, as spreadsheets write, dropped
    except FileNotFoundError:
        raise InputError("detections", source, "file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError("detections", source, f"cannot read: {exc}") from None
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise InputError("detections", source, "empty file (no header)")
    try:
        records = list(_csv.reader(lines))
    except _csv.Error as exc:
        raise InputError("detections", source, f"malformed CSV: {exc}") from None
    header = [h.strip() for h in records[0]]
    records = records[1:]
    missing = [c for c in CSV_REQUIRED if c not in header]
    if missing:
        raise InputError(f"{source}: column", missing[0], "missing (required: "
                         + ", ".join(CSV_REQUIRED) + "; the file has: " + ", ".join(header) + ")")
    if len(set(header)) != len(header):
        dup = next(h for h in header if header.count(h) > 1)
        raise InputError(f"{source}: column", dup, "named twice in the header")
    if not records:
        raise InputError("detections", source, "no detection rows")
    for i, rec in enumerate(records):
        if len(rec) != len(header):
            raise InputError(f"{source}: row {i + 1}", len(rec),
                             f"fields, but the header has {len(header)}")
    cols = _parse(source, header, records)
    fp = default_focal_plane() if focal_plane is None else focal_plane
    planet = np.char.lower(cols["planet"])
    allowed = [str(p).lower() for p in planets]
    bad = ~np.isin(planet, allowed)
    if bad.any():
        rows = np.flatnonzero(bad)
        raise InputError(f"{source}: column planet, rows {_rows_text(rows)}", str(cols["planet"][rows[0]]),
                         "unknown planet; known: " + ", ".join(allowed))
    cols["planet"] = planet
    given = Table({"detector": cols["detector"]})
    if "channel_ghz" in cols:
        given["channel_ghz"] = cols["channel_ghz"]
    check_channels(given, fp, source=source)  # before the channels are filled in from the detectors
    if "channel_ghz" not in cols:
        lookup = {str(n): int(c) for n, c in zip(fp.names, fp.channel_ghz)}
        cols["channel_ghz"] = np.array([lookup[d] for d in cols["detector"]], dtype=np.int64)
    if "mjd_tdb" not in cols:
        if rings is None:
            raise InputError(f"{source}: column", "mjd_tdb",
                             "missing, and no ring table given to take the epochs from")
        cols["mjd_tdb"] = _ring_epochs(cols["ring"], rings, source)
    elif rings is not None:
        _ring_epochs(cols["ring"], rings, source)
    if "snr" not in cols:
        cols["snr"] = cols["amplitude_k"] / cols["amplitude_err_k"]
    out = Table()
    for name in _ORDER:
        out[name] = cols[name]
    for name in header:
        if name not in _ORDER:
            out[name] = cols[name]
    out.meta["kind"] = "detections"
    out.meta["source"] = path.name
    check_detections(out, source=source)  # duplicates too
    return out


def _ring_epochs(ring, rings, source):
    known = np.asarray(rings["ring"]).astype(np.int64)
    mjd = np.asarray(rings["mjd_tdb"], dtype=float)
    pos = {int(r): k for k, r in enumerate(known)}
    bad = np.flatnonzero(~np.isin(ring, known))
    if len(bad):
        raise InputError(f"{source}: column ring, rows {_rows_text(bad)}", int(ring[bad[0]]),
                         "not in the ring table")
    return np.array([mjd[pos[int(r)]] for r in ring])


def write_detections_csv(table: Table, path) -> Path:
    """Write a detection table as CSV (the columns of the module notes, in
    the ECSV's order, then any others), atomically; floats with 17
    significant digits, so that :func:`read_detections_csv` reads the same
    numbers back.

    Raises
    ------
    InputError
        A required column missing from ``table``.
    """
    missing = [c for c in CSV_REQUIRED if c not in table.colnames]
    if missing:
        raise InputError("detections: column", missing[0], "missing")
    names = [c for c in _ORDER if c in table.colnames]
    names += [c for c in table.colnames if c not in names]
    path = Path(path)
    with atomic_path(path, ".tmp") as tmp, open(tmp, "w", newline="", encoding="utf-8") as fh:
        w = _csv.writer(fh)
        w.writerow(names)
        columns = [np.asarray(table[c]) for c in names]
        for i in range(len(table)):
            w.writerow([repr(float(c[i])) if np.issubdtype(c.dtype, np.floating)
                        else str(c[i]) for c in columns])
    return path
