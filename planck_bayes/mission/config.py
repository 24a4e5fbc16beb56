"""Mission configuration: a TOML file, validated, with documented defaults.

Every value has a default (below, with its source) and every value can be
set in the TOML file; the command line overrides a few of them. A bad
value raises :class:`~planck_bayes.errors.InputError` naming the field.

The TOML layout (every key optional)::

    seed = 20080701

    [mission]
    start = "2008-07-01"          # UTC date of ring 0
    n_rings = 10950               # one ring per hour: 456 days
    strategy = "sinusoidal"       # or "precessional"
    ring_hours = 1.0
    planets = ["mars", "jupiter", "saturn", "uranus", "neptune"]
    detectors = "all"             # or a list of names
    channels = "all"              # or a list of GHz
    focal_plane = ""              # a user ECSV/CSV; "" = built in (or use [focal_plane])
    boresight_deg = 85.0
    observer_distance_km = 1.5e6  # L2 beyond the Earth-Moon barycentre
    aberration = true

    [scanning]
    theta_arcmin = 2.5
    amplitude_deg = 10.0
    n_s = 2.0
    n_p = 2.05

    [attitude]                    # planck_bayes/mission/attitude.py
    file = ""                     # pointing periods (CSV, ECSV, FITS); "" = the scanning law
    time_scale = "utc"            # of its start/end columns: utc, tt, tdb, tai

    [orbit]                       # planck_bayes/mission/orbit.py
    kind = "l2"                   # "l2", "lissajous", "table" or "spk"
    file = ""                     # the table (CSV, Horizons CSV, FITS) or the kernel (.bsp)
    frame = "ecliptic"            # table: "ecliptic" (J2000) or "equatorial" (ICRF)
    center = "ssb"                # table: "ssb", "sun", "emb" or "earth"
    spk_target = 0                # spk: NAIF ids of the segment
    spk_center = 0
    amplitude_x_km = 9.0e4        # lissajous (see LissajousObserver)
    amplitude_y_km = 2.9e5
    amplitude_z_km = 2.6e5
    period_xy_days = 178.0
    period_z_days = 181.0
    phase_xy_deg = 0.0
    phase_z_deg = 0.0

    File names are relative to the TOML file. With an attitude table,
    ``mission.n_rings`` defaults to its number of periods (a smaller value
    takes the first ones) and ``mission.start`` to its first start.

    [noise]
    sigma_nu_arcsec = 1.0
    star_tracker_arcsec = 1.0
    nutation_arcsec = 1.0
    snr_min = 30.0
    n_circles = 60.0
    spin_rpm = 1.0
    phase_coefficient = 1.7
    star_tracker_corr_arcsec = 0.0   # AR(1) star-tracker error over rings (0: off)
    star_tracker_corr_rings = 24.0   # its correlation length [rings]; > 0
    gain_drift_percent = 0.0         # fractional amplitude systematic (0: off)
    gain_drift_per = "ring"          # "ring", "transit" or "detection"
    planet_at_crossing = false       # the planet at each detection's crossing time

    [truth]
    psi_ref0_arcsec = 10.0 ...
    detector_offsets = "none"     # "none", "focal-length" or "random"
    focal_length_fraction = 1e-4
    offset_sigma_arcsec = 0.0
    offsets_file = ""             # true focal plane from a file (relative to the TOML):
    offsets_format = "auto"       # "flown-j12", "flown-j34" (planck_bayes/mission/flown.py),
                                  # "table", "rimo", "levels"; offsets = file - nominal

    [focal_plane]                 # the nominal focal plane from a file (focalplane_io.py)
    file = ""                     # relative to the TOML; "" = mission.focal_plane
    format = "auto"               # "table" (ECSV/CSV), "rimo" (FITS), "levels" (Level-S text)

    [beams]                       # the true beams (planck_bayes/model/beams.py)
    model = "circular"            # or "elliptical": the table's ellipticity and orientation
    ellipticity = {}              # per channel, replaces the table's: {"30" = 1.39}; >= 1
    fwhm_scatter_percent = 0.0    # per-detector true FWHM scatter about the table [%]
    ellipticity_scatter = 0.0     # ... of the ellipticity (reflected at 1)
    angle_scatter_deg = 0.0       # ... of the major-axis orientation [deg]
    time_constants = false        # bolometer time constants (tau_bol of the table)
    tau_bol_s = {}                # per channel, replaces the table's: {"100" = 7.8e-3}; >= 0
    tau_scatter_percent = 0.0     # per-detector true time-constant scatter about the table [%]
    saturation_k = {}             # nonlinearity A / (1 + A / A_sat): {"857" = 100.0},
                                  # or one number for every channel; > 0 [K]

    The defaults reproduce the simulator without beam effects (circular
    beams of the table's FWHM, instantaneous and linear detectors) bit for
    bit; a configuration whose [beams] are all defaults writes no [beams]
    section (:meth:`Config.to_dict`), so its files are unchanged too.

    [drift]                       # the calibration's drift model (planck_bayes/model/drift.py)
    model = "linear"              # "linear" (eq. 1), "piecewise" or "bspline"
    breakpoints_days = []         # piecewise: changes of slope, days from the start
    jumps_days = []               # piecewise: discontinuities, days from the start
    knots_days = []               # bspline: interior knots, days from the start
    degree = 3                    # bspline: degree (1 .. 5)

    One model for the simulator's truth (with ``[truth] drift_arcsec``)
    and for the posterior; a default [drift] section is not written
    (:meth:`Config.to_dict`), so files of linear-drift simulations are
    unchanged.

    [brightness]                  # replace entries of Table 1 [K]
    jupiter = {"217" = 172.0}

    [priors]                      # the posterior's (planck_bayes/bayes/priors.py)
    global_sd_arcsec = 600.0
    offset_sd_arcsec = 60.0
    gauge_sd_arcsec = 0.01
    drift_sd_arcsec = 600.0       # the non-linear drift coefficients
    hyper_widths = []             # ring-error widths marginalised: "star_tracker", "nutation"
    width_log_sd = 0.5            # their log-normal prior's sd (median: the [noise] width); > 0
    width_nodes = 3               # Gauss-Hermite nodes per free width
    amplitude_floor_percent = 0.0 # fractional amplitude floor, added in quadrature
    ring_gain_percent = 0.0       # a per-ring gain nuisance's prior sd (0: none)

    [sampling]                    # emcee (planck_bayes/bayes/sampling.py)
    n_walkers = 32
    tau_factor = 50.0
    tau_rtol = 0.05
    min_ess = 1000.0
    move = "de"                   # or "stretch" (emcee's default)
    max_steps = 20000
    check_every = 250

    [tod]                         # simulate --tod and detect (planck_bayes/tod/, docs/tod.md)
    rate_hz = 0.0                 # sampling rate [Hz]; 0 = each detector's f_samp_hz of the table
    window_fwhm = 5.0             # half-width of a window about each crossing [beam FWHM along the scan]
    white_noise = true            # white noise of sd NET * sqrt(rate) per sample
    knee_hz = 0.0                 # 1/f noise knee frequency [Hz] (0: no 1/f noise)
    slope = 1.0                   # 1/f noise spectral slope: PSD ~ (knee / f)^slope; > 0
    baseline_k = 0.0              # slow baseline: sd of its per-ring level and change [K_RJ] (0: none)
    flagged_fraction = 0.0        # fraction of samples flagged (flags = 1), in [0, 1)
    glitch_rate_hz = 0.0          # glitches (one-sample spikes, not flagged) per second
    glitch_sigma = 30.0           # their amplitude [white-noise sd]; > 0
    attitude_step_s = 10.0        # spacing of the attitude quaternions written [s]; > 0
    time_scale = "tdb"            # the scale of TOD time stamps when a file does not state it

    [validation]                  # planck-bayes validate (planck_bayes/bayes/validate.py)
    global_halfwidth_arcsec = 60.0
    offset_sd_arcsec = 1.0
    n_draws = 99
    emcee_steps = 400
    emcee_burn = 100
    alpha = 0.01
"""

