"""The instrument's and the simulation's sections of the configuration:
``[noise]``, ``[truth]``, ``[beams]``, ``[drift]`` and ``[tod]`` (the TOML
layout: :mod:`planck_bayes.config`)."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["NoiseConfig", "TruthConfig", "BeamsConfig", "DriftConfig", "TodConfig", "BEAM_MODELS",
           "GAIN_DRIFT_PER", "TOD_TIME_SCALES"]

GAIN_DRIFT_PER = ("ring", "transit", "detection")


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

