"""The simulator: a mission configuration and its truth in, a detection list
out, as a Level-2 pipeline would deliver it.

The simulator calls the package's one forward model
(:func:`planck_bayes.model.geometry.transit` for phase and ordinate,
:func:`planck_bayes.model.photometry.disc_beam_response` for the amplitude),
takes the planets from the mission layer
(:func:`planck_bayes.mission.rings.planet_geometry`, at each ring's own
epoch, as the estimators do) and the ring perturbations from
:mod:`planck_bayes.model.perturbations`, and adds the noise of the paper's
Section 5:

* star-tracker errors: the ring table reports the spin axis with a
  Gaussian error of ``noise.star_tracker_arcsec`` in each coordinate
  (longitude times cos latitude, and latitude), common to every detection
  of the ring (:func:`~planck_bayes.model.perturbations.report_spin_axis`);
  the detections themselves are made with the true axis;
* nutation: on each ring the spin axis is tilted by
  ``noise.nutation_arcsec`` towards the direction at phase
  ``psi_FRP + phi_ring`` about the spin axis, with ``phi_ring`` uniform in
  [0, 2 pi) and common to the ring (our model: the paper gives only the
  amplitude): :func:`~planck_bayes.model.perturbations.nutation_tilt` with
  ``(a, b) = A (cos phi, sin phi)``;
* amplitude noise: white, ``sigma_A`` from the detector's NET and the time
  a ring spends on a beam-sized patch (:func:`~planck_bayes.model.photometry.ring_noise`);
* phase noise: eq. (9), independent per detection;
* a correlated star tracker (``noise.star_tracker_corr_arcsec`` > 0): an
  AR(1) error over rings per coordinate, stationary sd
  ``star_tracker_corr_arcsec``, correlation ``exp(-1 / star_tracker_corr_rings)``
  between consecutive rings, added to the white one (:func:`ar1_series`);
* gain drift (``noise.gain_drift_percent`` > 0): each amplitude, signal
  and noise, times ``1 + g`` with ``g ~ N(0, gain_drift_percent / 100)``
  drawn per ring, per transit or per detection (``noise.gain_drift_per``);
* the planet at the crossing time (``noise.planet_at_crossing``): each
  detection sees the planet at its ring's mean crossing time
  (:func:`~planck_bayes.mission.rings.crossing_epochs`, from the noise-free
  phase) instead of at mid-ring; the estimators place it alike from the
  observed phase (:class:`~planck_bayes.detections.observations.Observations`);
* selection: detections with observed SNR below ``noise.snr_min`` are
  dropped, as a pipeline would.

Beams (``[beams]``, :class:`~planck_bayes.config.BeamsConfig`):
with the defaults, circular beams of the table's FWHM and instantaneous,
linear detectors, exactly as above. Otherwise the true beams of the
realisation (:func:`~planck_bayes.simulation.truth.true_beams`, scatter
from the fifth stream of the seed, recorded in the truth) go through
:func:`planck_bayes.model.beams.detection_response`: an elliptical beam
tilted against the scan moves the peak along the scan with the
cross-scan distance, a time constant delays it (a later phase) and lowers
it, a nonlinearity compresses it. The reported errors (``sigma_A``, eq. 9)
stay those of the table's nominal beam, as a pipeline that does not know
the true beams would report them.

Rings are one per ``mission.ring_hours`` from ``mission.start`` unless
explicit mid-ring epochs are given (``ring_epochs=``, irregular pointing
periods) or the configuration names an attitude table (``[attitude]``,
:mod:`planck_bayes.mission.attitude`: each period's middle and its spin
axis, the true axis of the simulation); the ring table then carries those
epochs. The planets are seen from the ``[orbit]`` observer
(:func:`planck_bayes.mission.orbit.observer_of`).

Random draws come from child generators of ``SeedSequence(seed)``, one per
kind of draw (:func:`~planck_bayes.simulation.truth.seeds`), so the same
seed gives the same bytes.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import astropy.units as u
import numpy as np
from astropy.table import Table
from astropy.time import Time

from planck_bayes.detections.transits import find_transits, transit_labels
from planck_bayes.errors import InputError
from planck_bayes.mission import ephemeris as _eph
from planck_bayes.mission.attitude import read_attitude
from planck_bayes.config import Config
from planck_bayes.mission.focalplane import FocalPlane
from planck_bayes.mission.focalplane_io import focal_plane_of
from planck_bayes.mission.orbit import observer_of
from planck_bayes.mission.rings import (MJD_TO_JD, RingTable, crossing_epochs, mission_days,
                                        planet_geometry, planets_at_epochs)
from planck_bayes.mission.scanning import get_law
from planck_bayes.model.clock import MissionClock
from planck_bayes.model.drift import DriftModel, calibration_at
from planck_bayes.model.geometry import lonlat_to_vector, transit, vector_to_lonlat
from planck_bayes.model.beams import detection_response
from planck_bayes.model.perturbations import nutation_tilt, report_spin_axis
from planck_bayes.model.photometry import brightness_temperature, disc_beam_response, phase_error, ring_noise
from planck_bayes.simulation.storage import DETECTION_COLUMNS, Simulation, read_simulation
from planck_bayes.simulation.truth import Truth, beam_stream, make_truth, noise_streams, seeds, true_beams
from planck_bayes.units import ARCSEC, DEG, FWHM_TO_SIGMA

__all__ = [
    "MissionGeometry",
    "mission_geometry",
    "uniform_ring_epochs",
    "ar1_series",
    "PreparedMission",
    "prepare",
    "simulate",
    # importable from here too (their homes: truth.py, storage.py, detections/transits.py)
    "Truth",
    "make_truth",
    "Simulation",
    "read_simulation",
    "DETECTION_COLUMNS",
    "find_transits",
    "transit_labels",
]

# Candidates below this true SNR cannot reach snr_min: it would take a
# fluctuation of more than 10 sigma of the amplitude noise.
_SNR_MARGIN = 10.0
# A (ring, planet) pair is examined when the planet is within this angle
# of the FRP's scan circle (focal plane ~5 deg plus beams).
_COARSE_BAND = 8.0 * DEG


@dataclass(frozen=True)
class MissionGeometry:
    """Everything about a mission that does not depend on the noise.

    Attributes
    ----------
    config : Config
    focal_plane : FocalPlane
    rings : ndarray of int, shape (n_rings,)
    jd_tdb : ndarray, shape (n_rings,)
        Mid-ring epochs (TDB Julian dates).
    spin_axis : ndarray, shape (n_rings, 3)
        Nominal (true) spin axis, ecliptic unit vectors.
    planets : tuple of str
    planet_vectors : ndarray, shape (n_planets, n_rings, 3)
        Apparent planet directions at mid-ring.
    planet_radius : ndarray, shape (n_planets, n_rings) [rad]
        Angular radius of each planet's disc.
    """

    config: Config
    focal_plane: FocalPlane
    rings: np.ndarray
    jd_tdb: np.ndarray
    spin_axis: np.ndarray
    planets: tuple
    planet_vectors: np.ndarray
    planet_radius: np.ndarray

    @property
    def ring_max(self) -> int:
        """The last ring number."""
        return int(self.rings[-1])

    @cached_property
    def days(self) -> np.ndarray:
        """Mid-ring epochs [days of TT from ``mission.start``:
        :func:`~planck_bayes.mission.rings.mission_days`], shape (n_rings,)."""
        return mission_days(self.jd_tdb, self.config.start_time)

    @cached_property
    def clock(self) -> MissionClock:
        """The drift's time: the first and last ring epochs (:mod:`planck_bayes.model.clock`)."""
        return MissionClock(float(self.days[0]), float(self.days[-1]))

    @property
    def boresight(self) -> float:
        return self.config.mission.boresight_deg * DEG