from __future__ import annotations

import dataclasses
import functools
import tomllib
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import astropy.units as u
import erfa
from astropy.time import Time

from planck_bayes.errors import InputError
from planck_bayes.mission.ephemeris import PLANETS

__all__ = [
    "MissionConfig",
    "ScanningConfig",
    "NoiseConfig",
    "TruthConfig",
    "FocalPlaneConfig",
    "BrightnessConfig",
    "BeamsConfig",
    "BeamPriorsConfig",
    "BEAM_MODELS",
    "DriftConfig",
    "PriorsConfig",
    "SamplingConfig",
    "ValidationConfig",
    "TodConfig",
    "AttitudeConfig",
    "OrbitConfig",
    "Config",
    "load_config",
    "DE421_START",
    "DE421_END",
]

DE421_START = "1899-07-30"  # the first day is kept free for the light time
DE421_END = "2053-10-09"


#: The largest prior width [arcsec] the configuration accepts: a full turn.
FULL_TURN_ARCSEC = 1296000
#: The most walkers ``[sampling] n_walkers`` accepts.
MAX_WALKERS = 10000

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
class NoiseConfig:
    """Errors of the simulation (the paper's Section 5, first paragraph).

    * ``sigma_nu_arcsec = 1``: error of the velocity-phase relation from
      the star tracker, eq. (9) (paper).
    * ``star_tracker_arcsec = 1``: error in each spin-axis coordinate per
      ring, common to every detection of the ring (paper).
    * ``nutation_arcsec = 1``: nutation amplitude (paper).
    * ``snr_min = 30``: minimum signal-to-noise ratio of a detection (paper).
    * ``n_circles = 60``, ``spin_rpm = 1``: circles per ring and spin rate,
      for the ring noise (paper's Section 1: "roughly 60 or so circles").
    * ``phase_coefficient = 1.7``: eq. (9)'s empirical coefficient.
    * ``star_tracker_corr_arcsec = 0``: the stationary sd of a slowly
      correlated star-tracker error per coordinate, an AR(1) process over
      rings with correlation ``exp(-|dring| / star_tracker_corr_rings)``,
      on top of the white one (0: off; ``star_tracker_corr_rings`` > 0).
    * ``gain_drift_percent = 0``: a fractional amplitude systematic, each
      amplitude times ``1 + N(0, gain_drift_percent / 100)`` drawn per
      ``gain_drift_per``: ``"ring"`` (common to a ring's detections),
      ``"transit"`` (common to a transit's) or ``"detection"``.
    * ``planet_at_crossing = false``: the planet at its mid-ring position
      (the paper); true: where it is at each detection's crossing time
      (:func:`~planck_bayes.mission.rings.crossing_epochs`), for the
      simulator and the estimators alike.

    The new keys at their defaults reproduce the simulator and its files
    byte for byte (:meth:`Config.to_dict` leaves them out).
    """

    sigma_nu_arcsec: float = 1.0
    star_tracker_arcsec: float = 1.0
    nutation_arcsec: float = 1.0
    snr_min: float = 30.0
    n_circles: float = 60.0
    spin_rpm: float = 1.0
    phase_coefficient: float = 1.7
    star_tracker_corr_arcsec: float = 0.0
    star_tracker_corr_rings: float = 24.0
    gain_drift_percent: float = 0.0
    gain_drift_per: str = "ring"
    planet_at_crossing: bool = False


@dataclass(frozen=True)
class TruthConfig:
    """The true calibration offsets and drifts [arcsec] and detector offsets.

    The defaults are illustrative pre-launch misalignments, non-zero so
    that every estimator has something to find. ``detector_offsets``:
    ``"none"``; ``"focal-length"``: each detector displaced radially from
    the FRP by ``focal_length_fraction`` of its distance (the paper's
    Figure 3 uses 0.01 %, i.e. 1e-4); ``"random"``: Gaussian offsets of
    ``offset_sigma_arcsec`` in each direction. The two add if both are
    set by choosing ``"focal-length+random"``. ``offsets`` adds explicit
    offsets, in TOML ``offsets = {"217-1" = [dx_arcsec, dy_arcsec]}``
    (held as a tuple of ``(detector, dx, dy)``). ``offsets_file`` adds the
    offsets of a true focal plane given as a file (a path relative to the
    TOML file): each detector's position there minus its nominal one, for
    the detectors in both; ``offsets_format`` is ``"flown-j12"`` /
    ``"flown-j34"`` (a flown-focal-plane file, first or second pair of
    Jupiter transits, :mod:`planck_bayes.mission.flown`), ``"table"``,
    ``"rimo"``, ``"levels"`` (:mod:`planck_bayes.mission.focalplane_io`) or
    ``"auto"`` (flown-j12 for a file whose header names ``theta_uv_j12``,
    else by extension).
    ``drift_arcsec``: the
    non-linear coefficients of the ``[drift]`` model
    (planck_bayes/model/drift.py), ``{psi_ref = [c2, c3, ...], rho = [...]}``
    (held as ``((parameter, (c2, ...)), ...)``); a parameter not given has
    none (a straight line); each list has the model's length.
    """

    psi_ref0_arcsec: float = 10.0
    psi_ref1_arcsec: float = 5.0
    alpha_frp0_arcsec: float = 20.0
    alpha_frp1_arcsec: float = -10.0
    rho0_arcsec: float = 60.0
    rho1_arcsec: float = 30.0
    detector_offsets: str = "none"
    focal_length_fraction: float = 1e-4
    offset_sigma_arcsec: float = 0.0
    offsets: tuple = ()
    offsets_file: str = ""
    offsets_format: str = "auto"
    drift_arcsec: tuple = ()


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


