"""The detection step of a continuous scan: one detection per crossing.

A scan whose spin axis moves while it spins (LiteBIRD's: 0.05 rpm about an
axis precessing at 45 deg about the anti-Sun line) has no rings to bin, so
each pass of a detector over a planet is fitted on its own: its crossing
time and peak amplitude, the observables of the crossing model
(:mod:`planck_bayes.model.crossing`, docs/crossings.md). The output is the
crossing table :meth:`~planck_bayes.detections.crossings.CrossingList.from_table`
reads.

The steps, per source of time-ordered data (:class:`~planck_bayes.tod.streams.TodSource`):

1. **Which passes.** The scanning law of the configuration
   (:func:`~planck_bayes.mission.scanning.spinning_scan_of`, its time zero
   ``mission.start``) on a grid over the data's span, with the planets of
   the ephemeris: every local minimum of a detector's distance to a planet
   within ``BAND_FWHM`` of its beam (the search of
   :func:`~planck_bayes.simulation.crossings.find_crossings`). The law
   only chooses the passes to look at.
2. **The prediction**, on the attitude as reconstructed (the source's
   quaternions, slerped as litebird_sim does:
   :class:`~planck_bayes.model.local_attitude.StreamAttitude`): the
   closest approach of the detector's nominal line of sight (nominal
   position and calibration) to the planet, by Newton's method
   (:func:`~planck_bayes.model.crossing.closest_approach`), the planet
   linear in time about it (the ephemeris at the pass and 600 s either
   side). Kept: ``|eta|`` within ``BAND_FWHM`` FWHM and a predicted peak
   of at least ``snr_min / 3`` of the pass's amplitude noise; a fainter
   planet within a brighter one's window on the same detector is dropped
   as confused.
3. **The attitude must be known over a crossing**: an interval between
   two quaternions longer than ``GAP_FACTOR`` times the stream's typical
   interval (the smallest median over its first 600 s and over each
   quarter turn read about the passes) that meets the window ``+-
   window_fwhm`` FWHM of a pass is a gap; when the detector has unflagged
   samples there the source is refused
   (:class:`~planck_bayes.errors.InputError`), else the pass is not in
   the data (files of windows about the crossings have such gaps between
   them) and is counted as ``outside``.
4. **The fit** of the window's unflagged, finite samples. In the nominal
   detector frame the planet's track ``u(t)`` is known from the attitude
   and the ephemeris, and the true line of sight is a fixed direction
   ``k`` (the calibration and the detector's offset are one constant
   rotation of that frame). The model::

       s(t) = A B(angle(u(t), k(delta))) / B(|eta_nom|) + c0 + c1 (t - t_nom)

   ``B`` the planet's disc in the circular Gaussian beam of the focal
   plane's FWHM (:func:`~planck_bayes.model.photometry.disc_beam_response`),
   ``k(delta)`` the line of sight moved by ``delta`` along the track's
   direction at the predicted crossing, a line as the local baseline.
   Gauss-Newton in ``delta`` with ``A, c0, c1`` solved exactly at each
   step. The cross-scan position is not fitted (on one pass it is
   degenerate with ``A``): it stays nominal.
5. **Glitches**: samples more than 5 noise sd (and 1e-3 of the peak) from
   the model are dropped and the fit repeated, two rounds at most, then a
   last fit. A fit that moves more than one FWHM is refused as not
   converged.
6. **Noise and errors**: the per-sample sd is 1.4826 times the median
   absolute residual off the source (``|x| > ON_SOURCE_FWHM`` FWHM along
   the scan, at least 3 samples each side, else the pass is dropped),
   scaled for the line's two parameters; the errors of ``A`` and
   ``delta`` are the fit's covariance with that sd (the baseline's
   parameters fitted with them).
7. **The crossing's time**: the closest approach of the planet to the
   fitted line of sight (Newton on the stream again), its error the
   ``delta``'s over the planet's speed across the frame, with
   ``noise.sigma_nu_arcsec`` along the scan in quadrature (eq. 9's floor,
   as the ring detection's). Times are seconds from the source's two-part
   epoch until the table's astropy ``Time`` (TDB, two parts in ECSV): the
   microsecond is kept.

Approximations, bounded: the cross-scan position of the line of sight is
held nominal in turning ``delta`` into a time; with the track's curvature
``kappa`` in the detector's frame (about cot 50 deg per radian) an offset
``epsilon`` across the scan moves the time by ``(t_c - t_nom) epsilon
kappa``: 3e-4 of a shift of at most 0.1 s for an arcmin, 3e-5 s. The
profile's shape is the nominal ordinate's: for a disc of radius ``R`` in a
beam of sd ``sigma`` its width changes by order ``(R/sigma)^2 (eta/sigma)
(d_eta/sigma)``, below 1e-6 for Jupiter in a 30 arcmin beam.

Assumes: white noise over a window after the line (a 1/f knee well below
one over the window's duration), circular Gaussian beams of the table's
FWHM, one pass of a planet per window.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from astropy.table import Table
from astropy.time import Time, TimeDelta

import astropy.units as u

from planck_bayes.errors import InputError
from planck_bayes.mission import ephemeris as _eph
from planck_bayes.mission.orbit import observer_of
from planck_bayes.mission.scanning import spinning_scan_of
from planck_bayes.model.crossing import closest_approach
from planck_bayes.model.local_attitude import LinearPlanet, StreamAttitude
from planck_bayes.model.photometry import (brightness_temperature, disc_beam_response,
                                           interpolated_brightness_table, ring_noise)
from planck_bayes.model.quaternions import conjugate, detector_rotation, multiply, rotate
from planck_bayes.units import ARCSEC, DEG, FWHM_TO_SIGMA

__all__ = ["CrossingDetections", "detect_crossings", "write_crossings", "BAND_FWHM",
           "GAP_FACTOR", "ON_SOURCE_FWHM"]

BAND_FWHM = 3.0
"""Passes whose nominal closest approach is within this many FWHM are fitted."""
GAP_FACTOR = 4.0
"""An attitude interval longer than this times the stream's median is a gap."""
ON_SOURCE_FWHM = 3.0
"""Samples farther than this many FWHM along the scan are off the source."""
CLIP_SIGMA = 5.0
_RATE_STEP_S = 600.0
_Z = np.array([0.0, 0.0, 1.0])
_IDENTITY = np.array([0.0, 0.0, 0.0, 1.0])
_DAY = 86400.0