def uniform_ring_epochs(config: Config) -> np.ndarray:
    """Mid-ring epochs of regular rings: ``start + (k + 1/2) ring_hours``.

    Returns
    -------
    jd_tdb : ndarray, shape (n_rings,)
        TDB Julian dates.
    """
    m = config.mission
    rings = np.arange(m.n_rings)
    return _eph.to_jd_tdb(config.start_time + (rings + 0.5) * m.ring_hours * u.hour)


def _ring_epochs(config: Config, ring_epochs) -> np.ndarray:
    """``ring_epochs`` (astropy Time or TDB Julian dates) checked, as JD TDB."""
    if ring_epochs is None:
        return uniform_ring_epochs(config)
    jd = _eph.to_jd_tdb(ring_epochs) if isinstance(ring_epochs, Time) else ring_epochs
    jd = np.asarray(jd, dtype=float)
    n = config.mission.n_rings
    if jd.shape != (n,):
        raise InputError("ring_epochs", f"shape {jd.shape}", f"must have mission.n_rings = {n} entries")
    table = RingTable(ring=np.arange(n), jd_tdb=jd, spin_lon=np.zeros(n), spin_lat=np.zeros(n))
    table.validate(source="ring_epochs")
    return jd


def mission_geometry(config: Config, *, focal_plane: FocalPlane | None = None,
                     ring_epochs=None, planets=None) -> MissionGeometry:
    """Ephemeris, scanning law and focal plane of a mission.

    Parameters
    ----------
    config : Config
    focal_plane : FocalPlane, optional
        Default: the configuration's (:func:`~planck_bayes.mission.focalplane_io.focal_plane_of`).
    ring_epochs : astropy.time.Time or array_like, shape (n_rings,), optional
        Mid-ring epochs (a Time, or TDB Julian dates), strictly
        increasing: irregular pointing periods. Default: one ring per
        ``mission.ring_hours`` from ``mission.start``. The scanning law
        still steps the spin axis once per ring, and ``lambda0`` is the
        anti-Sun longitude at ``mission.start``. Not with an attitude
        table, which gives the epochs and the axes (the first
        ``mission.n_rings`` of its periods).
    planets : PlanetGeometry, optional
        The mission's planets already computed at these ring epochs (e.g.
        a slice of one computed for many missions,
        :mod:`planck_bayes.studies.forecast`); default: computed here.

    Raises
    ------
    InputError
        Unknown planet, detector or strategy; dates outside DE421; ring
        epochs of the wrong length, not finite or not increasing.
    """
    m = config.mission
    fp = focal_plane_of(config) if focal_plane is None else focal_plane
    rings = np.arange(m.n_rings)
    observer = observer_of(config)
    if config.attitude.file:  # the pointing periods and their axes from the attitude table
        if ring_epochs is not None:
            raise InputError("ring_epochs", "given", "the attitude table gives the ring epochs")
        attitude = read_attitude(config.attitude.file,
                                 time_scale=config.attitude.time_scale).head(m.n_rings)
        jd_tdb, lon, lat = attitude.mid_jd_tdb, attitude.spin_lon, attitude.spin_lat
    else:
        jd_tdb = _ring_epochs(config, ring_epochs)
        lambda0 = (float(_eph.sun_longitude(config.start_time, observer=observer)) + 180.0) * DEG
        s = config.scanning
        law = get_law(m.strategy, theta_arcmin=s.theta_arcmin, amplitude_deg=s.amplitude_deg,
                      n_s=s.n_s, n_p=s.n_p)
        lon, lat = law.spin_axis(rings, lambda0)
    if planets is None:
        planets = planet_geometry(m.planets, jd_tdb, aberration=m.aberration, observer=observer)
    elif planets.vectors.shape[1] != len(jd_tdb):
        raise InputError("planets", f"{planets.vectors.shape[1]} epochs",
                         f"must have mission.n_rings = {len(jd_tdb)} epochs")
    return MissionGeometry(
        config=config, focal_plane=fp, rings=rings, jd_tdb=jd_tdb,
        spin_axis=lonlat_to_vector(lon, lat), planets=planets.planets,
        planet_vectors=planets.vectors, planet_radius=planets.radius,
    )


