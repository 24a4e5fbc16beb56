"""Time streams from the package's own forward model: ``simulate --tod``.

For a mission configuration and its truth (the rings, truth and candidate
crossings that :func:`planck_bayes.simulation.simulator.prepare` and
:func:`~planck_bayes.simulation.simulator.simulate` make: nothing of the
geometry is repeated here), each (ring, detector, planet) candidate of
``simulate`` gets samples in a window about its crossing on every circle of
the ring, in the package's TOD layout (:mod:`planck_bayes.tod.hdf5`).

The model (docs/tod.md)
-----------------------
* Time: seconds from the mission's start in TDB (the file's epoch, a
  two-part JD). Ring ``i`` spans ``[t_start, t_stop)`` (``mission.ring_hours``
  about its mid epoch, or the attitude table's period); it holds
  ``n_c = floor(duration * f)`` circles (``f`` the spin rate), centred on
  the mid epoch: circle ``k`` starts at ``t_k = t_mid - n_c / (2 f) + k / f``
  with the FRP at geometric phase 0 (towards the north ecliptic pole), so
  the geometric phase is ``psi(t) = 2 pi f (t - t_0)`` -- the timing that
  :func:`~planck_bayes.mission.rings.crossing_epochs` assumes.
* Samples at ``t = n / rate`` (``n`` an integer: one clock for the whole
  mission), in windows of +- ``tod.window_fwhm`` beam FWHM along the scan
  about each circle's predicted crossing, clipped to the ring.
* The signal: the planet's uniform disc (radius from the ephemeris,
  brightness of Table 1 or ``[brightness]``) through the detector's
  circular Gaussian beam of the table's FWHM
  (:func:`~planck_bayes.model.photometry.disc_beam_response`) at the angle
  between the detector's TRUE line of sight at the sample's time and the
  planet's apparent direction at that time. The line of sight is
  :func:`~planck_bayes.model.geometry.detector_direction` of the true spin
  axis, ``psi(t)``, the boresight nominal + ``alpha_frp``, the roll
  ``rho`` and the detector's true offsets, tilted by the ring's nutation
  (as :func:`~planck_bayes.model.perturbations.nutation_tilt` tilts it in
  ``simulate``). The calibration is evaluated once per ring, at its mid
  epoch, as ``simulate`` does. The planet's direction and radius are
  Chebyshev interpolants of the ephemeris over the ring
  (:data:`PLANET_NODES` nodes).
* Noise (``[tod]``): white, sd ``NET * sqrt(rate)``; 1/f of two-sided PSD
  ``sd^2 / rate * (knee / f)^slope`` over each ring; a baseline (level and
  linear change over the ring); flagged samples (flags = 1, the signal
  pushed up by :data:`FLAG_SPIKE_SIGMA` sd); glitches (one-sample spikes,
  not flagged). Draws from :func:`~planck_bayes.simulation.truth.tod_stream`,
  one child per ring and detector, so the detection list ``simulate``
  writes is unchanged, and a ring's samples do not depend on the others.
* The attitude written is the attitude as reconstructed: the ring table's
  (reported) spin axis, the on-board phase ``psi(t) + psi_ref``, the
  nominal boresight, no roll; :data:`quaternions <planck_bayes.model.quaternions>`
  every ``tod.attitude_step_s`` over each ring (slerp between them is
  exact up to rounding: a constant rotation rate about a fixed axis).

Idealised: instantaneous samples (no integration over the sample, no
time constant), circular beams, no far sidelobes, the calibration constant
over a ring, no gain drift. ``[beams]`` other than the defaults and
``noise.gain_drift_percent > 0`` are refused.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.polynomial import chebyshev

from planck_bayes.errors import InputError
from planck_bayes.mission.attitude import read_attitude
from planck_bayes.config import Config
from planck_bayes.mission.orbit import observer_of
from planck_bayes.mission.rings import planet_geometry
from planck_bayes.model.drift import DriftModel, calibration_at
from planck_bayes.model.geometry import (detector_direction, lonlat_to_vector, rotate_small, spin_frame,
                                         transit)
from planck_bayes.model.photometry import brightness_temperature, disc_beam_response
from planck_bayes.model.quaternions import boresight_attitude
from planck_bayes.simulation.simulator import PreparedMission, prepare, simulate
from planck_bayes.simulation.storage import Simulation
from planck_bayes.simulation.truth import tod_stream
from planck_bayes.tod.hdf5 import TodWriter
from planck_bayes.tod.streams import Epoch
from planck_bayes.units import ARCSEC, DEG

__all__ = ["TodPlan", "check_tod_config", "plan_tod", "ring_samples", "ring_attitude", "planet_at",
           "stretches", "write_stretch", "simulate_tod", "FLAG_SPIKE_SIGMA", "PLANET_NODES",
           "RING_GUARD_S", "FILE_GAP_RINGS", "CHUNK", "UNITS"]

UNITS = "K_RJ"
#: Flagged samples are pushed up by this many white-noise sd (a reader that
#: ignores the flags sees them).
FLAG_SPIKE_SIGMA = 100.0
#: Chebyshev nodes of the planet's interpolant over a ring.
PLANET_NODES = 9
#: The last attitude quaternion of a ring and its last sample lie this far
#: before the ring's stop [s], so that slerp never spans two rings.
RING_GUARD_S = 1e-3
_SECONDS_PER_DAY = 86400.0
#: Runs of rings with candidate crossings closer than this many rings share a
#: file (one file per transit of the focal plane: its detector rows cross the
#: planet a few rings apart).
FILE_GAP_RINGS = 24
#: Samples per chunk of the files written: a window reads one or two chunks
#: (16384 samples, 0.3 MB), and a detector with few samples does not take a
#: large chunk on disk.
CHUNK = 16384


@dataclass(frozen=True)
class TodPlan:
    """What the time streams of a mission share (build it with :func:`plan_tod`).

    Attributes
    ----------
    config : Config
    prepared : PreparedMission
    simulation : Simulation
        The detection list ``simulate`` makes (its truth: star-tracker
        errors, nutation phases; its ring table: the reported axes).
    epoch : Epoch
        The mission's start, TDB: the origin of every time stamp.
    t_start, t_stop, t_mid : ndarray, shape (n_rings,) [s from the epoch]
    n_circles : ndarray of int, shape (n_rings,)
    reported_axis : ndarray, shape (n_rings, 3)
    psi_ref, d_alpha, rho : ndarray, shape (n_rings,) [rad]
        The true calibration on each ring.
    rate_hz : ndarray, shape (n_det,)
        Each detector's sampling rate.
    ring_seeds : list of numpy.random.SeedSequence, one per ring
    by_ring : dict
        Ring index -> indices into ``prepared.candidates``.
    """

    config: Config
    prepared: PreparedMission
    simulation: Simulation
    epoch: Epoch
    t_start: np.ndarray
    t_stop: np.ndarray
    t_mid: np.ndarray
    n_circles: np.ndarray
    reported_axis: np.ndarray
    psi_ref: np.ndarray
    d_alpha: np.ndarray
    rho: np.ndarray
    rate_hz: np.ndarray
    ring_seeds: list
    by_ring: dict

    @property
    def omega(self) -> float:
        """The spin rate [rad/s]."""
        return 2.0 * np.pi * self.config.noise.spin_rpm / 60.0


def check_tod_config(config: Config) -> None:
    """Refuse what the time-stream simulator does not model.

    Raises
    ------
    InputError
        ``[beams]`` not the defaults (extended beams), or a gain drift.
    """
    if not config.beams.is_default:
        raise InputError("beams", config.beams.model,
                         "simulate --tod models circular Gaussian beams of the table's FWHM only: "
                         "set [beams] to its defaults (extended beams are not simulated in time streams)")
    if config.noise.gain_drift_percent > 0:
        raise InputError("noise.gain_drift_percent", config.noise.gain_drift_percent,
                         "simulate --tod does not model a gain drift: set it to 0")


def _ring_bounds(config: Config, jd_mid) -> tuple[np.ndarray, np.ndarray]:
    """Start and stop of each ring, TDB Julian dates."""
    if config.attitude.file:
        att = read_attitude(config.attitude.file,
                            time_scale=config.attitude.time_scale).head(config.mission.n_rings)
        return np.asarray(att.start_jd_tdb, dtype=float), np.asarray(att.end_jd_tdb, dtype=float)
    half = config.mission.ring_hours / 48.0
    return jd_mid - half, jd_mid + half


def plan_tod(config: Config, *, prepared: PreparedMission | None = None,
             simulation: Simulation | None = None, noise_seed=None) -> TodPlan:
    """The shared part of a mission's time streams.

    Parameters
    ----------
    config : Config
    prepared : PreparedMission, optional
        :func:`~planck_bayes.simulation.simulator.prepare` of ``config``.
    simulation : Simulation, optional
        :func:`~planck_bayes.simulation.simulator.simulate` of it (its
        truth and ring table); made here when not given.
    noise_seed : int or SeedSequence, optional
        Seeds the streams' noise instead of ``config.seed``.

    Raises
    ------
    InputError
        Extended beams or a gain drift (:func:`check_tod_config`).
    """
    check_tod_config(config)
    prep = prepare(config) if prepared is None else prepared
    sim = simulate(config, prepared=prep) if simulation is None else simulation
    geo = prep.geometry
    fp = geo.focal_plane
    epoch = Epoch.from_time(config.start_time.tdb)

    def seconds(jd):
        return ((np.asarray(jd, dtype=float) - epoch.jd1) - epoch.jd2) * _SECONDS_PER_DAY

    jd0, jd1 = _ring_bounds(config, geo.jd_tdb)
    t_start, t_stop, t_mid = seconds(jd0), seconds(jd1), seconds(geo.jd_tdb)
    # rings that touch (within the 40 us of a float JD) share their boundary exactly
    touch = np.abs(t_start[1:] - t_stop[:-1]) < 1e-3
    shared = 0.5 * (t_start[1:] + t_stop[:-1])
    t_start[1:] = np.where(touch, shared, t_start[1:])
    t_stop[:-1] = np.where(touch, shared, t_stop[:-1])
    f = config.noise.spin_rpm / 60.0
    # a ring within 1 ms of n circles holds n (its boundaries move by microseconds)
    n_circles = np.maximum(np.floor((t_stop - t_start) * f + 1e-3 * f).astype(np.int64), 1)
    reported = lonlat_to_vector(np.asarray(sim.rings["spin_lon_deg"]) * DEG,
                                np.asarray(sim.rings["spin_lat_deg"]) * DEG)
    truth = prep.truth
    psi_ref, d_alpha, rho = calibration_at(truth.calibration, truth.drift,
                                           DriftModel.from_config(config.drift, config.mission),
                                           geo.days, geo.clock)
    rate = np.full(len(fp), config.tod.rate_hz) if config.tod.rate_hz > 0 else np.asarray(
        fp.f_samp_hz, dtype=float)
    cand = prep.candidates
    order = np.argsort(cand["ring"], kind="stable")
    rings_sorted = cand["ring"][order]
    starts = np.searchsorted(rings_sorted, np.unique(rings_sorted))
    by_ring = {int(r): order[a:b] for r, a, b in
               zip(np.unique(rings_sorted), starts, np.r_[starts[1:], len(order)])}
    seed = config.seed if noise_seed is None else noise_seed
    return TodPlan(config=config, prepared=prep, simulation=sim, epoch=epoch,
                   t_start=t_start, t_stop=t_stop, t_mid=t_mid, n_circles=n_circles,
                   reported_axis=reported, psi_ref=np.broadcast_to(psi_ref, t_mid.shape).copy(),
                   d_alpha=np.broadcast_to(d_alpha, t_mid.shape).copy(),
                   rho=np.broadcast_to(rho, t_mid.shape).copy(), rate_hz=rate,
                   ring_seeds=tod_stream(seed).spawn(len(t_mid)), by_ring=by_ring)


def _circle_zero(plan: TodPlan, i: int) -> float:
    """``t_0``: the start of ring ``i``'s first circle [s]."""
    f = plan.omega / (2.0 * np.pi)
    return float(plan.t_mid[i] - plan.n_circles[i] / (2.0 * f))