@dataclass
class CrossingDetections:
    """What :func:`detect_crossings` found.

    Attributes
    ----------
    table : astropy.table.Table
        One row per crossing: the columns of
        :data:`~planck_bayes.detections.crossings.CROSSING_COLUMNS`
        (``time`` a TDB ``Time``) and ``snr``, ``time_fit_err_s``,
        ``eta_nominal_arcsec``, ``chi2_red``, ``n_samples``,
        ``flagged_fraction``, ``noise_k``.
    counts : dict
        ``candidates`` (passes predicted), ``confused``, ``outside`` (the
        window not inside the data), ``empty``, ``no_baseline``,
        ``not_converged``, ``below_snr``.
    config : Config
    """

    table: Table
    counts: dict
    config: object = field(repr=False, default=None)


def _knots_gap(stream_t, t0, t1, typical):
    """The first attitude interval longer than ``GAP_FACTOR * typical`` that
    meets ``[t0, t1]``, as ``(a, b)``; None when there is none."""
    j0 = max(int(np.searchsorted(stream_t, t0, side="right")) - 1, 0)
    j1 = min(int(np.searchsorted(stream_t, t1, side="left")), len(stream_t) - 1)
    if j1 <= j0:
        return None
    dt = np.diff(stream_t[j0:j1 + 1])
    big = np.flatnonzero(dt > GAP_FACTOR * typical)
    if not len(big):
        return None
    k = j0 + int(big[0])
    return float(stream_t[k]), float(stream_t[k + 1])


