"""The package's own HDF5 layout of time-ordered data, version 1.

One file holds one stretch of data: an attitude stream, optionally the
pointing periods, and any number of detectors' samples (docs/tod.md has
the table of every dataset and attribute with its unit)::

    /                       attrs format = "planck_bayes.tod", version = 1,
                            epoch_jd1, epoch_jd2, time_scale, units,
                            boresight_deg, spin_rpm
    /attitude/t             float64 (n_q,)    [s from the epoch], strictly increasing
    /attitude/quat          float64 (n_q, 4)  boresight-to-ecliptic (x, y, z, w), as reconstructed
    /pointing_periods/ring, t_start, t_stop   (optional)
    /detectors/<NAME>/t         float64 (n,)  [s from the epoch], strictly increasing, gaps allowed
    /detectors/<NAME>/signal    float32 or float64 (n,)  [units]
    /detectors/<NAME>/flags     uint8 (n,), 0 = good  (optional)
    /detectors/<NAME>/t_index   float64 (n_chunks,): the time of each chunk's first sample
    /detectors/<NAME>           attrs chunk: the chunk length [samples]

:class:`TodWriter` writes a file piece by piece (memory bounded by the
piece), :func:`write_tod` in one call; :func:`open_tod` returns a
:class:`~planck_bayes.tod.streams.TodSource` that reads a window of time by
a binary search on ``t_index`` and one read of the chunks it spans, so
that memory is bounded by the window, not by the file.

Every check raises :class:`~planck_bayes.errors.InputError` naming the
file and the field.
"""

from __future__ import annotations

import os
from pathlib import Path

import h5py
import numpy as np

from planck_bayes._io import umask_mode
from planck_bayes.errors import InputError
from planck_bayes.tod.streams import AttitudeStream, Epoch, OpenFile, Window

__all__ = ["FORMAT", "VERSION", "DEFAULT_CHUNK", "NORM_TOLERANCE", "TodWriter", "write_tod", "open_tod",
           "HDF5Tod"]

FORMAT = "planck_bayes.tod"
VERSION = 1
#: Samples per chunk of the detectors' datasets (and rows per chunk of the attitude).
DEFAULT_CHUNK = 65536
#: The largest departure of a quaternion's norm from 1 the reader accepts.
NORM_TOLERANCE = 1e-6
_ROOT_ATTRS = ("format", "version", "epoch_jd1", "epoch_jd2", "time_scale", "units",
               "boresight_deg", "spin_rpm")


def _times(path, field, t):
    """``t`` as float64, checked finite and strictly increasing."""
    t = np.asarray(t, dtype=np.float64)
    if t.ndim != 1:
        raise InputError(f"{path}: {field}", f"shape {t.shape}", "must be one-dimensional")
    bad = ~np.isfinite(t)
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise InputError(f"{path}: {field}[{k}]", float(t[k]), "time stamps must be finite")
    back = np.diff(t) <= 0
    if back.any():
        k = int(np.flatnonzero(back)[0])
        raise InputError(f"{path}: {field}[{k + 1}]", float(t[k + 1]),
                         f"time stamps must increase strictly (the one before is {t[k]!r} s)")
    return t


def _unit_quaternions(path, field, quat, first_row=0):
    quat = np.asarray(quat, dtype=np.float64)
    if quat.ndim != 2 or quat.shape[1] != 4:
        raise InputError(f"{path}: {field}", f"shape {quat.shape}", "must be (n, 4): (x, y, z, w)")
    norm = np.linalg.norm(quat, axis=1)
    bad = ~(np.abs(norm - 1.0) <= NORM_TOLERANCE)  # NaN fails too
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise InputError(f"{path}: {field}[{first_row + k}]", quat[k].tolist(),
                         f"not a unit quaternion (norm {norm[k]!r}; tolerance {NORM_TOLERANCE:g})")
    return quat


