"""The detection step of a continuous scan (planck_bayes/tod/detect_crossings.py)
on the package's own streams (planck_bayes/tod/simulate_spinning.py).

The case: LiteBIRD's scan (SpinningScan's defaults), the four 30 arcmin
detectors of tests/_crossing_cases.py, Jupiter over three days from
2025-02-10 UTC (26 passes within 3 FWHM; before the leap-second table's
end, so no "dubious year" warning), sampled at 20 Hz, the attitude every
0.5 s. The truth moves the line of sight by tens of arcsec.
"""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace
from functools import lru_cache

import numpy as np
import pytest
from astropy.table import Table
from astropy.time import Time
import astropy.units as u

from _crossing_cases import focal_plane, spinning_config
from planck_bayes.config import load_config
from planck_bayes.errors import InputError
from planck_bayes.mission.scanning import SpinningScan
from planck_bayes.model.geometry import CalibrationParameters
from planck_bayes.model.photometry import brightness_temperature, disc_beam_response
from planck_bayes.tod.detect_crossings import detect_crossings
from planck_bayes.tod.hdf5 import open_tod
from planck_bayes.tod.simulate_spinning import simulate_spinning_tod
from planck_bayes.units import ARCSEC, FWHM_TO_SIGMA

START = "2025-02-10"
DAYS = 3.0
PLANETS = ("jupiter",)
RATE_HZ = 20.0


def _truth(fp):
    from planck_bayes.simulation.crossings import CrossingTruth

    cal = CalibrationParameters.from_arcsec(psi_ref0=20, psi_ref1=5, alpha_frp0=-15, rho0=-40)
    return CrossingTruth(cal, dx=np.array([0, 5, 0, -3]) * ARCSEC, dy=np.array([0, -4, 0, 2]) * ARCSEC)


def _write_focal_plane(fp, path):
    t = Table()
    t["detector"] = fp.names
    t["channel_ghz"] = fp.channel_ghz
    t["x_deg"] = np.degrees(fp.x)
    t["y_deg"] = np.degrees(fp.y)
    t["fwhm_arcmin"] = np.degrees(fp.fwhm) * 60
    t["net_k_sqrt_s"] = fp.net_k_sqrt_s
    t.write(path, format="ascii.csv", overwrite=True)


def config_file(tmp_path, fp=None):
    fp = focal_plane() if fp is None else fp
    _write_focal_plane(fp, tmp_path / "fp.csv")
    path = tmp_path / "mission.toml"
    path.write_text(spinning_config(START, 72, tmp_path / "fp.csv"), encoding="utf-8")
    return path


@lru_cache(maxsize=4)
def case(net_scale=1.0):
    """found, the direct simulation, the truth, the focal plane, the scan."""
    from planck_bayes.simulation.crossings import find_crossings, simulate_crossings

    fp = focal_plane()
    fp = replace(fp, net_k_sqrt_s=fp.net_k_sqrt_s * net_scale)
    scan, start = SpinningScan(), Time(START, scale="utc")
    found = find_crossings(scan, fp, PLANETS, start=start, duration_days=DAYS)
    truth = _truth(fp)
    sim = simulate_crossings(scan, fp, truth, planets=PLANETS, start=start, duration_days=DAYS,
                             seed=1, found=found, snr_min=5.0)
    return found, sim, truth, fp, scan, start


def streams(path, net_scale=1.0, *, seed=2, **noise):
    found, sim, truth, fp, scan, start = case(net_scale)
    return simulate_spinning_tod(path, found, scan, truth=truth, clock=sim.crossings.clock,
                                 start=start, focal_plane=fp, planets=PLANETS, rate_hz=RATE_HZ,
                                 seed=seed, **noise)