def ring_attitude(plan: TodPlan, i: int) -> tuple[np.ndarray, np.ndarray]:
    """The reconstructed attitude over ring ``i``.

    Returns
    -------
    t : ndarray, shape (m,) [s from the epoch]
        From the ring's start to :data:`RING_GUARD_S` before its stop,
        evenly spaced, at most ``tod.attitude_step_s`` apart.
    quat : ndarray, shape (m, 4)
        Boresight-to-ecliptic quaternions: reported axis, on-board phase
        ``psi(t) + psi_ref``, nominal boresight, no roll.
    """
    t0, t1 = float(plan.t_start[i]), float(plan.t_stop[i]) - RING_GUARD_S
    m = int(np.ceil((t1 - t0) / plan.config.tod.attitude_step_s))
    t = np.linspace(t0, t1, m + 1)
    phase = plan.omega * (t - _circle_zero(plan, i)) + plan.psi_ref[i]
    quat = boresight_attitude(np.broadcast_to(plan.reported_axis[i], (len(t), 3)), phase,
                              boresight=plan.prepared.geometry.boresight)
    return t, quat


def _planet_interpolants(plan: TodPlan, i: int, planets) -> dict:
    """Chebyshev coefficients of each planet's direction and radius over ring ``i``."""
    config = plan.config
    geo = plan.prepared.geometry
    t0, t1 = float(plan.t_start[i]) - 1.0, float(plan.t_stop[i]) + 1.0
    nodes = np.cos(np.pi * (np.arange(PLANET_NODES) + 0.5) / PLANET_NODES)  # on [-1, 1]
    t = 0.5 * (t0 + t1) + 0.5 * (t1 - t0) * nodes
    jd = plan.epoch.jd1 + (plan.epoch.jd2 + t / _SECONDS_PER_DAY)
    names = [geo.planets[k] for k in planets]
    pg = planet_geometry(names, jd, aberration=config.mission.aberration, observer=observer_of(config))
    out = {}
    for j, k in enumerate(planets):
        coef_v = chebyshev.chebfit(nodes, pg.vectors[j], PLANET_NODES - 1)
        coef_r = chebyshev.chebfit(nodes, pg.radius[j], PLANET_NODES - 1)
        out[int(k)] = (t0, t1, coef_v, coef_r)
    return out