def _law_passes(scan, fp, dets, planets, *, t0_law, t1_law, start, band, observer, aberration):
    """Every local minimum of a detector's distance to a planet within
    ``band`` on the scanning law, ``[t0_law, t1_law]`` [s from ``start``].

    Returns ``(det, planet, t_law)`` arrays (the grid's minima)."""
    speed = 2 * np.pi / scan.spin_period_s * np.sin(scan.boresight) + 2 * np.pi / scan.precession_period_s
    step = 0.5 * band / speed
    grid = np.arange(t0_law - 3600.0, t1_law + 2 * 3600.0, 3600.0)
    lon = np.unwrap(_eph.sun_longitude(start + grid * u.s, observer=observer) * DEG + np.pi)
    jd1, jd2 = _eph.to_jd_tdb(start, split=True)
    pv, _ = _eph.apparent_vectors(planets, (float(jd1) + float(jd2)) + grid / _DAY,
                                  aberration=aberration, observer=observer)
    rot = detector_rotation(fp.x[dets], fp.y[dets])
    r_max = float(np.max(np.hypot(fp.x[dets], fp.y[dets])))
    limit = band + speed * step
    out = []
    chunk = _DAY
    for a in np.arange(t0_law, t1_law, chunk):
        t = np.arange(a - step, min(a + chunk, t1_law) + step, step)
        q = scan.attitude(t, np.interp(t, grid, lon))
        bore = rotate(q, _Z)
        for ip in range(len(planets)):
            p = np.stack([np.interp(t, grid, pv[ip][:, k]) for k in range(3)], axis=1)
            p /= np.linalg.norm(p, axis=1, keepdims=True)
            near = np.arccos(np.clip(np.sum(bore * p, axis=1), -1.0, 1.0)) < limit + r_max
            near = np.convolve(near, np.ones(3), mode="same") > 0
            idx = np.flatnonzero(near)
            if len(idx) < 3:
                continue
            los = rotate(multiply(q[idx][None], rot[:, None]), _Z)
            d = np.arccos(np.clip(np.sum(los * p[idx], axis=-1), -1.0, 1.0))
            inner = (idx[1:-1] - idx[:-2] == 1) & (idx[2:] - idx[1:-1] == 1)
            mins = (d[:, 1:-1] <= d[:, :-2]) & (d[:, 1:-1] < d[:, 2:]) & (d[:, 1:-1] < limit) & inner
            k, j = np.nonzero(mins)
            tm = t[idx[j + 1]]
            sel = (tm >= a) & (tm < a + chunk)
            out += [(dets[kk], ip, tt) for kk, tt in zip(k[sel], tm[sel])]
    if not out:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0)
    d, p, t = (np.array(v) for v in zip(*out))
    return d.astype(np.int64), p.astype(np.int64), t.astype(float)


def _planet_track(planets, planet, epoch, t_s, *, aberration, observer):
    """LinearPlanet about source times ``t_s`` (N,), and the disc's radius."""
    h = _RATE_STEP_S
    jd = epoch.jd_tdb(np.concatenate([t_s, t_s + h, t_s - h]))
    vec, dist = _eph.apparent_vectors(planets, jd, aberration=aberration, observer=observer)
    n = len(t_s)
    sel = (planet, np.arange(n))
    p0, pp, pm = vec[:, :n][sel], vec[:, n:2 * n][sel], vec[:, 2 * n:][sel]
    radius = np.stack([0.5 * _eph.angular_diameter(name, dist[j, :n])
                       for j, name in enumerate(planets)])[sel]
    return LinearPlanet(p0, (pp - pm) / (2 * h)), radius


def _frame_track(stream, planet_dir, planet_vel, t_nom, x, y, t):
    """The planet in the nominal detector frame (n, 3) at source times ``t``."""
    q = multiply(stream.at(t), detector_rotation(np.full(len(t), x), np.full(len(t), y)))
    p = planet_dir + (t - t_nom)[:, None] * planet_vel
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    return rotate(conjugate(q), p)


