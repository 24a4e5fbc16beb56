"""A data set, real or simulated: what every estimator reads.

The detection list and its ring table (the two an estimator needs), the
mission configuration they belong to (focal plane, planets, observer, noise
model), and the truth when it is known -- a simulation's, or an outside
simulator's -- else None. A real mission's data set and a simulated one are
the same object; :class:`~planck_bayes.simulation.storage.Simulation` adds
the writing of its three files.
"""

from __future__ import annotations

from dataclasses import dataclass

from astropy.table import Table

from planck_bayes.config import Config

__all__ = ["Dataset"]


@dataclass
class Dataset:
    """Detections, rings, the mission; the truth where known.

    Attributes
    ----------
    detections : astropy.table.Table
        One row per detection (the columns of docs/data.md).
    rings : astropy.table.Table
        One row per ring: ring, mjd_tdb, spin_lon_deg, spin_lat_deg (the
        spin axis as the star tracker reports it).
    config : Config
        The mission the data belong to.
    truth : planck_bayes.simulation.truth.Truth or None
        The true calibration, offsets and ring errors, where known.
    """

    detections: Table
    rings: Table
    config: Config
    truth: object | None = None

    @property
    def has_truth(self) -> bool:
        return self.truth is not None
