"""The continuous-scan detection step on litebird_sim's own time streams.

The interop tier: skipped without litebird_sim (docs/interop.md). litebird_sim
makes the data with its own pointing code: LiteBIRD's scan
(``SpinningScanningStrategy`` from 2025-02-10 TDB, its quaternions every
second), the TRUE instrument as its ``InstrumentInfo``
(``spin_rotangle_rad = -psi_ref``, ``spin_boresight_angle_rad = 50 deg +
alpha_frp``, ``boresight_rotangle_rad = rho``, docs/crossings.md) and the
true detector quaternions, ``prepare_pointings`` and ``get_pointings`` of
every 20 Hz sample; Jupiter (the package's ephemeris, linear in time over
each file) in the focal plane's circular Gaussian beams at each sample's
distance; white noise from ``add_noise_to_observations``. The files
(``write_list_of_observations``, one per pass of the focal plane) carry
the attitude as reconstructed: the nominal instrument and detector
quaternions. ``detect_crossings`` reads them (planck_bayes/tod/litebird.py)
and the posterior of its crossings recovers the truth.
"""

from __future__ import annotations

from dataclasses import asdict, replace

import numpy as np
import pytest
from astropy.time import Time, TimeDelta

from _crossing_cases import SAMPLED, focal_plane, spinning_config, truth_params
from planck_bayes.mission.scanning import SpinningScan
from planck_bayes.model.geometry import CalibrationParameters
from planck_bayes.units import ARCSEC, DEG, FWHM_TO_SIGMA

START = "2025-02-10"
DAYS = 14.0
RATE_HZ = 20.0
CALIBRATION_ARCSEC = dict(psi_ref0=40.0, alpha_frp0=-25.0, rho0=60.0)  # constant in time
OFFSETS_ARCSEC = {"d1": (8.0, -6.0), "d3": (-5.0, 4.0)}


def _lines_of_sight(pointings):
    theta, phi = pointings[..., 0], pointings[..., 1]
    return np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)],
                    axis=-1)


def _write_files(lbs, out, fp, true_fp, scan, start, found, rng):
    """One litebird_sim file per pass of the focal plane; returns their paths."""
    from planck_bayes.mission import ephemeris as eph
    from planck_bayes.mission import focalplane_io as fio
    from planck_bayes.model.photometry import brightness_temperature, disc_beam_response

    psi, alpha, rho = (CALIBRATION_ARCSEC[k] * ARCSEC for k in ("psi_ref0", "alpha_frp0", "rho0"))
    strategy = lbs.SpinningScanningStrategy(spin_sun_angle_rad=scan.spin_sun_angle,
                                            precession_rate_hz=1.0 / scan.precession_period_s,
                                            spin_rate_hz=1.0 / scan.spin_period_s)
    spin2ecl = strategy.generate_spin2ecl_quaternions(start_time=start,
                                                      time_span_s=DAYS * 86400.0 + 600.0,
                                                      delta_time_s=1.0)
    true_instrument = lbs.InstrumentInfo(name="true", spin_rotangle_rad=-psi,
                                         spin_boresight_angle_rad=scan.boresight + alpha,
                                         boresight_rotangle_rad=rho)
    nominal = lbs.InstrumentInfo(name="nominal", spin_boresight_angle_rad=scan.boresight)
    q_true = fio.to_quaternions(true_fp, frame="litebird")
    q_nominal = fio.to_quaternions(fp, frame="litebird")
    t_b = brightness_temperature("jupiter", fp.channel_ghz)
    speed = 2 * np.pi / scan.spin_period_s * np.sin(scan.boresight)
    half = 7.0 * np.max(fp.fwhm) / speed
    t = np.sort(found["t_s"])
    groups = np.split(t, np.flatnonzero(np.diff(t) > 2 * half + 60.0) + 1)
    paths = []
    for k, g in enumerate(groups):
        i0 = int(np.floor(g[0] - half))  # whole seconds: the attitude's own grid
        n = int(round((g[-1] - g[0] + 2 * half) * RATE_HZ))
        t0 = start + TimeDelta(float(i0), format="sec")
        t0.precision = 9
        t0.format = "isot"
        # the attitude of this file: the mission's quaternions about it, their own start
        q_slice = spin2ecl.quats[i0 - 2:i0 + int(n / RATE_HZ) + 4]
        t_q = start + TimeDelta(float(i0 - 2), format="sec")
        t_q.precision = 9
        t_q.format = "isot"
        provider = lbs.RotQuaternion(quats=q_slice, start_time=t_q, sampling_rate_hz=1.0)

        def detectors(quats):
            return [asdict(lbs.DetectorInfo(
                name=str(fp.names[d]), sampling_rate_hz=RATE_HZ, quat=quats[d],
                bandcenter_ghz=float(fp.channel_ghz[d]), net_ukrts=float(fp.net_k_sqrt_s[d]) * 1e6,
                fwhm_arcmin=float(fp.fwhm[d] / DEG * 60))) for d in range(len(fp))]

        true_obs = lbs.Observation(detectors=detectors(q_true), n_samples_global=n,
                                   start_time_global=t0, sampling_rate_hz=RATE_HZ)
        true_obs.prepare_pointings(true_instrument, provider)
        mid = t0 + TimeDelta(0.5 * n / RATE_HZ, format="sec")
        jd = (mid.tdb.jd1 + mid.tdb.jd2) + np.array([0.0, 600.0, -600.0]) / 86400.0
        vec, dist = eph.apparent_vectors(("jupiter",), jd)
        p0, rate = vec[0, 0], (vec[0, 1] - vec[0, 2]) / 1200.0
        radius = 0.5 * eph.angular_diameter("jupiter", dist[0, 0])
        t_rel = np.arange(n) / RATE_HZ - 0.5 * n / RATE_HZ
        p = p0 + t_rel[:, None] * rate
        p /= np.linalg.norm(p, axis=1, keepdims=True)
        for j in range(len(fp)):
            los = _lines_of_sight(true_obs.get_pointings(j)[0])
            d = np.arccos(np.clip(np.sum(los * p, axis=1), -1.0, 1.0))
            true_obs.tod[j] = disc_beam_response(d, radius, fp.fwhm[j] * FWHM_TO_SIGMA, t_b[j])
        lbs.add_noise_to_observations(true_obs, "white",
                                      dets_random=[np.random.default_rng(s)
                                                   for s in rng.spawn(len(fp))])
        written = lbs.Observation(detectors=detectors(q_nominal), n_samples_global=n,
                                  start_time_global=t0, sampling_rate_hz=RATE_HZ)
        written.prepare_pointings(nominal, provider)
        written.tod[:] = true_obs.tod
        (path,) = lbs.write_list_of_observations(written, out, file_name_mask=f"pass{k:04d}.h5")
        paths.append(path)
    return paths


