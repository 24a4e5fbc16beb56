"""Build the package's focal-plane table from the Level-S database.

This is how ``planck_bayes/data/focalplane.ecsv`` was made::

    python -m planck_bayes.mission._make_focalplane_table \\
        planck_levels_fp_database_v6.1.txt planck_bayes/data/focalplane.ecsv

The input is the Level-S focal-plane database v6.1
(planck_levels_fp_database_v6.1.txt, compiled by M. Ashdown, 2009-03-27).
Only these of its 23 columns are used: detector (1), phi_uv (2), theta_uv
(3), psi_uv (4), nu_cen (7), f_samp (13), tau_bol (14), fwhm_beam (17),
ellipticity (18), psi_ell (19) and NET_RJ (20).

Conversion
----------
Level-S places a detector by rotating a fiducial beam, which points along
the telescope line of sight z with its y axis along the nominal scan
direction, about the axis ``a = (-sin phi_uv, cos phi_uv, 0)`` by
``theta_uv``.  In the telescope frame the detector direction is therefore
``(sin theta_uv cos phi_uv, sin theta_uv sin phi_uv, cos theta_uv)``.  The
telescope x axis points (roughly) towards the spin axis, and, as the
satellite spins right-handedly about its spin axis, the line of sight moves
towards telescope -y.  In the package's azimuthal-equidistant focal-plane
coordinates about the line of sight (x along the motion of the line of
sight, y away from the spin axis; see ``docs/focalplane.md``) this is
exactly::

    x = s * theta_uv * sin(phi_uv)     with s = LEVEL_S_SCAN_SIGN = -1
    y =   - theta_uv * cos(phi_uv)

(psi_uv only turns the beam about its own axis; it does not move it.)

This module depends on numpy and astropy only, so that it also runs as a
plain script.
"""

from __future__ import annotations

import math
import sys
from collections import OrderedDict
from pathlib import Path

import numpy as np
from astropy import units as u
from astropy.table import Table

__all__ = [
    "LEVEL_S_SCAN_SIGN",
    "LEVEL_S_BORESIGHT_DEG",
    "level_s_to_xy",
    "read_database",
    "build_table",
    "main",
]

LEVEL_S_SCAN_SIGN = -1
"""Sign s in ``x = s theta_uv sin(phi_uv)``.

-1: Level-S spins the satellite right-handedly about its spin axis (the
satellite x axis of the HFI axis convention, pointing away from the Sun),
which moves the telescope line of sight along telescope **-y**; the
database's "y axis aligned with the nominal scan direction" therefore points
against the motion of the line of sight.
"""

LEVEL_S_BORESIGHT_DEG = 85.0
"""Angle between the spin axis and the telescope line of sight (theta_b)."""

# 1-based column numbers in the database, as documented in its header.
_COLUMNS = {
    "detector": 1,
    "phi_uv": 2,
    "theta_uv": 3,
    "psi_uv": 4,
    "nu_cen": 7,
    "f_samp": 13,
    "tau_bol": 14,
    "fwhm_beam": 17,
    "ellipticity": 18,
    "psi_ell": 19,
    "net_rj": 20,
}
_N_COLUMNS = 23
_KNOWN_CHANNELS_GHZ = (30, 44, 70, 100, 143, 217, 353, 545, 857)


def level_s_to_xy(theta_uv, phi_uv):
    """Convert Level-S focal-plane angles to the package's (x, y).

    Parameters
    ----------
    theta_uv, phi_uv : float or array_like
        Level-S angles, in any angular unit (the output is in the same unit
        as `theta_uv`); `phi_uv` in **radians**.

    Returns
    -------
    x, y : ndarray
        Scan offset ``x = s theta_uv sin(phi_uv)`` (s = LEVEL_S_SCAN_SIGN)
        and cross-scan offset ``y = -theta_uv cos(phi_uv)``.  These are
        exact azimuthal-equidistant coordinates about the line of sight.
    """
    theta_uv = np.asarray(theta_uv, dtype=float)
    phi_uv = np.asarray(phi_uv, dtype=float)
    x = LEVEL_S_SCAN_SIGN * theta_uv * np.sin(phi_uv)
    y = -theta_uv * np.cos(phi_uv)
    return x, y