def truth_of_passes(net_scale=1.0):
    """Every pass's true crossing time (TDB Time), true amplitude [K], detector."""
    from planck_bayes.model.local_attitude import crossing_observables

    found, sim, truth, fp, scan, start = case(net_scale)
    c = sim.crossings
    det = found["det"]
    from planck_bayes.mission.rings import mission_days

    e1, e2 = found["epoch_jd"]
    psi, d_alpha, rho = truth.at(mission_days(e1 + e2, start), c.clock)
    _, eta, t_rel = crossing_observables(found["attitude"], found["planet_track"],
                                         fp.x[det] + truth.dx[det], fp.y[det] + truth.dy[det],
                                         psi, d_alpha, rho)
    t_b = brightness_temperature("jupiter", fp.channel_ghz[det])
    amp = disc_beam_response(eta, found["radius"], fp.fwhm[det] * FWHM_TO_SIGMA, t_b)
    time = Time(e1, e2 + t_rel / 86400.0, format="jd", scale="tdb")
    return time, amp, np.asarray(fp.names)[det]


def match(table, net_scale=1.0):
    """(detection row, pass) pairs, the time difference [s], amplitude difference [K]."""
    time, amp, names = truth_of_passes(net_scale)
    rows, passes, dt, da = [], [], [], []
    for k, r in enumerate(table):
        m = np.flatnonzero(names == r["detector"])
        d = (r["time"] - time[m]).sec
        j = int(np.argmin(np.abs(d)))
        assert abs(d[j]) < 1.0, "a detection that is no pass"
        rows.append(k)
        passes.append(m[j])
        dt.append(d[j])
        da.append(r["amplitude_k"] - amp[m[j]])
    return np.array(rows), np.array(passes), np.array(dt), np.array(da)


def _detect(path, tmp_path, net_scale=1.0):
    fp = case(net_scale)[3]
    cfg = load_config(config_file(tmp_path, fp))
    with open_tod(path) as src:
        return detect_crossings([src], cfg, focal_plane=fp)


def test_noise_free_streams_give_the_true_crossings(tmp_path):
    """Noise a millionth of the table's: within 1.5 FWHM of the planet the
    crossing times are the truth's to 50 microseconds (the attitude's slerp
    at 0.5 s is 0.013 arcsec, 16 us along the scan; measured up to 19 us)
    and the peaks to 1e-4 of themselves (1.6e-5 measured), one detection
    per pass, and no pass twice."""
    path = streams(tmp_path / "tod.h5", 1e-6)
    res = _detect(path, tmp_path, 1e-6)
    rows, passes, dt, da = match(res.table, 1e-6)
    assert len(np.unique(passes)) == len(passes)
    amp = truth_of_passes(1e-6)[1][passes]
    close = np.abs(res.table["eta_nominal_arcsec"][rows]) < 1.5 * 1800.0
    assert close.sum() >= 14
    assert np.max(np.abs(dt[close])) < 50e-6
    assert np.max(np.abs(da[close] / amp[close])) < 1e-4
    assert set(res.table.colnames) >= {"detector", "planet", "time", "time_err_s", "amplitude_k",
                                       "amplitude_err_k", "chi2_red", "noise_k", "n_samples"}


def test_detections_agree_with_the_direct_list_within_their_errors(tmp_path):
    """One noise draw at the table's NET: every crossing of simulate_crossings'
    direct list above SNR 10 is detected (near the cut of 5 the two lists'
    SNRs differ: detect's amplitude errors, measured, are 1.3-1.6 times the
    direct list's idealised ones), and the two lists' times and peaks
    differ within their errors (|z| < 4.5 each)."""
    path = streams(tmp_path / "tod.h5")
    res = _detect(path, tmp_path)
    found, sim, truth, fp, scan, start = case()
    c = sim.crossings
    e1, e2 = c.epoch_jd
    t_direct = Time(e1, e2 + c.time_s / 86400.0, format="jd", scale="tdb")
    names = np.asarray(fp.names)[c.det]
    matched = []
    for r in res.table:
        m = np.flatnonzero(names == r["detector"])
        d = (r["time"] - t_direct[m]).sec
        if not len(m) or np.min(np.abs(d)) > 1.0:
            continue
        j = m[int(np.argmin(np.abs(d)))]
        matched.append(j)
        assert abs(np.min(np.abs(d))) < 4.5 * np.hypot(r["time_err_s"], c.time_err_s[j])
        assert abs(r["amplitude_k"] - c.amp[j]) < 4.5 * np.hypot(r["amplitude_err_k"], c.amp_err[j])
    assert len(set(matched)) == len(matched)
    assert set(np.flatnonzero(c.amp / c.amp_err >= 10.0)) <= set(matched)