BEAM_MODELS = ("circular", "elliptical")
"""Beam models of the simulator: ``circular`` (the table's FWHM, no
orientation) and ``elliptical`` (FWHM, ellipticity and orientation)."""


@dataclass(frozen=True)
class BeamsConfig:
    """The true beams and detector response of a simulation.

    * ``model = "circular"``: circular Gaussian beams of the table's FWHM
      (the paper's simulation); ``"elliptical"``: elliptical Gaussian beams
      with the table's ellipticity (max / min FWHM) and major-axis
      orientation (:attr:`~planck_bayes.mission.focalplane.FocalPlane.beam_angle`).
    * ``ellipticity``: per-channel replacements of the table's ellipticity
      (``((channel, e), ...)``; ``{"30" = 1.39}`` in TOML), each >= 1.
    * ``fwhm_scatter_percent``, ``ellipticity_scatter``,
      ``angle_scatter_deg``: Gaussian per-detector differences of the true
      beams from the table (FWHM in %, ellipticity reflected at 1,
      orientation in deg), drawn per realisation; all >= 0, default 0.
    * ``time_constants``: the bolometers' single-pole time response with
      the table's ``tau_bol`` (0 for LFI), replaced per channel by
      ``tau_bol_s`` (each >= 0 s); ``tau_scatter_percent``: Gaussian
      per-detector difference of the true time constants from those (%,
      >= 0, default 0; reflected at 0).
    * ``saturation_k``: a compressive nonlinearity ``A / (1 + A / A_sat)``
      in the channels listed (``((channel, A_sat), ...)``, channel 0 =
      every channel; ``{"857" = 100.0}`` or ``saturation_k = 100.0`` in
      TOML), each A_sat > 0 K. Default: none, linear.
    """

    model: str = "circular"
    ellipticity: tuple = ()
    fwhm_scatter_percent: float = 0.0
    ellipticity_scatter: float = 0.0
    angle_scatter_deg: float = 0.0
    time_constants: bool = False
    tau_bol_s: tuple = ()
    tau_scatter_percent: float = 0.0
    saturation_k: tuple = ()

    @property
    def is_default(self) -> bool:
        """True if these are the defaults (no beam effect at all)."""
        return self == BeamsConfig()


@dataclass(frozen=True)
class DriftConfig:
    """The drift model of the calibration parameters (``[drift]``;
    planck_bayes/model/drift.py, whose notes define the bases): ``model``
    one of ``linear`` (the paper's eq. 1, default), ``piecewise`` (changes
    of slope at ``breakpoints_days``, steps at ``jumps_days``) or
    ``bspline`` (interior ``knots_days``, ``degree``). Days from the
    mission's start; one model for psi_ref, alpha_frp and rho."""

    model: str = "linear"
    breakpoints_days: tuple = ()
    jumps_days: tuple = ()
    knots_days: tuple = ()
    degree: int = 3

    @property
    def is_default(self) -> bool:
        return self == DriftConfig()


@dataclass(frozen=True)
class BeamPriorsConfig:
    """What the posterior knows of the beams (``[priors.beams]``), for the
    extended model (planck_bayes/bayes/posterior.py, ``beams=``): each
    detector's beam is the instrument's nominal one (the table and the
    ``[beams]`` section, without scatter), uncertain by

    * ``fwhm_frac_sd``: its FWHM, a fraction (0.03 = 3 %);
    * ``ellipticity_sd``: its ellipticity (max / min FWHM);
    * ``angle_sd_deg``: the orientation of its major axis [deg];
    * ``tau_frac_sd``: the bolometer time constant, a fraction;

    Gaussian, independent (0: known exactly; all 0 by default). The
    posterior sees them as per-detector nuisances
    (planck_bayes/bayes/beam_nuisances.py): the cross-scan width and the
    along-scan drift of the peak, their widths propagated from these, and
    the time constant's phase lag. ``exclude_planets`` and
    ``exclude_above_ghz``: detections of those planets in channels above
    that frequency are left out of the posterior (the flight's rule for
    the bolometers' nonlinear response to Jupiter and Saturn; default:
    none).
    """

    fwhm_frac_sd: float = 0.0
    ellipticity_sd: float = 0.0
    angle_sd_deg: float = 0.0
    tau_frac_sd: float = 0.0
    exclude_planets: tuple = ()
    exclude_above_ghz: int = 0


@dataclass(frozen=True)
class PriorsConfig:
    """Gaussian prior widths of the posterior [arcsec] (planck_bayes/bayes/priors.py):
    10 arcmin on each global offset and drift, 1 arcmin on each sampled
    detector offset, 0.01 arcsec on the gauge combinations when every
    detector is sampled, 10 arcmin on each non-linear drift coefficient
    (``drift_sd_arcsec``; [drift] models other than linear).

    The noise model's hyperparameters (docs/noise.md): ``hyper_widths``
    lists the ring-error widths that are not taken as known
    (``"star_tracker"``, ``"nutation"``), each with a log-normal prior of
    median its ``[noise]`` value and log-sd ``width_log_sd`` (> 0),
    marginalised by Gauss-Hermite quadrature on ``width_nodes`` nodes per
    width; ``amplitude_floor_percent``: each amplitude's error sd becomes
    ``hypot(sigma_A, f A)``; ``ring_gain_percent``: a gain common to each
    ring's amplitudes, a ring nuisance of that prior sd (0: none)."""

    global_sd_arcsec: float = 600.0
    offset_sd_arcsec: float = 60.0
    gauge_sd_arcsec: float = 0.01
    drift_sd_arcsec: float = 600.0
    hyper_widths: tuple = ()
    width_log_sd: float = 0.5
    width_nodes: int = 3
    amplitude_floor_percent: float = 0.0
    ring_gain_percent: float = 0.0
    beams: BeamPriorsConfig = BeamPriorsConfig()


@dataclass(frozen=True)
class SamplingConfig:
    """emcee settings (planck_bayes/bayes/sampling.py, which takes this
    object as it is): walkers; convergence when the chain is longer than
    ``tau_factor`` tau, every parameter's effective sample size after
    burn-in is at least ``min_ess`` and tau changes by less than
    ``tau_rtol`` between checks; a hard cap ``max_steps``; a check (and an
    append to the chain file) every ``check_every`` steps. ``move``: emcee's
    proposal, ``"de"`` (differential evolution, emcee's ``DEMove``: a tau
    three times shorter than the stretch move's on the six globals) or ``"stretch"`` (emcee's default)."""

    n_walkers: int = 32
    tau_factor: float = 50.0
    tau_rtol: float = 0.05
    min_ess: float = 1000.0
    move: str = "de"
    max_steps: int = 20000
    check_every: int = 250


