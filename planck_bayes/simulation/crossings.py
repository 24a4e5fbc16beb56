"""The crossing simulator: every planet crossing of every detector on a
spinning, precessing scan, with the truth applied through the crossing
model and the noise added.

1. The search (:func:`find_crossings`). The attitude of the scan
   (:class:`~planck_bayes.mission.scanning.SpinningScan`, the anti-Sun line
   from the ephemeris) is sampled every ``step_s``; the detectors are taken
   in patches of neighbours, and where a patch's centre comes within
   reach of a planet (the band, the grid's half step and the patch's
   radius; the planets interpolated from an hourly ephemeris) each of its
   detectors' angular distance to it is taken on the grid, and each local minimum within ``band`` (plus the grid's half
   step) is a candidate pass. Each candidate is
   refined by Newton's method on the nominal pointing
   (:func:`~planck_bayes.model.crossing.closest_approach`), so the
   crossing's epoch is its nominal closest approach; there its attitude
   (:class:`~planck_bayes.model.local_attitude.PrecessingAttitude`) and the
   planet are taken as a crossing table's reader takes them
   (:func:`~planck_bayes.detections.crossings.scan_geometry`: the
   ephemeris at the epoch, the rates from 600 s either side). Passes whose nominal closest approach is
   farther than ``band`` are dropped.
2. The truth (:class:`CrossingTruth`: the six globals, a drift model's
   coefficients, the detectors' offsets) goes through the one crossing
   model (:func:`~planck_bayes.model.local_attitude.crossing_observables`),
   which gives the true crossing time and ordinate; the amplitude is
   :func:`~planck_bayes.model.photometry.disc_beam_response` at the true
   ordinate (circular Gaussian beams of the focal plane's FWHM).
3. The noise: the amplitude's, white, from the detector's NET and the
   time one pass spends on a beam-sized patch
   (:func:`~planck_bayes.model.photometry.ring_noise` with one circle);
   the time's, the paper's eq. (9) along the scan
   (:func:`~planck_bayes.model.photometry.phase_error`) turned into time by
   the scan speed. Crossings with an observed SNR below ``snr_min`` are
   dropped. Draws from a Generator seeded by ``seed``.

4. The attitude error (``sigma_attitude_arcsec`` > 0): each pass (one
   spin period) sees the planet with its attitude turned by a small
   rotation about each ecliptic axis, ``N(0, sigma_attitude)`` each,
   common to the pass's crossings
   (:class:`~planck_bayes.model.local_attitude.RotatedAttitude`); the
   crossing list carries the reconstructed attitude and the sd (as its
   ``sigma_star_tracker``). Drawn after the detections' noise, so the
   default draws do not change.
5. The correlated attitude error (``sigma_attitude_corr_arcsec`` > 0):
   a second rotation of each pass, about each ecliptic axis an AR(1)
   process over the passes of stationary sd ``sigma_attitude_corr_arcsec``
   and correlation ``exp(-|k - k'| T / tau)`` between passes ``k`` and
   ``k'`` (``T`` the spin period, ``tau = attitude_corr_hours``): an
   Ornstein-Uhlenbeck error (a star tracker's slow error, a thermal drift)
   held constant over each pass (:func:`attitude_errors`). It is drawn for
   every pass of the span, whether crossed or not, after the white error
   and only when on; the crossing list carries its sd and time
   (``sigma_attitude_corr``, ``attitude_corr_s``), which
   :class:`~planck_bayes.bayes.posterior.crossing_density.CrossingPosterior`
   marginalises with the same covariance.
6. The beams' widths (``fwhm_scatter_percent`` > 0): each detector's true
   FWHM is its table value times ``1 + N(0, fwhm_scatter_percent / 100)``
   (the ring simulator's scatter, docs/robustness.md), drawn after the
   attitude errors and only when on; the beams stay circular Gaussians. The amplitude is the true
   beam's; the errors (the time's eq. 9, the amplitude's noise) are the
   table beam's, as a pipeline reports them (the ring simulator's choice).
7. The nutation (``nutation_arcsec`` > 0): each pass's body tilted
   against its spin axis by ``nutation_arcsec`` towards a direction fixed
   in the spinning frame, its angle uniform in [0, 2 pi) and drawn per
   pass (:class:`~planck_bayes.model.local_attitude.TiltedAttitude`): the
   ring simulator's nutation (docs/geometry.md) on the passes, a wobble
   at the spin frequency that turns with the spin in the ecliptic. Drawn
   last, for every pass of the span, only when on; the crossing list
   carries its amplitude (``sigma_nutation``), which the posterior
   marginalises as the ring posterior does (two Gaussian components of
   variance ``A^2 / 2``, the fixed amplitude's fourth moments in the
   second-order columns).
"""

