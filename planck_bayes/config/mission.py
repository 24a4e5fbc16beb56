"""The mission's sections of the configuration: ``[mission]``,
``[scanning]``, ``[attitude]``, ``[orbit]``, ``[focal_plane]`` and
``[brightness]`` (the TOML layout: :mod:`planck_bayes.config`)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from planck_bayes.mission.ephemeris import PLANETS

__all__ = ["MissionConfig", "ScanningConfig", "AttitudeConfig", "OrbitConfig", "FocalPlaneConfig",
           "BrightnessConfig", "OFFSETS_FORMATS", "FOCAL_PLANE_FORMATS", "DE421_START", "DE421_END"]

DE421_START = "1899-07-30"  # the first day is kept free for the light time
DE421_END = "2053-10-09"


@dataclass(frozen=True)
class MissionConfig:
    """The mission: when, how long, which scanning law, which instrument.

    ``n_rings = 10950`` (456 days at one ring per hour): Planck's nominal
    mission of about 15 months, which holds the two full sky surveys the
    mission was designed for (each survey needs the spin axis to turn by
    180 deg, about six months at 1 deg/day) with the margin the nominal
    plan carried.
    """

    start: str = "2008-07-01"
    n_rings: int = 10950
    strategy: str = "sinusoidal"
    ring_hours: float = 1.0
    planets: tuple = PLANETS
    detectors: object = "all"
    channels: object = "all"
    focal_plane: str = ""
    boresight_deg: float = 85.0
    observer_distance_km: float = 1.5e6
    aberration: bool = True


@dataclass(frozen=True)
class ScanningConfig:
    """The paper's scanning-law parameters (Section 4.1)."""

    theta_arcmin: float = 2.5
    amplitude_deg: float = 10.0
    n_s: float = 2.0
    n_p: float = 2.05



@dataclass(frozen=True)
class AttitudeConfig:
    """The attitude table (planck_bayes/mission/attitude.py): ``file``, a
    CSV, ECSV or FITS table of pointing periods (start, end, spin axis);
    "" (default) = the scanning law of ``mission.strategy``.
    ``time_scale``: the scale of its string or numeric epochs."""

    file: str = ""
    time_scale: str = "utc"


@dataclass(frozen=True)
class OrbitConfig:
    """The satellite's orbit (planck_bayes/mission/orbit.py).

    ``kind``: ``"l2"`` (default: ``mission.observer_distance_km`` beyond
    the Earth-Moon barycentre), ``"lissajous"`` (that point plus the
    ``amplitude_*``, ``period_*``, ``phase_*`` Lissajous motion, phases at
    ``mission.start``), ``"table"`` (``file``: position and velocity
    against time, in ``frame`` about ``center``) or ``"spk"`` (``file``:
    an SPK kernel, segment ``spk_center`` -> ``spk_target``, NAIF ids)."""

    kind: str = "l2"
    file: str = ""
    frame: str = "ecliptic"
    center: str = "ssb"
    spk_target: int = 0
    spk_center: int = 0
    amplitude_x_km: float = 9.0e4
    amplitude_y_km: float = 2.9e5
    amplitude_z_km: float = 2.6e5
    period_xy_days: float = 178.0
    period_z_days: float = 181.0
    phase_xy_deg: float = 0.0
    phase_z_deg: float = 0.0



OFFSETS_FORMATS = ("auto", "flown-j12", "flown-j34", "table", "rimo", "levels")
"""Formats of ``[truth] offsets_file``."""
FOCAL_PLANE_FORMATS = ("auto", "table", "rimo", "levels")
"""Formats of ``[focal_plane] file`` (planck_bayes/mission/focalplane_io.py)."""


@dataclass(frozen=True)
class FocalPlaneConfig:
    """The nominal focal plane from a file (``[focal_plane]``): ``file``, a
    path relative to the TOML file ("" = ``mission.focal_plane``, or the
    shipped table), and its ``format``: ``"table"`` (the package's ECSV/CSV),
    ``"rimo"`` (a RIMO-style FITS table), ``"levels"`` (a Level-S text
    database) or ``"auto"`` (by extension). ``mission.detectors`` and
    ``mission.channels`` then select from it."""

    file: str = ""
    format: str = "auto"

    @property
    def is_default(self) -> bool:
        return self == FocalPlaneConfig()


BrightnessConfig = dataclasses.make_dataclass(
    "BrightnessConfig", [(p, tuple, field(default=())) for p in PLANETS], frozen=True,
)
BrightnessConfig.__module__ = __name__  # for pickling (process pools)
BrightnessConfig.__doc__ = """Brightness temperatures [K] that replace entries of the paper's
    Table 1 (planck_bayes/photometry.py), per planet: one field for each
    of :data:`~planck_bayes.mission.ephemeris.PLANETS`,
    ``jupiter = {"217" = 170.0}`` in TOML (held as ``((channel, K), ...)``).
    Empty: Table 1 as published."""


