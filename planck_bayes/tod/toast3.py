"""TOAST 3's HDF5 observations read as a :class:`~planck_bayes.tod.streams.TodSource`.

One file per TOAST ``Observation``, as ``toast.io.save_hdf5`` writes it
(format version 2; docs/interop.md has the layout): h5py and numpy only,
TOAST is not needed to read them.

What is read
------------
* ``shared/times`` (n,): UNIX seconds, one per sample, shared by every
  detector. TOAST's time stamps are UTC by definition (POSIX seconds, leap
  seconds not counted), so the time scale is the format's: UTC. The epoch
  is the first sample (its UTC day from the UNIX day number, the seconds
  of the day added: exact). A file with a sample on a UTC day that has a
  leap second is refused: there UNIX seconds are not seconds of time.
  The float64 seconds resolve 0.24 us in 2023 (within the package's 1 us):
  the epoch is rounded by half that, which moves every phase by up to
  2.6 mas at 1 rpm.
* ``shared/boresight_radec`` (n, 4): one boresight quaternion per sample,
  ``(x, y, z, w)``, in TOAST's boresight frame, equatorial (ICRS) unless
  the simulation ran in ecliptic coordinates (``coord="E"``; the key is the
  same either way and the file does not say: the caller states it). In
  the package's frame (:mod:`planck_bayes.model.quaternions`) the attitude
  is ``Q q_toast R_z(pi)``: the half turn about the line of sight between
  TOAST's boresight frame and the package's, and ``Q`` the rotation into
  the package's ecliptic (the J2000 mean ecliptic of
  :mod:`planck_bayes.mission.ephemeris`). For ``coord="E"`` the file's
  ecliptic is TOAST's (a rotation of the equator by the IAU 1976 obliquity,
  84381.448 arcsec, without the frame bias), taken back to ICRS first.
* ``detdata/<field>`` (n_det, n): the samples, row d the detector d of
  ``observation_detectors``; a field TOAST compressed (a group, not a
  dataset) is refused.
* ``instrument/focalplane``: each detector's ``quat`` (TOAST's frame,
  :func:`~planck_bayes.mission.focalplane_io.from_quaternions` with
  ``frame="toast"``), compared with the focal plane's nominal position: a
  detector further than ``position_tolerance_arcsec`` is refused.
* Flags: ``shared/flags`` (n,) and ``detdata/flags`` (n_det, n); a sample
  is good where neither has a bit of its mask set (default: any bit) and
  the signal is finite. A detector that ``observation_detector_flags``
  flags (a bit of ``detector_flag_mask``) is left out of ``detectors``
  (``flagged_detectors`` names it).

The samples are read by windows: a binary search on every ``chunk``-th
time stamp (held in memory at open), then the chunks the window spans.
Every bad or missing field is an :class:`~planck_bayes.errors.InputError`
naming the file and the field.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
from astropy.time import Time, TimeDelta

from planck_bayes.errors import InputError
from planck_bayes.tod.litebird import _text
from planck_bayes.tod.streams import AttitudeStream, Epoch, OpenFile, Window

__all__ = ["ToastTod", "open_toast", "is_toast_file", "FORMAT_VERSION", "OBLIQUITY_1976_ARCSEC"]

FORMAT_VERSION = 2
#: TOAST's ecliptic (``toast.qarray.equ2ecl``): the equator turned by the IAU 1976 obliquity.
OBLIQUITY_1976_ARCSEC = 84381.448
_CHUNK = 65536
_POSIX_MJD = 40587  # the MJD of 1970-01-01, UNIX time 0
_NORM_TOLERANCE = 1e-6
_COORDS = ("C", "E")


def is_toast_file(path) -> bool:
    """True for an HDF5 file with TOAST's marks: a root attribute
    ``toast_format_version`` and a dataset ``shared/times``."""
    import h5py

    try:
        with h5py.File(path, "r") as f:
            return "toast_format_version" in f.attrs and isinstance(f.get("shared/times"),
                                                                      h5py.Dataset)
    except (OSError, ValueError):
        return False


def _frame_rotation(coord: str) -> np.ndarray:
    """The quaternion taking the file's sky frame to the package's ecliptic."""
    from planck_bayes.mission.ephemeris import _ecliptic_matrix
    from planck_bayes.model.quaternions import from_matrix
    from planck_bayes.units import ARCSEC

    matrix = _ecliptic_matrix()
    if coord == "E":
        eps = OBLIQUITY_1976_ARCSEC * ARCSEC
        c, s = math.cos(eps), math.sin(eps)
        toast_ecliptic = np.array([[1.0, 0.0, 0.0], [0.0, c, s], [0.0, -s, c]])  # v_ecl = M v_eq
        matrix = matrix @ toast_ecliptic.T
    return from_matrix(matrix)


class ToastTod(OpenFile):
    """One TOAST 3 observation file, read by windows (:func:`open_toast`).

    Attributes
    ----------
    path : Path
    epoch : Epoch
        The first sample's time, UTC.
    detectors : tuple of str
        The detectors read, in the file's order (flagged ones left out).
    flagged_detectors : tuple of str
        The detectors ``observation_detector_flags`` flags.
    units : str
        The signal's ``units`` attribute (TOAST's ``K`` is thermodynamic).
    n_samples : int
    t_start, t_stop : float
        First and last time stamp [s from ``epoch``].
    position_offsets_arcsec : ndarray
        Distance of each detector's ``quat`` line of sight from its nominal
        focal-plane position [arcsec], in the order of ``detectors``.
    """

    def __init__(self, path, *, coord="C", focal_plane=None, signal_field="signal",
                 attitude_field="boresight_radec", position_tolerance_arcsec=1.0,
                 shared_flag_mask=None, detector_flag_mask=None, chunk=_CHUNK):
        import h5py

        from planck_bayes.mission.focalplane import default_focal_plane

        if coord not in _COORDS:
            raise InputError("coord", coord, "must be 'C' (equatorial, TOAST's default) or 'E' "
                             "(ecliptic)")
        self.path = Path(path)
        self._where = f"TOAST file {str(self.path)!r}"
        self._signal_field = f"detdata/{signal_field}"
        self._attitude_field = f"shared/{attitude_field}"
        self._shared_mask = None if shared_flag_mask is None else int(shared_flag_mask)
        self._det_mask = None if detector_flag_mask is None else int(detector_flag_mask)
        self._chunk = int(chunk)
        self._rotation = _frame_rotation(coord)
        self.coord = coord
        if not self.path.is_file():
            raise InputError(self._where, str(self.path), "no such file")
        try:
            self._h5 = h5py.File(self.path, "r")
        except OSError as exc:
            raise InputError(self._where, str(self.path), f"not an HDF5 file ({exc})") from None
        fp = default_focal_plane() if focal_plane is None else focal_plane
        try:
            self._read_header()
            self._read_times()
            self._read_data()
            self._read_detectors(fp, position_tolerance_arcsec)
        except BaseException:
            self._h5.close()
            raise

    def _err(self, field, value, reason):
        return InputError(f"{self._where}, {field}", value, reason)

    # -- opening -------------------------------------------------------------

    def _read_header(self):
        attrs = self._h5.attrs
        if "toast_format_version" not in attrs:
            raise self._err("attrs['toast_format_version']", None, "missing: not a TOAST file")
        version = int(attrs["toast_format_version"])
        if version != FORMAT_VERSION:
            raise self._err("attrs['toast_format_version']", version,
                            f"this reader reads TOAST's format version {FORMAT_VERSION}")
        for key in ("observation_detectors", "observation_samples"):
            if key not in attrs:
                raise self._err(f"attrs[{key!r}]", None, "missing")
        try:
            names = json.loads(_text(attrs["observation_detectors"]))
        except (TypeError, ValueError):
            names = None
        if not (isinstance(names, list) and names and all(isinstance(n, str) for n in names)):
            raise self._err("attrs['observation_detectors']", _text(attrs["observation_detectors"]),
                            "not a JSON list of detector names")
        if len(set(names)) != len(names):
            raise self._err("attrs['observation_detectors']", names, "a detector named twice")
        self._names = names
        self.n_samples = int(attrs["observation_samples"])
        flags = attrs.get("observation_detector_flags")
        try:
            flags = {} if flags is None else json.loads(_text(flags))
        except (TypeError, ValueError):
            flags = None
        if not isinstance(flags, dict):
            raise self._err("attrs['observation_detector_flags']", None,
                            "not a JSON object of detector flags")
        self._det_flags = {str(k): int(v) for k, v in flags.items()}

    def _read_times(self):
        import h5py

        times = self._h5.get("shared/times")
        if not isinstance(times, h5py.Dataset):
            raise self._err("dataset 'shared/times'", None, "missing (a stream without time stamps)")
        if times.shape != (self.n_samples,) or self.n_samples < 2:
            raise self._err("dataset 'shared/times'", f"shape {times.shape}",
                            f"must be (observation_samples,) = ({self.n_samples},), at least 2")
        self._times = times
        index = np.asarray(times[::self._chunk], dtype=np.float64)
        last = float(times[self.n_samples - 1])
        rows = np.arange(0, self.n_samples, self._chunk)
        if rows[-1] != self.n_samples - 1:
            rows = np.append(rows, self.n_samples - 1)
            self._check_times("dataset 'shared/times'", np.append(index, last), rows=rows)
        else:
            self._check_times("dataset 'shared/times'", index, rows=rows)
        self._index = index
        self._t0 = float(index[0])
        # POSIX days are 86400 s; UTC days with a leap second are not, and
        # astropy's "unix" format smears such a day: both refused there.
        days = np.arange(math.floor(self._t0 / 86400.0), math.floor(last / 86400.0) + 1)
        mjd = Time(_POSIX_MJD + days, format="mjd", scale="utc")
        length = (Time(_POSIX_MJD + days + 1, format="mjd", scale="utc") - mjd).sec
        if np.any(length != 86400.0):
            day = mjd[int(np.flatnonzero(length != 86400.0)[0])].iso[:10]
            raise self._err("dataset 'shared/times'", f"{self._t0!r} .. {last!r}",
                            f"the observation lies on {day}, a UTC day with a leap second, where "
                            "UNIX seconds are not seconds of time")
        day0 = math.floor(self._t0 / 86400.0)
        start = (Time(_POSIX_MJD + day0, format="mjd", scale="utc")
                 + TimeDelta(self._t0 - 86400.0 * day0, format="sec"))
        self.epoch = Epoch.from_time(start)
        self.t_start = 0.0
        self.t_stop = last - self._t0

    def _check_times(self, field, t, *, first_row=0, rows=None):
        """``t`` finite and strictly increasing; ``rows`` (default
        ``first_row + arange``) names a bad one's row."""
        def row(k):
            return int(rows[k]) if rows is not None else first_row + k

        bad = ~np.isfinite(t)
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            raise self._err(f"{field}[{row(k)}]", float(t[k]), "time stamps must be finite")
        back = np.diff(t) <= 0
        if back.any():
            k = int(np.flatnonzero(back)[0]) + 1
            raise self._err(f"{field}[{row(k)}]", float(t[k]),
                            f"time stamps must increase strictly (the one before is {t[k - 1]!r})")

    def _read_data(self):
        import h5py

        h5 = self._h5
        n, n_det = self.n_samples, len(self._names)
        signal = h5.get(self._signal_field)
        if isinstance(signal, h5py.Group):
            raise self._err(f"{self._signal_field!r}", "compressed",
                            "TOAST's compressed detector data is not read: save it uncompressed")
        if not isinstance(signal, h5py.Dataset):
            raise self._err(f"dataset {self._signal_field!r}", None, "missing")
        if signal.shape != (n_det, n):
            raise self._err(f"dataset {self._signal_field!r}", f"shape {signal.shape}",
                            f"must be (detectors, samples) = ({n_det}, {n})")
        self._signal = signal
        self.units = str(_text(signal.attrs.get("units", "K")))
        att = h5.get(self._attitude_field)
        if not isinstance(att, h5py.Dataset):
            raise self._err(f"dataset {self._attitude_field!r}", None, "missing (no pointing)")
        if att.shape != (n, 4):
            raise self._err(f"dataset {self._attitude_field!r}", f"shape {att.shape}",
                            f"must be (samples, 4) = ({n}, 4): one quaternion a sample")
        self._attitude = att
        self._shared_flags = h5.get("shared/flags")
        if self._shared_flags is not None and self._shared_flags.shape != (n,):
            raise self._err("dataset 'shared/flags'", f"shape {self._shared_flags.shape}",
                            f"must be ({n},)")
        self._flags = h5.get("detdata/flags")
        if isinstance(self._flags, h5py.Group):
            raise self._err("'detdata/flags'", "compressed",
                            "TOAST's compressed detector data is not read: save it uncompressed")
        if self._flags is not None and self._flags.shape != (n_det, n):
            raise self._err("dataset 'detdata/flags'", f"shape {self._flags.shape}",
                            f"must be ({n_det}, {n})")

    def _read_detectors(self, fp, tolerance_arcsec):
        from planck_bayes.mission.focalplane_io import from_quaternions
        from planck_bayes.units import ARCSEC

        table = self._h5.get("instrument/focalplane")
        field = "dataset 'instrument/focalplane'"
        if table is None:
            raise self._err(field, None, "missing (the detectors' quaternions)")
        try:
            table = table[...]
            names = [_text(x) for x in table["name"]]
            quats = np.asarray(table["quat"], dtype=np.float64)
        except (ValueError, KeyError, TypeError):
            raise self._err(field, None, "not a table with columns name and quat") from None
        row = {name: k for k, name in enumerate(names)}
        mask = self._det_mask
        flagged = tuple(d for d in self._names
                        if self._det_flags.get(d, 0) & (mask if mask is not None else ~0))
        keep = [d for d in self._names if d not in flagged]
        if not keep:
            raise self._err("attrs['observation_detector_flags']", self._det_flags,
                            "every detector is flagged")
        for d in keep:
            if d not in row:
                raise self._err(field, d, "a detector of observation_detectors without a row")
            if d not in fp:
                raise self._err("attrs['observation_detectors']", d,
                                "a detector unknown to the focal plane")
        q = quats[[row[d] for d in keep]]
        if q.shape[1:] != (4,) or not np.all(np.isfinite(q)):
            raise self._err(f"{field}['quat']", None, "must be finite (x, y, z, w) quaternions")
        norm = np.linalg.norm(q, axis=1)
        if np.any(np.abs(norm - 1.0) > _NORM_TOLERANCE):
            k = int(np.argmax(np.abs(norm - 1.0)))
            raise self._err(f"{field}['quat'] of {keep[k]}", float(norm[k]), "not a unit quaternion")
        x, y, _ = from_quaternions(q, frame="toast")
        idx = [fp.index(d) for d in keep]
        offsets = np.hypot(x - fp.x[idx], y - fp.y[idx]) / ARCSEC
        bad = np.flatnonzero(offsets > tolerance_arcsec)
        if bad.size:
            k = int(bad[np.argmax(offsets[bad])])
            raise self._err(f"{field}['quat'] of {keep[k]}",
                            f"{offsets[k]:.3f} arcsec from the focal plane's position",
                            f"{bad.size} detector(s) beyond position_tolerance_arcsec = "
                            f"{tolerance_arcsec:g}: the detection step assumes the focal plane's "
                            "nominal positions (TOAST's frame: focalplane_io.to_quaternions(fp, "
                            "frame='toast'))")
        self.detectors = tuple(keep)
        self.flagged_detectors = flagged
        self.position_offsets_arcsec = offsets
        self._row = {d: self._names.index(d) for d in keep}

    # -- reading -------------------------------------------------------------

    def _span(self, t0, t1):
        """Rows ``[i0, i1)`` of the samples with ``t0 <= t <= t1`` [s from the
        epoch], and their time stamps."""
        index = self._index - self._t0
        k0 = max(int(np.searchsorted(index, t0, side="right")) - 1, 0)
        k1 = max(int(np.searchsorted(index, t1, side="right")) - 1, 0)
        lo, hi = k0 * self._chunk, min((k1 + 1) * self._chunk, self.n_samples)
        t = np.asarray(self._times[lo:hi], dtype=np.float64)
        self._check_times("dataset 'shared/times'", t, first_row=lo)
        t = t - self._t0
        i0 = int(np.searchsorted(t, t0, side="left"))
        i1 = int(np.searchsorted(t, t1, side="right"))
        return lo + i0, lo + i1, t[i0:i1]

    def _bad(self, flags, mask):
        flags = np.asarray(flags)
        return (flags & mask) != 0 if mask is not None else flags != 0

    def window(self, detector: str, t0: float, t1: float) -> Window:
        """The detector's samples with ``t0 <= t <= t1`` [s from ``epoch``]
        (empty arrays when none is inside).

        Raises
        ------
        InputError
            A detector not read from the file; time stamps read that are
            not finite or not increasing.
        """
        if detector not in self._row:
            why = ("flagged by observation_detector_flags" if detector in self.flagged_detectors
                   else "not in the file (it has " + ", ".join(self.detectors) + ")")
            raise self._err("detector", detector, why)
        i0, i1, t = self._span(t0, t1)
        d = self._row[detector]
        signal = np.asarray(self._signal[d, i0:i1], dtype=np.float64)
        good = np.isfinite(signal)
        if self._shared_flags is not None:
            good &= ~self._bad(self._shared_flags[i0:i1], self._shared_mask)
        if self._flags is not None:
            good &= ~self._bad(self._flags[d, i0:i1], self._det_mask)
        return Window(detector=detector, t=t, signal=signal, good=good)

    def attitude(self, t0: float, t1: float) -> AttitudeStream:
        """The boresight-to-ecliptic quaternions (the package's frame)
        covering ``[t0, t1]``: the samples inside and one beyond each end.

        Raises
        ------
        InputError
            A window the observation does not cover; a quaternion that is
            not of unit norm.
        """
        from planck_bayes.model.quaternions import multiply, rotation_z

        if t0 < self.t_start or t1 > self.t_stop or t1 < t0:
            raise self._err(f"dataset {self._attitude_field!r}",
                            f"[{self.t_start:.6f}, {self.t_stop:.6f}] s",
                            f"does not cover the window [{t0:.6f}, {t1:.6f}] s")
        i0, i1, _ = self._span(t0, t1)
        j0, j1 = max(i0 - 1, 0), min(i1 + 1, self.n_samples)
        t = np.asarray(self._times[j0:j1], dtype=np.float64) - self._t0
        quat = np.asarray(self._attitude[j0:j1], dtype=np.float64)
        norm = np.linalg.norm(quat, axis=1)
        bad = ~(np.abs(norm - 1.0) <= _NORM_TOLERANCE)
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            raise self._err(f"dataset {self._attitude_field!r}, row {j0 + k}", quat[k].tolist(),
                            "not a unit quaternion")
        quat = multiply(multiply(self._rotation, quat), rotation_z(math.pi))
        return AttitudeStream(t=t, quat=quat)

    def __repr__(self):
        return (f"ToastTod({str(self.path)!r}, {len(self.detectors)} detectors, "
                f"{self.n_samples} samples, coord {self.coord!r})")