from __future__ import annotations

from dataclasses import dataclass

import astropy.units as u
import numpy as np

from planck_bayes.detections.crossings import CrossingList, scan_geometry
from planck_bayes.mission import ephemeris as _eph
from planck_bayes.mission.rings import mission_days
from planck_bayes.model.clock import MissionClock
from planck_bayes.model.crossing import closest_approach
from planck_bayes.model.drift import calibration_at
from planck_bayes.model.geometry import CalibrationParameters
from planck_bayes.model.local_attitude import RotatedAttitude, TiltedAttitude, crossing_observables
from planck_bayes.model.photometry import brightness_temperature, disc_beam_response, phase_error, ring_noise
from planck_bayes.model.quaternions import detector_rotation, multiply, rotate
from planck_bayes.simulation.simulator import ar1_series
from planck_bayes.units import ARCSEC, DEG, FWHM_TO_SIGMA

__all__ = ["CrossingTruth", "CrossingSimulation", "find_crossings", "simulate_crossings",
           "attitude_errors"]

_Z = np.array([0.0, 0.0, 1.0])
_DAY = 86400.0


@dataclass(frozen=True)
class CrossingTruth:
    """The true calibration of a crossing simulation.

    Attributes
    ----------
    calibration : CalibrationParameters
        The six globals [rad].
    dx, dy : ndarray, shape (n_det,) [rad]
        Each detector's offset from its nominal position.
    drift : DriftModel or None
        A non-linear drift model (None: the paper's linear drift).
    drift_extra : ndarray, shape (3, m) [rad], or None
        Its coefficients (rows psi_ref, alpha_frp, rho).
    """

    calibration: CalibrationParameters
    dx: np.ndarray
    dy: np.ndarray
    drift: object = None
    drift_extra: np.ndarray | None = None

    def at(self, day, clock):
        """``(psi_ref, d_alpha, rho)`` [rad] at epochs ``day`` [days]."""
        return calibration_at(self.calibration, self.drift_extra, self.drift, day, clock)


@dataclass(frozen=True)
class CrossingSimulation:
    """The crossing list a simulation gives, and its truth.

    Attributes
    ----------
    crossings : CrossingList
    truth : CrossingTruth
    true_time_s, true_eta : ndarray, shape (N,)
        The noise-free crossing times [s from each epoch] and ordinates [rad]
        (with the attitude errors).
    attitude_error : ndarray, shape (N, 3) [rad]
        Each crossing's pass's attitude error (rotation vector, ecliptic):
        the white and the correlated parts' sum.
    true_fwhm : ndarray, shape (n_det,) [rad], or None
        Each detector's true FWHM where it differs from the table's
        (``fwhm_scatter_percent``).
    nutation_tilt : ndarray, shape (N, 2) [rad], or None
        Each crossing's pass's body tilt (``TiltedAttitude``'s ``tilt``).
    """

    crossings: CrossingList
    truth: CrossingTruth
    true_time_s: np.ndarray
    true_eta: np.ndarray
    attitude_error: np.ndarray
    true_fwhm: np.ndarray | None = None
    nutation_tilt: np.ndarray | None = None


