"""The instrument's and the simulation's sections of the configuration:
``[noise]``, ``[truth]``, ``[beams]``, ``[drift]`` and ``[tod]`` (the TOML
layout: :mod:`planck_bayes.config`)."""

from __future__ import annotations

from dataclasses import dataclass

from planck_bayes.config.constraints import between, non_negative, one_of, positive, setting

__all__ = ["NoiseConfig", "TruthConfig", "BeamsConfig", "DriftConfig", "TodConfig", "BEAM_MODELS",
           "GAIN_DRIFT_PER", "TOD_TIME_SCALES", "OFFSETS_FORMATS", "DETECTOR_OFFSETS"]

GAIN_DRIFT_PER = ("ring", "transit", "detection")
TOD_TIME_SCALES = ("tdb", "tt", "utc", "tai")
OFFSETS_FORMATS = ("auto", "flown-j12", "flown-j34", "table", "rimo", "levels")
"""Formats of ``[truth] offsets_file``."""
DETECTOR_OFFSETS = ("focal-length", "focal-length+random", "none", "random")
"""Modes of ``[truth] detector_offsets``."""
BEAM_MODELS = ("circular", "elliptical")
"""Beam models of the simulator: ``circular`` (the table's FWHM, no
orientation) and ``elliptical`` (FWHM, ellipticity and orientation)."""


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

    sigma_nu_arcsec: float = setting(1.0, non_negative())
    star_tracker_arcsec: float = setting(1.0, non_negative())
    nutation_arcsec: float = setting(1.0, non_negative())
    snr_min: float = setting(30.0, positive())
    n_circles: float = setting(60.0, positive())
    spin_rpm: float = setting(1.0, positive())
    phase_coefficient: float = setting(1.7, positive())
    star_tracker_corr_arcsec: float = setting(0.0, non_negative("0: off"))
    star_tracker_corr_rings: float = setting(24.0, positive("a correlation length in rings"))
    gain_drift_percent: float = setting(0.0, non_negative("0: off"))
    gain_drift_per: str = setting("ring", one_of(GAIN_DRIFT_PER))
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
    detector_offsets: str = setting("none", one_of(DETECTOR_OFFSETS))
    focal_length_fraction: float = 1e-4
    offset_sigma_arcsec: float = setting(0.0, non_negative())
    offsets: tuple = ()
    offsets_file: str = ""
    offsets_format: str = setting("auto", one_of(OFFSETS_FORMATS))
    drift_arcsec: tuple = ()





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

    model: str = setting("circular", one_of(
        BEAM_MODELS, reason=f"unknown beam model; known: {', '.join(BEAM_MODELS)}"))
    ellipticity: tuple = ()
    fwhm_scatter_percent: float = setting(0.0, non_negative())
    ellipticity_scatter: float = setting(0.0, non_negative())
    angle_scatter_deg: float = setting(0.0, non_negative())
    time_constants: bool = False
    tau_bol_s: tuple = ()
    tau_scatter_percent: float = setting(0.0, non_negative())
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

    rate_hz: float = setting(0.0, non_negative())
    window_fwhm: float = setting(5.0, between(1, float("inf"), low_open=False, reason=(
        "must be at least 1 (beam FWHM on each side of the crossing)")))
    white_noise: bool = True
    knee_hz: float = setting(0.0, non_negative())
    slope: float = setting(1.0, positive())
    baseline_k: float = setting(0.0, non_negative())
    flagged_fraction: float = setting(0.0, between(0, 1, low_open=False))
    glitch_rate_hz: float = setting(0.0, non_negative())
    glitch_sigma: float = setting(30.0, positive())
    attitude_step_s: float = setting(10.0, positive())
    time_scale: str = setting("tdb", one_of(TOD_TIME_SCALES))