def _shift_direction(stream, planet_dir, planet_vel, t_nom, x, y):
    """The track's unit direction (2,) in the frame's tangent plane at ``t_nom``."""
    h = 1e-3
    u = _frame_track(stream, planet_dir, planet_vel, t_nom, x, y, np.array([t_nom - h, t_nom + h]))
    v = u[1, :2] - u[0, :2]
    return v / np.hypot(*v)


def _line_of_sight(delta, e):
    """Unit vector (3,) ``delta`` [rad] from z towards ``e`` (2,)."""
    return np.array([np.sin(delta) * e[0], np.sin(delta) * e[1], np.cos(delta)])


def _profile(u_track, delta, e, radius, sigma, peak_ref):
    k = _line_of_sight(delta, e)
    d = np.arctan2(np.linalg.norm(np.cross(u_track, k), axis=1), u_track @ k)
    return disc_beam_response(d, radius, sigma, 1.0) / peak_ref


def _fit_pass(t, s, u_track, tau_scale, e, radius, sigma, peak_ref, off, fwhm, max_iter=30):
    """Gauss-Newton in delta, (A, c0, c1) linear. Returns a dict or a reason string."""
    h = 1e-4 * sigma
    tau = t / tau_scale
    use = np.ones(len(t), bool)
    delta = 0.0
    for clip_round in range(3):
        for _ in range(max_iter):
            f = _profile(u_track[use], delta, e, radius, sigma, peak_ref)
            fp = (_profile(u_track[use], delta + h, e, radius, sigma, peak_ref)
                  - _profile(u_track[use], delta - h, e, radius, sigma, peak_ref)) / (2 * h)
            lin = np.stack([f, np.ones(use.sum()), tau[use]], axis=1)
            coef, *_ = np.linalg.lstsq(lin, s[use], rcond=None)
            r = s[use] - lin @ coef
            jac = np.column_stack([lin, coef[0] * fp])
            step, *_ = np.linalg.lstsq(jac, r, rcond=None)
            delta += step[3]
            if abs(delta) > fwhm:
                return "not_converged"
            if abs(step[3]) < 1e-7 * sigma:
                break
        else:
            return "not_converged"
        f = _profile(u_track, delta, e, radius, sigma, peak_ref)
        lin = np.stack([f, np.ones(len(t)), tau], axis=1)
        coef, *_ = np.linalg.lstsq(lin[use], s[use], rcond=None)
        resid = s - lin @ coef
        n_off = int((use & off).sum())
        noise = 1.4826 * np.median(np.abs(resid[use & off])) * np.sqrt(n_off / max(n_off - 2, 1))
        if clip_round == 2:
            break
        bad = use & (np.abs(resid) > max(CLIP_SIGMA * noise, 1e-3 * abs(coef[0])))
        if not bad.any():
            break
        use &= ~bad
        if (use & off & (t < 0)).sum() < 3 or (use & off & (t > 0)).sum() < 3:
            return "no_baseline"
    fp = (_profile(u_track[use], delta + h, e, radius, sigma, peak_ref)
          - _profile(u_track[use], delta - h, e, radius, sigma, peak_ref)) / (2 * h)
    jac = np.column_stack([lin[use], coef[0] * fp])
    cov = noise ** 2 * np.linalg.inv(jac.T @ jac)
    chi2 = float(np.sum(resid[use] ** 2) / noise ** 2 / max(use.sum() - 4, 1))
    return dict(delta=delta, amp=float(coef[0]), amp_err=float(np.sqrt(cov[0, 0])),
                delta_err=float(np.sqrt(cov[3, 3])), noise=float(noise), chi2_red=chi2,
                n_samples=int(use.sum()))