def planet_at(interpolant, t) -> tuple[np.ndarray, np.ndarray]:
    """A planet's apparent direction (unit vectors, (n, 3)) and disc radius
    [rad] at times ``t`` [s] from its interpolant over a ring."""
    t0, t1, coef_v, coef_r = interpolant
    x = (2.0 * np.asarray(t, dtype=float) - (t0 + t1)) / (t1 - t0)
    v = chebyshev.chebval(x, coef_v).T
    return v / np.linalg.norm(v, axis=-1, keepdims=True), chebyshev.chebval(x, coef_r)


def _concatenated_ranges(lo, hi) -> np.ndarray:
    """Every integer of ``[lo[j], hi[j]]`` for all j, concatenated."""
    n = np.maximum(hi - lo + 1, 0)
    total = int(n.sum())
    first = np.repeat(lo, n)
    offset = np.arange(total) - np.repeat(np.cumsum(n) - n, n)
    return first + offset


def _one_over_f(rng, n, sigma, rate, knee, slope) -> np.ndarray:
    """A stretch of ``n`` samples of 1/f noise: two-sided PSD
    ``sigma^2 / rate * (knee / f)^slope`` (no mean: the zero frequency is 0)."""
    freq = np.fft.rfftfreq(n, d=1.0 / rate)
    amp = np.zeros(len(freq))
    amp[1:] = sigma * np.sqrt(0.5 * n * (knee / freq[1:]) ** slope)
    z = rng.standard_normal((len(freq), 2))
    spec = amp * (z[:, 0] + 1j * z[:, 1])
    if n % 2 == 0:  # the Nyquist term is real
        spec[-1] = amp[-1] * np.sqrt(2.0) * z[-1, 0]
    return np.fft.irfft(spec, n)


