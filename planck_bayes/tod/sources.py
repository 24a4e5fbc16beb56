"""Open a file of time-ordered data with the reader its root attributes name.

* ``format == "planck_bayes.tod"``: the package's own layout
  (:func:`planck_bayes.tod.hdf5.open_tod`); the file states its time scale.
* a root attribute ``det_idx`` and a dataset ``tod``: litebird_sim's
  ``write_observations`` (``planck_bayes.tod.litebird.open_litebird``,
  when that reader is installed); these files do not state their time
  scale, so it must be given.
"""

from __future__ import annotations

from pathlib import Path

from planck_bayes.errors import InputError

__all__ = ["open_source", "kind_of"]


def kind_of(path) -> str:
    """``"planck_bayes"`` or ``"litebird"`` from the file's root attributes.

    Raises
    ------
    InputError
        Not a file, not HDF5, or neither layout.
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
    except OSError as exc:
        raise InputError("TOD file", str(path), f"not an HDF5 file ({exc})") from None
    raise InputError(f"{path}: root attributes", fmt if fmt is None else str(fmt),
                     "neither the package's TOD layout (format = 'planck_bayes.tod') nor "
                     "litebird_sim's (an attribute det_idx and a dataset tod)")


def open_source(path, *, time_scale: str | None = None):
    """The :class:`~planck_bayes.tod.streams.TodSource` of ``path`` (a
    context manager: close it after use).

    Parameters
    ----------
    path : path-like
    time_scale : {"tdb", "tt", "utc", "tai"}, optional
        The scale of the time stamps, for files that do not state it
        (litebird_sim's); a file that states another is refused.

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
    return open_litebird(path, time_scale=time_scale)
