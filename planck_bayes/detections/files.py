"""Reading and checking detection lists (ECSV, as the simulator writes them)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from astropy.table import Table

from planck_bayes.errors import InputError
from planck_bayes.mission.ephemeris import PLANETS

__all__ = ["read_detections", "read_ecsv", "check_detections", "check_channels",
           "REQUIRED_COLUMNS"]

REQUIRED_COLUMNS = {
    "ring": "int",
    "mjd_tdb": "float",
    "detector": "str",
    "channel_ghz": "int",
    "planet": "str",
    "phase_deg": "float",
    "phase_err_arcsec": "float",
    "amplitude_k": "float",
    "amplitude_err_k": "float",
    "snr": "float",
}
_POSITIVE = ("phase_err_arcsec", "amplitude_err_k")
#: The smallest error a detection may carry [arcsec, K]: a nano-arcsec of
#: phase is 1e4 times finer than any planet's crossing is measured.
MIN_ERROR = 1e-9


def read_detections(path) -> Table:
    """Read a detection list and check it (see :func:`check_detections`).

    Raises
    ------
    InputError
        Missing or unreadable file, missing column, bad values (naming the
        column and the 1-based data rows).
    """
    table = read_ecsv(path, what="detections")
    check_detections(table, source=str(path))
    return table


def read_ecsv(path, *, what="file", required=()) -> Table:
    """Read an ECSV table; a missing or unreadable file, or a missing
    required column, is an InputError naming it."""
    path = Path(path)
    try:
        table = Table.read(path, format="ascii.ecsv")
    except FileNotFoundError:
        raise InputError(what, str(path), "file not found") from None
    except Exception as exc:
        raise InputError(what, str(path), f"not a readable ECSV table ({exc})") from None
    for col in required:
        if col not in table.colnames:
            raise InputError(f"{path}: column", col, "missing")
    return table


def _rows(mask, limit=10) -> str:
    rows = np.nonzero(mask)[0] + 1
    text = ", ".join(str(r) for r in rows[:limit])
    return text + (f" and {len(rows) - limit} more" if len(rows) > limit else "")


def check_detections(table: Table, *, source: str = "detections", focal_plane=None) -> None:
    """Refuse a detection table with missing columns or bad values.

    NaN or infinite numbers, errors not positive or below
    :data:`MIN_ERROR`, amplitudes not positive, negative rings, unknown
    planets and duplicated detections (one detector, ring and planet twice)
    are refused with the row numbers (1-based). With ``focal_plane`` (a
    :class:`~planck_bayes.mission.focalplane.FocalPlane`), so are unknown
    detectors and channels that disagree with their detector's
    (:func:`check_channels`). Any reader of detections (ECSV, CSV...) can
    call it on its table.
    """
    for col, kind in REQUIRED_COLUMNS.items():
        if col not in table.colnames:
            raise InputError(f"{source}: column", col, "missing")
        data = np.asarray(table[col])
        if kind in ("int", "float") and not np.issubdtype(data.dtype, np.number):
            raise InputError(f"{source}: column {col}", str(data.dtype), "must be numeric")
        if kind == "int" and not np.issubdtype(data.dtype, np.integer):
            bad = data != np.round(data)
            if bad.any():
                raise InputError(f"{source}: column {col}, rows {_rows(bad)}", data[bad][0],
                                 "must be an integer")
        if kind in ("int", "float"):
            bad = ~np.isfinite(data.astype(float))
            if bad.any():
                raise InputError(f"{source}: column {col}, rows {_rows(bad)}", data[bad][0],
                                 "must be a finite number")
    for col in _POSITIVE:
        data = np.asarray(table[col], dtype=float)
        bad = data <= 0
        if bad.any():
            raise InputError(f"{source}: column {col}, rows {_rows(bad)}", data[bad][0],
                             "errors must be positive")
        bad = data < MIN_ERROR
        if bad.any():
            raise InputError(f"{source}: column {col}, rows {_rows(bad)}", data[bad][0],
                             f"errors must be at least {MIN_ERROR:g} (in the column's unit): a "
                             f"smaller one's weight overflows")
    amp = np.asarray(table["amplitude_k"], dtype=float)
    bad = amp <= 0
    if bad.any():
        raise InputError(f"{source}: column amplitude_k, rows {_rows(bad)}", amp[bad][0],
                         "must be positive (a detection is a planet brighter than the sky)")
    ring = np.asarray(table["ring"])
    if (ring < 0).any():
        bad = ring < 0
        raise InputError(f"{source}: column ring, rows {_rows(bad)}", ring[bad][0], "must be >= 0")
    planet = np.char.lower(np.asarray(table["planet"]).astype(str))
    bad = ~np.isin(planet, PLANETS)
    if bad.any():
        raise InputError(f"{source}: column planet, rows {_rows(bad)}", planet[bad][0],
                         f"unknown planet; known: {', '.join(PLANETS)}")
    _check_duplicates(table, source)
    if focal_plane is not None:
        check_channels(table, focal_plane, source=source)


def _check_duplicates(table: Table, source: str) -> None:
    """One detection per detector, ring and planet."""
    keys = [f"{d}|{r}|{p}" for d, r, p in zip(np.asarray(table["detector"]).astype(str),
                                              np.asarray(table["ring"]).tolist(),
                                              np.char.lower(np.asarray(table["planet"]).astype(str)))]
    _, first, counts = np.unique(keys, return_index=True, return_counts=True)
    if (counts > 1).any():
        key = np.asarray(keys)[np.sort(first[counts > 1])[0]]
        rows = np.nonzero(np.asarray(keys) == key)[0] + 1
        det, ring, planet = key.split("|")
        raise InputError(f"{source}: rows {', '.join(str(r) for r in rows)}",
                         f"{det}, ring {ring}, {planet}",
                         "duplicated detection (one detector, ring and planet more than once)")


def check_channels(table: Table, focal_plane, *, source: str = "detections") -> None:
    """Refuse detectors not in ``focal_plane`` and a ``channel_ghz`` that
    disagrees with its detector's channel there (rows 1-based)."""
    names = np.asarray(table["detector"]).astype(str)
    lookup = {str(n): int(c) for n, c in zip(focal_plane.names, focal_plane.channel_ghz)}
    unknown = ~np.isin(names, list(lookup))
    if unknown.any():
        raise InputError(f"{source}: column detector, rows {_rows(unknown)}", names[unknown][0],
                         "not in the mission's focal plane")
    if "channel_ghz" not in table.colnames:
        return
    expected = np.array([lookup[n] for n in names], dtype=float)
    channel = np.asarray(table["channel_ghz"], dtype=float)
    bad = channel != expected
    if bad.any():
        k = int(np.nonzero(bad)[0][0])
        raise InputError(f"{source}: column channel_ghz, rows {_rows(bad)}",
                         np.asarray(table["channel_ghz"])[k],
                         f"disagrees with detector {names[k]}'s channel ({expected[k]:g} GHz)")