def ring_samples(plan: TodPlan, i: int) -> dict:
    """Every detector's samples on ring ``i``.

    Returns
    -------
    dict
        ``{detector: (t, signal, flags)}`` in focal-plane order: ``t``
        [s from the epoch] strictly increasing, ``signal`` [K_RJ] float64,
        ``flags`` uint8 (0 = good). Empty when the ring has no candidate.
    """
    idx = plan.by_ring.get(int(i))
    if idx is None:
        return {}
    config = plan.config
    tod = config.tod
    prep = plan.prepared
    geo, truth, cand = prep.geometry, prep.truth, prep.candidates
    fp = geo.focal_plane
    det, ip = cand["det"][idx], cand["planet"][idx]
    s = geo.spin_axis[i]
    boresight = geo.boresight + plan.d_alpha[i]
    rho = plan.rho[i]
    x_all, y_all = fp.x + truth.dx, fp.y + truth.dy
    q_mid = geo.planet_vectors[ip, i]
    phi, _ = transit(np.broadcast_to(s, q_mid.shape), q_mid, x_all[det], y_all[det],
                     boresight=boresight, roll=rho)  # the geometric phase of each crossing
    omega = plan.omega
    t0 = _circle_zero(plan, i)
    k = np.arange(plan.n_circles[i])
    t_cross = t0 + (k[None, :] * 2.0 * np.pi + phi[:, None]) / omega  # (n_cand, n_circles)
    speed = omega * np.sin(boresight + y_all[det])  # on the sky [rad/s]
    half = tod.window_fwhm * fp.fwhm[det] / speed
    lo_t, hi_t = float(plan.t_start[i]), float(plan.t_stop[i]) - RING_GUARD_S

    # the nutation: the body tilted towards phase psi(t) + phi_ring
    nut_phase = plan.simulation.truth.nutation_phase[i] if len(plan.simulation.truth.nutation_phase) else np.nan
    nut_amp = config.noise.nutation_arcsec * ARCSEC if np.isfinite(nut_phase) else 0.0
    e_n, e_t = spin_frame(s)
    planets = _planet_interpolants(plan, i, np.unique(ip))
    table = config.brightness_table()
    kinds = plan.ring_seeds[i].spawn(len(fp))

    out = {}
    for d in np.unique(det):
        mine = np.flatnonzero(det == d)
        rate = float(plan.rate_hz[d])
        lo = np.ceil(np.maximum(t_cross[mine] - half[mine, None], lo_t) * rate).astype(np.int64)
        hi = np.floor(np.minimum(t_cross[mine] + half[mine, None], hi_t) * rate).astype(np.int64)
        n = np.unique(_concatenated_ranges(lo.ravel(), hi.ravel()))
        if not len(n):
            continue
        t = n / rate
        psi = omega * (t - t0)
        los = detector_direction(s, x_all[d], y_all[d], boresight=boresight, roll=rho, frp_phase=psi)
        if nut_amp > 0:
            c, sn = np.cos(psi + nut_phase), np.sin(psi + nut_phase)
            towards = nut_amp * (c[:, None] * e_n + sn[:, None] * e_t)
            los = rotate_small(los, np.cross(s, towards))
        signal = np.zeros(len(t))
        sigma_b = fp.sigma_beam[d]
        for p in np.unique(ip[mine]):
            q, radius = planet_at(planets[int(p)], t)
            sep = np.arctan2(np.linalg.norm(np.cross(los, q), axis=-1), np.sum(los * q, axis=-1))
            t_b = brightness_temperature(geo.planets[p], fp.channel_ghz[d:d + 1], table)[0]
            signal += disc_beam_response(sep, radius, sigma_b, t_b)
        signal, flags = _add_noise(kinds[d], signal, t, n, rate, fp.net_k_sqrt_s[d], tod,
                                   t_mid=float(plan.t_mid[i]),
                                   duration=float(plan.t_stop[i] - plan.t_start[i]))
        out[str(fp.names[d])] = (t, signal, flags)
    return out