@dataclass(frozen=True)
class ValidationConfig:
    """The truth prior and the settings of ``planck-bayes validate``
    (planck_bayes/bayes/validate.py).

    The prior each realisation's truth is drawn from:

    * ``global_halfwidth_arcsec = 60``: each of the six globals uniform
      within +- 60 arcsec of the configured ``[truth]`` value;
    * ``offset_sd_arcsec = 1``: every detector's (dx, dy) normal with 1
      arcsec sd, conditioned on the gauge (mean dx, mean dy, mean rotation:
      planck_bayes/bayes/priors.py) being that of the posterior's gauge
      prior, so that the globals describe the mean focal plane.

    The model has no beam or noise hyperparameters to draw (beams and
    noise levels are known to the posterior), so the prior has none.

    ``n_draws = 99``: L, the posterior draws the truth is ranked among
    (L + 1 = 100 rank values). ``emcee_steps = 400``, ``emcee_burn = 100``:
    each emcee chain, started from the Laplace approximation; the L draws
    are spread evenly over the kept steps of every walker (see
    :func:`planck_bayes.bayes.validate.thinned_draws`). ``alpha = 0.01``: the
    false-alarm rate of each family of tests of the verdict.
    """

    global_halfwidth_arcsec: float = 60.0
    offset_sd_arcsec: float = 1.0
    n_draws: int = 99
    emcee_steps: int = 400
    emcee_burn: int = 100
    alpha: float = 0.01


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


@dataclass(frozen=True)
class TodConfig:
    """Time-ordered data (``[tod]``): what ``planck-bayes simulate --tod``
    writes (planck_bayes/tod/simulate.py) and the time scale ``detect``
    assumes for files that do not state one (docs/tod.md).

    * ``rate_hz``: the sampling rate [Hz], one for every detector; 0
      (default) = each detector's ``f_samp_hz`` of the focal-plane table
      (32.5, 45 and 76.8 Hz for LFI's 30, 44 and 70 GHz, 200 Hz for HFI).
    * ``window_fwhm``: samples are written in a window of +- this many
      beam FWHM (along the scan, on the sky) about each predicted crossing
      of each circle; >= 1.
    * ``white_noise``: white noise of per-sample sd NET * sqrt(rate)
      (the table's ``net_k_sqrt_s``); false = noise-free signal.
    * ``knee_hz``, ``slope``: 1/f noise of power spectral density
      ``sigma^2 / rate * (knee_hz / f)^slope`` beside the white noise
      (``knee_hz = 0``: none); ``slope > 0``.
    * ``baseline_k``: a slow baseline, per ring a level and a linear change
      over the ring each drawn with this sd [K_RJ] (0: none).
    * ``flagged_fraction``: the fraction of samples flagged (flags = 1,
      their signal replaced by a large spurious value), in [0, 1).
    * ``glitch_rate_hz``, ``glitch_sigma``: one-sample spikes (not
      flagged) at this mean rate [1/s], of ``glitch_sigma`` white-noise sd.
    * ``attitude_step_s``: spacing of the quaternions of the attitude
      stream [s] (slerp between them reproduces the reconstructed attitude:
      docs/tod.md gives the error measured); > 0.
    * ``time_scale``: ``"tdb"`` (default), ``"tt"``, ``"utc"`` or
      ``"tai"``; the scale of time stamps in files that do not carry one
      (litebird_sim's); the package's own files state theirs.
    """

    rate_hz: float = 0.0
    window_fwhm: float = 5.0
    white_noise: bool = True
    knee_hz: float = 0.0
    slope: float = 1.0
    baseline_k: float = 0.0
    flagged_fraction: float = 0.0
    glitch_rate_hz: float = 0.0
    glitch_sigma: float = 30.0
    attitude_step_s: float = 10.0
    time_scale: str = "tdb"


TOD_TIME_SCALES = ("tdb", "tt", "utc", "tai")


_SECTIONS = {
    "mission": MissionConfig,
    "scanning": ScanningConfig,
    "noise": NoiseConfig,
    "truth": TruthConfig,
    "focal_plane": FocalPlaneConfig,
    "brightness": BrightnessConfig,
    "beams": BeamsConfig,
    "drift": DriftConfig,
    "priors": PriorsConfig,
    "sampling": SamplingConfig,
    "validation": ValidationConfig,
    "attitude": AttitudeConfig,
    "orbit": OrbitConfig,
    "tod": TodConfig,
}
_OPTIONAL_SECTIONS = ("attitude", "orbit", "tod")  # written only when not the defaults


#: Keys written by :meth:`Config.to_dict` only when not at their defaults.
_QUIET_DEFAULTS = {
    "noise": ("star_tracker_corr_arcsec", "star_tracker_corr_rings", "gain_drift_percent",
              "gain_drift_per", "planet_at_crossing"),
    "priors": ("hyper_widths", "width_log_sd", "width_nodes", "amplitude_floor_percent",
               "ring_gain_percent"),
}
HYPER_WIDTHS = ("star_tracker", "nutation")
GAIN_DRIFT_PER = ("ring", "transit", "detection")


def _plain(v):
    return list(v) if isinstance(v, tuple) else v


