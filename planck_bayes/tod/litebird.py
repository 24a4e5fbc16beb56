"""litebird_sim's TOD files read as a :class:`~planck_bayes.tod.streams.TodSource`.

One HDF5 file per litebird_sim ``Observation``, as
``litebird_sim.write_observations`` (``write_list_of_observations``) writes
it (docs/interop.md has the layout): h5py and numpy only, litebird_sim is
not needed to read them.

What is read
------------
* ``tod`` (or another TOD field): ``(n_det, n_samples)``, row d the
  detector d of the ``detectors`` attribute (a JSON list; the name is
  matched against the focal plane). Sample i is at ``start_time + i /
  sampling_rate_hz``; the time stamps are seconds from the first sample,
  whose time is the :class:`~planck_bayes.tod.streams.Epoch`.
* ``start_time``: litebird_sim writes an ``astropy.time.Time`` start as an
  MJD decimal string at full precision, in the Time's scale -- which the
  file does not state: the caller gives ``time_scale`` (litebird_sim's
  default is TDB; its own reader takes UTC). Parsed as a string by astropy
  (a float MJD would be 0.6 us coarse). A float start is seconds from an
  origin the file does not state either: the caller gives ``origin``.
* ``pointing_provider_rot_quaternion``: the boresight-to-ecliptic
  quaternions ``(x, y, z, w)`` (litebird_sim's boresight frame, the frame
  of :mod:`planck_bayes.model.quaternions`), one every ``1 /
  sampling_rate_hz`` from its own ``start_time``, read by slices.  That
  start is written as ``str(Time)``: in the Time's format at its
  ``precision``, for an ISO time milliseconds by default.  A start
  rounded to 1 ms moves the attitude by up to 0.5 ms, 10.8 arcsec of spin
  phase at 1 rpm.  When the string resolves the start to better than
  0.5 us it is used; otherwise, if the TOD's start lies within the
  rounding of the string, the quaternions are taken to start with the TOD
  (litebird_sim's quaternions start at its simulation's start, which is
  the first observation's) and a warning says so; otherwise the file is
  refused unless the caller states ``attitude_start``.
* ``rot_quaternion_NNNN``: detector NNNN's detector-to-boresight rotation
  in litebird_sim's frame (``focalplane_io.from_quaternions(frame=
  "litebird")``), compared with the focal plane's nominal position: the
  detection step assumes the focal plane's positions, so a detector
  further than ``position_tolerance_arcsec`` from its nominal position is
  refused (a time-dependent detector quaternion too).
* ``global_flags`` and ``flags_NNNN``: run-length encoded (row 0 the run
  lengths, row 1 the values); a sample is good where neither has a bit of
  ``flag_mask`` set (default: any bit) and the signal is finite.

Every bad or missing field is an :class:`~planck_bayes.errors.InputError`
naming the file and the field.
"""

from __future__ import annotations

import json
import math
import re
import warnings
from pathlib import Path

import numpy as np
from astropy.time import Time, TimeDelta

from planck_bayes.errors import InputError
from planck_bayes.tod.streams import AttitudeStream, Epoch, OpenFile, Window

__all__ = ["LitebirdTod", "LitebirdTimeWarning", "is_litebird_file", "open_litebird"]

ATTITUDE = "pointing_provider_rot_quaternion"
TIME_RESOLUTION_S = 0.5e-6
"""A start time resolved to this or better [s] is taken as exact (the
package keeps times to 1 microsecond)."""

_SPIN_ARCSEC_PER_S = 360.0 * 3600.0 / 60.0  # phase rate at 1 rpm [arcsec/s]
_NUMBER = re.compile(r"^\s*[+-]?(\d+)(?:\.(\d*))?\s*$")


class LitebirdTimeWarning(UserWarning):
    """A time in a litebird_sim file taken on an assumption (the message says which)."""