def _detect_source(source, config, fp, scan, planets, counts, rows):
    """The crossings of one source appended to ``rows``."""
    observer, aberration = observer_of(config), config.mission.aberration
    start = config.start_time
    offset = float((source.epoch.time(0.0) - start).to_value(u.s))  # law time of source t = 0
    names = list(fp.names)
    unknown = [d for d in source.detectors if d not in names]
    if unknown:
        raise InputError("TOD detector", unknown[0], "not in the mission's focal plane")
    dets = np.array([names.index(d) for d in source.detectors], dtype=np.int64)
    band = BAND_FWHM * float(np.max(fp.fwhm[dets]))
    det, ip, t_law = _law_passes(scan, fp, dets, planets, t0_law=source.t_start + offset,
                                 t1_law=source.t_stop + offset, start=start, band=band,
                                 observer=observer, aberration=aberration)
    if not len(det):
        return
    order = np.argsort(t_law)
    det, ip, t_guess = det[order], ip[order], t_law[order] - offset  # source seconds
    rate = 2 * np.pi / scan.spin_period_s
    window_fwhm = float(config.tod.window_fwhm)
    quarter = 0.25 * scan.spin_period_s
    speed_nom = rate * np.sin(scan.boresight)
    # every channel of the focal plane, Table 1 interpolated in frequency where it lacks one
    t_b_table = interpolated_brightness_table(config.brightness_table(), fp.channel_ghz[dets])
    where = getattr(source, "path", "TOD")
    probe = source.attitude(source.t_start, min(source.t_start + 600.0, source.t_stop))
    typical = float(np.median(np.diff(probe.t))) if len(probe.t) > 1 else np.inf
    # clusters of passes that share one read of the attitude
    splits = np.flatnonzero(np.diff(t_guess) > 2 * quarter) + 1
    for idx in np.split(np.arange(len(t_guess)), splits):
        lo = max(t_guess[idx[0]] - quarter, source.t_start)
        hi = min(t_guess[idx[-1]] + quarter, source.t_stop)
        stream = source.attitude(lo, hi)
        if len(stream.t) > 4:
            typical = min(typical, float(np.median(np.diff(stream.t))))
        half_w = window_fwhm * fp.fwhm[det[idx]] / speed_nom
        inside = (t_guess[idx] - half_w >= source.t_start) & (t_guess[idx] + half_w <= source.t_stop)
        for m, j in enumerate(idx):
            if not inside[m]:
                continue
            w = half_w[m] + 5.0  # the law's time, give or take
            gap = _knots_gap(stream.t, t_guess[j] - w, t_guess[j] + w, typical)
            if gap is None:
                continue
            inside[m] = False  # no attitude: no pass to fit, unless there are samples
            name = str(fp.names[det[j]])
            win = source.window(name, max(gap[0], t_guess[j] - w), min(gap[1], t_guess[j] + w))
            if np.any(win.good):
                raise InputError(f"{where}: attitude", f"a gap [{gap[0]:.3f}, {gap[1]:.3f}] s",
                                 f"{name} crosses {planets[ip[j]]} near {t_guess[j]:.3f} s, "
                                 f"within it, and has {int(np.sum(win.good))} samples there: the "
                                 "attitude of a crossing is unknown")
        counts["outside"] += int((~inside).sum())
        idx = idx[inside]
        if not len(idx):
            continue
        x, y = fp.x[det[idx]], fp.y[det[idx]]
        t_nom = t_guess[idx].copy()
        for _ in range(2):  # the planet re-centred on the prediction once
            track, radius = _planet_track(planets, ip[idx], source.epoch, t_nom,
                                          aberration=aberration, observer=observer)
            att = StreamAttitude(stream.t, stream.quat, t_nom, rate, scan.boresight)
            cal = np.broadcast_to(_IDENTITY, (len(idx), 4))
            try:
                t_rel, eta, speed = closest_approach(att, track, np.zeros(len(idx)), x, y, cal,
                                                     nominal_boresight=scan.boresight)
            except RuntimeError as exc:
                raise InputError(f"{where}: attitude", f"[{lo:.3f}, {hi:.3f}] s",
                                 "the passes the scanning law predicts there are not on the "
                                 f"stream ({exc}): it does not follow [scanning] from "
                                 "mission.start") from None
            if np.any(np.abs(t_rel) > quarter):
                raise InputError(f"{where}: attitude", f"[{lo:.3f}, {hi:.3f}] s",
                                 f"a pass {np.max(np.abs(t_rel)):.1f} s from where the scanning "
                                 "law predicts it: the stream does not follow [scanning] from "
                                 "mission.start")
            t_nom = t_nom + t_rel
        # one pass found twice (two minima on the law's grid): the first kept
        order = np.lexsort((t_nom, ip[idx], det[idx]))
        same = ((np.diff(det[idx][order]) == 0) & (np.diff(ip[idx][order]) == 0)
                & (np.diff(t_nom[order]) < quarter))
        if same.any():
            first = np.sort(order[np.concatenate([[True], ~same])])
            idx, t_nom, eta, speed = idx[first], t_nom[first], eta[first], speed[first]
            track, radius = track.subset(first), radius[first]
        _fit_cluster(source, config, fp, scan, planets, stream, typical, idx, det, ip, t_nom, eta, speed,
                     track, radius, t_b_table, counts, rows, window_fwhm, where)


