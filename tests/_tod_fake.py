"""In-memory time-ordered data with a known crossing, for tests/test_detect.py.

The streams come from the package's own forward model: the reconstructed
attitude is :func:`~planck_bayes.model.quaternions.boresight_attitude`
(nominal boresight, no roll, on-board phase = geometric phase + psi_ref),
the true line of sight :func:`~planck_bayes.model.geometry.detector_direction`
(with the calibration's boresight offset, roll and the detector's offset),
the signal :func:`~planck_bayes.model.photometry.disc_beam_response` of
the planet (the ephemeris at the ring's start, middle and end, interpolated
quadratically to each sample's time: it moves arcsec over a ring) at the
sample's distance from it. The truth is the crossing at the ring's middle. The spin axis of each ring is
placed so that the planet crosses the chosen detector at a chosen
ordinate.

Only samples near each circle's crossing are kept (as ``simulate --tod``
writes), so a ring of a 200 Hz detector is a few thousand samples.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from astropy.time import Time

from planck_bayes.config import Config
from planck_bayes.mission.focalplane import default_focal_plane
from planck_bayes.mission.rings import planet_geometry
from planck_bayes.model.geometry import detector_direction, transit
from planck_bayes.model.photometry import brightness_temperature, disc_beam_response
from planck_bayes.model.quaternions import boresight_attitude
from planck_bayes.tod.streams import AttitudeStream, Epoch, Window
from planck_bayes.units import ARCMIN, ARCSEC, DEG, FWHM_TO_SIGMA


def _rotate_about(v, axis, angle):
    axis = axis / np.linalg.norm(axis)
    return (v * np.cos(angle) + np.cross(axis, v) * np.sin(angle)
            + axis * np.dot(axis, v) * (1 - np.cos(angle)))


def _planet_over(planet, t0, t1, epoch, config, t):
    """The planet's direction at times ``t`` of a ring ``[t0, t1]`` [s]:
    the ephemeris at the start, middle and end, quadratic in time."""
    nodes = np.array([t0, 0.5 * (t0 + t1), t1])
    v = planet_geometry([planet], epoch.jd_tdb(nodes), aberration=config.mission.aberration).vectors[0]
    coef = np.polyfit(nodes - nodes[1], v, 2)  # (3, 3): powers by components
    tt = np.asarray(t) - nodes[1]
    q = coef[0] * tt[:, None] ** 2 + coef[1] * tt[:, None] + coef[2]
    return q / np.linalg.norm(q, axis=1, keepdims=True)


@dataclass
class FakeTod:
    """A TodSource held in memory (see the module notes).

    Build with :func:`make_fake`; :meth:`draw` adds a noise realisation.
    """

    epoch: Epoch
    detectors: tuple
    units: str
    t_start: float
    t_stop: float
    pointing_periods: tuple | None
    att_t: np.ndarray
    att_q: np.ndarray
    data: dict  # detector -> (t, clean signal)
    noisy: dict = field(default_factory=dict)  # detector -> (signal, good)
    truth: dict = field(default_factory=dict)
    path: str = "fake.h5"

    def window(self, detector, t0, t1):
        t, clean = self.data[detector]
        sig, good = self.noisy.get(detector, (clean, np.ones(len(t), bool)))
        i0, i1 = np.searchsorted(t, t0, "left"), np.searchsorted(t, t1, "right")
        return Window(detector, t[i0:i1].copy(), np.asarray(sig[i0:i1], float), good[i0:i1].copy())

    def attitude(self, t0, t1):
        t = self.att_t
        if t0 < t[0] or t1 > t[-1]:
            from planck_bayes.errors import InputError
            raise InputError("attitude/t", f"[{t[0]:.6f}, {t[-1]:.6f}] s",
                             f"does not cover the requested window [{t0:.6f}, {t1:.6f}] s")
        j0 = max(int(np.searchsorted(t, t0, side="right")) - 1, 0)
        j1 = max(min(int(np.searchsorted(t, t1, side="left")), len(t) - 1), j0 + 1)
        return AttitudeStream(t[j0:j1 + 1].copy(), self.att_q[j0:j1 + 1].copy())

    def draw(self, rng, *, sigma, flagged_fraction=0.0, glitch_rate=0.0, glitch_sigma=30.0,
             baseline=None, gaps=()):
        """A copy with white noise of sd ``sigma`` per sample and, optionally,
        flags (flagged samples set to 1e3), glitches (``glitch_rate`` per
        sample, ``glitch_sigma`` sd, unflagged), a baseline ``baseline(t)``
        added, and gaps (time intervals removed)."""
        noisy, data = {}, {}
        for det, (t, clean) in self.data.items():
            y = clean + sigma * rng.standard_normal(len(t))
            if baseline is not None:
                y = y + baseline(t)
            good = rng.uniform(size=len(t)) >= flagged_fraction
            y = np.where(good, y, 1e3)
            if glitch_rate:
                hit = rng.uniform(size=len(t)) < glitch_rate
                y = y + hit * glitch_sigma * sigma * rng.choice([-1.0, 1.0], len(t))
            keep = np.ones(len(t), bool)
            for a, b in gaps:
                keep &= ~((t >= a) & (t <= b))
            data[det] = (t[keep], clean[keep])
            noisy[det] = (y[keep], good[keep])
        return replace(self, data=data, noisy=noisy)


def make_fake(*, detector="143-1a", planet="jupiter", start="2009-10-01T00:00:00",
              n_periods=2, period_s=1800.0, eta_arcmin=1.0, rate_hz=200.0,
              psi_ref_arcsec=20.0, d_alpha_arcsec=-15.0, rho_arcsec=30.0,
              offset_arcsec=(4.0, -3.0), window_fwhm=6.0, attitude_step_s=10.0,
              axis_drift_arcsec_per_hour=0.0, spin_rpm=1.0, config=None, with_periods=True,
              phase0_deg=37.0):
    """A :class:`FakeTod` of ``n_periods`` rings of ``period_s`` seconds,
    one detector, one planet crossing it at ordinate ``eta_arcmin`` on
    every ring; the truth (each ring's crossing phase, ordinate and peak
    amplitude, from :func:`~planck_bayes.model.geometry.transit` and the
    true pointing) in ``.truth``."""
    config = Config() if config is None else config
    fp = default_focal_plane()
    j = fp.index(detector)
    nominal = config.mission.boresight_deg * DEG
    t0 = Time(start, scale="tdb")
    epoch = Epoch.from_time(t0)
    gap = 120.0  # a repointing between periods [s]
    starts = np.arange(n_periods) * (period_s + gap)
    stops = starts + period_s
    mids = 0.5 * (starts + stops)
    jd_mid = epoch.jd_tdb(mids)
    geo = planet_geometry([planet], jd_mid, aberration=config.mission.aberration)
    x = fp.x[j] + offset_arcsec[0] * ARCSEC
    y = fp.y[j] + offset_arcsec[1] * ARCSEC
    boresight = nominal + d_alpha_arcsec * ARCSEC
    rho = rho_arcsec * ARCSEC
    psi_ref = psi_ref_arcsec * ARCSEC
    fwhm = fp.fwhm[j]
    sigma_b = fwhm * FWHM_TO_SIGMA
    t_b = float(brightness_temperature(planet, [fp.channel_ghz[j]])[0])
    omega = 2 * np.pi * spin_rpm / 60.0

    att_t, att_q, det_t, det_y = [], [], [], []
    truth = {"ring": [], "phase": [], "eta": [], "amplitude": [], "radius": [], "spin_axis": []}
    for k in range(n_periods):
        q = geo.vectors[0, k]
        radius = geo.radius[0, k]
        # the spin axis at the angle that gives the ordinate: first the
        # detector's opening angle at this axis (independent of the axis)
        from planck_bayes.model.geometry import detector_in_spin_frame, roll_offsets
        alpha_d, _ = detector_in_spin_frame(*roll_offsets(x, y, rho), boresight)
        a = float(alpha_d) + eta_arcmin * ARCMIN
        perp = np.cross(q, [0.0, 0.0, 1.0])
        perp /= np.linalg.norm(perp)
        perp = _rotate_about(perp, q, (0.4 + 0.3 * k))
        s = np.cos(a) * q + np.sin(a) * perp
        s /= np.linalg.norm(s)
        drift = np.cross(s, perp)
        drift = drift / np.linalg.norm(drift) * axis_drift_arcsec_per_hour * ARCSEC / 3600.0

        def axis(t):
            v = s[None, :] + (np.asarray(t) - mids[k])[:, None] * drift[None, :]
            return v / np.linalg.norm(v, axis=1, keepdims=True)

        phase_true, eta_true = transit(s, q, x, y, boresight=boresight, roll=rho, psi_ref=psi_ref)
        truth["ring"].append(100 + k)
        truth["phase"].append(float(phase_true))
        truth["eta"].append(float(eta_true))
        truth["amplitude"].append(float(disc_beam_response(abs(eta_true), radius, sigma_b, t_b)))
        truth["radius"].append(float(radius))
        truth["spin_axis"].append(s)
        # geometric phase of the FRP: psi0 + omega (t - start)
        psi0 = phase0_deg * DEG

        def geo_phase(t):
            return psi0 + omega * (np.asarray(t) - starts[k])

        tk = np.arange(starts[k] - 2 * attitude_step_s, stops[k] + 2 * attitude_step_s + 1e-9,
                       attitude_step_s)
        att_t.append(tk)
        att_q.append(boresight_attitude(axis(tk), geo_phase(tk) + psi_ref, boresight=nominal))
        n = int(period_s * rate_hz)
        ts = starts[k] + (np.arange(n) + 0.37) / rate_hz
        # keep samples near the crossing (on-board phase about phase_true)
        u = np.mod(geo_phase(ts) + psi_ref - phase_true + np.pi, 2 * np.pi) - np.pi
        scale = np.sin(a)
        ts = ts[np.abs(u) < window_fwhm * fwhm / scale]
        los = detector_direction(axis(ts), x, y, boresight=boresight, roll=rho,
                                 frp_phase=geo_phase(ts))
        q_t = _planet_over(planet, starts[k], stops[k], epoch, config, ts)
        d = 2 * np.arcsin(np.clip(0.5 * np.linalg.norm(los - q_t, axis=1), 0, 1))
        det_t.append(ts)
        det_y.append(disc_beam_response(d, radius, sigma_b, t_b))
    att_t = np.concatenate(att_t)
    att_q = np.concatenate(att_q)
    t = np.concatenate(det_t)
    periods = (np.array(truth["ring"]), starts, stops) if with_periods else None
    for key in ("phase", "eta", "amplitude", "radius"):
        truth[key] = np.array(truth[key])
    truth["sigma_white"] = float(fp.net_k_sqrt_s[j] * np.sqrt(rate_hz))
    truth["fwhm"] = float(fwhm)
    return FakeTod(epoch=epoch, detectors=(detector,), units="K_RJ", t_start=float(t[0]),
                   t_stop=float(t[-1]), pointing_periods=periods, att_t=att_t, att_q=att_q,
                   data={detector: (t, np.concatenate(det_y))}, truth=truth)