@dataclass(frozen=True)
class PreparedMission:
    """What a Monte Carlo shares between realisations: the geometry, the
    truth's deterministic part and the (ring, detector, planet) candidates.

    Build it with :func:`prepare`."""

    config: Config
    geometry: MissionGeometry
    truth: Truth
    candidates: dict


def prepare(config: Config, *, truth: Truth | None = None, ring_epochs=None,
            geometry: MissionGeometry | None = None) -> PreparedMission:
    """Geometry, truth and candidate crossings of ``config``, noise apart.

    Parameters
    ----------
    config : Config
    truth : Truth, optional
        Overrides the truth built from ``config.truth`` (and its seed).
    ring_epochs : astropy.time.Time or array_like, shape (n_rings,), optional
        Explicit mid-ring epochs (see :func:`mission_geometry`).
    geometry : MissionGeometry, optional
        :func:`mission_geometry` of ``config``, already built (the truth
        differs between realisations, the geometry does not); the
        candidates are searched again for ``truth``.
    """
    geo = mission_geometry(config, ring_epochs=ring_epochs) if geometry is None else geometry
    truth = make_truth(config, geo.focal_plane) if truth is None else truth
    cand = _candidates(geo, truth, config.noise.snr_min - _SNR_MARGIN)
    return PreparedMission(config=config, geometry=geo, truth=truth, candidates=cand)