def _fit_cluster(source, config, fp, scan, planets, stream, typical, idx, det, ip, t_nom, eta,
                 speed, track, radius, t_b_table, counts, rows, window_fwhm, where):
    """Fit the passes ``idx`` of one cluster (their predictions ``t_nom``,
    ``eta``, ``speed``, ``track``, ``radius``) and append the detections."""
    fwhm = fp.fwhm[det[idx]]
    sigma = fwhm * FWHM_TO_SIGMA
    t_b = np.empty(len(idx))
    for k, planet in enumerate(planets):
        sel = ip[idx] == k
        if sel.any():
            t_b[sel] = brightness_temperature(planet, fp.channel_ghz[det[idx][sel]], t_b_table)
    sigma_a = ring_noise(fp.net_k_sqrt_s[det[idx]], fwhm, scan.boresight + fp.y[det[idx]],
                         n_circles=1.0, spin_rpm=60.0 / scan.spin_period_s)
    predicted = disc_beam_response(np.maximum(np.abs(eta) - 0.25 * fwhm, 0.0), radius, sigma, t_b)
    keep = (np.abs(eta) <= BAND_FWHM * fwhm) & (predicted >= config.noise.snr_min / 3.0 * sigma_a)
    counts["candidates"] += int(keep.sum())
    half = window_fwhm * fwhm / speed
    # a fainter planet within a brighter one's window on the same detector: confused
    kept = np.flatnonzero(keep)
    by_det = {}
    for a in kept:
        by_det.setdefault(int(det[idx[a]]), []).append(a)
    for group in by_det.values():
        if len(group) < 2:
            continue
        g = np.array(group)
        near = ((ip[idx[g]][:, None] != ip[idx[g]][None, :])
                & (np.abs(t_nom[g][:, None] - t_nom[g][None, :]) < half[g][:, None] + half[g][None, :])
                & (predicted[g][:, None] < predicted[g][None, :]))
        confused = g[near.any(axis=1)]
        keep[confused] = False
        counts["confused"] += len(confused)
    sigma_nu = float(config.noise.sigma_nu_arcsec) * ARCSEC
    fitted = []
    for a in np.flatnonzero(keep):
        j = idx[a]
        name = str(fp.names[det[j]])
        win = source.window(name, t_nom[a] - half[a], t_nom[a] + half[a])
        gap = _knots_gap(stream.t, t_nom[a] - half[a], t_nom[a] + half[a], typical)
        if gap is not None and np.any(win.good):
            raise InputError(f"{where}: attitude", f"a gap [{gap[0]:.3f}, {gap[1]:.3f}] s",
                             f"{name} crosses {planets[ip[j]]} at {t_nom[a]:.3f} s, within it: "
                             "the attitude of a crossing is unknown")
        good = win.good & np.isfinite(win.signal)
        n_all = len(win.t)
        if good.sum() < 8:
            counts["empty"] += 1
            continue
        t = np.asarray(win.t, float)[good]
        s = np.asarray(win.signal, float)[good]
        pdir, pvel = track.direction[a], track.velocity[a]
        u_track = _frame_track(stream, pdir, pvel, t_nom[a], fp.x[det[j]], fp.y[det[j]], t)
        e = _shift_direction(stream, pdir, pvel, t_nom[a], fp.x[det[j]], fp.y[det[j]])
        peak_ref = float(disc_beam_response(abs(eta[a]), radius[a], sigma[a], 1.0))
        tt = t - t_nom[a]
        off = np.abs(tt) * speed[a] > ON_SOURCE_FWHM * fwhm[a]
        if (off & (tt < 0)).sum() < 3 or (off & (tt > 0)).sum() < 3:
            counts["no_baseline"] += 1
            continue
        fit = _fit_pass(tt, s, u_track, half[a], e, radius[a], sigma[a], peak_ref, off, fwhm[a])
        if isinstance(fit, str):
            counts[fit] += 1
            continue
        snr = fit["amp"] / fit["amp_err"]
        if not snr >= config.noise.snr_min:
            counts["below_snr"] += 1
            continue
        # the time: the closest approach of the planet to the fitted line of sight
        axis = np.array([-e[1], e[0], 0.0]) * np.sin(0.5 * fit["delta"])
        k_rot = np.concatenate([axis, [np.cos(0.5 * fit["delta"])]])
        d_rot = detector_rotation(fp.x[det[j]], fp.y[det[j]])
        fitted.append((a, j, name, fit, snr, multiply(multiply(d_rot, k_rot), conjugate(d_rot)),
                       float(1.0 - good.sum() / max(n_all, 1))))
    if not fitted:
        return
    pos = np.array([f[0] for f in fitted])
    dd = det[idx[pos]]
    att = StreamAttitude(stream.t, stream.quat, t_nom[pos], 2 * np.pi / scan.spin_period_s,
                         scan.boresight)
    t_rel, _, v_c = closest_approach(att, track.subset(pos), np.zeros(len(pos)), fp.x[dd], fp.y[dd],
                                     np.stack([f[5] for f in fitted]),
                                     nominal_boresight=scan.boresight)
    for (a, j, name, fit, snr, _, flagged), dt, v in zip(fitted, t_rel, v_c):
        t_fit_err = fit["delta_err"] / float(v)
        rows.append(dict(detector=name, planet=planets[ip[j]], t_s=float(t_nom[a] + dt),
                         epoch=source.epoch, time_err_s=float(np.hypot(t_fit_err, sigma_nu / float(v))),
                         amplitude_k=fit["amp"], amplitude_err_k=fit["amp_err"], snr=float(snr),
                         time_fit_err_s=t_fit_err, eta_nominal_arcsec=float(eta[a]) / ARCSEC,
                         chi2_red=fit["chi2_red"], n_samples=fit["n_samples"],
                         flagged_fraction=flagged, noise_k=fit["noise"]))


