"""Open a file of time-ordered data with the reader its root attributes name.

* ``format == "planck_bayes.tod"``: the package's own layout
  (:func:`planck_bayes.tod.hdf5.open_tod`); the file states its time scale.
* a root attribute ``det_idx`` and a dataset ``tod``: litebird_sim's
  ``write_observations`` (``planck_bayes.tod.litebird.open_litebird``,
  when that reader is installed); these files do not state their time
  scale, so it must be given.
* a root attribute ``toast_format_version`` and a dataset ``shared/times``:
  TOAST 3's ``save_hdf5`` (``planck_bayes.tod.toast3.open_toast``); UNIX
  seconds, so UTC by the format; the frame of its boresight quaternions
  (``coord``, equatorial by default) is not in the file.
"""

from __future__ import annotations

from pathlib import Path

from planck_bayes.errors import InputError

__all__ = ["open_source", "kind_of", "managed"]


def managed(source):
    """``source`` as a context manager: itself when it is one, closed at the
    end when it has ``close``, else left as it is (a reader that opens its
    file per read)."""
    from contextlib import closing, nullcontext

    if hasattr(source, "__enter__") and hasattr(source, "__exit__"):
        return source
    if callable(getattr(source, "close", None)):
        return closing(source)
    return nullcontext(source)


def kind_of(path) -> str:
    """``"planck_bayes"``, ``"litebird"`` or ``"toast"`` from the file's root attributes.

    Raises
    ------
    InputError
        Not a file, not HDF5, or none of the three layouts.
    """
    import h5py

    path = Path(path)
    if not path.is_file():
        raise InputError("TOD file", str(path), "no such file")
    try:
        with h5py.File(path, "r") as h5:
            fmt = h5.attrs.get("format")
            if isinstance(fmt, bytes):
                fmt = fmt.decode("utf-8", "replace")
            if fmt == "planck_bayes.tod":
                return "planck_bayes"
            if "det_idx" in h5.attrs and "tod" in h5:
                return "litebird"
            if "toast_format_version" in h5.attrs and "shared/times" in h5:
                return "toast"
    except OSError as exc:
        raise InputError("TOD file", str(path), f"not an HDF5 file ({exc})") from None
    raise InputError(f"{path}: root attributes", fmt if fmt is None else str(fmt),
                     "none of the package's TOD layout (format = 'planck_bayes.tod'), "
                     "litebird_sim's (an attribute det_idx and a dataset tod) and TOAST 3's "
                     "(an attribute toast_format_version and a dataset shared/times)")


def open_source(path, *, time_scale: str | None = None, focal_plane=None, coord: str = "C"):
    """The :class:`~planck_bayes.tod.streams.TodSource` of ``path`` (use it
    in ``with managed(...)``).

    Parameters
    ----------
    path : path-like
    time_scale : {"tdb", "tt", "utc", "tai"}, optional
        The scale of the time stamps, for files that do not state it
        (litebird_sim's); a file that states another is refused.
    focal_plane : FocalPlane, optional
        The mission's, for litebird_sim's and TOAST's readers (they match
        the file's detectors and their quaternions against it).
    coord : {"C", "E"}
        For TOAST's files: the frame of the boresight quaternions.

    Raises
    ------
    InputError
        An unknown layout; a litebird_sim file without ``time_scale`` or
        without its reader; a time scale that contradicts the file's.
    """
    kind = kind_of(path)
    if kind == "planck_bayes":
        from planck_bayes.tod.hdf5 import open_tod

        source = open_tod(path)
        if time_scale is not None and time_scale != source.epoch.scale:
            source.close()
            raise InputError("--time-scale", time_scale,
                             f"{path} states its time scale, {source.epoch.scale!r}: "
                             f"the two disagree")
        return source
    if kind == "toast":
        from planck_bayes.tod.toast3 import open_toast

        if time_scale is not None and time_scale != "utc":
            raise InputError("--time-scale", time_scale,
                             f"{path} is TOAST's, whose UNIX time stamps are UTC: the two disagree")
        return open_toast(path, coord=coord, focal_plane=focal_plane)
    if time_scale is None:
        raise InputError(f"{path}: time scale", None,
                         "litebird_sim's files do not state it: give --time-scale or "
                         "[tod] time_scale in the configuration")
    try:
        from planck_bayes.tod.litebird import open_litebird
    except ImportError:
        raise InputError(f"{path}", "litebird_sim file",
                         "this installation has no reader of litebird_sim's files "
                         "(planck_bayes.tod.litebird)") from None
    return open_litebird(path, time_scale=time_scale, focal_plane=focal_plane)