def test_an_attitude_gap_over_a_crossing_is_refused(tmp_path):
    found = case()[0]
    t = float(found["t_s"][np.flatnonzero(found["det"] == 1)[0]])
    path = streams(tmp_path / "tod.h5", attitude_gap=(t - 3.0, t + 4.0))
    with pytest.raises(InputError, match="gap") as info:
        _detect(path, tmp_path)
    assert "d1 crosses jupiter" in str(info.value)


def test_a_stream_that_is_not_the_configured_law_is_refused(tmp_path):
    """The configuration's spin phase 90 deg from the streams': the law's
    passes are not in the data, and detect says so rather than finding
    nothing."""
    path = streams(tmp_path / "tod.h5")
    fp = case()[3]
    text = config_file(tmp_path, fp).read_text().replace('law = "spinning"',
                                                         'law = "spinning"\nspin_phase_deg = 90.0')
    (tmp_path / "wrong.toml").write_text(text)
    with open_tod(path) as src, pytest.raises(InputError, match="scanning law|does not follow"):
        detect_crossings([src], load_config(tmp_path / "wrong.toml"), focal_plane=fp)


@pytest.mark.slow  # two runs of the command: 3 s
def test_the_command_writes_the_crossing_table_and_refuses_a_gap_in_one_line(tmp_path):
    """``planck-bayes detect`` on a spinning configuration: the crossing
    table, read by CrossingList.from_table; a gap over a crossing: one line,
    exit status 2, nothing written."""
    from planck_bayes.detections.crossings import CrossingList

    found, sim, truth, fp, scan, start = case()
    cfg = config_file(tmp_path)
    good = streams(tmp_path / "good.h5")
    t = float(found["t_s"][np.flatnonzero(found["det"] == 1)[0]])
    bad = streams(tmp_path / "bad.h5", attitude_gap=(t - 3.0, t + 4.0))
    out = tmp_path / "crossings.ecsv"
    r = subprocess.run([sys.executable, "-m", "planck_bayes", "detect", str(good), "--config",
                        str(cfg), "-o", str(out)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    table = Table.read(out)
    direct = _detect(good, tmp_path)
    assert np.all(table["detector"] == direct.table["detector"])
    assert np.max(np.abs((table["time"] - direct.table["time"]).sec)) < 1e-6  # ECSV: two parts
    crossings = CrossingList.from_table(table, scan=scan, focal_plane=fp, planets=PLANETS,
                                        start=start, duration_days=DAYS)
    assert len(crossings) == len(table) >= np.sum(sim.crossings.amp / sim.crossings.amp_err >= 10)
    out2 = tmp_path / "refused.ecsv"
    r = subprocess.run([sys.executable, "-m", "planck_bayes", "detect", str(bad), "--config",
                        str(cfg), "-o", str(out2)], capture_output=True, text=True)
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1 and "gap" in r.stderr
    assert "Traceback" not in r.stderr and not out2.exists()


def _z_over_draws(tmp_path, net_scale, draws, **noise):
    zt, za = [], []
    for k in range(draws):
        path = streams(tmp_path / f"tod{k}.h5", net_scale, seed=np.random.SeedSequence([7, k]), **noise)
        res = _detect(path, tmp_path, net_scale)
        rows, passes, dt, da = match(res.table, net_scale)
        zt += list(dt / res.table["time_err_s"][rows])
        za += list(da / res.table["amplitude_err_k"][rows])
        path.unlink()
    return np.array(zt), np.array(za)


@pytest.mark.slow  # 20 draws, about 10 s
@pytest.mark.parametrize("net_scale, noise", [
    (1.0, {}),
    (30.0, {}),
    (1.0, dict(knee_hz=0.005, flagged_fraction=0.05, glitch_rate_hz=0.2)),
])
def test_the_errors_are_the_scatter_over_noise_draws(tmp_path, net_scale, noise):
    """Over 20 noise draws, z = (detected - true) / stated error of the
    crossing times and peaks: rms within 1 +- 4 / sqrt(2 n) (4 sd of the rms
    of n unit normals), mean within 4 / sqrt(n). Measured at the table's
    NET (SNR 100-2000): time rms 1.06, amplitude 1.04 over 173 detections;
    NET x 30: 1.10, 1.05 over 100."""
    zt, za = _z_over_draws(tmp_path, net_scale, 20, **noise)
    n = len(zt)
    assert n >= 80
    for z in (zt, za):
        assert abs(np.sqrt(np.mean(z ** 2)) - 1.0) < 4.0 / np.sqrt(2 * n)
        assert abs(np.mean(z)) < 4.0 / np.sqrt(n)


@pytest.mark.slow
def test_the_band_rejects_errors_halved_or_doubled(tmp_path):
    """The negative control of the test above: the same z with the errors
    halved or doubled fall outside its band."""
    zt, za = _z_over_draws(tmp_path, 1.0, 10)
    n = len(zt)
    for factor in (0.5, 2.0):
        assert abs(np.sqrt(np.mean((zt / factor) ** 2)) - 1.0) > 4.0 / np.sqrt(2 * n)


@pytest.mark.slow  # two weeks of streams, detect and the posterior: about 15 s
def test_the_posterior_of_the_detections_recovers_the_truth(tmp_path):
    """Two weeks of Jupiter from the streams: detect's crossing table, read
    by CrossingList.from_table, gives a CrossingPosterior (the six globals,
    d1's and d3's offsets) whose mode is within its Laplace errors of the
    truth: the truth's squared Mahalanobis distance below the chi-square's
    (10 degrees of freedom) 0.9999 quantile, 35.6; with the detection
    times 5 ms late (4-5 of their errors for the brightest) it is beyond."""
    from planck_bayes.bayes.posterior.crossing_density import CrossingPosterior
    from planck_bayes.detections.crossings import CrossingList
    from planck_bayes.simulation.crossings import find_crossings

    from _crossing_cases import SAMPLED, truth_params

    fp, scan, start, days = focal_plane(), SpinningScan(), Time(START, scale="utc"), 14.0
    found = find_crossings(scan, fp, PLANETS, start=start, duration_days=days)
    truth = _truth(fp)
    from planck_bayes.model.clock import MissionClock

    path = simulate_spinning_tod(tmp_path / "tod.h5", found, scan, truth=truth,
                                 clock=MissionClock(0.0, days), start=start, focal_plane=fp,
                                 planets=PLANETS, rate_hz=RATE_HZ, seed=11)
    res = _detect(path, tmp_path)
    assert len(res.table) > 30

    def distance(table):
        crossings = CrossingList.from_table(table, scan=scan, focal_plane=fp, planets=PLANETS,
                                            start=start, duration_days=days)
        post = CrossingPosterior(crossings, detectors=SAMPLED)
        x, _ = post.mode(iterations=3)
        post = post.recentred(x)
        x, cov = post.mode(iterations=2)
        r = x - truth_params(truth)
        return float(r @ np.linalg.solve(cov, r))

    d2 = distance(res.table)
    late = res.table.copy()
    late["time"] = late["time"] + 5e-3 * u.s
    d2_late = distance(late)
    print(f"{len(res.table)} crossings; d2 {d2:.2f}, 5 ms late {d2_late:.1f}")
    assert d2 < 35.6
    assert d2_late > 35.6