class TodWriter:
    """Write a TOD file of the package's layout piece by piece.

    The file is written under a temporary name beside ``path`` and renamed
    to ``path`` by :meth:`close` (the umask's mode); a writer left by an
    exception (``with`` block) removes it, so no half-written file is left.

    Parameters
    ----------
    path : path-like
    epoch : Epoch
        Origin of every time stamp (two-part JD and its scale).
    units : str
        Unit of the samples (``"K_RJ"``: antenna temperature in K).
    boresight_deg : float
        The nominal boresight angle the attitude assumes [deg].
    spin_rpm : float
        Spin rate [rpm] (informative).
    chunk : int
        Samples per chunk.
    signal_dtype : {"float32", "float64"}

    Examples
    --------
    >>> with TodWriter(path, epoch=e, boresight_deg=85.0, spin_rpm=1.0) as w:  # doctest: +SKIP
    ...     w.append_attitude(t_q, quat)
    ...     w.append("LFI-27M", t, signal, flags)
    """

    def __init__(self, path, *, epoch: Epoch, units: str = "K_RJ", boresight_deg: float,
                 spin_rpm: float, chunk: int = DEFAULT_CHUNK, signal_dtype="float64"):
        self.path = Path(path)
        if not isinstance(epoch, Epoch):
            raise TypeError("epoch must be an Epoch")
        if int(chunk) < 1:
            raise InputError(f"{self.path}: chunk", chunk, "must be a positive number of samples")
        self.chunk = int(chunk)
        self.signal_dtype = np.dtype(signal_dtype)
        if self.signal_dtype not in (np.float32, np.float64):
            raise InputError(f"{self.path}: signal dtype", str(self.signal_dtype),
                             "must be float32 or float64")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._tmp = self.path.with_name(f".{self.path.name}.{os.getpid()}.tmp")
        self._h5 = h5py.File(self._tmp, "w")
        a = self._h5.attrs
        a["format"] = FORMAT
        a["version"] = np.int64(VERSION)
        a["epoch_jd1"] = np.float64(epoch.jd1)
        a["epoch_jd2"] = np.float64(epoch.jd2)
        a["time_scale"] = epoch.scale
        a["units"] = str(units)
        a["boresight_deg"] = np.float64(boresight_deg)
        a["spin_rpm"] = np.float64(spin_rpm)
        self._last = {}  # detector or "attitude" -> last time stamp written
        self._index = {}  # detector -> list of chunk-start times
        self._has_flags = {}

    # -- writing ----------------------------------------------------------
    def _dataset(self, group, name, dtype, shape_tail=()):
        if name in group:
            return group[name]
        return group.create_dataset(name, shape=(0, *shape_tail), maxshape=(None, *shape_tail),
                                    dtype=dtype, chunks=(self.chunk, *shape_tail), track_times=False)

    @staticmethod
    def _extend(ds, data):
        n0 = ds.shape[0]
        ds.resize(n0 + len(data), axis=0)
        ds[n0:] = data
        return n0

    def _check_after(self, key, field, t):
        last = self._last.get(key)
        if len(t) and last is not None and not t[0] > last:
            raise InputError(f"{self.path}: {field}", float(t[0]),
                             f"time stamps must increase strictly (the last written is {last!r} s)")

    def append_attitude(self, t, quat) -> None:
        """Append quaternions ``quat`` (n, 4) at times ``t`` [s from the epoch]."""
        t = _times(self.path, "attitude/t", t)
        quat = _unit_quaternions(self.path, "attitude/quat", quat)
        if len(quat) != len(t):
            raise InputError(f"{self.path}: attitude/quat", len(quat),
                             f"rows must match attitude/t's {len(t)}")
        self._check_after("attitude", "attitude/t", t)
        g = self._h5.require_group("attitude")
        self._extend(self._dataset(g, "t", np.float64), t)
        self._extend(self._dataset(g, "quat", np.float64, (4,)), quat)
        if len(t):
            self._last["attitude"] = float(t[-1])

    def pointing_periods(self, ring, t_start, t_stop) -> None:
        """Write the pointing periods (once): ring numbers and their start and stop [s]."""
        ring = np.asarray(ring, dtype=np.int64)
        t_start = np.asarray(t_start, dtype=np.float64)
        t_stop = np.asarray(t_stop, dtype=np.float64)
        if not (ring.shape == t_start.shape == t_stop.shape) or ring.ndim != 1:
            raise InputError(f"{self.path}: pointing_periods", [ring.shape, t_start.shape, t_stop.shape],
                             "ring, t_start and t_stop must have one length")
        if not (np.all(np.isfinite(t_start)) and np.all(np.isfinite(t_stop))
                and np.all(t_stop > t_start)):
            raise InputError(f"{self.path}: pointing_periods", "t_start, t_stop",
                             "must be finite with t_stop > t_start")
        g = self._h5.create_group("pointing_periods")
        for name, v in (("ring", ring), ("t_start", t_start), ("t_stop", t_stop)):
            g.create_dataset(name, data=v, track_times=False)

    def append(self, detector: str, t, signal, flags=None) -> None:
        """Append a detector's samples (a piece after the last one written).

        Parameters
        ----------
        detector : str
        t : array_like, shape (n,)
            [s from the epoch], strictly increasing, after the detector's
            last sample written.
        signal : array_like, shape (n,)
        flags : array_like of uint8, shape (n,), optional
            0 = good. Give flags for every piece of a detector or none.
        """
        name = str(detector)
        if not name or "/" in name:
            raise InputError(f"{self.path}: detector", name, "must be a non-empty name without '/'")
        field = f"detectors/{name}"
        t = _times(self.path, f"{field}/t", t)
        signal = np.asarray(signal)
        if signal.shape != t.shape:
            raise InputError(f"{self.path}: {field}/signal", f"{signal.size} samples",
                             f"must match {field}/t's {t.size}")
        if flags is not None:
            flags = np.asarray(flags)
            if flags.shape != t.shape:
                raise InputError(f"{self.path}: {field}/flags", f"{flags.size} samples",
                                 f"must match {field}/t's {t.size}")
        has = flags is not None
        if self._has_flags.setdefault(name, has) != has:
            raise InputError(f"{self.path}: {field}/flags", "given for some pieces only",
                             "give flags with every piece of a detector or with none")
        self._check_after(name, f"{field}/t", t)
        g = self._h5.require_group(field)
        g.attrs["chunk"] = np.int64(self.chunk)
        n0 = self._extend(self._dataset(g, "t", np.float64), t)
        self._extend(self._dataset(g, "signal", self.signal_dtype), signal.astype(self.signal_dtype))
        if has:
            self._extend(self._dataset(g, "flags", np.uint8), flags.astype(np.uint8))
        first = -(-n0 // self.chunk) * self.chunk  # the first chunk start at or after n0
        self._index.setdefault(name, []).extend(t[first - n0::self.chunk].tolist())
        if len(t):
            self._last[name] = float(t[-1])

    # -- closing ----------------------------------------------------------
    def close(self) -> Path:
        """Write the chunk indices, close and rename the file to ``path``."""
        if self._h5 is None:
            return self.path
        try:
            for name, index in self._index.items():
                g = self._h5[f"detectors/{name}"]
                g.create_dataset("t_index", data=np.asarray(index, dtype=np.float64),
                                 track_times=False)
            if "attitude" not in self._h5:
                raise InputError(f"{self.path}: attitude", "none", "no attitude was written")
            self._h5.close()
            self._h5 = None
            os.chmod(self._tmp, umask_mode())
            os.replace(self._tmp, self.path)
        except BaseException:
            self.abort()
            raise
        return self.path

    def abort(self) -> None:
        """Close and delete the temporary file; nothing is left at ``path``."""
        if self._h5 is not None:
            try:
                self._h5.close()
            except Exception:
                pass
            self._h5 = None
        self._tmp.unlink(missing_ok=True)

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            self.close()
        else:
            self.abort()
        return False


def write_tod(path, *, epoch: Epoch, attitude_t, attitude_quat, detectors: dict,
              pointing_periods=None, units: str = "K_RJ", boresight_deg: float,
              spin_rpm: float, chunk: int = DEFAULT_CHUNK, signal_dtype="float64") -> Path:
    """Write a whole TOD file in one call.

    Parameters
    ----------
    path : path-like
    epoch : Epoch
    attitude_t : array_like, shape (n_q,) [s from the epoch]
    attitude_quat : array_like, shape (n_q, 4)
        Boresight-to-ecliptic quaternions (x, y, z, w), as reconstructed.
    detectors : dict
        ``{name: (t, signal)}`` or ``{name: (t, signal, flags)}``.
    pointing_periods : tuple (ring, t_start, t_stop), optional
    units, boresight_deg, spin_rpm, chunk, signal_dtype
        As for :class:`TodWriter`.

    Returns
    -------
    Path

    Raises
    ------
    InputError
        Times not finite or not strictly increasing, a quaternion not of
        unit norm, lengths that disagree.
    """
    with TodWriter(path, epoch=epoch, units=units, boresight_deg=boresight_deg,
                   spin_rpm=spin_rpm, chunk=chunk, signal_dtype=signal_dtype) as w:
        w.append_attitude(attitude_t, attitude_quat)
        if pointing_periods is not None:
            w.pointing_periods(*pointing_periods)
        for name, data in detectors.items():
            w.append(name, *data)
    return Path(path)


def _read(dataset, lo: int, hi: int, dtype) -> np.ndarray:
    """Elements ``[lo, hi)`` of a one-dimensional dataset (an ``h5py.h5d``
    DatasetID), as ``dtype`` (HDF5 converts): one hyperslab read into a
    new array."""
    out = np.empty(max(hi - lo, 0), dtype=dtype)
    if len(out):
        space = dataset.get_space()
        space.select_hyperslab((lo,), (len(out),))
        dataset.read(h5py.h5s.create_simple((len(out),)), space, out)
    return out


def _read_all(dataset) -> np.ndarray:
    """A whole one-dimensional dataset as float64 (the shape is checked by the caller)."""
    if len(dataset.shape) != 1:
        return np.empty(dataset.shape)
    return _read(dataset, 0, dataset.shape[0], np.float64)


class HDF5Tod(OpenFile):
    """A TOD file of the package's layout, read by windows of time
    (a :class:`~planck_bayes.tod.streams.TodSource`). Build it with
    :func:`open_tod`; close it with :meth:`close` or a ``with`` block.

    Opening checks the structure (format, version, attributes, datasets,
    their lengths, the chunk indices and the attitude's time stamps); each
    read checks the data it reads (times finite and increasing, agreeing
    with the chunk index; quaternions of unit norm).

    Attributes
    ----------
    path : Path
    epoch : Epoch
    detectors : tuple of str
    units : str
    boresight_deg, spin_rpm : float
    t_start, t_stop : float
        First and last sample time over all detectors [s from the epoch].
    """

    def __init__(self, path):
        self.path = Path(path)
        try:
            # no chunk cache: every dataset is held open (a cache each), and each
            # chunk range is read once
            self._h5 = h5py.File(self.path, "r", rdcc_nbytes=0)
        except FileNotFoundError:
            raise InputError("TOD file", str(self.path), "no such file") from None
        except OSError as exc:
            raise InputError("TOD file", str(self.path), f"not an HDF5 file ({exc})") from None
        try:
            self._open()
        except BaseException:
            self._h5.close()
            raise

    def _err(self, field, value, reason):
        return InputError(f"{self.path}: {field}", value, reason)

    def _open(self):
        h5 = self._h5
        attrs = h5.attrs
        fmt = attrs.get("format")
        if isinstance(fmt, bytes):
            fmt = fmt.decode("utf-8", "replace")
        if fmt != FORMAT:
            raise self._err("format", fmt if fmt is None else str(fmt),
                            f"not a {FORMAT} file (its root attribute format must be {FORMAT!r})")
        version = attrs.get("version")
        if version is None or int(version) != VERSION:
            raise self._err("version", version if version is None else int(version),
                            f"unknown version; this reader reads version {VERSION}")
        for name in _ROOT_ATTRS:
            if name not in attrs:
                raise self._err(name, None, "root attribute missing")
        jd1, jd2 = float(attrs["epoch_jd1"]), float(attrs["epoch_jd2"])
        scale = attrs["time_scale"]
        scale = scale.decode() if isinstance(scale, bytes) else str(scale)
        if not (np.isfinite(jd1) and np.isfinite(jd2)):
            raise self._err("epoch_jd1, epoch_jd2", [jd1, jd2], "must be finite")
        try:
            self.epoch = Epoch(jd1, jd2, scale)
        except InputError as exc:
            raise self._err("time_scale", scale, exc.reason) from None
        units = attrs["units"]
        self.units = units.decode() if isinstance(units, bytes) else str(units)
        self.boresight_deg = float(attrs["boresight_deg"])
        self.spin_rpm = float(attrs["spin_rpm"])
        if not 0 < self.boresight_deg < 180:
            raise self._err("boresight_deg", self.boresight_deg, "must be in (0, 180) deg")

        # the attitude: its time stamps held (8 bytes a quaternion), the quaternions read by window
        for name in ("attitude/t", "attitude/quat"):
            if name not in h5:
                raise self._err(name, None, "dataset missing" + (
                    " (the attitude's time stamps)" if name.endswith("/t") else ""))
        quat = h5["attitude/quat"]
        self._att_t = _times(self.path, "attitude/t", h5["attitude/t"][()])
        if quat.ndim != 2 or quat.shape[1] != 4:
            raise self._err("attitude/quat", f"shape {quat.shape}", "must be (n_q, 4): (x, y, z, w)")
        if quat.shape[0] != len(self._att_t):
            raise self._err("attitude/quat", f"{quat.shape[0]} rows",
                            f"must match attitude/t's {len(self._att_t)}")
        if len(self._att_t) < 2:
            raise self._err("attitude/t", len(self._att_t), "the attitude needs at least two samples")
        self._quat = quat

        # the pointing periods, optional
        self.pointing_periods = None
        if "pointing_periods" in h5:
            g = h5["pointing_periods"]
            for name in ("ring", "t_start", "t_stop"):
                if name not in g:
                    raise self._err(f"pointing_periods/{name}", None, "dataset missing")
            ring, t0, t1 = g["ring"][()], g["t_start"][()], g["t_stop"][()]
            if not (ring.shape == t0.shape == t1.shape) or ring.ndim != 1:
                raise self._err("pointing_periods", [ring.shape, t0.shape, t1.shape],
                                "ring, t_start and t_stop must have one length")
            if not (np.all(np.isfinite(t0)) and np.all(np.isfinite(t1)) and np.all(t1 > t0)):
                raise self._err("pointing_periods/t_stop", "t_start, t_stop",
                                "must be finite with t_stop > t_start")
            self.pointing_periods = (ring.astype(np.int64), t0.astype(float), t1.astype(float))

        # the detectors: structure, lengths and chunk indices, through h5py's
        # low-level interface (a high-level lookup by name costs ~0.1 ms,
        # more than the small reads: 74 detectors took 50 ms a file)
        if "detectors" not in h5 or not len(h5["detectors"]):
            raise self._err("detectors", None, "no detector in the file")
        self._det = {}
        starts, stops = [], []
        detectors = h5["detectors"]
        for name in detectors:
            field = f"detectors/{name}"
            g = h5py.h5g.open(detectors.id, name.encode())
            ids = {}
            for ds in ("t", "signal", "t_index", "flags"):
                try:
                    ids[ds] = h5py.h5d.open(g, ds.encode())
                except KeyError:
                    if ds != "flags":
                        raise self._err(f"{field}/{ds}", None, "dataset missing" + (
                            " (the time stamps)" if ds == "t" else "")) from None
            t, sig, flags = ids["t"], ids["signal"], ids.get("flags")
            n = t.shape[0] if len(t.shape) == 1 else -1
            if len(t.shape) != 1:
                raise self._err(f"{field}/t", f"shape {t.shape}", "must be one-dimensional")
            if sig.shape != (n,):
                raise self._err(f"{field}/signal", f"shape {sig.shape}", f"must match {field}/t's ({n},)")
            if sig.dtype not in (np.float32, np.float64):
                raise self._err(f"{field}/signal", str(sig.dtype), "must be float32 or float64")
            if flags is not None and flags.shape != (n,):
                raise self._err(f"{field}/flags", f"shape {flags.shape}", f"must match {field}/t's ({n},)")
            chunk = None
            if h5py.h5a.exists(g, b"chunk"):
                attr = h5py.h5a.open(g, b"chunk")
                value = np.zeros(attr.shape, attr.dtype)
                attr.read(value)
                chunk = value.reshape(-1)[0] if value.size == 1 else value
            if chunk is None or np.ndim(chunk) or int(chunk) < 1:
                shown = chunk if chunk is None else np.asarray(chunk).tolist()
                raise self._err(f"{field}.attrs['chunk']", shown, "must be a positive number of samples")
            chunk = int(chunk)
            index = _times(self.path, f"{field}/t_index", _read_all(ids["t_index"]))
            if len(index) != -(-n // chunk):
                raise self._err(f"{field}/t_index", f"{len(index)} entries",
                                f"must have one per chunk of {chunk} samples: {-(-n // chunk)}")
            if n == 0:
                raise self._err(f"{field}/t", "0 samples", "a detector without samples")
            last = float(_read(t, n - 1, n, np.float64)[0])
            if not np.isfinite(last) or last < index[-1]:
                raise self._err(f"{field}/t[{n - 1}]", last, "time stamps must be finite and increasing")
            # the datasets held: a group's lookup by name costs more than a small read
            self._det[name] = ((t, sig, flags), index, chunk, n)
            starts.append(index[0])
            stops.append(last)
        self.detectors = tuple(self._det)
        self.t_start = float(min(starts))
        self.t_stop = float(max(stops))

    # -- reading ----------------------------------------------------------
    def window(self, detector: str, t0: float, t1: float) -> Window:
        """The detector's samples with ``t0 <= t <= t1`` [s from the epoch].

        Reads only the chunks the window spans (a binary search on
        ``t_index``). An empty window (no sample inside) returns empty
        arrays.

        Raises
        ------
        InputError
            A detector not in the file; times in the chunks read that are
            not finite or not increasing, or disagree with the index.
        """
        if detector not in self._det:
            raise self._err("detector", detector,
                            f"not in the file (it holds {', '.join(self.detectors[:8])}"
                            f"{' ...' if len(self.detectors) > 8 else ''})")
        (ds_t, ds_signal, ds_flags), index, chunk, n = self._det[detector]
        k0 = max(int(np.searchsorted(index, t0, side="right")) - 1, 0)
        k1 = max(int(np.searchsorted(index, t1, side="right")) - 1, 0)
        lo, hi = k0 * chunk, min((k1 + 1) * chunk, n)
        field = f"detectors/{detector}"
        t = _read(ds_t, lo, hi, np.float64)
        bad = ~np.isfinite(t)
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            raise self._err(f"{field}/t[{lo + k}]", float(t[k]), "time stamps must be finite")
        back = np.diff(t) <= 0
        if back.any():
            k = int(np.flatnonzero(back)[0]) + 1
            raise self._err(f"{field}/t[{lo + k}]", float(t[k]),
                            f"time stamps must increase strictly (the one before is {t[k - 1]!r} s)")
        if not np.array_equal(t[::chunk], index[k0:k1 + 1]):
            raise self._err(f"{field}/t_index", index[k0:k1 + 1].tolist()[:3],
                            f"disagrees with {field}/t at the chunk starts")
        i0 = int(np.searchsorted(t, t0, side="left"))
        i1 = int(np.searchsorted(t, t1, side="right"))
        signal = _read(ds_signal, lo + i0, lo + i1, np.float64)
        if ds_flags is not None:
            good = _read(ds_flags, lo + i0, lo + i1, ds_flags.dtype) == 0
        else:
            good = np.ones(i1 - i0, dtype=bool)
        return Window(detector=detector, t=t[i0:i1].copy(), signal=signal, good=good)

    def attitude(self, t0: float, t1: float) -> AttitudeStream:
        """The attitude covering ``[t0, t1]``: the quaternions inside and
        one beyond each end.

        Raises
        ------
        InputError
            The attitude does not cover ``[t0, t1]``; a quaternion read
            that is not of unit norm.
        """
        t = self._att_t
        if t0 < t[0] or t1 > t[-1] or not t0 <= t1:
            raise self._err("attitude/t", f"[{t[0]:.6f}, {t[-1]:.6f}] s",
                            f"does not cover the requested window [{t0:.6f}, {t1:.6f}] s")
        j0 = max(int(np.searchsorted(t, t0, side="right")) - 1, 0)
        j1 = min(int(np.searchsorted(t, t1, side="left")), len(t) - 1)
        j1 = max(j1, j0 + 1)
        quat = _unit_quaternions(self.path, "attitude/quat", self._quat[j0:j1 + 1], first_row=j0)
        return AttitudeStream(t=t[j0:j1 + 1].copy(), quat=quat)

    def check_all(self) -> None:
        """Read every chunk once (memory bounded by a chunk) and check the
        time stamps and the quaternions; raises InputError at the first fault."""
        for j in range(0, len(self._att_t), DEFAULT_CHUNK):
            _unit_quaternions(self.path, "attitude/quat", self._quat[j:j + DEFAULT_CHUNK], first_row=j)
        for name, ((ds_t, _, _), index, chunk, n) in self._det.items():
            field = f"detectors/{name}"
            previous = -np.inf
            for k in range(len(index)):
                t = _read(ds_t, k * chunk, min((k + 1) * chunk, n), np.float64)
                bad = ~np.isfinite(t)
                if bad.any():
                    j = int(np.flatnonzero(bad)[0])
                    raise self._err(f"{field}/t[{k * chunk + j}]", float(t[j]),
                                    "time stamps must be finite")
                back = np.diff(np.concatenate([[previous], t])) <= 0
                if back.any():
                    j = int(np.flatnonzero(back)[0])
                    raise self._err(f"{field}/t[{k * chunk + j}]", float(t[j]),
                                    "time stamps must increase strictly")
                if t[0] != index[k]:
                    raise self._err(f"{field}/t_index[{k}]", float(index[k]),
                                    f"disagrees with {field}/t[{k * chunk}] = {t[0]!r}")
                previous = t[-1]

    def __repr__(self):
        return (f"HDF5Tod({str(self.path)!r}, {len(self.detectors)} detectors, "
                f"t {self.t_start:.3f} .. {self.t_stop:.3f} s, {self.epoch.scale})")


def open_tod(path) -> HDF5Tod:
    """Open a TOD file of the package's layout (docs/tod.md).

    Returns
    -------
    HDF5Tod
        A :class:`~planck_bayes.tod.streams.TodSource`; also a context
        manager (``with open_tod(p) as tod: ...``).

    Raises
    ------
    InputError
        Not an HDF5 file or not this format; an unknown version; a missing
        attribute or dataset (the time stamps); times not finite or not
        strictly increasing; lengths that disagree; a chunk index that does
        not fit its stream. Faults inside the data are found where they are
        read (:meth:`HDF5Tod.window`, :meth:`HDF5Tod.attitude`) or by
        :meth:`HDF5Tod.check_all`.
    """
    return HDF5Tod(path)
