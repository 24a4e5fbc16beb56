"""The satellite's orbit: the observer of the planets, chosen in the TOML.

``[orbit] kind`` selects one of four observers, each an object with
``posvel(jd_tdb) -> (pos_km (n, 3), vel_km_s (n, 3))``, barycentric ICRF
(the interface of :mod:`planck_bayes.mission.ephemeris`):

``"l2"`` (default)
    :class:`~planck_bayes.mission.ephemeris.L2Observer` at
    ``mission.observer_distance_km`` beyond the Earth-Moon barycentre.
``"lissajous"``
    :class:`LissajousObserver`: that L2 point plus a Lissajous motion
    about it in the rotating Sun-EMB frame (a preset, not a flown orbit).
``"table"``
    A table of position and velocity against time (:func:`read_orbit_table`,
    e.g. a JPL Horizons vector table exported as CSV), interpolated by
    :class:`~planck_bayes.mission.ephemeris.TableObserver`.
``"spk"``
    :class:`SPKObserver`: one segment of an SPK kernel (``.bsp``) read
    with jplephem, its centre added from DE421.

:func:`observer_of` builds the one a configuration names; the simulator
and :meth:`~planck_bayes.detections.observations.Observations.from_tables`
both call it, so what is simulated is what is fitted.
"""

from __future__ import annotations

import functools
import math
from pathlib import Path

import numpy as np

from planck_bayes.errors import InputError
from planck_bayes.mission import ephemeris as _eph

__all__ = [
    "ORBIT_KINDS",
    "ORBIT_FRAMES",
    "ORBIT_CENTERS",
    "LissajousObserver",
    "SPKObserver",
    "read_orbit_table",
    "write_orbit_table",
    "observer_of",
]

ORBIT_KINDS = ("l2", "lissajous", "table", "spk")
#: Frames of an orbit table: ICRF (equatorial) or the J2000 mean ecliptic and equinox.
ORBIT_FRAMES = ("equatorial", "ecliptic")
#: Origins of an orbit table, with their NAIF ids (DE421 provides each).
ORBIT_CENTERS = {"ssb": 0, "sun": 10, "emb": 3, "earth": 399}

_S_PER_DAY = 86400.0
# DE421 chains (centre, target) from the solar-system barycentre
_CENTER_CHAINS = {0: (), 10: ((0, 10),), 3: ((0, 3),), 399: ((0, 3), (3, 399))}


def _center_posvel(naif: int, jd: np.ndarray):
    """Barycentric ICRF position (n, 3) km and velocity (n, 3) km/s of a
    DE421 body (0, 3, 10 or 399)."""
    pos = np.zeros((jd.size, 3))
    vel = np.zeros((jd.size, 3))
    kernel = _eph._kernel()
    for pair in _CENTER_CHAINS[naif]:
        p, v = kernel[pair].compute_and_differentiate(jd)
        pos += np.asarray(p).T
        vel += np.asarray(v).T / _S_PER_DAY
    return pos, vel