def read_database(path) -> list[dict]:
    """Read the detector rows of the Level-S focal-plane database.

    Parameters
    ----------
    path : str or path-like
        The database file (planck_levels_fp_database_v6.1.txt).

    Returns
    -------
    list of dict
        One dict per detector, in file order, with keys ``detector``,
        ``phi_uv``, ``theta_uv``, ``psi_uv`` (deg), ``nu_cen`` (Hz),
        ``f_samp`` (Hz), ``tau_bol`` (s), ``fwhm_beam`` (arcmin),
        ``ellipticity``, ``psi_ell`` (deg) and ``net_rj`` (K s^0.5).

    Raises
    ------
    ValueError
        If a data line does not have the 23 documented columns or a value
        cannot be parsed.
    """
    rows = []
    with open(path, encoding="utf-8") as fh:
        for lineno, line in enumerate(fh, start=1):
            text = line.strip()
            if not text or text.startswith("#"):
                continue
            if "=" in text:  # the "Version = 6.1" line
                continue
            fields = text.split()
            if len(fields) != _N_COLUMNS:
                raise ValueError(
                    f"{path}: line {lineno}: expected {_N_COLUMNS} columns, "
                    f"found {len(fields)}"
                )
            row = {"detector": fields[_COLUMNS["detector"] - 1]}
            for key, col in _COLUMNS.items():
                if key == "detector":
                    continue
                try:
                    row[key] = float(fields[col - 1])
                except ValueError as exc:
                    raise ValueError(
                        f"{path}: line {lineno}: column {col} ({key}): {exc}"
                    ) from None
            rows.append(row)
    if not rows:
        raise ValueError(f"{path}: no detector rows found")
    return rows


def _channel_ghz(nu_cen_hz: float) -> int:
    ghz = int(round(nu_cen_hz / 1e9))
    if ghz not in _KNOWN_CHANNELS_GHZ or not math.isclose(
        nu_cen_hz, ghz * 1e9, rel_tol=1e-9
    ):
        raise ValueError(f"unexpected band centre {nu_cen_hz!r} Hz")
    return ghz