@pytest.mark.slow  # litebird_sim's pointing (numba compiles: 10 s), 14 days of passes
def test_litebird_sims_streams_detected_and_the_truth_recovered(tmp_path):
    """Jupiter over two weeks on four detectors, made by litebird_sim:
    detect gives one crossing per pass, and the posterior of the six
    globals and d1's and d3's offsets (the crossings' attitude the files'
    own) holds the truth within its errors: the squared Mahalanobis
    distance below the chi-square's (10 degrees of freedom) 0.9999
    quantile, 35.6; the truth with psi_ref's sign flipped (had the sign
    relation been the other) is far outside."""
    lbs = pytest.importorskip("litebird_sim")
    from planck_bayes.bayes.posterior.crossing_density import CrossingPosterior
    from planck_bayes.config import load_config
    from planck_bayes.detections.crossings import CrossingList
    from planck_bayes.simulation.crossings import CrossingTruth, find_crossings
    from planck_bayes.tod.detect_crossings import detect_crossings
    from planck_bayes.tod.crossing_attitude import on_attitude_stream
    from planck_bayes.tod.litebird import open_litebird

    from test_detect_crossings import _write_focal_plane

    fp, scan = focal_plane(), SpinningScan()
    _write_focal_plane(fp, tmp_path / "fp.csv")
    (tmp_path / "m.toml").write_text(spinning_config(START, 336, tmp_path / "fp.csv",
                                                     '[tod]\ntime_scale = "tdb"\n'))
    cfg = load_config(tmp_path / "m.toml")
    start = cfg.start_time.tdb  # litebird_sim's scan and the law share their zero
    dx = np.array([OFFSETS_ARCSEC.get(n, (0.0, 0.0))[0] for n in fp.names]) * ARCSEC
    dy = np.array([OFFSETS_ARCSEC.get(n, (0.0, 0.0))[1] for n in fp.names]) * ARCSEC
    true_fp = replace(fp, x=fp.x + dx, y=fp.y + dy)
    found = find_crossings(scan, fp, ("jupiter",), start=start, duration_days=DAYS)
    out = tmp_path / "tod"
    out.mkdir()
    paths = _write_files(lbs, out, fp, true_fp, scan, start, found, np.random.SeedSequence(2025))
    sources = [open_litebird(p, time_scale="tdb", focal_plane=fp) for p in paths]
    res = detect_crossings(sources, cfg, focal_plane=fp)
    assert len(res.table) > 30
    crossings = CrossingList.from_table(res.table, scan=scan, focal_plane=fp,
                                        planets=("jupiter",), start=cfg.start_time,
                                        duration_days=DAYS)
    crossings = on_attitude_stream(crossings, sources, start=cfg.start_time, scan=scan)
    post = CrossingPosterior(crossings, detectors=SAMPLED)
    x, _ = post.mode(iterations=3)
    post = post.recentred(x)
    x, cov = post.mode(iterations=2)
    truth = CrossingTruth(CalibrationParameters.from_arcsec(**CALIBRATION_ARCSEC), dx, dy)
    r = x - truth_params(truth)
    d2 = float(r @ np.linalg.solve(cov, r))
    print(f"litebird_sim: {len(res.table)} crossings, counts {res.counts}; mode - truth "
          f"{np.round(r, 3)} arcsec, sd {np.round(np.sqrt(np.diag(cov)), 3)}, d2 {d2:.2f}")
    assert d2 < 35.6
    flipped = truth_params(CrossingTruth(CalibrationParameters.from_arcsec(
        **dict(CALIBRATION_ARCSEC, psi_ref0=-CALIBRATION_ARCSEC["psi_ref0"])), dx, dy))
    r = x - flipped
    assert float(r @ np.linalg.solve(cov, r)) > 35.6