def simulate(config: Config, *, prepared: PreparedMission | None = None,
             noise_seed=None, ring_epochs=None, noise_free: bool = False) -> Simulation:
    """Simulate the detection list of a mission.

    Parameters
    ----------
    config : Config
        The mission, noise and truth; ``config.seed`` seeds every draw.
    prepared : PreparedMission, optional
        :func:`prepare` of ``config``, shared by Monte Carlo realisations.
    noise_seed : int or numpy.random.SeedSequence, optional
        Seeds the noise (star tracker, nutation, amplitudes, phases)
        instead of ``config.seed``; the truth stays that of
        ``config.seed``. Monte Carlo realisations pass children of
        ``SeedSequence.spawn``.
    ring_epochs : astropy.time.Time or array_like, shape (n_rings,), optional
        Explicit mid-ring epochs (irregular pointing periods; see
        :func:`mission_geometry`), when ``prepared`` is not given.
    noise_free : bool
        Switch the noise draws off: no star-tracker error, no nutation
        tilt, amplitudes and phases at their model values. The detection
        errors are still those the noise would have (from the noise-free
        SNR), and so is the selection (noise-free SNR >= ``snr_min``): the
        list at which the Fisher information is evaluated
        (:mod:`planck_bayes.studies.forecast`). The truth then records zero
        star-tracker errors and NaN nutation phases.

    Returns
    -------
    Simulation
    """
    prep = prepare(config, ring_epochs=ring_epochs) if prepared is None else prepared
    geo = prep.geometry
    fp = geo.focal_plane
    truth = prep.truth
    noise = config.noise
    _, rng_st, rng_nut, rng_det = seeds(config.seed if noise_seed is None else noise_seed)
    n_rings = len(geo.rings)

    # ring-level errors, drawn for every ring whatever is detected
    star_tracker = rng_st.standard_normal((n_rings, 2)) * noise.star_tracker_arcsec * ARCSEC
    nutation_phase = rng_nut.uniform(0.0, 2.0 * np.pi, n_rings)
    rng_ar1, rng_gain = noise_streams(config.seed if noise_seed is None else noise_seed)
    if noise.star_tracker_corr_arcsec > 0:  # drawn only when on: the default draws stay as they were
        star_tracker = star_tracker + ar1_series(
            rng_ar1.standard_normal((n_rings, 2)), np.exp(-1.0 / noise.star_tracker_corr_rings),
        ) * noise.star_tracker_corr_arcsec * ARCSEC
    if noise_free:
        star_tracker = np.zeros_like(star_tracker)
        nutation_phase = np.full(n_rings, np.nan)
    beams = None
    if not config.beams.is_default:
        beams = true_beams(config, fp, beam_stream(config.seed if noise_seed is None else noise_seed))
    truth = Truth(truth.calibration, truth.detectors, truth.dx, truth.dy, star_tracker, nutation_phase,
                  beams, truth.drift)

    cand = prep.candidates
    ring, det, ip = cand["ring"], cand["det"], cand["planet"]
    s = geo.spin_axis[ring]
    q = geo.planet_vectors[ip, ring]
    psi_ref, d_alpha, rho = calibration_at(truth.calibration, truth.drift, _drift_model(geo),
                                           geo.days[ring], geo.clock)
    x = fp.x[det] + truth.dx[det]
    y = fp.y[det] + truth.dy[det]
    kwargs = dict(boresight=geo.boresight + d_alpha, roll=rho)
    # nutation: tilt the body by A towards phase psi_FRP + phi_ring
    radius = geo.planet_radius[ip, ring]
    if noise.planet_at_crossing:
        # the planet at the crossing time of the noise-free phase (the
        # nutation moves it by arcsec: 1e-6 of a circle)
        phase0, _ = transit(s, q, x, y, psi_ref=psi_ref, **kwargs)
        q, _, radius = planets_at_epochs(
            geo.planets, ip, crossing_epochs(geo.jd_tdb[ring], phase0, noise.spin_rpm),
            aberration=config.mission.aberration,
            observer=observer_of(config))
    if noise.nutation_arcsec > 0 and not noise_free:
        frp_phase, _ = transit(s, q, x, y, **kwargs)
        amp = noise.nutation_arcsec * ARCSEC
        phi = nutation_phase[ring]
        q = nutation_tilt(s, q, frp_phase, amp * np.cos(phi), amp * np.sin(phi))
    phase, eta = transit(s, q, x, y, psi_ref=psi_ref, **kwargs)

    sigma_b = fp.sigma_beam[det]
    alpha_d = geo.boresight + d_alpha + y  # opening angle for the scan speed (first order)
    t_b = np.empty(len(ring))
    table = config.brightness_table()
    for k, planet in enumerate(geo.planets):
        sel = ip == k
        t_b[sel] = brightness_temperature(planet, fp.channel_ghz[det[sel]], table)
    if beams is None:
        signal = disc_beam_response(eta, radius, sigma_b, t_b)
    else:
        dphase, signal = detection_response(
            eta, radius, t_b, sigma=beams.fwhm[det] * FWHM_TO_SIGMA,
            ellipticity=beams.ellipticity[det], angle=beams.angle[det], tau=beams.tau_bol[det],
            opening_angle=alpha_d, spin_rpm=noise.spin_rpm, a_sat=beams.a_sat[det])
        phase = phase + dphase
    sigma_a = ring_noise(fp.net_k_sqrt_s[det], fp.fwhm[det], alpha_d,
                         n_circles=noise.n_circles, spin_rpm=noise.spin_rpm)
    z = rng_det.standard_normal((len(ring), 2))
    if noise_free:
        z = np.zeros_like(z)
    amplitude = signal + sigma_a * z[:, 0]
    snr = amplitude / sigma_a
    sigma_phase = phase_error(np.maximum(snr, 1e-300), sigma_b, sigma_nu=noise.sigma_nu_arcsec * ARCSEC,
                              coefficient=noise.phase_coefficient) / np.sin(alpha_d)
    phase_obs = np.mod(phase + sigma_phase * z[:, 1], 2.0 * np.pi)
    if noise.gain_drift_percent > 0 and not noise_free:
        # a calibration error: the reported amplitude (and SNR) only, not
        # the phase's precision
        amplitude = amplitude * (1.0 + _gain_drift(rng_gain, noise, ring, ip, n_rings, geo.days))
        snr = amplitude / sigma_a
    keep = snr >= noise.snr_min

    det_table = Table()
    det_table["ring"] = ring[keep].astype(np.int32)
    det_table["mjd_tdb"] = geo.jd_tdb[ring[keep]] - MJD_TO_JD
    det_table["detector"] = np.asarray(fp.names)[det[keep]]
    det_table["channel_ghz"] = fp.channel_ghz[det[keep]].astype(np.int32)
    det_table["planet"] = np.asarray(geo.planets)[ip[keep]]
    det_table["phase_deg"] = phase_obs[keep] / DEG
    det_table["phase_err_arcsec"] = sigma_phase[keep] / ARCSEC
    det_table["amplitude_k"] = amplitude[keep]
    det_table["amplitude_err_k"] = sigma_a[keep]
    det_table["snr"] = snr[keep]
    for name, unit in (("phase_deg", "deg"), ("phase_err_arcsec", "arcsec"),
                       ("amplitude_k", "K"), ("amplitude_err_k", "K"), ("mjd_tdb", "d")):
        det_table[name].unit = unit

    lon, lat = vector_to_lonlat(geo.spin_axis)
    reported = report_spin_axis(lon, lat, star_tracker)
    ring_table = RingTable(geo.rings, geo.jd_tdb, *reported).to_table()
    return Simulation(detections=det_table, rings=ring_table, truth=truth, config=config)