class LissajousObserver:
    """An observer on a Lissajous orbit about the model L2 point.

    About ``L2Observer(distance_km)`` the offset, in the frame rotating
    with the Sun-EMB line (``x`` from the Sun through the EMB, ``z`` along
    the EMB's orbital angular momentum, ``y = z x x`` along the orbital
    motion), is::

        dx = A_x cos(w_xy t + phi_xy)
        dy = A_y sin(w_xy t + phi_xy)
        dz = A_z sin(w_z t + phi_z),    t from the epoch (TDB JD) t0,

    with ``w = 2 pi / period``. The velocity adds the frame's rotation,
    ``Omega x offset`` with ``Omega = (r x w) / |r|^2`` of the EMB about
    the Sun. This is a kinematic preset (no dynamics): the defaults are
    round numbers of the size of the orbits flown about the Sun-Earth L2
    (amplitudes of a few 1e5 km, periods near six months: the linearised
    restricted three-body problem gives in-plane and out-of-plane
    frequencies of about 2.06 and 2.02 times the Earth's mean motion,
    i.e. periods of about 178 and 181 days, and ``A_y / A_x`` about 3.2).

    Parameters
    ----------
    distance_km : float
        Distance of the centre (the L2 model point) beyond the EMB.
    amplitude_x_km, amplitude_y_km, amplitude_z_km : float
        Amplitudes, km (>= 0).
    period_xy_days, period_z_days : float
        Periods of the in-plane and out-of-plane motion, days (> 0).
    phase_xy_deg, phase_z_deg : float
        Phases at ``epoch_jd_tdb``, degrees.
    epoch_jd_tdb : float
        Epoch of the phases, TDB Julian date.

    Raises
    ------
    InputError
        A negative amplitude, a period that is not positive, a value not finite.
    """

    def __init__(self, *, distance_km=1.5e6, amplitude_x_km=9.0e4, amplitude_y_km=2.9e5,
                 amplitude_z_km=2.6e5, period_xy_days=178.0, period_z_days=181.0,
                 phase_xy_deg=0.0, phase_z_deg=0.0, epoch_jd_tdb=2451545.0):
        values = dict(amplitude_x_km=amplitude_x_km, amplitude_y_km=amplitude_y_km,
                      amplitude_z_km=amplitude_z_km, period_xy_days=period_xy_days,
                      period_z_days=period_z_days, phase_xy_deg=phase_xy_deg,
                      phase_z_deg=phase_z_deg, epoch_jd_tdb=epoch_jd_tdb)
        for name, v in values.items():
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise InputError(f"orbit.{name}", v, "must be a finite number")
            if name.startswith("amplitude") and v < 0:
                raise InputError(f"orbit.{name}", v, "must be >= 0 km")
            if name.startswith("period") and v <= 0:
                raise InputError(f"orbit.{name}", v, "must be positive (days)")
        self.center = _eph.L2Observer(distance_km=distance_km)
        self.amplitude_km = np.array([amplitude_x_km, amplitude_y_km, amplitude_z_km], float)
        self.omega = 2 * np.pi / np.array([period_xy_days, period_z_days]) / _S_PER_DAY  # rad/s
        self.phase = np.radians([phase_xy_deg, phase_z_deg])
        self.epoch_jd_tdb = float(epoch_jd_tdb)

    def __repr__(self) -> str:
        ax, ay, az = self.amplitude_km
        return f"<LissajousObserver A = ({ax:.3g}, {ay:.3g}, {az:.3g}) km about {self.center!r}>"

    def offset(self, jd_tdb):
        """The offset from the L2 point in the rotating frame.

        Returns
        -------
        offset_km : ndarray, shape (n, 3)
            (dx, dy, dz), km.
        rate_km_s : ndarray, shape (n, 3)
            Its time derivative in that frame, km/s.
        """
        t = (np.atleast_1d(np.asarray(jd_tdb, dtype=float)) - self.epoch_jd_tdb) * _S_PER_DAY
        a_xy = self.omega[0] * t + self.phase[0]
        a_z = self.omega[1] * t + self.phase[1]
        ax, ay, az = self.amplitude_km
        off = np.stack([ax * np.cos(a_xy), ay * np.sin(a_xy), az * np.sin(a_z)], axis=-1)
        rate = np.stack([-ax * self.omega[0] * np.sin(a_xy), ay * self.omega[0] * np.cos(a_xy),
                         az * self.omega[1] * np.cos(a_z)], axis=-1)
        return off, rate

    def posvel(self, jd_tdb):
        """Barycentric ICRF position (n, 3) km and velocity (n, 3) km/s.

        Raises
        ------
        InputError
            A date outside DE421.
        """
        jd = _eph._as_jd_array(jd_tdb)
        pos0, vel0 = self.center.posvel(jd)
        emb, v_emb = _eph._body_posvel("emb", jd)
        sun, v_sun = _eph._body_posvel("sun", jd)
        r, w = emb - sun, v_emb - v_sun
        ex = r / np.linalg.norm(r, axis=-1, keepdims=True)
        h = np.cross(r, w)
        ez = h / np.linalg.norm(h, axis=-1, keepdims=True)
        ey = np.cross(ez, ex)
        basis = np.stack([ex, ey, ez], axis=-1)  # columns: the rotating axes in ICRF
        off, rate = self.offset(jd)
        d = np.einsum("nij,nj->ni", basis, off)
        omega = h / np.sum(r * r, axis=-1, keepdims=True)
        v = np.einsum("nij,nj->ni", basis, rate) + np.cross(omega, d)
        return pos0 + d, vel0 + v