def is_litebird_file(path) -> bool:
    """True for an HDF5 file with litebird_sim's marks: a root attribute
    ``det_idx`` and a dataset ``tod``."""
    import h5py

    try:
        with h5py.File(path, "r") as f:
            return "det_idx" in f.attrs and isinstance(f.get("tod"), h5py.Dataset)
    except (OSError, ValueError):
        return False


def _text(value):
    if isinstance(value, bytes):
        return value.decode("utf-8", errors="replace")
    if isinstance(value, np.ndarray) and value.shape == ():
        return _text(value.item())
    return value


def _parse_time(value, scale, where):
    """(Time, half resolution [s]) of a start-time string of litebird_sim's.

    A decimal number is an MJD (litebird_sim's ``to_value("mjd",
    subfmt="bytes")``, or ``str`` of an MJD Time); anything else a string
    astropy reads (ISO, ISOT, year-day). The resolution is half a unit of
    its last digit.
    """
    text = _text(value)
    if not isinstance(text, str):
        raise InputError(where, value, "expected a time string")
    m = _NUMBER.match(text)
    try:
        if m:
            decimals = len(m.group(2) or "")
            return (Time(text.strip(), format="mjd", scale=scale),
                    0.5 * 10.0 ** -decimals * 86400.0)
        t = Time(text.strip(), scale=scale)
    except (ValueError, TypeError):
        raise InputError(where, text, "not a time astropy reads (ISO, ISOT, year-day, "
                         "or an MJD number)") from None
    seconds = text.strip().rsplit(":", 1)[-1]
    decimals = len(seconds.split(".", 1)[1]) if "." in seconds else 0
    return t, 0.5 * 10.0 ** -decimals