@dataclass(frozen=True)
class Config:
    """A whole configuration. Build it with :func:`load_config` or
    :meth:`from_dict`; change it with :meth:`override`."""

    seed: int = 20080701
    mission: MissionConfig = field(default_factory=MissionConfig)
    scanning: ScanningConfig = field(default_factory=ScanningConfig)
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    truth: TruthConfig = field(default_factory=TruthConfig)
    focal_plane: FocalPlaneConfig = field(default_factory=FocalPlaneConfig)
    brightness: BrightnessConfig = field(default_factory=BrightnessConfig)
    beams: BeamsConfig = field(default_factory=BeamsConfig)
    drift: DriftConfig = field(default_factory=DriftConfig)
    priors: PriorsConfig = field(default_factory=PriorsConfig)
    sampling: SamplingConfig = field(default_factory=SamplingConfig)
    validation: ValidationConfig = field(default_factory=ValidationConfig)
    attitude: AttitudeConfig = field(default_factory=AttitudeConfig)
    orbit: OrbitConfig = field(default_factory=OrbitConfig)
    tod: TodConfig = field(default_factory=TodConfig)

    @classmethod
    def from_dict(cls, data: dict, *, source: str = "configuration") -> "Config":
        """Validate a nested dict (as from TOML) into a Config.

        Raises
        ------
        InputError
            Unknown section or key, wrong type, or a value out of range.
        """
        if not isinstance(data, dict):
            raise InputError(source, data, "must be a table")
        unknown = set(data) - {"seed", *_SECTIONS}
        if unknown:
            key = sorted(unknown)[0]
            raise InputError(f"{source}: {key}", data[key], "unknown key or section")
        kwargs = {}
        if "seed" in data:
            kwargs["seed"] = _coerce(f"{source}: seed", data["seed"], 0)
        for name, klass in _SECTIONS.items():
            section = data.get(name, {})
            if not isinstance(section, dict):
                raise InputError(f"{source}: {name}", section, "must be a table")
            kwargs[name] = _build_section(klass, section, f"{source}: {name}")
        config = cls(**kwargs)
        config.validate(source=source)
        return config

    def to_dict(self) -> dict:
        """Plain nested dict (TOML/JSON-safe)."""
        out = {"seed": self.seed}
        for name in _SECTIONS:
            section = dataclasses.asdict(getattr(self, name))
            out[name] = {k: (list(v) if isinstance(v, tuple) else v) for k, v in section.items()}
        out["truth"]["offsets"] = {n: [dx, dy] for n, dx, dy in self.truth.offsets}
        out["brightness"] = {p: {str(c): t for c, t in getattr(self.brightness, p)}
                             for p in PLANETS}
        for name in _OPTIONAL_SECTIONS:  # files without them stay as they were
            if getattr(self, name) == _SECTIONS[name]():
                del out[name]
        if self.focal_plane.is_default:
            del out["focal_plane"]  # files without a focal-plane file stay as they were
        if not self.truth.offsets_file and self.truth.offsets_format == "auto":
            del out["truth"]["offsets_file"], out["truth"]["offsets_format"]
        out["truth"]["drift_arcsec"] = {p: list(c) for p, c in self.truth.drift_arcsec}
        if not self.truth.drift_arcsec:  # files of linear-drift simulations stay as they were
            del out["truth"]["drift_arcsec"]
        if self.drift.is_default:
            del out["drift"]
        if self.priors.drift_sd_arcsec == PriorsConfig.drift_sd_arcsec:
            del out["priors"]["drift_sd_arcsec"]
        for name, keys in _QUIET_DEFAULTS.items():  # files of earlier runs stay as they were
            default = _SECTIONS[name]()
            for k in keys:
                if out[name][k] == _plain(getattr(default, k)):
                    del out[name][k]
        if self.beams.is_default:
            del out["beams"]  # files of beam-free simulations stay as they were
        else:
            for name in _CHANNEL_TABLES:
                out["beams"][name] = {(str(c) if c else "all"): v
                                      for c, v in getattr(self.beams, name)}
        return out

    def override(self, **changes) -> "Config":
        """A copy with ``section__key=value`` (or ``seed=``) changes, validated.

        ``None`` values are ignored, so command-line options that were
        not given can be passed straight through.
        """
        data = self.to_dict()
        for key, value in changes.items():
            if value is None:
                continue
            if key == "seed":
                data["seed"] = value
                continue
            section, _, name = key.partition("__")
            data.setdefault(section, {})[name] = value
        return Config.from_dict(data, source="override")

    def validate(self, *, source: str = "configuration") -> None:
        """Check ranges and names; raise InputError naming the field."""
        m, n, t = self.mission, self.noise, self.truth
        if not 0 <= self.seed < 2**63:
            raise InputError(f"{source}: seed", self.seed,
                             "must be a non-negative integer below 2**63 (it is stored as a 64-bit "
                             "integer in the chains and records)")
        if m.n_rings < 2:
            raise InputError(f"{source}: mission.n_rings", m.n_rings,
                             "must be at least 2 (a drift over the mission needs two rings)")
        if m.ring_hours <= 0:
            raise InputError(f"{source}: mission.ring_hours", m.ring_hours, "must be positive")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", erfa.ErfaWarning)  # "dubious year" far from now
            start = _parse_date(f"{source}: mission.start", m.start)
            end = start + m.n_rings * m.ring_hours * u.hour
            first, last = Time(DE421_START, scale="tdb"), Time(DE421_END, scale="tdb")
            if start.tdb.jd < first.jd or end.tdb.jd > last.jd:
                side = (f"starts before its first day, {DE421_START}" if start.tdb.jd < first.jd
                        else f"ends after its last day, {DE421_END} 00:00 TDB")
                raise InputError(
                    f"{source}: mission.start", m.start,
                    f"the mission ({start.iso[:16]} .. {end.iso[:16]}, {m.n_rings} rings of "
                    f"{m.ring_hours:g} h) {side}: it must lie within the DE421 ephemeris, "
                    f"{DE421_START} .. {DE421_END}",
                )
        if m.strategy not in ("sinusoidal", "precessional"):
            raise InputError(
                f"{source}: mission.strategy", m.strategy, "must be 'sinusoidal' or 'precessional'"
            )
        for p in m.planets:
            if str(p).lower() not in PLANETS:
                raise InputError(
                    f"{source}: mission.planets", p, f"unknown planet; known: {', '.join(PLANETS)}"
                )
        if not m.planets:
            raise InputError(f"{source}: mission.planets", [], "at least one planet is needed")
        seen = [str(p).lower() for p in m.planets]
        for p in seen:
            if seen.count(p) > 1:
                raise InputError(f"{source}: mission.planets", p,
                                 "listed more than once (each planet's detections would be doubled)")
        if not 0 < m.boresight_deg < 180:
            raise InputError(f"{source}: mission.boresight_deg", m.boresight_deg, "must be in (0, 180)")
        if m.observer_distance_km < 0:
            raise InputError(
                f"{source}: mission.observer_distance_km", m.observer_distance_km, "must be >= 0"
            )
        for name in ("sigma_nu_arcsec", "star_tracker_arcsec", "nutation_arcsec"):
            if getattr(n, name) < 0:
                raise InputError(f"{source}: noise.{name}", getattr(n, name), "must be >= 0")
        for name in ("snr_min", "n_circles", "spin_rpm", "phase_coefficient"):
            if getattr(n, name) <= 0:
                raise InputError(f"{source}: noise.{name}", getattr(n, name), "must be positive")
        _validate_noise_model(self, source)
        modes = {"none", "focal-length", "random", "focal-length+random"}
        if t.detector_offsets not in modes:
            raise InputError(
                f"{source}: truth.detector_offsets", t.detector_offsets,
                f"must be one of {', '.join(sorted(modes))}",
            )
        _validate_drift(self, source)
        for name in ("global_sd_arcsec", "offset_sd_arcsec", "gauge_sd_arcsec", "drift_sd_arcsec"):
            value = getattr(self.priors, name)
            if not 0 < value <= FULL_TURN_ARCSEC:
                raise InputError(f"{source}: priors.{name}", value,
                                 f"must be positive and at most a full turn, {FULL_TURN_ARCSEC} arcsec")
        bp = self.priors.beams
        for name in ("fwhm_frac_sd", "ellipticity_sd", "angle_sd_deg", "tau_frac_sd",
                     "exclude_above_ghz"):
            if getattr(bp, name) < 0:
                raise InputError(f"{source}: priors.beams.{name}", getattr(bp, name),
                                 "must be zero (off) or positive")
        for planet in bp.exclude_planets:
            if planet not in PLANETS:
                raise InputError(f"{source}: priors.beams.exclude_planets", planet,
                                 f"not a planet of the package ({', '.join(PLANETS)})")
        sp = self.sampling
        for name in ("n_walkers", "max_steps", "check_every", "tau_factor", "tau_rtol", "min_ess"):
            if getattr(sp, name) <= 0:
                raise InputError(f"{source}: sampling.{name}", getattr(sp, name), "must be positive")
        if sp.n_walkers > MAX_WALKERS:
            raise InputError(f"{source}: sampling.n_walkers", sp.n_walkers,
                             f"must be at most {MAX_WALKERS} (the chain keeps walkers x parameters "
                             f"numbers per step)")
        if sp.move not in ("de", "stretch"):
            raise InputError(f"{source}: sampling.move", sp.move, 'must be "de" or "stretch"')
        _validate_validation(self.validation, source)
        _validate_inputs(self.attitude, self.orbit, source)
        _validate_tod(self.tod, source)
        if t.offsets_format not in OFFSETS_FORMATS:
            raise InputError(f"{source}: truth.offsets_format", t.offsets_format,
                             f"must be one of {', '.join(OFFSETS_FORMATS)}")
        if self.focal_plane.format not in FOCAL_PLANE_FORMATS:
            raise InputError(f"{source}: focal_plane.format", self.focal_plane.format,
                             f"must be one of {', '.join(FOCAL_PLANE_FORMATS)}")
        if self.focal_plane.file and m.focal_plane:
            raise InputError(f"{source}: focal_plane.file", self.focal_plane.file,
                             "give the focal plane once: mission.focal_plane is also set")
        if t.offset_sigma_arcsec < 0:
            raise InputError(f"{source}: truth.offset_sigma_arcsec", t.offset_sigma_arcsec, "must be >= 0")
        b = self.beams
        if b.model not in BEAM_MODELS:
            raise InputError(f"{source}: beams.model", b.model, f"unknown beam model; known: {', '.join(BEAM_MODELS)}")
        for name in ("fwhm_scatter_percent", "ellipticity_scatter", "angle_scatter_deg",
                     "tau_scatter_percent"):
            if getattr(b, name) < 0:
                raise InputError(f"{source}: beams.{name}", getattr(b, name), "must be >= 0")
        for c, e in b.ellipticity:
            if c == 0:
                raise InputError(f"{source}: beams.ellipticity", "all", "give the channels one by one")
            if not e >= 1.0:
                raise InputError(f"{source}: beams.ellipticity.{c}", e, "must be >= 1 (max FWHM / min FWHM)")
        for c, tau in b.tau_bol_s:
            if c == 0:
                raise InputError(f"{source}: beams.tau_bol_s", "all", "give the channels one by one")
            if not tau >= 0.0:
                raise InputError(f"{source}: beams.tau_bol_s.{c}", tau, "must be >= 0 (seconds)")
        for c, a in b.saturation_k:
            if not a > 0.0:
                raise InputError(f"{source}: beams.saturation_k.{c or 'all'}", a, "must be positive [K]")

    def brightness_table(self) -> dict:
        """Table 1 with this configuration's replacements, ``{planet: {GHz: K}}``."""
        from planck_bayes.model.photometry import BRIGHTNESS_TEMPERATURE_K

        table = {p: dict(row) for p, row in BRIGHTNESS_TEMPERATURE_K.items()}
        for p in PLANETS:
            table[p].update(dict(getattr(self.brightness, p)))
        return table

    @property
    def start_time(self) -> Time:
        """Start of ring 0, UTC."""
        return _parse_date("mission.start", self.mission.start)

    @property
    def drift_span_days(self) -> float | None:
        """The mission's length for the ``[drift]`` breakpoints, jumps and
        knots [days of TT from ``mission.start``]: with an attitude table,
        to its last pointing period's end (its gaps included); None when
        the rings are regular (``n_rings ring_hours / 24``) or the drift
        has no such days (the table is then not read)."""
        d = self.drift
        if not self.attitude.file or not (d.breakpoints_days or d.jumps_days or d.knots_days):
            return None
        return _attitude_span_days(self.attitude.file, self.attitude.time_scale,
                                   str(self.mission.start))