def _anti_sun(start, duration_s, observer):
    """Hourly anti-Sun longitudes [rad], unwrapped, and their times [s]."""
    t = np.arange(0.0, duration_s + 2 * 3600.0, 3600.0)
    lon = _eph.sun_longitude(start + t * u.s, observer=observer) * DEG + np.pi
    return t, np.unwrap(lon)


def _interp_rows(t, grid_t, rows):
    """Linear interpolation of ``rows`` (n_grid, k) at ``t`` (M,)."""
    return np.stack([np.interp(t, grid_t, rows[:, k]) for k in range(rows.shape[1])], axis=1)


def _planet_at(planets, jd1, jd2, *, aberration, observer):
    """Apparent unit vectors (P, N, 3) at two-part epochs (their sum to the
    ephemeris: 40 microseconds, 1e-7 arcsec of a planet's motion)."""
    vec, dist = _eph.apparent_vectors(planets, jd1 + jd2, aberration=aberration, observer=observer)
    return vec, dist


def _patches(focal_plane, los, size):
    """The detectors in patches of at most ``size`` neighbours (columns 4 deg
    wide in x, ordered in y): each patch's members, its centre (the mean
    line of sight, boresight frame) and its radius [rad] about it."""
    key = np.lexsort((focal_plane.y, np.floor(focal_plane.x / (4 * DEG))))
    out = []
    for a in range(0, len(key), int(size)):
        members = np.sort(key[a:a + int(size)])
        centre = np.mean(los[members], axis=0)
        centre /= np.linalg.norm(centre)
        radius = float(np.max(np.arccos(np.clip(los[members] @ centre, -1.0, 1.0))))
        out.append((members, centre, radius))
    return out