class LitebirdTod(OpenFile):
    """One litebird_sim TOD file, read by windows (:func:`open_litebird`).

    Attributes
    ----------
    path : Path
    epoch : Epoch
        Time of the first sample, in the caller's time scale.
    detectors : tuple of str
        In the file's order (row of ``tod``).
    units : str
        The ``units`` attribute (litebird_sim's ``Units`` member name;
        ``K_CMB`` when absent, as litebird_sim's reader assumes).
    sampling_rate_hz : float
    n_samples : int
    t_start, t_stop : float
        First and last time stamp [s from ``epoch``].
    attitude_start_s : float
        Time of the first attitude quaternion [s from ``epoch``].
    attitude_start_resolution_s : float
        Half the resolution of the attitude's start as the file states it
        [s] (0 when the caller stated it).
    position_offsets_arcsec : ndarray, shape (n_det,)
        Distance of each detector's ``rot_quaternion`` line of sight from
        its nominal focal-plane position [arcsec].
    """

    def __init__(self, path, *, time_scale, focal_plane=None, tod_field="tod",
                 attitude_start=None, origin=None, position_tolerance_arcsec=1.0,
                 flag_mask=None):
        import h5py

        from planck_bayes.mission.focalplane import default_focal_plane

        from planck_bayes.tod.streams import _SCALES

        if time_scale not in _SCALES:
            raise InputError("time scale", time_scale, "must be one of " + ", ".join(_SCALES)
                             + " (litebird_sim's files do not state theirs)")
        self.path = Path(path)
        self._field = tod_field
        self._mask = None if flag_mask is None else int(flag_mask)
        where = f"litebird_sim file {str(self.path)!r}"
        self._where = where
        if not self.path.is_file():
            raise InputError(where, str(self.path), "no such file")
        fp = default_focal_plane() if focal_plane is None else focal_plane
        try:
            f = h5py.File(self.path, "r")
        except OSError as exc:
            raise InputError(where, str(self.path), f"not an HDF5 file ({exc})") from None
        with f:
            self._read_header(f, where, time_scale, origin)
            self._read_attitude_start(f, where, time_scale, attitude_start)
            self._read_detectors(f, where, fp, position_tolerance_arcsec)
            self._runs = {"global_flags": self._read_flags(f, "global_flags")}
            for d in range(len(self.detectors)):
                self._runs[d] = self._read_flags(f, f"flags_{d:04d}")

    # -- the header ----------------------------------------------------------

    def _read_header(self, f, where, time_scale, origin):
        import h5py

        tod = f.get(self._field)
        if not isinstance(tod, h5py.Dataset):
            raise InputError(f"{where}, dataset {self._field!r}", None, "missing")
        if tod.ndim != 2 or tod.shape[1] < 1:
            raise InputError(f"{where}, dataset {self._field!r}", f"shape {tod.shape}",
                             "must be (n_detectors, n_samples) with samples")
        attrs = tod.attrs
        for key in ("start_time", "sampling_rate_hz", "detectors"):
            if key not in attrs:
                raise InputError(f"{where}, {self._field}.attrs[{key!r}]", None,
                                 "missing (a stream without time stamps)" if key != "detectors"
                                 else "missing")
        rate = attrs["sampling_rate_hz"]
        try:
            rate = float(rate)
        except (TypeError, ValueError):
            raise InputError(f"{where}, {self._field}.attrs['sampling_rate_hz']", _text(rate),
                             "not a number") from None
        if not (math.isfinite(rate) and rate > 0):
            raise InputError(f"{where}, {self._field}.attrs['sampling_rate_hz']", rate,
                             "must be a positive number [Hz]")
        self.sampling_rate_hz = rate
        self.n_samples = int(tod.shape[1])
        self._n_rows = int(tod.shape[0])
        start = _text(attrs["start_time"])
        field = f"{where}, {self._field}.attrs['start_time']"
        self._float_times = not isinstance(start, str)
        if "mjd_time" in attrs and bool(attrs["mjd_time"]) == self._float_times:
            raise InputError(f"{where}, {self._field}.attrs['mjd_time']", bool(attrs["mjd_time"]),
                             f"disagrees with start_time = {start!r} (an MJD string when True, "
                             "seconds when False)")
        if self._float_times:
            try:
                start_s = float(start)
            except (TypeError, ValueError):
                raise InputError(field, start, "neither an MJD string nor seconds") from None
            if origin is None:
                raise InputError(field, start_s, "seconds from an origin the file does not state: "
                                 "pass origin= (the time of 0 s, with its scale)")
            self._tod_start_s = start_s
            t0 = Time(origin).copy()
            epoch_time = t0 + TimeDelta(start_s, format="sec")
        else:
            epoch_time, resolution = _parse_time(start, time_scale, field)
            if resolution > TIME_RESOLUTION_S:
                raise InputError(field, start, f"resolves the start to {2 * resolution:.3g} s only "
                                 "(times are kept to 1 us)")
        self._start_time = epoch_time
        self.epoch = Epoch.from_time(epoch_time)
        units = _text(attrs.get("units", "K_CMB"))
        self.units = str(units)
        self.t_start = 0.0
        self.t_stop = (self.n_samples - 1) / rate

    def _read_attitude_start(self, f, where, time_scale, attitude_start):
        import h5py

        q = f.get(ATTITUDE)
        field = f"{where}, dataset {ATTITUDE!r}"
        if not isinstance(q, h5py.Dataset):
            raise InputError(field, None, "missing (no pointing)")
        if q.ndim != 2 or q.shape[1] != 4 or q.shape[0] < 2:
            raise InputError(field, f"shape {q.shape}", "must be (n >= 2, 4) quaternions")
        for key in ("start_time", "sampling_rate_hz"):
            if key not in q.attrs:
                raise InputError(f"{where}, {ATTITUDE}.attrs[{key!r}]", None, "missing")
        try:
            rate = float(q.attrs["sampling_rate_hz"])
        except (TypeError, ValueError):
            rate = math.nan
        if not (math.isfinite(rate) and rate > 0):
            raise InputError(f"{where}, {ATTITUDE}.attrs['sampling_rate_hz']",
                             _text(q.attrs["sampling_rate_hz"]), "must be a positive number [Hz]")
        self._q_rate = rate
        self._n_q = int(q.shape[0])
        start = _text(q.attrs["start_time"])
        sfield = f"{where}, {ATTITUDE}.attrs['start_time']"
        if self._float_times:
            try:
                offset, resolution = float(start) - self._tod_start_s, 0.0
            except (TypeError, ValueError):
                raise InputError(sfield, start, "must be seconds, as the TOD's start is") from None
        else:
            if not isinstance(start, str):
                raise InputError(sfield, start, "must be a time string, as the TOD's start is")
            t_q, resolution = _parse_time(start, time_scale, sfield)
            offset = float((t_q - self._start_time).sec)
        if attitude_start is not None:
            if isinstance(attitude_start, Time):
                given = float((attitude_start - self._start_time).sec)
            else:
                given = float(attitude_start)
            if abs(given - offset) > resolution + TIME_RESOLUTION_S:
                raise InputError("attitude_start", f"{given:.6f} s from the TOD's start",
                                 f"contradicts {sfield} = {start!r} ({offset:.6f} s, "
                                 f"+- {resolution:.3g} s)")
            offset, resolution = given, 0.0
        elif resolution <= TIME_RESOLUTION_S:
            if abs(offset) <= resolution:
                offset = 0.0  # the TOD's start, as written to the string's last digit
        else:
            phase = resolution * _SPIN_ARCSEC_PER_S
            if abs(offset) <= resolution:
                warnings.warn(
                    f"{sfield} = {start!r} is rounded to +-{resolution * 1e3:.3g} ms "
                    f"({phase:.3g} arcsec of phase at 1 rpm); taken as the TOD's start "
                    f"({offset * 1e3:+.3f} ms from it), where litebird_sim's quaternions start "
                    "for its first observation; pass attitude_start= to state it",
                    LitebirdTimeWarning, stacklevel=3)
                offset, resolution = 0.0, 0.0
            else:
                raise InputError(sfield, start, f"rounded to +-{resolution * 1e3:.3g} ms, up to "
                                 f"{phase:.3g} arcsec of phase at 1 rpm, and not the TOD's start: "
                                 "pass attitude_start= (its exact time)")
        self.attitude_start_s = offset
        self.attitude_start_resolution_s = resolution
        t_end = offset + (self._n_q - 1) / rate
        if offset > self.t_start or t_end < self.t_stop:
            raise InputError(field, f"[{offset:.6f}, {t_end:.6f}] s from the TOD's start",
                             f"the pointing does not cover the data [0, {self.t_stop:.6f}] s")

    def _read_detectors(self, f, where, fp, tolerance_arcsec):
        from planck_bayes.mission.focalplane_io import from_quaternions
        from planck_bayes.units import ARCSEC

        field = f"{where}, {self._field}.attrs['detectors']"
        try:
            records = json.loads(_text(f[self._field].attrs["detectors"]))
            names = [str(r["name"]) for r in records]
        except (TypeError, ValueError, KeyError):
            raise InputError(field, None, "not a JSON list of detectors with names") from None
        if len(names) != self._n_rows:
            raise InputError(field, len(names), f"{self._n_rows} rows in {self._field!r}: "
                             "one detector per row")
        seen = set()
        for name in names:
            if name in seen:
                raise InputError(field, name, "duplicate detector")
            seen.add(name)
            if name not in fp:
                raise InputError(field, name, "a detector unknown to the focal plane")
        if "det_idx" not in f.attrs:
            raise InputError(f"{where}, attrs['det_idx']", None, "missing: not a litebird_sim file")
        quats = []
        for d in range(len(names)):
            key = f"rot_quaternion_{d:04d}"
            q = f.get(key)
            if q is None or q.ndim != 2 or q.shape[1] != 4 or q.shape[0] < 1:
                raise InputError(f"{where}, dataset {key!r}", None if q is None else f"shape {q.shape}",
                                 f"detector {names[d]}'s quaternion: must be (1, 4)")
            q = np.asarray(q[...], dtype=float)
            if not np.all(np.isfinite(q)):
                raise InputError(f"{where}, dataset {key!r}", "NaN or infinite", "must be finite")
            if q.shape[0] > 1 and np.max(np.abs(np.abs(np.sum(q * q[0], axis=1))
                                                - np.sum(q[0] ** 2))) > 1e-12:
                raise InputError(f"{where}, dataset {key!r}", f"shape {q.shape}",
                                 "a time-dependent detector quaternion: the detection step "
                                 "assumes fixed positions")
            norm = float(np.linalg.norm(q[0]))
            if abs(norm - 1.0) > 1e-6:
                raise InputError(f"{where}, dataset {key!r}", norm, "not a unit quaternion")
            quats.append(q[0])
        x, y, _ = from_quaternions(np.array(quats), frame="litebird")
        idx = [fp.index(n) for n in names]
        nominal = np.stack([fp.x[idx], fp.y[idx]], axis=-1)
        offsets = np.hypot(x - nominal[:, 0], y - nominal[:, 1]) / ARCSEC
        self.detectors = tuple(names)
        self._row = {n: d for d, n in enumerate(names)}
        self.positions = {n: (float(x[d]), float(y[d])) for d, n in enumerate(names)}
        self.position_offsets_arcsec = offsets
        bad = np.flatnonzero(offsets > tolerance_arcsec)
        if bad.size:
            k = int(bad[np.argmax(offsets[bad])])
            raise InputError(f"{where}, dataset 'rot_quaternion_{k:04d}' ({names[k]})",
                             f"{offsets[k]:.3f} arcsec from the focal plane's position",
                             f"{bad.size} detector(s) beyond position_tolerance_arcsec = "
                             f"{tolerance_arcsec:g}: the detection step assumes the focal "
                             "plane's nominal positions (litebird_sim's frame: "
                             "focalplane_io.to_quaternions(fp, frame='litebird'))")

    def _read_flags(self, f, key):
        """(run ends, values) of a run-length encoded flag dataset, or None."""
        if key not in f:
            return None
        field = f"{self._where}, dataset {key!r}"
        data = np.asarray(f[key][...])
        if data.ndim != 2 or data.shape[0] != 2:
            raise InputError(field, f"shape {data.shape}", "must be (2, n_runs): run lengths, values")
        if not (np.all(np.isfinite(data)) and np.all(data == np.round(data))):
            raise InputError(field, None, "run lengths and flag values must be integers")
        runs = data[0].astype(np.int64)
        if np.any(runs < 1) or int(runs.sum()) != self.n_samples:
            raise InputError(field, int(runs.sum()), f"the runs must be positive and add up to "
                             f"the {self.n_samples} samples")
        return np.cumsum(runs), data[1].astype(np.int64)

    # -- reading -------------------------------------------------------------

    def _bad(self, encoded, i0, i1):
        """Flagged samples i0 <= i < i1 of one run-length encoded set."""
        if encoded is None:
            return np.zeros(i1 - i0, dtype=bool)
        ends, values = encoded
        starts = ends - np.diff(ends, prepend=0)
        j0 = int(np.searchsorted(ends, i0, side="right"))
        j1 = int(np.searchsorted(starts, i1, side="left"))
        lengths = np.minimum(ends[j0:j1], i1) - np.maximum(starts[j0:j1], i0)
        flags = np.repeat(values[j0:j1], lengths)
        return (flags & self._mask) != 0 if self._mask is not None else flags != 0

    def window(self, detector: str, t0: float, t1: float) -> Window:
        """The detector's samples with ``t0 <= t <= t1`` [s from ``epoch``].

        Raises
        ------
        InputError
            A detector not in the file, or no sample in the window.
        """
        import h5py

        if detector not in self._row:
            raise InputError(f"{self._where}, detector", detector,
                             "not in the file (it has " + ", ".join(self.detectors) + ")")
        f_s = self.sampling_rate_hz
        i0 = max(int(math.ceil(t0 * f_s - 1e-9)), 0)
        i1 = min(int(math.floor(t1 * f_s + 1e-9)), self.n_samples - 1) + 1
        if i1 <= i0:
            raise InputError(f"{self._where}, window of {detector}", [t0, t1],
                             f"an empty window: the file's samples are at [0, {self.t_stop:.6f}] s")
        d = self._row[detector]
        with h5py.File(self.path, "r") as f:
            signal = f[self._field][d, i0:i1]
        good = ~(self._bad(self._runs["global_flags"], i0, i1) | self._bad(self._runs[d], i0, i1))
        good &= np.isfinite(signal)
        return Window(detector=detector, t=np.arange(i0, i1) / f_s, signal=signal, good=good)

    def attitude(self, t0: float, t1: float) -> AttitudeStream:
        """The boresight-to-ecliptic quaternions covering ``[t0, t1]`` (one beyond each end).

        Raises
        ------
        InputError
            A window the attitude does not cover, or non-unit quaternions.
        """
        import h5py

        f_q = self._q_rate
        t_end = self.attitude_start_s + (self._n_q - 1) / f_q
        if t0 < self.attitude_start_s or t1 > t_end or t1 < t0:
            raise InputError(f"{self._where}, dataset {ATTITUDE!r}",
                             f"[{self.attitude_start_s:.6f}, {t_end:.6f}] s",
                             f"does not cover the window [{t0:.6f}, {t1:.6f}] s")
        j0 = max(int(math.floor((t0 - self.attitude_start_s) * f_q)) - 1, 0)
        j1 = min(int(math.ceil((t1 - self.attitude_start_s) * f_q)) + 1, self._n_q - 1) + 1
        with h5py.File(self.path, "r") as f:
            quat = np.asarray(f[ATTITUDE][j0:j1], dtype=float)
        norm = np.linalg.norm(quat, axis=1)
        if not np.all(np.abs(norm - 1.0) <= 1e-6):
            k = int(np.argmax(~(np.abs(norm - 1.0) <= 1e-6)))
            raise InputError(f"{self._where}, dataset {ATTITUDE!r}, row {j0 + k}",
                             quat[k], "not a unit quaternion")
        return AttitudeStream(t=self.attitude_start_s + np.arange(j0, j1) / f_q, quat=quat)