@functools.lru_cache(maxsize=8)
def _attitude_span_days(file: str, time_scale: str, start: str) -> float:
    """Days of TT from ``start`` to the attitude table's last end."""
    from planck_bayes.mission.attitude import read_attitude
    from planck_bayes.mission.rings import mission_days

    table = read_attitude(file, time_scale=time_scale)
    return float(mission_days(table.end_jd_tdb[-1:], _parse_date("mission.start", start))[0])


def _validate_drift(config: "Config", source: str) -> None:
    """[drift] against the mission, and [truth] drift_arcsec against [drift]."""
    from planck_bayes.model.drift import CALIBRATION, DriftModel, check_drift

    m = config.mission
    span = config.drift_span_days
    check_drift(config.drift, m.n_rings * m.ring_hours / 24.0 if span is None else span,
                ring_days=m.ring_hours / 24.0, source=source)
    n_extra = DriftModel.from_config(config.drift, m, mission_days=span).n_extra
    for name, coef in config.truth.drift_arcsec:
        if name not in CALIBRATION:
            raise InputError(f"{source}: truth.drift_arcsec.{name}", list(coef),
                             f"unknown calibration parameter; known: {', '.join(CALIBRATION)}")
        if len(coef) != n_extra:
            raise InputError(f"{source}: truth.drift_arcsec.{name}", list(coef),
                             f"must have {n_extra} coefficients, those of the [drift] model "
                             f"{config.drift.model!r}")