class SPKObserver:
    """The spacecraft's segment of an SPK kernel, read with jplephem.

    The segment gives the target's position relative to its centre; the
    centre's barycentric position is added from DE421 (centre 0, 3, 10 or
    399), so the result is barycentric ICRF.

    Parameters
    ----------
    path : str or Path
        The kernel (``.bsp``).
    target, center : int
        NAIF ids of the segment (``center = 0``: barycentric).

    Raises
    ------
    InputError
        A missing or unreadable file; no (center, target) segment in it; a
        centre DE421 does not provide.
    """

    def __init__(self, path, *, target: int, center: int = 0):
        from jplephem.spk import SPK

        path = Path(path)
        if not path.is_file():
            raise InputError("orbit.file", str(path), "file not found")
        if center not in _CENTER_CHAINS:
            raise InputError("orbit.spk_center", center,
                             f"must be one of {sorted(_CENTER_CHAINS)} (NAIF ids DE421 provides)")
        try:
            self._kernel = SPK.open(str(path))
        except Exception as exc:
            raise InputError("orbit.file", str(path), f"not a readable SPK kernel ({exc})") from None
        self.path, self.target, self.center = str(path), int(target), int(center)
        segments = [s for s in self._kernel.segments
                    if s.center == self.center and s.target == self.target]
        if not segments:
            pairs = sorted({(s.center, s.target) for s in self._kernel.segments})
            self.close()
            raise InputError("orbit.spk_target", self.target,
                             f"no segment with centre {self.center} in {path.name} "
                             f"(its (centre, target) pairs: {pairs})")
        self._segments = sorted(segments, key=lambda s: s.start_jd)
        self.span_jd_tdb = (min(s.start_jd for s in segments), max(s.end_jd for s in segments))

    def close(self) -> None:
        """Close the kernel (also done when the observer is collected)."""
        kernel = getattr(self, "_kernel", None)
        if kernel is not None:
            kernel.close()
            self._kernel = None

    def __del__(self):
        try:
            self.close()
        except Exception:  # at interpreter exit
            pass

    def __repr__(self) -> str:
        return f"<SPKObserver {Path(self.path).name} target {self.target} centre {self.center}>"

    def posvel(self, jd_tdb):
        """Barycentric ICRF position (n, 3) km and velocity (n, 3) km/s.

        Raises
        ------
        InputError
            (field ``"times"``) a date outside the kernel's segments.
        """
        jd = _eph._as_jd_array(jd_tdb)
        a, b = self.span_jd_tdb
        bad = ~((jd >= a) & (jd <= b))
        if bad.any():
            raise InputError("times", _eph._iso_tdb(float(jd[bad][0])),
                             f"outside the SPK segment ({_eph._iso_tdb(a)} .. {_eph._iso_tdb(b)})")
        pos = np.empty((jd.size, 3))
        vel = np.empty((jd.size, 3))
        done = np.zeros(jd.size, bool)
        for seg in self._segments:  # a later segment wins where they overlap
            sel = (jd >= seg.start_jd) & (jd <= seg.end_jd)
            if sel.any():
                p, v = seg.compute_and_differentiate(jd[sel])
                pos[sel] = np.asarray(p).T
                vel[sel] = np.asarray(v).T / _S_PER_DAY
                done |= sel
        if not done.all():
            raise InputError("times", _eph._iso_tdb(float(jd[~done][0])),
                             "falls in a gap between the SPK segments")
        c_pos, c_vel = _center_posvel(self.center, jd)
        return pos + c_pos, vel + c_vel


# ---------------------------------------------------------------------------
# Orbit tables
# ---------------------------------------------------------------------------

#: Columns of an orbit table (case-insensitive): epoch, position [km], velocity [km/s].
ORBIT_COLUMNS = ("jdtdb", "x", "y", "z", "vx", "vy", "vz")