def open_litebird(path, *, time_scale, focal_plane=None, tod_field="tod", attitude_start=None,
                  origin=None, position_tolerance_arcsec=1.0, flag_mask=None) -> LitebirdTod:
    """Open a litebird_sim TOD file as a TodSource (module notes).

    Parameters
    ----------
    path : str or path-like
    time_scale : {"tdb", "tt", "utc", "tai"}
        The scale of the file's times (not in the file: the mission
        configuration states it; litebird_sim's default is TDB).
    focal_plane : FocalPlane, optional
        The mission's (default: the shipped 74 detectors).
    tod_field : str
        The TOD dataset (default ``"tod"``).
    attitude_start : astropy.time.Time or float, optional
        The first attitude quaternion's time (a Time, or seconds from the
        TOD's first sample), when the file's string is rounded.
    origin : astropy.time.Time, optional
        For a file with float start times: the time of 0 s.
    position_tolerance_arcsec : float
        Largest distance of a detector's quaternion from its nominal
        focal-plane position [arcsec].
    flag_mask : int, optional
        Flag bits that make a sample bad (default: any bit).

    Returns
    -------
    LitebirdTod

    Raises
    ------
    InputError
        A missing or malformed field (named with the file), a detector
        unknown to the focal plane or away from its position, pointing that
        does not cover the data, a rounded attitude start that cannot be
        placed.
    """
    return LitebirdTod(path, time_scale=time_scale, focal_plane=focal_plane, tod_field=tod_field,
                       attitude_start=attitude_start, origin=origin,
                       position_tolerance_arcsec=position_tolerance_arcsec, flag_mask=flag_mask)