def _validate_noise_model(config: Config, source: str) -> None:
    """The correlated star tracker, gain drift and the noise hyperparameters."""
    n, p = config.noise, config.priors
    for name in ("star_tracker_corr_arcsec", "gain_drift_percent"):
        if getattr(n, name) < 0:
            raise InputError(f"{source}: noise.{name}", getattr(n, name), "must be >= 0 (0: off)")
    if not n.star_tracker_corr_rings > 0:
        raise InputError(f"{source}: noise.star_tracker_corr_rings", n.star_tracker_corr_rings,
                         "must be positive (a correlation length in rings)")
    if n.gain_drift_per not in GAIN_DRIFT_PER:
        raise InputError(f"{source}: noise.gain_drift_per", n.gain_drift_per,
                         f"must be one of {', '.join(GAIN_DRIFT_PER)}")
    if not p.width_log_sd > 0:
        raise InputError(f"{source}: priors.width_log_sd", p.width_log_sd, "must be positive")
    if p.width_nodes < 1:
        raise InputError(f"{source}: priors.width_nodes", p.width_nodes, "must be positive")
    for name in ("amplitude_floor_percent", "ring_gain_percent"):
        if getattr(p, name) < 0:
            raise InputError(f"{source}: priors.{name}", getattr(p, name), "must be >= 0 (0: off)")
    for w in p.hyper_widths:
        if w not in HYPER_WIDTHS:
            raise InputError(f"{source}: priors.hyper_widths", w,
                             f"unknown width; known: {', '.join(HYPER_WIDTHS)}")
        value = getattr(n, f"{w}_arcsec")
        if not value > 0:
            raise InputError(f"{source}: noise.{w}_arcsec", value,
                             "must be positive when its width is a hyperparameter (priors.hyper_widths)")


def _validate_tod(d: TodConfig, source: str) -> None:
    for name in ("rate_hz", "knee_hz", "baseline_k", "glitch_rate_hz"):
        if not getattr(d, name) >= 0:
            raise InputError(f"{source}: tod.{name}", getattr(d, name), "must be >= 0")
    for name in ("slope", "glitch_sigma", "attitude_step_s"):
        if not getattr(d, name) > 0:
            raise InputError(f"{source}: tod.{name}", getattr(d, name), "must be positive")
    if not d.window_fwhm >= 1:
        raise InputError(f"{source}: tod.window_fwhm", d.window_fwhm,
                         "must be at least 1 (beam FWHM on each side of the crossing)")
    if not 0 <= d.flagged_fraction < 1:
        raise InputError(f"{source}: tod.flagged_fraction", d.flagged_fraction, "must be in [0, 1)")
    if d.time_scale not in TOD_TIME_SCALES:
        raise InputError(f"{source}: tod.time_scale", d.time_scale,
                         f"must be one of {', '.join(TOD_TIME_SCALES)}")


def _validate_validation(v: ValidationConfig, source: str) -> None:
    for name in ("global_halfwidth_arcsec", "offset_sd_arcsec"):
        if not getattr(v, name) > 0:
            raise InputError(f"{source}: validation.{name}", getattr(v, name), "must be positive")
    if v.n_draws < 10:
        raise InputError(f"{source}: validation.n_draws", v.n_draws, "must be at least 10")
    if v.emcee_burn < 0 or v.emcee_steps <= v.emcee_burn:
        raise InputError(f"{source}: validation.emcee_steps", v.emcee_steps,
                         f"must exceed validation.emcee_burn = {v.emcee_burn} (>= 0)")
    if not 0 < v.alpha < 0.5:
        raise InputError(f"{source}: validation.alpha", v.alpha, "must be in (0, 0.5)")


def _validate_inputs(a: AttitudeConfig, o: OrbitConfig, source: str) -> None:
    from planck_bayes.mission.attitude import TIME_SCALES
    from planck_bayes.mission.orbit import ORBIT_CENTERS, ORBIT_FRAMES, ORBIT_KINDS

    if a.time_scale not in TIME_SCALES:
        raise InputError(f"{source}: attitude.time_scale", a.time_scale,
                         f"must be one of {', '.join(TIME_SCALES)}")
    if o.kind not in ORBIT_KINDS:
        raise InputError(f"{source}: orbit.kind", o.kind, f"must be one of {', '.join(ORBIT_KINDS)}")
    if o.kind in ("table", "spk") and not o.file:
        raise InputError(f"{source}: orbit.file", o.file, f'orbit.kind = "{o.kind}" needs a file')
    if o.frame not in ORBIT_FRAMES:
        raise InputError(f"{source}: orbit.frame", o.frame, f"must be one of {', '.join(ORBIT_FRAMES)}")
    if o.center not in ORBIT_CENTERS:
        raise InputError(f"{source}: orbit.center", o.center,
                         f"must be one of {', '.join(ORBIT_CENTERS)}")
    for name in ("amplitude_x_km", "amplitude_y_km", "amplitude_z_km"):
        if getattr(o, name) < 0:
            raise InputError(f"{source}: orbit.{name}", getattr(o, name), "must be >= 0 km")
    for name in ("period_xy_days", "period_z_days"):
        if not getattr(o, name) > 0:
            raise InputError(f"{source}: orbit.{name}", getattr(o, name), "must be positive (days)")


def _resolve_inputs(data: dict, base: Path, source: str) -> dict:
    """Make ``attitude.file`` and ``orbit.file`` relative to the TOML's
    directory; with an attitude table, default ``mission.n_rings`` and
    ``mission.start`` from it."""
    for name in ("attitude", "orbit"):
        section = data.get(name)
        if isinstance(section, dict) and isinstance(section.get("file"), str) and section["file"]:
            section["file"] = str((base / section["file"]).resolve())
    att = data.get("attitude")
    if isinstance(att, dict) and isinstance(att.get("file"), str) and att["file"]:
        from planck_bayes.mission.attitude import read_attitude

        scale = att.get("time_scale", "utc")
        if not isinstance(scale, str):
            raise InputError(f"{source}: attitude.time_scale", scale, "must be a string")
        table = read_attitude(att["file"], time_scale=scale)
        mission = data.setdefault("mission", {})
        if isinstance(mission, dict):
            mission.setdefault("n_rings", len(table))
            mission.setdefault("start", table.start_time.utc.isot)
    return data


def _parse_date(field_name, value) -> Time:
    try:
        return Time(str(value), scale="utc")
    except Exception:
        raise InputError(field_name, value, "not a date (use ISO, e.g. 2008-07-01)") from None


def _coerce(field_name, value, default):
    """Coerce ``value`` to the type of ``default``, or raise InputError."""
    if isinstance(default, bool):
        if isinstance(value, bool):
            return value
        raise InputError(field_name, value, "must be true or false")
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or int(value) != value:
            raise InputError(field_name, value, "must be an integer")
        return int(value)
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise InputError(field_name, value, "must be a number")
        value = float(value)
        if value != value or value in (float("inf"), float("-inf")):
            raise InputError(field_name, value, "must be finite")
        return value
    if ": beams." in field_name and field_name.rsplit(".", 1)[1] in _CHANNEL_TABLES:
        return _coerce_channel_table(field_name, value)
    if field_name.endswith("truth.offsets"):
        return _coerce_offsets(field_name, value)
    if field_name.endswith("truth.drift_arcsec"):
        return _coerce_drift(field_name, value)
    if field_name.endswith(("breakpoints_days", "jumps_days", "knots_days")):
        if isinstance(value, str) or not isinstance(value, (list, tuple)):
            raise InputError(field_name, value, "must be a list of days")
        return tuple(_coerce(field_name, v, 0.0) for v in value)
    if ": brightness." in field_name or field_name.startswith("brightness."):
        return _coerce_brightness(field_name, value)
    if isinstance(default, tuple):
        if isinstance(value, str) or not isinstance(value, (list, tuple)):
            raise InputError(field_name, value, "must be a list")
        return tuple(str(v).lower() for v in value)
    if field_name.endswith(("detectors", "channels")):
        if value == "all":
            return "all"
        if isinstance(value, (list, tuple)) and value:
            if field_name.endswith("channels"):
                return tuple(_coerce(field_name, v, 0) for v in value)
            return tuple(str(v) for v in value)
        raise InputError(field_name, value, "must be \"all\" or a non-empty list")
    if isinstance(default, str):
        if not isinstance(value, str):
            raise InputError(field_name, value, "must be a string")
        return value
    return value