_COUNTS = ("candidates", "confused", "outside", "empty", "no_baseline", "not_converged",
           "below_snr")


def detect_crossings(sources, config, *, focal_plane=None) -> CrossingDetections:
    """Detect every crossing of a planet by a detector in continuous-scan
    time streams (module notes).

    Parameters
    ----------
    sources : sequence of TodSource
        The time streams and the attitude as reconstructed (the nominal
        boresight angle, no roll, the on-board phase).
    config : Config
        ``[scanning] law = "spinning"`` (its time zero ``mission.start``),
        ``mission`` (planets, boresight angle, observer, aberration),
        ``noise.snr_min``, ``noise.sigma_nu_arcsec``, ``noise.spin_rpm``,
        ``[tod] window_fwhm``, the brightness table (Table 1 interpolated
        linearly in log frequency to the bands it lacks, as the crossing
        simulator takes it).
    focal_plane : FocalPlane, optional
        The mission's (default: the configuration's).

    Returns
    -------
    CrossingDetections

    Raises
    ------
    InputError
        A configuration that scans by rings; a detector unknown to the
        focal plane; a crossing whose window meets a gap of the attitude
        stream where its detector has samples; a stream that does not
        follow the configured scanning law (a pass more than a quarter
        turn from where the law puts it); no pass in the data at all; the
        reader's faults.
    """
    from planck_bayes.mission.focalplane_io import focal_plane_of

    scan = spinning_scan_of(config)
    fp = focal_plane_of(config) if focal_plane is None else focal_plane
    planets = tuple(str(p).lower() for p in config.mission.planets)
    if not float(config.tod.window_fwhm) >= ON_SOURCE_FWHM + 1.0:
        raise InputError("tod.window_fwhm", config.tod.window_fwhm,
                         f"must be at least {ON_SOURCE_FWHM + 1:g} (the noise is measured beyond "
                         f"{ON_SOURCE_FWHM:g} FWHM)")
    counts = {k: 0 for k in _COUNTS}
    rows = []
    for source in sources:
        _detect_source(source, config, fp, scan, planets, counts, rows)
    if counts["candidates"] == 0:
        raise InputError("TOD", ", ".join(str(getattr(s, "path", "source")) for s in sources),
                         "no pass of a planet falls where the data hold samples and attitude "
                         "(the planets not in them, or the stream not the scanning law of "
                         "[scanning] from mission.start)")
    return CrossingDetections(_table(rows), counts, config)