def _add_noise(seq, signal, t, n, rate, net, tod, *, t_mid, duration):
    """The ``[tod]`` noise on one detector's samples of one ring."""
    white, pink, base, flag, glitch = (np.random.default_rng(c) for c in seq.spawn(5))
    sigma = net * np.sqrt(rate)
    signal = signal.copy()
    if tod.white_noise:
        signal += sigma * white.standard_normal(len(t))
    if tod.knee_hz > 0:
        span = int(n[-1] - n[0] + 1)
        signal += _one_over_f(pink, span, sigma, rate, tod.knee_hz, tod.slope)[n - n[0]]
    if tod.baseline_k > 0:
        a = tod.baseline_k * base.standard_normal(2)
        signal += a[0] + a[1] * (t - t_mid) / duration
    flags = np.zeros(len(t), dtype=np.uint8)
    if tod.flagged_fraction > 0:
        bad = flag.uniform(size=len(t)) < tod.flagged_fraction
        flags[bad] = 1
        signal[bad] += FLAG_SPIKE_SIGMA * sigma
    if tod.glitch_rate_hz > 0:
        hit = glitch.uniform(size=len(t)) < tod.glitch_rate_hz / rate
        signal[hit] += tod.glitch_sigma * sigma
    return signal, flags


def stretches(plan: TodPlan) -> list[np.ndarray]:
    """The rings of each file, in time order: every ring from the first to
    the last of a run of rings holding candidate crossings with gaps of at
    most :data:`FILE_GAP_RINGS` rings -- a transit of the focal plane by one
    planet or more. The rings between hold the attitude only."""
    rings = np.array(sorted(plan.by_ring), dtype=np.int64)
    if not len(rings):
        return []
    cuts = np.flatnonzero(np.diff(rings) > FILE_GAP_RINGS) + 1
    return [np.arange(r[0], r[-1] + 1) for r in np.split(rings, cuts)]