def _horizons_body(text: str, source: str):
    """Header names and data lines of a Horizons CSV export ($$SOE .. $$EOE),
    or of a plain CSV file with a header row."""
    lines = text.splitlines()
    if "$$SOE" in text:
        soe = next(i for i, s in enumerate(lines) if s.strip() == "$$SOE")
        eoe = next((i for i, s in enumerate(lines) if s.strip() == "$$EOE"), None)
        if eoe is None:
            raise InputError(f"{source}", "$$EOE", "the Horizons table has no end marker")
        header = next((lines[i] for i in range(soe - 1, -1, -1)
                       if "," in lines[i] and not set(lines[i].strip()) <= {"*"}), None)
        if header is None:
            raise InputError(source, "$$SOE", "no column header above the data")
        return header, lines[soe + 1:eoe]
    body = [s for s in lines if s.strip() and not s.lstrip().startswith("#")]
    if not body:
        raise InputError(source, "rows", "the orbit table is empty")
    return body[0], body[1:]


def _read_orbit_csv(path: Path):
    try:
        text = path.read_text(encoding="utf-8-sig")  # a byte-order mark dropped
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError("orbit.file", str(path), f"cannot read ({exc})") from None
    header, rows = _horizons_body(text, str(path))
    names = [h.strip().lower() for h in header.split(",")]
    idx = {}
    for col in ORBIT_COLUMNS:
        if col not in names:
            raise InputError(f"{path}: column", col.upper(),
                             f"missing (the columns are {', '.join(n for n in names if n)})")
        idx[col] = names.index(col)
    data = np.empty((len(rows), len(ORBIT_COLUMNS)))
    for i, line in enumerate(rows):
        cells = line.split(",")
        for j, col in enumerate(ORBIT_COLUMNS):
            try:
                data[i, j] = float(cells[idx[col]])
            except (IndexError, ValueError):
                cell = cells[idx[col]].strip() if idx[col] < len(cells) else ""
                raise InputError(f"{path}: column {col.upper()}, row {i + 1}", cell,
                                 "must be a number") from None
    return data


def _read_orbit_fits(path: Path):
    from astropy.table import Table

    try:
        table = Table.read(path, format="fits")
    except Exception as exc:
        raise InputError("orbit.file", str(path), f"not a readable FITS table ({exc})") from None
    lookup = {c.lower(): c for c in table.colnames}
    out = []
    for col in ORBIT_COLUMNS:
        if col not in lookup:
            raise InputError(f"{path}: column", col.upper(),
                             f"missing (the columns are {', '.join(table.colnames)})")
        out.append(np.asarray(table[lookup[col]], dtype=float))
    return np.stack(out, axis=-1)


def read_orbit_table(path, *, frame: str = "ecliptic", center: str = "ssb"):
    """An orbit table (CSV or FITS) as an interpolating observer.

    Parameters
    ----------
    path : str or Path
        A CSV file with a header row, or a JPL Horizons vector table
        exported as CSV (the data between ``$$SOE`` and ``$$EOE``, the
        column names from the line above), or a FITS binary table. The
        columns (case-insensitive; others are ignored): ``JDTDB`` (TDB
        Julian date), ``X``, ``Y``, ``Z`` [km], ``VX``, ``VY``, ``VZ`` [km/s].
    frame : {"ecliptic", "equatorial"}
        The axes: the J2000 mean ecliptic and equinox (Horizons' default,
        "ecliptic and mean equinox of reference epoch") or the ICRF
        (Horizons' "Earth mean equator and equinox of reference epoch",
        i.e. ICRF to 0.02 arcsec).
    center : {"ssb", "sun", "emb", "earth"}
        The origin (Horizons' ``@0``, ``@10`` (or ``@sun``), ``@3``,
        ``@399``); the origin's barycentric position and velocity are
        added from DE421.

    Returns
    -------
    TableObserver

    Raises
    ------
    InputError
        An unknown frame or centre, a missing or unreadable file, a
        missing column, a cell that is not a number, NaN, epochs not
        strictly increasing, fewer than two rows.
    """
    from astropy.time import Time

    if frame not in ORBIT_FRAMES:
        raise InputError("orbit.frame", frame, f"must be one of {', '.join(ORBIT_FRAMES)}")
    if center not in ORBIT_CENTERS:
        raise InputError("orbit.center", center, f"must be one of {', '.join(ORBIT_CENTERS)}")
    path = Path(path)
    if not path.is_file():
        raise InputError("orbit.file", str(path), "file not found")
    name = path.name.lower()
    data = _read_orbit_fits(path) if name.endswith((".fits", ".fit")) else _read_orbit_csv(path)
    if len(data) < 2:
        raise InputError(f"{path}: rows", len(data), "the orbit table needs at least two rows")
    bad = ~np.isfinite(data)
    if bad.any():
        i, j = np.argwhere(bad)[0]
        raise InputError(f"{path}: column {ORBIT_COLUMNS[j].upper()}, row {i + 1}",
                         float(data[i, j]), "must be a finite number")
    jd = data[:, 0]
    back = np.diff(jd) <= 0
    if back.any():
        k = int(np.nonzero(back)[0][0])
        raise InputError(f"{path}: column JDTDB, row {k + 2}", float(jd[k + 1]),
                         f"epochs must increase strictly (row {k + 1}: {float(jd[k])})")
    pos, vel = data[:, 1:4], data[:, 4:7]
    if frame == "ecliptic":
        m = _eph._ecliptic_matrix()  # v_ecl = M v_icrs, so v_icrs = M^T v_ecl
        pos, vel = pos @ m, vel @ m
    naif = ORBIT_CENTERS[center]
    if naif:
        _eph._check_span(jd)
        c_pos, c_vel = _center_posvel(naif, jd)
        pos, vel = pos + c_pos, vel + c_vel
    return _eph.TableObserver(Time(jd, format="jd", scale="tdb"), pos, vel)