def _coerce_offsets(field_name, value):
    """``{name: [dx, dy]}`` or a sequence of ``(name, dx, dy)`` -> tuple."""
    if isinstance(value, dict):
        items = [(k, *v) if isinstance(v, (list, tuple)) else (k, v) for k, v in value.items()]
    elif isinstance(value, (list, tuple)):
        items = [tuple(v) if isinstance(v, (list, tuple)) else (v,) for v in value]
    else:
        raise InputError(field_name, value, 'must be a table {"detector" = [dx_arcsec, dy_arcsec]}')
    out = []
    for item in items:
        if len(item) != 3 or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                     for v in item[1:]):
            raise InputError(f"{field_name}.{item[0]}", list(item[1:]), "must be [dx_arcsec, dy_arcsec]")
        out.append((str(item[0]), float(item[1]), float(item[2])))
    return tuple(out)


def _coerce_drift(field_name, value):
    """``{parameter: [c2, ...]}`` -> tuple of (parameter, tuple of float)."""
    if not isinstance(value, dict):
        raise InputError(field_name, value, "must be a table {psi_ref = [c2_arcsec, ...], ...}")
    out = []
    for name, coef in value.items():
        if isinstance(coef, str) or not isinstance(coef, (list, tuple)):
            raise InputError(f"{field_name}.{name}", coef, "must be a list of numbers [arcsec]")
        out.append((str(name), tuple(_coerce(f"{field_name}.{name}", c, 0.0) for c in coef)))
    return tuple(out)


_CHANNEL_TABLES = ("ellipticity", "tau_bol_s", "saturation_k")
_KNOWN_CHANNELS = (30, 44, 70, 100, 143, 217, 353, 545, 857)


def _coerce_channel_table(field_name, value):
    """``{channel: number}`` (channel ``"all"`` -> 0) or one number (all
    channels) -> sorted tuple of (int channel, float)."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        value = {"all": value}
    if not isinstance(value, dict):
        raise InputError(field_name, value, 'must be a table {"857" = value, ...} by channel [GHz]')
    out = []
    for key, v in value.items():
        c = 0 if str(key) == "all" else None
        if c is None:
            try:
                c = int(key)
            except (TypeError, ValueError):
                raise InputError(f"{field_name}.{key}", v, f"unknown channel; known: {_KNOWN_CHANNELS}") from None
            if c not in _KNOWN_CHANNELS:
                raise InputError(f"{field_name}.{key}", v, f"unknown channel; known: {_KNOWN_CHANNELS}")
        if isinstance(v, bool) or not isinstance(v, (int, float)) or v != v:
            raise InputError(f"{field_name}.{key}", v, "must be a number")
        out.append((c, float(v)))
    return tuple(sorted(out))


def _coerce_brightness(field_name, value):
    """``{channel: K}`` (or pairs) -> sorted tuple of (int channel, float K)."""
    items = value.items() if isinstance(value, dict) else value
    try:
        pairs = [(int(c), t) for c, t in items]
    except (TypeError, ValueError):
        raise InputError(field_name, value, 'must be a table {"217" = 172.0, ...} of K by GHz') from None
    known = (30, 44, 70, 100, 143, 217, 353, 545, 857)
    out = []
    for c, t in pairs:
        if c not in known:
            raise InputError(f"{field_name}.{c}", t, f"unknown channel; known: {known}")
        if isinstance(t, bool) or not isinstance(t, (int, float)) or not t > 0:
            raise InputError(f"{field_name}.{c}", t, "must be a positive temperature [K]")
        out.append((c, float(t)))
    return tuple(sorted(out))


def _build_section(klass, section: dict, where: str):
    defaults = {f.name: f.default for f in dataclasses.fields(klass)}
    unknown = set(section) - set(defaults)
    if unknown:
        key = sorted(unknown)[0]
        raise InputError(f"{where}.{key}", section[key], f"unknown key; known: {', '.join(defaults)}")
    values = {}
    for k, v in section.items():
        if dataclasses.is_dataclass(defaults[k]):  # a nested section, e.g. [priors.beams]
            if not isinstance(v, dict):
                raise InputError(f"{where}.{k}", v, "must be a table")
            values[k] = _build_section(type(defaults[k]), v, f"{where}.{k}")
        else:
            values[k] = _coerce(f"{where}.{k}", v, defaults[k])
    return klass(**values)


def load_config(path=None) -> Config:
    """Read a TOML configuration; ``None`` gives the built-in default.

    Raises
    ------
    InputError
        Unreadable or malformed file, or a bad value (naming the field).
    """
    if path is None:
        return Config()
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")  # a byte-order mark dropped
    except OSError as exc:
        raise InputError("config", str(path), f"cannot read: {exc.strerror}") from None
    except UnicodeDecodeError as exc:
        line = exc.object[: exc.start].count(b"\n") + 1
        raise InputError("config", str(path), f"not UTF-8 text (byte {exc.object[exc.start]:#04x} "
                         f"on line {line}); TOML files are UTF-8") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError("config", str(path), f"malformed TOML: {exc}") from None
    data = _resolve_inputs(data, path.parent, str(path))
    config = Config.from_dict(data, source=str(path))
    return _relative_to(config, path.parent)


def _relative_to(config: Config, base: Path) -> Config:
    """``[focal_plane] file`` and ``[truth] offsets_file`` taken relative to ``base``."""
    fp, t = config.focal_plane, config.truth
    if fp.file and not Path(fp.file).is_absolute():
        config = dataclasses.replace(config, focal_plane=dataclasses.replace(
            fp, file=str((base / fp.file).resolve())))
    if t.offsets_file and not Path(t.offsets_file).is_absolute():
        config = dataclasses.replace(config, truth=dataclasses.replace(
            t, offsets_file=str((base / t.offsets_file).resolve())))
    return config