def _drift_model(geo: MissionGeometry) -> DriftModel:
    """The mission's drift model (evaluated on ``geo.clock``)."""
    c = geo.config
    return DriftModel.from_config(c.drift, c.mission, mission_days=c.drift_span_days)


def ar1_series(z, rho):
    """A stationary unit-variance AR(1) series from white draws.

    ``x_0 = z_0``, ``x_k = rho x_{k-1} + sqrt(1 - rho^2) z_k``.

    Parameters
    ----------
    z : ndarray, shape (n, ...)
        Standard normal draws.
    rho : float
        Correlation between consecutive terms, in [0, 1).

    Returns
    -------
    ndarray, shape of ``z``
    """
    z = np.asarray(z, dtype=float)
    x = np.empty_like(z)
    x[0] = z[0]
    scale = np.sqrt(1.0 - rho**2)
    for k in range(1, len(z)):  # 11000 rings: a few ms
        x[k] = rho * x[k - 1] + scale * z[k]
    return x


def _gain_drift(rng, noise, ring, planet, n_rings, days) -> np.ndarray:
    """Each candidate's fractional gain error: per ring, per transit (the
    planet's consecutive rings, as :func:`transit_labels` groups them by
    their epochs ``days[ring]``) or per detection."""
    sd = noise.gain_drift_percent / 100.0
    if noise.gain_drift_per == "ring":
        return sd * rng.standard_normal(n_rings)[ring]
    if noise.gain_drift_per == "detection":
        return sd * rng.standard_normal(len(ring))
    labels = transit_labels(days[ring], planet.astype(str))
    return sd * rng.standard_normal(labels.max() + 1 if len(labels) else 0)[labels]


