"""Time streams of a continuous scan from the crossing simulator's truth.

:func:`simulate_spinning_tod` writes one file of the package's layout
(docs/tod.md) holding, for every pass of
:func:`~planck_bayes.simulation.crossings.find_crossings`, each detector's
samples at ``rate_hz`` in a window of ``+- window_fwhm`` FWHM (along the
scan, at the spin's speed) about the pass, and the attitude as
reconstructed -- the scanning law's quaternions every ``attitude_step_s``,
over the pass and a quarter of a spin period either side, nothing between
the passes (the files are windows, not a mission).

The samples are the true instrument's: each sample's line of sight is the
scanning law's attitude (the crossing's
:class:`~planck_bayes.model.local_attitude.PrecessingAttitude`) turned by
the true calibration (:func:`~planck_bayes.model.crossing.calibration_rotation`
at the crossing's epoch, on the mission's clock) and the detector's true
position, its signal the planet's disc in the circular Gaussian beam
(:func:`~planck_bayes.model.photometry.disc_beam_response`, the planet
linear in time about the pass, as the crossing model holds it). The
attitude written carries no calibration. Slerp between its quaternions
differs from the law by 0.013 arcsec at 0.5 s (docs/crossings.md).

Noise, from a Generator seeded by ``seed``: white, per-sample sd ``NET
sqrt(rate)``; 1/f of PSD ``sigma^2 / rate (knee / f)^slope`` over each
contiguous stretch; a fraction of samples flagged (their value replaced by
a spurious 1e3 K); one-sample glitches, unflagged, of ``glitch_sigma``
white sd at ``glitch_rate_hz``. The truth's per-pass attitude errors are
not in the streams.
"""

from __future__ import annotations

import numpy as np

from planck_bayes.mission.rings import mission_days
from planck_bayes.model.crossing import calibration_rotation, detector_attitude
from planck_bayes.model.photometry import brightness_temperature, disc_beam_response
from planck_bayes.model.quaternions import rotate
from planck_bayes.tod.hdf5 import TodWriter
from planck_bayes.tod.simulate import _one_over_f
from planck_bayes.tod.streams import Epoch
from planck_bayes.units import DEG, FWHM_TO_SIGMA

__all__ = ["simulate_spinning_tod", "pass_signal"]

_Z = np.array([0.0, 0.0, 1.0])


def pass_signal(found, i, t, *, truth, clock, start, focal_plane, brightness_table=None):
    """The noise-free signal [K] of pass ``i`` of ``found`` at times ``t``
    (n,) [s from ``start``]."""
    d = int(found["det"][i])
    n = len(t)
    rep = np.full(n, i)
    att, track = found["attitude"].subset(rep), found["planet_track"].subset(rep)
    t_rel = np.asarray(t, float) - found["t_s"][i]
    e1, e2 = found["epoch_jd"]
    day = mission_days(np.array([e1[i] + e2[i]]), start)
    psi, d_alpha, rho = (np.full(n, float(np.ravel(v)[0])) for v in truth.at(day, clock))
    cal = calibration_rotation(psi, d_alpha, rho, nominal_boresight=att.boresight)
    x = np.full(n, focal_plane.x[d] + truth.dx[d])
    y = np.full(n, focal_plane.y[d] + truth.dy[d])
    los = rotate(detector_attitude(att(t_rel), cal, x, y), _Z)
    dist = np.arccos(np.clip(np.sum(los * track(t_rel), axis=1), -1.0, 1.0))
    planet = str(found["planets"][found["planet"][i]]) if "planets" in found else None
    t_b = brightness_temperature(planet, focal_plane.channel_ghz[d], brightness_table)
    return disc_beam_response(dist, found["radius"][i], focal_plane.fwhm[d] * FWHM_TO_SIGMA, t_b)


def _runs(k):
    """Start and stop (exclusive) positions of the consecutive runs of sorted ints ``k``."""
    cut = np.flatnonzero(np.diff(k) != 1) + 1
    return np.concatenate([[0], cut]), np.concatenate([cut, [len(k)]])