def write_stretch(plan: TodPlan, rings, path, *, progress=None) -> Path:
    """Write the rings ``rings`` (indices, consecutive) to one TOD file.

    ``progress``: called with 1 after each ring.
    """
    config = plan.config
    geo = plan.prepared.geometry
    rings = np.asarray(rings, dtype=np.int64)
    with TodWriter(path, epoch=plan.epoch, units=UNITS, boresight_deg=config.mission.boresight_deg,
                   spin_rpm=config.noise.spin_rpm, chunk=CHUNK) as w:
        w.pointing_periods(geo.rings[rings], plan.t_start[rings], plan.t_stop[rings])
        for i in rings:
            w.append_attitude(*ring_attitude(plan, int(i)))
            for name, (t, signal, flags) in ring_samples(plan, int(i)).items():
                w.append(name, t, signal, flags)
            if progress is not None:
                progress(1)
    return Path(path)


def simulate_tod(config: Config, directory, *, prepared: PreparedMission | None = None,
                 simulation: Simulation | None = None, progress=None) -> list[Path]:
    """Write a mission's time streams: ``directory/tod_NNNN.h5``, one file per
    transit of the focal plane (:func:`stretches`), numbered in time order.

    Parameters
    ----------
    config : Config
    directory : path-like
    prepared, simulation : optional
        As for :func:`plan_tod` (pass the ``simulate`` whose detection
        list is written beside the files).
    progress : callable, optional
        Called with the number of rings done (1 at a time).

    Returns
    -------
    list of Path
        The files written.
    """
    plan = plan_tod(config, prepared=prepared, simulation=simulation)
    directory = Path(directory)
    return [write_stretch(plan, rings, directory / f"tod_{k:04d}.h5", progress=progress)
            for k, rings in enumerate(stretches(plan))]