def _candidates(geo: MissionGeometry, truth: Truth, snr_floor: float) -> dict:
    """(ring, detector, planet) triples that may give a detection.

    First the (ring, planet) pairs with the planet within
    ``_COARSE_BAND`` of the FRP's scan circle, then, for every detector,
    the exact noise-free SNR; the triples with SNR above ``snr_floor`` are
    returned, sorted by planet, ring and detector.
    """
    fp = geo.focal_plane
    cos_a = np.einsum("prk,rk->pr", geo.planet_vectors, geo.spin_axis)
    alpha_p = np.arccos(np.clip(cos_a, -1.0, 1.0))
    ip, ring = np.nonzero(np.abs(alpha_p - geo.boresight) < _COARSE_BAND)
    n_det = len(fp)
    ip = np.repeat(ip, n_det)
    ring = np.repeat(ring, n_det)
    det = np.tile(np.arange(n_det), len(ring) // max(n_det, 1))
    s = geo.spin_axis[ring]
    q = geo.planet_vectors[ip, ring]
    _, d_alpha, rho = calibration_at(truth.calibration, truth.drift, _drift_model(geo),
                                     geo.days[ring], geo.clock)
    x = fp.x[det] + truth.dx[det]
    y = fp.y[det] + truth.dy[det]
    _, eta = transit(s, q, x, y, boresight=geo.boresight + d_alpha, roll=rho)
    # loose bound on |eta| first (nutation and star tracker move eta by
    # arcsec; the floor is 10 sigma below the threshold)
    t_b = np.zeros(len(ring))
    table = geo.config.brightness_table()
    for k, planet in enumerate(geo.planets):
        sel = ip == k
        t_b[sel] = brightness_temperature(planet, fp.channel_ghz[det[sel]], table)
    sigma_b = fp.sigma_beam[det]
    beams = geo.config.beams
    if not beams.is_default:
        # an upper bound over the true beams (5 sigma of their scatter):
        # widest cross-scan profile, narrowest beam's peak
        scatter = 5.0 * beams.fwhm_scatter_percent / 100.0
        if scatter >= 1.0:
            raise InputError("beams.fwhm_scatter_percent", beams.fwhm_scatter_percent,
                             "must be below 20 (5 sigma below a zero FWHM)")
        e_max = fp.ellipticity[det] if beams.model == "elliptical" else np.ones(len(det))
        for c, e in beams.ellipticity if beams.model == "elliptical" else ():
            e_max = np.where(fp.channel_ghz[det] == c, e, e_max)
        e_max = e_max + 5.0 * beams.ellipticity_scatter
        wide = sigma_b * (1.0 + scatter) * np.sqrt(e_max)
        narrow = sigma_b * (1.0 - scatter)
        signal = disc_beam_response(np.abs(eta) - 10 * ARCSEC, geo.planet_radius[ip, ring],
                                    wide, t_b) * (wide / narrow) ** 2
    sigma_a = ring_noise(fp.net_k_sqrt_s[det], fp.fwhm[det], geo.boresight + y,
                         n_circles=geo.config.noise.n_circles, spin_rpm=geo.config.noise.spin_rpm)
    if not beams.is_default:
        keep = signal / sigma_a > snr_floor
        return {"ring": ring[keep], "det": det[keep], "planet": ip[keep]}
    # a cheap upper bound first, S(e) <= T_b R^2 / (2 s^2) exp(-(e - R)^2 / (2 s^2))
    # for e >= R (i0e <= 1; the quadrature obeys it too): the exact
    # response only where the bound passes the floor
    e = np.abs(np.abs(eta) - 10 * ARCSEC)
    radius = geo.planet_radius[ip, ring]
    bound = t_b * radius**2 / (2 * sigma_b**2) * np.exp(-np.maximum(e - radius, 0.0)**2
                                                           / (2 * sigma_b**2))
    keep = bound / sigma_a > snr_floor
    idx = np.flatnonzero(keep)
    signal = disc_beam_response(e[idx], radius[idx], sigma_b[idx], t_b[idx])
    keep[idx] = signal / sigma_a[idx] > snr_floor
    return {"ring": ring[keep], "det": det[keep], "planet": ip[keep]}
