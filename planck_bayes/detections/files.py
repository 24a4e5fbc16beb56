"""Reading and checking detection lists (ECSV, as the simulator writes them)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from astropy.table import Table

from planck_bayes.errors import InputError
from planck_bayes.mission.ephemeris import PLANETS

__all__ = ["read_detections", "read_ecsv", "check_detections", "REQUIRED_COLUMNS"]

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


def check_detections(table: Table, *, source: str = "detections") -> None:
    """Refuse a detection table with missing columns or bad values.

    NaN or infinite numbers, non-positive errors, negative rings and
    unknown planets are refused with the row numbers (1-based).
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
    ring = np.asarray(table["ring"])
    if (ring < 0).any():
        bad = ring < 0
        raise InputError(f"{source}: column ring, rows {_rows(bad)}", ring[bad][0], "must be >= 0")
    planet = np.char.lower(np.asarray(table["planet"]).astype(str))
    bad = ~np.isin(planet, PLANETS)
    if bad.any():
        raise InputError(f"{source}: column planet, rows {_rows(bad)}", planet[bad][0],
                         f"unknown planet; known: {', '.join(PLANETS)}")