def find_crossings(scan, focal_plane, planets, *, start, duration_days, band=None, step_s=None,
                   aberration=True, observer=None, chunk_days=1.0, detector_chunk=128):
    """Every pass of every detector over every planet within ``band``.

    Parameters
    ----------
    scan : SpinningScan
        The scan, its time zero at ``start``.
    focal_plane : FocalPlane
    planets : sequence of str
    start : astropy.time.Time
        The scan's time zero (and the mission's start: the drift's days).
    duration_days : float
        The span searched [days], from ``start``.
    band : float [rad], optional
        The largest nominal closest approach kept (default three times the
        largest FWHM).
    step_s : float, optional
        The search grid's step [s] (default: the boresight moves half of
        ``band`` in a step).
    aberration, observer
        As :func:`~planck_bayes.mission.ephemeris.apparent_vectors`'s.
    chunk_days : float
        The grid is searched a chunk at a time [days]: memory bounded by
        the chunk.
    detector_chunk : int
        The detectors are searched in patches of at most this many
        neighbours, each where its centre is within reach of the planet
        (the band, the grid's half step, the patch's radius): memory
        bounded by the patch, time by the patch's reach.

    Returns
    -------
    dict
        ``det``, ``planet`` (N,) int; ``t_s`` (N,) the nominal closest
        approach [s from ``start``]; ``eta`` (N,) its ordinate [rad];
        ``attitude`` (PrecessingAttitude about ``t_s``); ``planet_track``
        (LinearPlanet); ``radius`` (N,) [rad]; ``epoch_jd`` (jd1, jd2), TDB.

    Raises
    ------
    ValueError
        A non-positive duration or step.
    """
    planets = tuple(str(p).lower() for p in planets)
    if not duration_days > 0:
        raise ValueError(f"duration_days must be positive, got {duration_days!r}")
    band = 3.0 * float(np.max(focal_plane.fwhm)) if band is None else float(band)
    speed = 2 * np.pi / scan.spin_period_s * np.sin(scan.boresight)
    step_s = 0.5 * band / speed if step_s is None else float(step_s)
    if not step_s > 0:
        raise ValueError(f"step_s must be positive, got {step_s!r}")
    duration_s = float(duration_days) * _DAY
    jd1, jd2 = _eph.to_jd_tdb(start, split=True)
    grid_t, grid_lon = _anti_sun(start, duration_s, observer)
    pv, _ = _planet_at(planets, np.full(len(grid_t), float(jd1)), float(jd2) + grid_t / _DAY,
                       aberration=aberration, observer=observer)
    det_rot = detector_rotation(focal_plane.x, focal_plane.y)  # (D, 4)
    patches = _patches(focal_plane, rotate(det_rot, _Z), detector_chunk)
    found = []  # (det, planet, t_grid)
    limit = band + speed * step_s
    chunk = float(chunk_days) * _DAY
    for a in np.arange(0.0, duration_s, chunk):
        t = np.arange(max(a - step_s, 0.0), min(a + chunk, duration_s) + step_s, step_s)
        q = scan.attitude(t, np.interp(t, grid_t, grid_lon))
        for ip in range(len(planets)):
            p = _interp_rows(t, grid_t, pv[ip])
            p /= np.linalg.norm(p, axis=1, keepdims=True)
            for members, centre, radius in patches:
                # a patch's detectors only where its centre is within reach of the planet
                near = np.arccos(np.clip(np.sum(rotate(q, centre) * p, axis=1), -1.0, 1.0))
                near = np.convolve(near < limit + radius, np.ones(3), mode="same") > 0
                idx = np.flatnonzero(near)  # and their neighbours
                if len(idx) < 3:
                    continue
                los = rotate(multiply(q[idx][None], det_rot[members][:, None]), _Z)  # (d, m, 3)
                d = np.arccos(np.clip(np.sum(los * p[idx], axis=-1), -1.0, 1.0))
                inner = (idx[1:-1] - idx[:-2] == 1) & (idx[2:] - idx[1:-1] == 1)
                mins = ((d[:, 1:-1] <= d[:, :-2]) & (d[:, 1:-1] < d[:, 2:])
                        & (d[:, 1:-1] < limit) & inner)
                k, j = np.nonzero(mins)
                tm = t[idx[j + 1]]
                sel = (tm >= a) & (tm < a + chunk)
                found += [(kk, ip, tt) for kk, tt in zip(members[k[sel]], tm[sel])]
    if not found:
        empty = np.zeros(0)
        return dict(det=np.zeros(0, np.int64), planet=np.zeros(0, np.int64), t_s=empty, eta=empty,
                    attitude=None, planet_track=None, radius=empty, epoch_jd=(empty, empty))
    det, ip, t_k = (np.array(v) for v in zip(*found))
    det, ip = det.astype(np.int64), ip.astype(np.int64)

    def local(t0, planet):
        epoch = (np.full(len(t0), float(jd1)), float(jd2) + t0 / _DAY)
        att, track, radius = scan_geometry(scan, planets, planet, epoch, start=start,
                                           aberration=aberration, observer=observer)
        return att, track, radius, epoch

    zero = np.zeros(len(t_k))
    x, y = focal_plane.x[det], focal_plane.y[det]
    att, track, _, _ = local(t_k, ip)
    cal = np.broadcast_to(np.array([0.0, 0.0, 0.0, 1.0]), (len(t_k), 4))
    # the candidates to 1e-9 rad (2e-4 arcsec), enough to tell the passes
    # apart and drop those beyond the band before the final Newton
    t_c, eta, _ = closest_approach(att, track, zero, x, y, cal, nominal_boresight=scan.boresight,
                                   tol_rad=1e-9)
    near = np.abs(eta) <= band
    det, ip, t_nom = det[near], ip[near], (t_k + t_c)[near]
    # one pass found twice (two grid minima): keep the first
    order = np.lexsort((t_nom, ip, det))
    det, ip, t_nom = det[order], ip[order], t_nom[order]
    same = (np.diff(det) == 0) & (np.diff(ip) == 0) & (np.diff(t_nom) < 0.25 * scan.spin_period_s)
    keep = np.concatenate([[True], ~same])
    det, ip, t_nom = det[keep], ip[keep], t_nom[keep]
    x, y = focal_plane.x[det], focal_plane.y[det]
    att, track, radius, epoch = local(t_nom, ip)
    cal = np.broadcast_to(np.array([0.0, 0.0, 0.0, 1.0]), (len(t_nom), 4))
    t_c, eta, _ = closest_approach(att, track, np.zeros(len(t_nom)), x, y, cal,
                                   nominal_boresight=scan.boresight)
    keep = np.abs(eta) <= band
    idx = np.flatnonzero(keep)
    return dict(det=det[idx], planet=ip[idx], t_s=t_nom[idx], eta=eta[idx],
                attitude=att.subset(idx), planet_track=track.subset(idx), radius=radius[idx],
                epoch_jd=(epoch[0][idx], epoch[1][idx]))