def open_toast(path, *, coord="C", focal_plane=None, signal_field="signal",
               attitude_field="boresight_radec", position_tolerance_arcsec=1.0,
               shared_flag_mask=None, detector_flag_mask=None) -> ToastTod:
    """Open a TOAST 3 observation file as a TodSource (module notes).

    Parameters
    ----------
    path : str or path-like
    coord : {"C", "E"}
        The frame of the file's boresight quaternions: equatorial (TOAST's
        default) or TOAST's ecliptic (not in the file: the simulation's
        ``coord``).
    focal_plane : FocalPlane, optional
        The mission's (default: the shipped 74 detectors).
    signal_field, attitude_field : str
        The ``detdata`` and ``shared`` fields of the samples and the
        boresight quaternions.
    position_tolerance_arcsec : float
        Largest distance of a detector's ``quat`` from its nominal
        focal-plane position [arcsec].
    shared_flag_mask, detector_flag_mask : int, optional
        Flag bits that make a sample (or, in ``observation_detector_flags``,
        a detector) bad; default any bit.

    Returns
    -------
    ToastTod

    Raises
    ------
    InputError
        A missing or malformed field (named with the file), a detector
        unknown to the focal plane or away from its position, compressed
        detector data, an observation across a leap second.
    """
    return ToastTod(path, coord=coord, focal_plane=focal_plane, signal_field=signal_field,
                    attitude_field=attitude_field,
                    position_tolerance_arcsec=position_tolerance_arcsec,
                    shared_flag_mask=shared_flag_mask, detector_flag_mask=detector_flag_mask)