def write_orbit_table(path, jd_tdb, observer, *, frame: str = "ecliptic", center: str = "ssb"):
    """Write ``observer``'s orbit at ``jd_tdb`` as a Horizons-like CSV table.

    Columns JDTDB, X, Y, Z [km], VX, VY, VZ [km/s] in ``frame`` about
    ``center`` (see :func:`read_orbit_table`); atomically.
    """
    from planck_bayes._io import atomic_path

    jd = _eph._as_jd_array(jd_tdb)
    pos, vel = observer.posvel(jd)
    naif = ORBIT_CENTERS[center]
    if naif:
        c_pos, c_vel = _center_posvel(naif, jd)
        pos, vel = pos - c_pos, vel - c_vel
    if frame == "ecliptic":
        m = _eph._ecliptic_matrix()
        pos, vel = pos @ m.T, vel @ m.T
    lines = ["JDTDB,X,Y,Z,VX,VY,VZ"]
    lines += [f"{t:.9f}," + ",".join(f"{v:.6f}" for v in p) + ","
              + ",".join(f"{v:.9f}" for v in w) for t, p, w in zip(jd, pos, vel)]
    path = Path(path)
    with atomic_path(path) as tmp:
        tmp.write_text("\n".join(lines) + "\n")
    return path


# ---------------------------------------------------------------------------
# The configuration's observer
# ---------------------------------------------------------------------------


def observer_of(config):
    """The observer a configuration's ``[orbit]`` names (see the module docstring).

    Parameters
    ----------
    config : planck_bayes.config.Config

    Raises
    ------
    InputError
        A bad orbit file or parameter (naming the field).
    """
    o, m = config.orbit, config.mission
    if o.kind == "l2":
        return _eph.L2Observer(distance_km=m.observer_distance_km)
    if o.kind == "lissajous":
        return LissajousObserver(
            distance_km=m.observer_distance_km, amplitude_x_km=o.amplitude_x_km,
            amplitude_y_km=o.amplitude_y_km, amplitude_z_km=o.amplitude_z_km,
            period_xy_days=o.period_xy_days, period_z_days=o.period_z_days,
            phase_xy_deg=o.phase_xy_deg, phase_z_deg=o.phase_z_deg,
            epoch_jd_tdb=float(_eph.to_jd_tdb(config.start_time)))
    if o.kind == "table":
        return _cached_table(o.file, _mtime(o.file), o.frame, o.center)
    return _cached_spk(o.file, _mtime(o.file), o.spk_target, o.spk_center)


def _mtime(path) -> float:
    try:
        return Path(path).stat().st_mtime
    except OSError:
        return -1.0  # the reader names the missing file


@functools.lru_cache(maxsize=8)
def _cached_table(path, mtime, frame, center):
    return read_orbit_table(path, frame=frame, center=center)


@functools.lru_cache(maxsize=8)
def _cached_spk(path, mtime, target, center):
    return SPKObserver(path, target=target, center=center)