def attitude_errors(rng, passes, n_passes, *, sigma_white, sigma_corr=0.0, corr_passes=1.0):
    """Each pass's attitude error, a rotation vector about the ecliptic axes.

    Per axis, the white part ``N(0, sigma_white)`` independent between
    passes, plus the correlated part: a stationary AR(1) series over all
    ``n_passes`` passes of the span (:func:`~planck_bayes.simulation.simulator.ar1_series`)
    of sd ``sigma_corr``, its correlation ``exp(-|k - k'| / corr_passes)``
    between passes ``k`` and ``k'``. The white draws come first, from
    ``rng``, one row per pass in ``passes``' sorted order (the draws of the
    white model alone); the correlated ones after, only when
    ``sigma_corr > 0``.

    Parameters
    ----------
    rng : numpy.random.Generator
    passes : ndarray of int, shape (N,)
        Each crossing's pass, ``0 .. n_passes - 1``.
    n_passes : int
        The passes of the span.
    sigma_white, sigma_corr : float [rad]
    corr_passes : float
        The correlation time in passes (``tau / T``); > 0.

    Returns
    -------
    ndarray, shape (N, 3) [rad]
        Each crossing's pass's error.

    Raises
    ------
    ValueError
        A pass outside ``0 .. n_passes - 1``, a non-positive correlation time.
    """
    passes = np.asarray(passes, dtype=np.int64)
    error = np.zeros((len(passes), 3))
    if sigma_white > 0:
        ids, which = np.unique(passes, return_inverse=True)
        error += rng.standard_normal((len(ids), 3))[which] * sigma_white
    if sigma_corr > 0:
        if not corr_passes > 0:
            raise ValueError(f"the correlation time must be positive, got {corr_passes!r} passes")
        if len(passes) and (passes.min() < 0 or passes.max() >= n_passes):
            raise ValueError(f"passes must be in 0 .. {n_passes - 1}")
        series = ar1_series(rng.standard_normal((int(n_passes), 3)), np.exp(-1.0 / corr_passes))
        error += series[passes] * sigma_corr
    return error


