"""What every reader of time-ordered data hands to the detection step.

A source of time-ordered data (:class:`TodSource`) is a set of detectors'
samples with time stamps and an attitude stream, read by windows of time so
that memory is bounded by a window, not by the mission. The package's own
HDF5 layout (docs/tod.md), litebird_sim's files and TOAST's each have a
reader that returns one.

Times are seconds from an epoch that is a two-part Julian date in a stated
time scale (:class:`Epoch`): a float64 count of seconds resolves 7 ns over a
year, where a float JD resolves 40 microseconds (0.4 arcsec of phase at
1 rpm).

The attitude is the boresight-to-ecliptic rotation of
:mod:`planck_bayes.model.quaternions`, as reconstructed: nominal boresight
angle, no roll, the on-board phase.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
from astropy.time import Time, TimeDelta

from planck_bayes.errors import InputError

__all__ = ["Epoch", "Window", "AttitudeStream", "TodSource", "OpenFile"]

_SCALES = ("tdb", "tt", "utc", "tai")


@dataclass(frozen=True)
class Epoch:
    """The origin of a source's time stamps: a two-part JD in a time scale.

    Parameters
    ----------
    jd1, jd2 : float
        Julian date ``jd1 + jd2`` (astropy's two-double split).
    scale : {"tdb", "tt", "utc", "tai"}
    """

    jd1: float
    jd2: float
    scale: str

    def __post_init__(self):
        if self.scale not in _SCALES:
            raise InputError("time scale", self.scale, f"must be one of {', '.join(_SCALES)}")
        if not (np.isfinite(self.jd1) and np.isfinite(self.jd2)):
            raise InputError("epoch", (self.jd1, self.jd2), "must be finite")

    @classmethod
    def from_time(cls, time: Time) -> "Epoch":
        return cls(float(time.jd1), float(time.jd2), time.scale)

    def time(self, seconds=0.0) -> Time:
        """``astropy.time.Time`` of ``seconds`` [s] after the epoch, at full precision."""
        t = Time(self.jd1, self.jd2, format="jd", scale=self.scale)
        return t + TimeDelta(np.asarray(seconds, dtype=float), format="sec")

    def jd_tdb(self, seconds=0.0) -> np.ndarray:
        """TDB Julian dates (one float each) of ``seconds`` after the epoch."""
        t = self.time(seconds).tdb
        return np.asarray(t.jd1 + t.jd2, dtype=float)


@dataclass(frozen=True)
class Window:
    """One detector's samples in a window of time.

    Attributes
    ----------
    detector : str
    t : ndarray, shape (n,)
        Time stamps [s from the source's epoch], increasing.
    signal : ndarray, shape (n,)
        Samples, in the source's unit (``TodSource.units``).
    good : ndarray of bool, shape (n,)
        False where a sample is flagged.
    """

    detector: str
    t: np.ndarray
    signal: np.ndarray
    good: np.ndarray


@dataclass(frozen=True)
class AttitudeStream:
    """Boresight-to-ecliptic quaternions against time.

    Attributes
    ----------
    t : ndarray, shape (n_q,)
        [s from the source's epoch], strictly increasing.
    quat : ndarray, shape (n_q, 4)
        ``(x, y, z, w)``, scalar last (:mod:`planck_bayes.model.quaternions`).
    """

    t: np.ndarray
    quat: np.ndarray

    def at(self, t) -> np.ndarray:
        """The attitude at ``t`` [s] (spherical linear interpolation).

        Raises
        ------
        InputError
            A time outside the stream (pointing that does not cover the data).
        """
        from planck_bayes.model.quaternions import slerp

        t = np.asarray(t, dtype=float)
        if t.size and (t.min() < self.t[0] or t.max() > self.t[-1]):
            raise InputError("attitude", f"[{self.t[0]:.6f}, {self.t[-1]:.6f}] s",
                             f"does not cover the data's times [{t.min():.6f}, {t.max():.6f}] s")
        return slerp(self.t, self.quat, t)


class TodSource(Protocol):
    """A reader of time-ordered data, read by windows of time.

    Attributes
    ----------
    epoch : Epoch
        Origin of every time stamp.
    detectors : tuple of str
        Detector names, as the focal plane names them.
    units : str
        Unit of the samples (``"K_CMB"``, ``"K_RJ"``...).
    t_start, t_stop : float
        First and last time stamp of the data [s from ``epoch``].
    """

    epoch: Epoch
    detectors: tuple
    units: str
    t_start: float
    t_stop: float

    def window(self, detector: str, t0: float, t1: float) -> Window:
        """The detector's samples with ``t0 <= t <= t1``."""

    def attitude(self, t0: float, t1: float) -> AttitudeStream:
        """The attitude stream covering ``[t0, t1]`` (one quaternion beyond each end)."""


class OpenFile:
    """What every reader shares: ``close`` releases the open HDF5 file
    held as ``_h5`` (None where a reader opens the file for each read), and
    the reader is its own context manager."""

    _h5 = None

    def close(self) -> None:
        if self._h5 is not None:
            self._h5.close()
            self._h5 = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False