def _table(rows) -> Table:
    table = Table()
    if rows:
        secs = TimeDelta(np.array([r["t_s"] for r in rows]), format="sec")
        scales = {r["epoch"].scale for r in rows}
        if len(scales) == 1:
            epoch = Time(np.array([r["epoch"].jd1 for r in rows]),
                         np.array([r["epoch"].jd2 for r in rows]), format="jd", scale=scales.pop())
        else:
            epoch = Time([Time(r["epoch"].jd1, r["epoch"].jd2, format="jd", scale=r["epoch"].scale).tdb
                          for r in rows])
        time = (epoch + secs).tdb
    else:
        time = Time(np.zeros(0), format="jd", scale="tdb")
    order = np.lexsort((time.jd2, time.jd1)) if rows else np.zeros(0, int)
    table["detector"] = [rows[i]["detector"] for i in order] if rows else np.zeros(0, str)
    table["planet"] = [rows[i]["planet"] for i in order] if rows else np.zeros(0, str)
    table["time"] = time[order]
    table["time"].info.serialize_method["ecsv"] = "jd1_jd2"
    for name, unit in (("time_err_s", u.s), ("amplitude_k", u.K), ("amplitude_err_k", u.K),
                       ("snr", None), ("time_fit_err_s", u.s), ("eta_nominal_arcsec", u.arcsec),
                       ("chi2_red", None), ("n_samples", None), ("flagged_fraction", None),
                       ("noise_k", u.K)):
        col = np.array([rows[i][name] for i in order]) if rows else np.zeros(0)
        table[name] = col if unit is None else col * unit
    return table


def write_crossings(result: CrossingDetections, path, *, meta: dict | None = None) -> list:
    """Write the crossing table as ECSV (the time's two parts kept),
    atomically; the metadata holds the configuration and the counts.
    Returns the paths written."""
    import json
    from pathlib import Path

    from planck_bayes import __version__
    from planck_bayes._io import atomic_path

    path = Path(path)
    path = path if path.suffix else path.with_name(path.name + ".ecsv")
    table = result.table.copy(copy_data=False)
    table["time"].info.serialize_method["ecsv"] = "jd1_jd2"
    table.meta = {"package": "planck_bayes", "version": __version__, "kind": "crossings",
                  "config": json.loads(json.dumps(result.config.to_dict())),
                  "detect": dict(meta or {}, counts=result.counts)}
    with atomic_path(path, ".tmp") as tmp:
        table.write(tmp, format="ascii.ecsv", overwrite=True)
    return [path]