def simulate_crossings(scan, focal_plane, truth: CrossingTruth, *, planets, start, duration_days,
                       seed, snr_min=5.0, sigma_nu_arcsec=0.0, phase_coefficient=1.7,
                       sigma_attitude_arcsec=0.0, sigma_attitude_corr_arcsec=0.0,
                       attitude_corr_hours=24.0, fwhm_scatter_percent=0.0, nutation_arcsec=0.0,
                       brightness_table=None, band=None, step_s=None,
                       aberration=True, observer=None, found=None,
                       noise_free=False) -> CrossingSimulation:
    """Simulate the crossing list of a spinning scan.

    Parameters
    ----------
    scan : SpinningScan
    focal_plane : FocalPlane
    truth : CrossingTruth
    planets : sequence of str
    start : astropy.time.Time
        The scan's time zero and the mission's start.
    duration_days : float
        The span [days]; the drift's clock runs from day 0 to this.
    seed : int or numpy.random.SeedSequence
        Seeds every draw.
    snr_min : float
        Crossings with a lower observed SNR are dropped.
    sigma_nu_arcsec, phase_coefficient : float
        Eq. (9)'s floor [arcsec] and coefficient.
    sigma_attitude_arcsec : float
        Each pass's attitude error about each ecliptic axis [arcsec] (0: none).
    sigma_attitude_corr_arcsec, attitude_corr_hours : float
        The correlated attitude error (module notes, 5): its stationary sd
        about each ecliptic axis [arcsec] (0: none) and its correlation
        time [h], > 0.
    fwhm_scatter_percent : float
        Each detector's true FWHM off its table value by this sd [%]
        (module notes, 6; 0: the table's).
    nutation_arcsec : float
        The nutation's amplitude [arcsec] (module notes, 7; 0: none).
    brightness_table : optional
        :func:`~planck_bayes.model.photometry.brightness_temperature`'s table.
    band, step_s, aberration, observer
        :func:`find_crossings`'s.
    found : dict, optional
        :func:`find_crossings`'s result for these arguments (the search
        does not depend on the truth or the noise).
    noise_free : bool
        The observed times and amplitudes are the true ones, and the
        attitude errors zero (their sd still the list's, for the
        posterior); the errors, and the SNR cut, from the noise-free SNR.
        The draws are made all the same.

    Returns
    -------
    CrossingSimulation

    Raises
    ------
    ValueError
        Offsets not one per detector, a negative attitude error or a
        non-positive correlation time, no crossing in the span.
    """
    if found is None:
        found = find_crossings(scan, focal_plane, planets, start=start,
                               duration_days=duration_days, band=band, step_s=step_s,
                               aberration=aberration, observer=observer)
    planets = tuple(str(p).lower() for p in planets)
    for name in ("dx", "dy"):
        if np.shape(getattr(truth, name)) != (len(focal_plane),):
            raise ValueError(f"truth.{name} has shape {np.shape(getattr(truth, name))}: one offset "
                             f"per detector of the focal plane ({len(focal_plane)}) [rad]")
    if not sigma_attitude_arcsec >= 0:
        raise ValueError(f"sigma_attitude_arcsec must be >= 0, got {sigma_attitude_arcsec!r}")
    if not sigma_attitude_corr_arcsec >= 0:
        raise ValueError(f"sigma_attitude_corr_arcsec must be >= 0, got "
                         f"{sigma_attitude_corr_arcsec!r}")
    if not attitude_corr_hours > 0:
        raise ValueError(f"attitude_corr_hours must be positive, got {attitude_corr_hours!r}")
    if not fwhm_scatter_percent >= 0:
        raise ValueError(f"fwhm_scatter_percent must be >= 0, got {fwhm_scatter_percent!r}")
    if not nutation_arcsec >= 0:
        raise ValueError(f"nutation_arcsec must be >= 0, got {nutation_arcsec!r}")
    rng = np.random.default_rng(seed)
    det, ip = found["det"], found["planet"]
    n = len(det)
    if n == 0:
        raise ValueError("no crossing in the span: a longer span, or planets the scan reaches")
    clock = MissionClock(0.0, float(duration_days))
    e1, e2 = found["epoch_jd"]
    day = mission_days(e1 + e2, start)
    psi_ref, d_alpha, rho = truth.at(day, clock)
    x = focal_plane.x[det] + np.asarray(truth.dx)[det]
    y = focal_plane.y[det] + np.asarray(truth.dy)[det]
    att, track = found["attitude"], found["planet_track"]
    passes = np.floor(found["t_s"] / scan.spin_period_s).astype(np.int64)
    z = rng.standard_normal((n, 2))
    n_passes = max(int(np.floor(float(duration_days) * _DAY / scan.spin_period_s)),
                   int(passes.max())) + 1
    error = attitude_errors(rng, passes, n_passes, sigma_white=sigma_attitude_arcsec * ARCSEC,
                            sigma_corr=sigma_attitude_corr_arcsec * ARCSEC,
                            corr_passes=attitude_corr_hours * 3600.0 / scan.spin_period_s)
    true_fwhm = None
    if fwhm_scatter_percent > 0:  # drawn last, only when on: the other draws stay as they were
        true_fwhm = focal_plane.fwhm * (1.0 + fwhm_scatter_percent / 100.0
                                        * rng.standard_normal(len(focal_plane)))
        if np.any(true_fwhm <= 0):
            raise ValueError(f"fwhm_scatter_percent {fwhm_scatter_percent!r} too large: a true "
                             "FWHM came out non-positive")
    tilt = np.zeros((n, 2))
    if nutation_arcsec > 0:  # drawn last, only when on
        angle = rng.uniform(0.0, 2 * np.pi, n_passes)[passes]
        tilt = nutation_arcsec * ARCSEC * np.stack([np.cos(angle), np.sin(angle)], axis=1)
    if noise_free:
        z[:], error[:], tilt[:] = 0.0, 0.0, 0.0
    true_att = RotatedAttitude(att, error)
    if nutation_arcsec > 0:
        true_att = TiltedAttitude(true_att, tilt)
    _, eta, t_true = crossing_observables(true_att, track, x, y, psi_ref, d_alpha, rho)
    t_b = np.empty(n)
    for k, planet in enumerate(planets):
        sel = ip == k
        t_b[sel] = brightness_temperature(planet, focal_plane.channel_ghz[det[sel]], brightness_table)
    sigma_b = focal_plane.fwhm[det] * FWHM_TO_SIGMA
    sigma_true = sigma_b if true_fwhm is None else true_fwhm[det] * FWHM_TO_SIGMA
    signal = disc_beam_response(eta, found["radius"], sigma_true, t_b)
    # the detector's opening angle from the spin axis: a detector across
    # the axis (LiteBIRD's MFT and HFT, y near -100 deg) has alpha_d < 0
    alpha_d = np.abs(scan.boresight + d_alpha + y)
    spin_rpm = 60.0 / scan.spin_period_s
    sigma_a = ring_noise(focal_plane.net_k_sqrt_s[det], focal_plane.fwhm[det], alpha_d,
                         n_circles=1.0, spin_rpm=spin_rpm)
    amp = signal + sigma_a * z[:, 0]
    snr = amp / sigma_a
    sigma_phase = phase_error(np.maximum(snr, 1e-300), sigma_b, sigma_nu=sigma_nu_arcsec * ARCSEC,
                              coefficient=phase_coefficient) / np.sin(alpha_d)
    sigma_t = sigma_phase / att.rate
    time_obs = t_true + sigma_t * z[:, 1]
    keep = np.flatnonzero(snr >= snr_min)
    crossings = CrossingList(
        ring=passes[keep], det=det[keep], planet=ip[keep], day=day[keep],
        attitude=att.subset(keep), planet_track=track.subset(keep),
        radius=found["radius"][keep], time_s=time_obs[keep], time_err_s=sigma_t[keep],
        amp=amp[keep], amp_err=sigma_a[keep], focal_plane=focal_plane, planets=planets,
        clock=clock, epoch_jd=(e1[keep], e2[keep]),
        sigma_star_tracker=float(sigma_attitude_arcsec) * ARCSEC,
        sigma_attitude_corr=float(sigma_attitude_corr_arcsec) * ARCSEC,
        attitude_corr_s=float(attitude_corr_hours) * 3600.0,
        sigma_nutation=float(nutation_arcsec) * ARCSEC)
    return CrossingSimulation(crossings, truth, t_true[keep], eta[keep], error[keep], true_fwhm,
                              tilt[keep])