def build_table(path_to_database) -> Table:
    """Build the package's focal-plane table from the Level-S database.

    Parameters
    ----------
    path_to_database : str or path-like
        The Level-S focal-plane database v6.1
        (planck_levels_fp_database_v6.1.txt).

    Returns
    -------
    astropy.table.Table
        One row per detector, sorted by frequency channel (database order
        within a channel), with columns ``detector``, ``instrument``,
        ``channel_ghz``, ``x_deg``, ``y_deg``, ``fwhm_arcmin``,
        ``ellipticity``, ``net_k_sqrt_s``, ``f_samp_hz``, ``theta_uv_deg``,
        ``phi_uv_deg``, ``psi_uv_deg``, ``psi_ell_deg`` and ``tau_bol_s``; units in the column metadata and
        the provenance and conventions in ``table.meta``.
    """
    rows = read_database(path_to_database)
    for row in rows:
        row["channel"] = _channel_ghz(row["nu_cen"])
        row["instrument"] = "LFI" if row["detector"].startswith("LFI-") else "HFI"
        if (row["instrument"] == "LFI") != (row["channel"] <= 70):
            raise ValueError(
                f"detector {row['detector']}: instrument {row['instrument']} "
                f"inconsistent with channel {row['channel']} GHz"
            )
    names = [r["detector"] for r in rows]
    if len(set(names)) != len(names):
        raise ValueError("duplicate detector names in the database")
    # stable sort by channel
    rows = sorted(rows, key=lambda r: r["channel"])

    theta = np.array([r["theta_uv"] for r in rows])
    phi = np.array([r["phi_uv"] for r in rows])
    x_deg, y_deg = level_s_to_xy(theta, np.deg2rad(phi))

    t = Table()
    t["detector"] = np.array([r["detector"] for r in rows], dtype=str)
    t["instrument"] = np.array([r["instrument"] for r in rows], dtype=str)
    t["channel_ghz"] = np.array([r["channel"] for r in rows], dtype=np.int64)
    t["x_deg"] = x_deg
    t["y_deg"] = y_deg
    t["fwhm_arcmin"] = np.array([r["fwhm_beam"] for r in rows])
    t["ellipticity"] = np.array([r["ellipticity"] for r in rows])
    t["net_k_sqrt_s"] = np.array([r["net_rj"] for r in rows])
    t["f_samp_hz"] = np.array([r["f_samp"] for r in rows])
    t["theta_uv_deg"] = theta
    t["phi_uv_deg"] = phi
    t["psi_uv_deg"] = np.array([r["psi_uv"] for r in rows])
    t["psi_ell_deg"] = np.array([r["psi_ell"] for r in rows])
    t["tau_bol_s"] = np.array([r["tau_bol"] for r in rows])

    units = {
        "x_deg": u.deg,
        "y_deg": u.deg,
        "fwhm_arcmin": u.arcmin,
        "net_k_sqrt_s": u.K * u.s ** 0.5,
        "f_samp_hz": u.Hz,
        "theta_uv_deg": u.deg,
        "phi_uv_deg": u.deg,
        "psi_uv_deg": u.deg,
        "psi_ell_deg": u.deg,
        "tau_bol_s": u.s,
        "channel_ghz": u.GHz,
    }
    for name, unit in units.items():
        t[name].unit = unit
    descriptions = {
        "detector": "Level-S detector ID (LFI-xxS/M, or band-horn[a/b] for HFI)",
        "instrument": "LFI (radiometer) or HFI (bolometer)",
        "channel_ghz": "nominal frequency channel (band centre nu_cen, GHz)",
        "x_deg": "scan offset from the FRP, positive along the motion of the "
        "line of sight (azimuthal equidistant)",
        "y_deg": "cross-scan offset from the FRP, positive away from the spin "
        "axis (azimuthal equidistant)",
        "fwhm_arcmin": "mean beam FWHM, sqrt(fwhm_max * fwhm_min)",
        "ellipticity": "beam ellipticity, fwhm_max / fwhm_min",
        "net_k_sqrt_s": "noise-equivalent temperature NET_RJ (Rayleigh-Jeans); "
        "per-sample rms = NET_RJ * sqrt(f_samp)",
        "f_samp_hz": "science sampling rate",
        "theta_uv_deg": "Level-S theta_uv (provenance)",
        "phi_uv_deg": "Level-S phi_uv (provenance)",
        "psi_uv_deg": "Level-S psi_uv: turn of the beam about its own axis "
        "(not used for positions; enters the beam orientation)",
        "psi_ell_deg": "Level-S psi_ell: beam major axis from the fiducial "
        "beam's x axis towards its y axis, before the psi_uv turn; in the "
        "(x, y) frame the major axis is at 90 deg - (psi_ell + psi_uv) "
        "from +x towards +y",
        "tau_bol_s": "bolometer time constant (0 for the LFI radiometers)",
    }
    for name, text in descriptions.items():
        t[name].description = text

    t.meta = OrderedDict(
        [
            ("title", "Planck focal plane for planck_bayes"),
            (
                "source",
                "Planck Level-S focal-plane database, version 6.1, 2009-03-27 "
                "(planck_levels_fp_database_v6.1.txt), compiled by M. Ashdown; "
                "columns 1, 2, 3, 4, 7, 13, 14, 17, 18, 19, 20",
            ),
            ("source_version", "6.1"),
            ("source_date", "2009-03-27"),
            (
                "conversion",
                "x = s * theta_uv * sin(phi_uv), y = -theta_uv * cos(phi_uv), "
                "s = -1; exact azimuthal-equidistant coordinates about the "
                "fiducial reference point (telescope line of sight, 85 deg "
                "from the spin axis); channel_ghz = round(nu_cen / 1e9)",
            ),
            ("scan_sign_s", LEVEL_S_SCAN_SIGN),
            (
                "convention",
                "x: scan offset, positive along the direction in which the "
                "line of sight moves as the satellite spins (x > 0 sees a "
                "source before the FRP); y: cross-scan offset, positive away "
                "from the spin axis (opening angle ~ 85 deg + y). Detector "
                "direction = cos(r) f + sin(r) (x u + y w) / r, r = "
                "sqrt(x^2 + y^2), f the line of sight, u the scan direction "
                "and w the direction away from the spin axis at f.",
            ),
            (
                "sign_evidence",
                "Level-S spins the satellite right-handedly about its spin "
                "axis (satellite x, HFI axis convention; simmission: "
                "rotm_0 * R_z(+rate t) about its own z, mapped to HFI x; "
                "cxxmod nominal pointing: q0 * quaternion((1,0,0), +2 pi/60)). "
                "The line of sight R_y(5 deg) z therefore moves along -y of "
                "the telescope frame, so s = -1. See docs/focalplane.md.",
            ),
            ("boresight_deg", LEVEL_S_BORESIGHT_DEG),
            ("made_by", "planck_bayes.mission._make_focalplane_table.build_table"),
        ]
    )
    return t


def main(argv=None) -> int:
    """Command line: ``database_path [output_path]``.

    Writes the ECSV to `output_path` (default: ``data/focalplane.ecsv``
    next to this module).
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    if not 1 <= len(argv) <= 2:
        print(
            "usage: python -m planck_bayes.mission._make_focalplane_table "
            "DATABASE [OUTPUT.ecsv]",
            file=sys.stderr,
        )
        return 2
    out = (
        Path(argv[1])
        if len(argv) == 2
        else Path(__file__).resolve().parents[1] / "data" / "focalplane.ecsv"
    )
    table = build_table(argv[0])
    out.parent.mkdir(parents=True, exist_ok=True)
    table.write(out, format="ascii.ecsv", overwrite=True)
    print(f"wrote {len(table)} detectors to {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