def simulate_spinning_tod(path, found, scan, *, truth, clock, start, focal_plane, planets, rate_hz,
                          seed, window_fwhm=6.0, attitude_step_s=0.5, white_noise=True,
                          knee_hz=0.0, slope=1.0, flagged_fraction=0.0, glitch_rate_hz=0.0,
                          glitch_sigma=30.0, attitude_gap=None, brightness_table=None):
    """Write the time streams of the passes ``found`` (module notes).

    Parameters
    ----------
    path : path-like
        The HDF5 file to write.
    found : dict
        :func:`~planck_bayes.simulation.crossings.find_crossings`' result.
    scan : SpinningScan
        The scan (its time zero ``start``).
    truth : CrossingTruth
    clock : MissionClock
        The drift's clock (the crossing list's).
    start : astropy.time.Time
        The scan's time zero; the file's epoch is it in TDB (the time
        stamps TDB seconds, as the crossing simulator's epochs count them).
    focal_plane : FocalPlane
    planets : sequence of str
        ``found``'s planets.
    rate_hz : float
        Every detector's sampling rate [Hz].
    seed : int or SeedSequence
    window_fwhm : float
        Samples within this many FWHM of each pass (at the spin's speed).
    attitude_step_s : float
        Spacing of the attitude's quaternions [s].
    white_noise, knee_hz, slope, flagged_fraction, glitch_rate_hz, glitch_sigma
        The noise (module notes).
    attitude_gap : (float, float), optional
        An interval [s from ``start``] with no quaternion (a stream with a
        gap, for the detection step's refusal).

    Returns
    -------
    pathlib.Path
    """
    found = dict(found, planets=tuple(planets))
    rng = np.random.default_rng(seed)
    epoch = Epoch.from_time(start.tdb)
    speed = 2 * np.pi / scan.spin_period_s * np.sin(scan.boresight)
    quarter = 0.25 * scan.spin_period_s
    det = np.asarray(found["det"])
    half = window_fwhm * focal_plane.fwhm[det] / speed
    t_s = np.asarray(found["t_s"])
    # the attitude: knots on one grid, about every pass
    lo = np.floor((t_s - half - quarter) / attitude_step_s).astype(np.int64)
    hi = np.ceil((t_s + half + quarter) / attitude_step_s).astype(np.int64)
    knots = np.unique(np.concatenate([np.arange(a, b + 1) for a, b in zip(lo, hi)]))
    t_q = knots * attitude_step_s
    if attitude_gap is not None:
        t_q = t_q[(t_q <= attitude_gap[0]) | (t_q >= attitude_gap[1])]
    # the law's attitude at the knots: each knot from its nearest pass in
    # time (each pass's attitude is linearised about its own epoch)
    by_time = np.argsort(t_s, kind="stable")
    sorted_t = t_s[by_time]
    after = np.clip(np.searchsorted(sorted_t, t_q), 0, len(t_s) - 1)
    before = np.clip(after - 1, 0, len(t_s) - 1)
    near = by_time[np.where(np.abs(sorted_t[before] - t_q) < np.abs(sorted_t[after] - t_q),
                            before, after)]
    quat = found["attitude"].subset(near)(t_q - t_s[near])
    with TodWriter(path, epoch=epoch, boresight_deg=scan.boresight / DEG,
                   spin_rpm=60.0 / scan.spin_period_s) as writer:
        writer.append_attitude(t_q, quat)
        for d in np.unique(det):
            mine = np.flatnonzero(det == d)
            k0 = np.ceil((t_s[mine] - half[mine]) * rate_hz).astype(np.int64)
            k1 = np.floor((t_s[mine] + half[mine]) * rate_hz).astype(np.int64)
            k = np.unique(np.concatenate([np.arange(a, b + 1) for a, b in zip(k0, k1)]))
            t = k / rate_hz
            signal = np.zeros(len(k))
            for i in mine:
                sel = (t >= t_s[i] - half[i] - 1.0 / rate_hz) & (t <= t_s[i] + half[i] + 1.0 / rate_hz)
                signal[sel] += pass_signal(found, i, t[sel], truth=truth, clock=clock, start=start,
                                           focal_plane=focal_plane, brightness_table=brightness_table)
            sigma = float(focal_plane.net_k_sqrt_s[d]) * np.sqrt(rate_hz)
            if white_noise:
                signal += sigma * rng.standard_normal(len(k))
            if knee_hz > 0:
                for a, b in zip(*_runs(k)):
                    signal[a:b] += _one_over_f(rng, b - a, sigma, rate_hz, knee_hz, slope)
            flags = np.zeros(len(k), np.uint8)
            if flagged_fraction > 0:
                bad = rng.random(len(k)) < flagged_fraction
                flags[bad] = 1
                signal[bad] = 1e3
            if glitch_rate_hz > 0:
                hit = rng.random(len(k)) < glitch_rate_hz / rate_hz
                signal[hit] += glitch_sigma * sigma * rng.choice([-1.0, 1.0], hit.sum())
            writer.append(str(focal_plane.names[d]), t, signal, flags)
    return writer.path
