"""planck_bayes/tod/detect.py: time streams in, the detection list out.

The streams are those of tests/_tod_fake.py (the package's forward model,
a known crossing) and, marked slow, those of ``simulate --tod``
(planck_bayes/tod/simulate.py). The statistical tests draw the noise from
seeded generators: the same numbers every run; their bands come from the
sampling noise of an rms over N values (sd 1/sqrt(2N)).
"""

from __future__ import annotations

import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from _tod_fake import make_fake  # noqa: E402

from planck_bayes.cli import main  # noqa: E402
from planck_bayes.errors import InputError  # noqa: E402
from planck_bayes.config import Config  # noqa: E402
from planck_bayes.model.photometry import disc_beam_response  # noqa: E402
from planck_bayes.model.quaternions import boresight_attitude, slerp, spin_and_phase  # noqa: E402
from planck_bayes.tod.detect import DETECT_COLUMNS, Profile, detect, write_detections  # noqa: E402
from planck_bayes.tod.periods import period_axis, sample_phase  # noqa: E402
from planck_bayes.tod.streams import AttitudeStream, Window  # noqa: E402
from planck_bayes.units import ARCMIN, ARCSEC, DEG, FWHM_TO_SIGMA  # noqa: E402

#: The z-score band: rms z within 1 +- 0.15 (over N >= 200 values the rms
#: has sd 1/sqrt(2N) <= 0.05, so the band is 3 sd or more wide).
BAND = 0.15
LOW_SNR = Config().override(noise__snr_min=5.0)


def _z(fake, result):
    d = result.detections
    k = np.searchsorted(fake.truth["ring"], np.asarray(d["ring"]))
    dphase = np.mod(np.asarray(d["phase_deg"]) * DEG - fake.truth["phase"][k] + np.pi,
                    2 * np.pi) - np.pi
    zp = dphase / ARCSEC / np.asarray(d["phase_fit_err_arcsec"])
    za = (np.asarray(d["amplitude_k"]) - fake.truth["amplitude"][k]) / np.asarray(d["amplitude_err_k"])
    return zp, za


def _draws(fake, n, *, noise, seed, config=LOW_SNR, **kw):
    rng = np.random.default_rng(seed)
    zp, za, n_det = [], [], 0
    for _ in range(n):
        src = fake.draw(rng, sigma=noise * fake.truth["sigma_white"], **kw)
        res = detect([src], config)
        p, a = _z(fake, res)
        zp.append(p)
        za.append(a)
        n_det += len(res.detections)
    return np.concatenate(zp), np.concatenate(za), n_det


def _rms(z):
    return float(np.sqrt(np.mean(np.square(z))))


def _in_band(z):
    return abs(_rms(z) - 1.0) < BAND


# -- the numerical pieces ------------------------------------------------------


@pytest.mark.parametrize("fwhm_arcmin, radius_arcsec, eta_arcmin", [
    (4.4, 20.0, 0.5), (7.0, 23.0, 3.0), (33.0, 23.0, 20.0), (4.4, 28.0, 5.0)])
def test_profile_is_the_disc_in_the_beam_to_1e_8_of_its_peak(fwhm_arcmin, radius_arcsec, eta_arcmin):
    sigma = fwhm_arcmin * ARCMIN * FWHM_TO_SIGMA
    scale = 0.99
    half = 5 * fwhm_arcmin * ARCMIN / scale
    eta, radius = eta_arcmin * ARCMIN, radius_arcsec * ARCSEC
    p = Profile(eta, radius, sigma, scale, half)
    x = np.random.default_rng(1).uniform(-half, half, 5000)
    exact = (disc_beam_response(np.hypot(scale * x, eta), radius, sigma, 1.0)
             / disc_beam_response(eta, radius, sigma, 1.0))
    g, g1, g2 = p.derivatives(x)
    assert np.abs(g - exact).max() < 1e-8

    def f(x):
        return (disc_beam_response(np.hypot(scale * x, eta), radius, sigma, 1.0)
                / disc_beam_response(eta, radius, sigma, 1.0))

    h = 0.01 * sigma / scale
    num1 = (f(x + h) - f(x - h)) / (2 * h)
    num2 = (f(x + h) - 2 * f(x) + f(x - h)) / h**2
    assert np.abs(g1 - num1).max() < 1e-4 * np.abs(num1).max()
    assert np.abs(g2 - num2).max() < 1e-3 * np.abs(num2).max()


@pytest.mark.parametrize("drift, wobble, tolerance", [
    (0.0, 0.0, 1e-6), (60.0, 0.0, 1e-3), (600.0, 0.0, 1e-6), (0.0, 2.0, 1e-6)])
def test_sample_phase_is_slerps(drift, wobble, tolerance):
    """Each sample's phase against spin_and_phase of the slerped attitude
    (knots 10 s apart): a still axis and one drifting 60 arcsec/h take the
    interpolation of the knots' phases (< 1e-3 arcsec); an axis drifting
    600 arcsec/h or wobbling 2 arcsec with the spin, the slerp itself."""
    boresight = 85 * DEG
    t = np.arange(0.0, 3600.0 + 1e-9, 10.0)
    ts = np.sort(np.random.default_rng(3).uniform(t[0], t[-1], 20000))
    lon = 0.7 + drift * ARCSEC / 3600 * t + wobble * ARCSEC * np.cos(2 * np.pi * t / 60 + 0.3)
    lat = 0.2 + wobble * ARCSEC * np.sin(2 * np.pi * t / 60 + 0.3)
    s = np.stack([np.cos(lat) * np.cos(lon), np.cos(lat) * np.sin(lon), np.sin(lat)], -1)
    q = boresight_attitude(s, 2 * np.pi / 60 * t + 1.0, boresight=boresight)
    att = AttitudeStream(t, q)
    _, tk, phik, _, _ = period_axis(att, t[0], t[-1] + 1e-6, boresight=boresight)
    got = sample_phase(att, tk, phik, ts, boresight=boresight)
    _, exact = spin_and_phase(slerp(t, q, ts), boresight=boresight)
    diff = np.abs(np.mod(got - exact + np.pi, 2 * np.pi) - np.pi) / ARCSEC
    assert diff.max() < tolerance, diff.max()
    linear = np.interp(ts, tk, phik)  # the fast path alone, where it is not taken, is worse
    if tolerance < 1e-3 and (drift or wobble):
        assert np.abs(np.mod(linear - exact + np.pi, 2 * np.pi) - np.pi).max() / ARCSEC > 1e-3


# -- statistics on known crossings ---------------------------------------------


#: module fixtures built once under -n: their tests on one worker (tests/conftest.py)
XDIST_SHARED = ("simulated", "moderate")


@pytest.fixture(scope="module")
def fake():
    return make_fake(n_periods=2)


@pytest.fixture(scope="module")
def moderate(fake):
    """200 noise draws of two rings at SNR ~ 70."""
    return _draws(fake, 200, noise=200.0, seed=11)


@pytest.mark.slow
def test_phase_and_amplitude_errors_are_the_scatter(moderate):
    zp, za, n = moderate
    assert n == 400 and len(zp) == 400
    for z in (zp, za):
        assert _in_band(z), _rms(z)
        assert abs(np.mean(z)) < 3 / np.sqrt(len(z))


@pytest.mark.slow
def test_the_band_rejects_errors_twice_too_small_or_too_large(moderate):
    """Negative control: the same detections with their errors halved or
    doubled fail the band."""
    zp, za, _ = moderate
    for z in (zp, za):
        assert not _in_band(2.0 * z) and not _in_band(0.5 * z)


@pytest.mark.slow
def test_high_snr_crossings_are_unbiased(fake):
    """SNR ~ 1.4e4 (Jupiter at 143 GHz, the table's noise): errors of
    0.016 arcsec and 1e-4 K still describe the scatter."""
    zp, za, n = _draws(fake, 120, noise=1.0, seed=12, config=Config())
    assert n == 240
    for z in (zp, za):
        assert _in_band(z), _rms(z)
        assert abs(np.mean(z)) < 3 / np.sqrt(len(z))


def _one_over_f(rng, sigma):
    """A slow drift: random sinusoids of periods 5-300 s, 10 white sd each."""
    periods = rng.uniform(5.0, 300.0, 8)
    phases = rng.uniform(0, 2 * np.pi, 8)
    amp = 10.0 * sigma * rng.standard_normal(8)

    def baseline(t):
        return np.sum(amp[:, None] * np.sin(2 * np.pi * t[None, :] / periods[:, None]
                                            + phases[:, None]), axis=0)
    return baseline


@pytest.mark.slow
def test_flags_gaps_glitches_and_a_slow_drift_do_not_bias(fake):
    rng = np.random.default_rng(13)
    sigma = 200.0 * fake.truth["sigma_white"]
    t0 = fake.data["143-1a"][0][0]
    zp, za, flagged = [], [], []
    for _ in range(200):
        src = fake.draw(rng, sigma=sigma, flagged_fraction=0.1, glitch_rate=0.01,
                        baseline=_one_over_f(rng, sigma),
                        gaps=[(t0 + 100.0, t0 + 400.0), (t0 + 900.0, t0 + 900.1)])
        res = detect([src], LOW_SNR)
        p, a = _z(fake, res)
        zp.append(p)
        za.append(a)
        flagged.append(np.asarray(res.detections["flagged_fraction"]))
    zp, za = np.concatenate(zp), np.concatenate(za)
    assert len(zp) == 400
    assert abs(np.mean(np.concatenate(flagged)) - 0.1) < 0.01
    for z in (zp, za):
        assert _in_band(z), _rms(z)
        assert abs(np.mean(z)) < 3 / np.sqrt(len(z))


def test_glitches_are_clipped_and_counted(fake):
    rng = np.random.default_rng(14)
    src = fake.draw(rng, sigma=200.0 * fake.truth["sigma_white"], glitch_rate=0.02, glitch_sigma=50.0)
    clean = fake.draw(np.random.default_rng(14), sigma=200.0 * fake.truth["sigma_white"])
    a, b = detect([src], LOW_SNR).detections, detect([clean], LOW_SNR).detections
    assert np.all(a["n_samples"] < b["n_samples"])  # the glitches on the source are gone
    zp, _ = _z(fake, detect([src], LOW_SNR))
    assert np.all(np.abs(zp) < 4)


@pytest.mark.slow
def test_a_moving_spin_axis_measures_the_phase_about_the_mean_axis():
    """The axis drifts 60 arcsec over the hour's ring: the phase measured
    (each circle about its own axis) is the crossing's about the mean
    axis, the ring table's, within its error."""
    fake = make_fake(n_periods=2, period_s=3600.0, axis_drift_arcsec_per_hour=60.0)
    zp, za, n = _draws(fake, 100, noise=200.0, seed=15)
    assert n == 200
    assert abs(_rms(zp) - 1.0) < 0.2 and abs(np.mean(zp)) < 3 / np.sqrt(len(zp))
    res = detect([fake.draw(np.random.default_rng(1), sigma=fake.truth["sigma_white"])], LOW_SNR)
    axis = np.stack(fake.truth["spin_axis"])
    rings = res.rings
    lon, lat = np.radians(rings["spin_lon_deg"]), np.radians(rings["spin_lat_deg"])
    got = np.stack([np.cos(lat) * np.cos(lon), np.cos(lat) * np.sin(lon), np.sin(lat)], -1)
    mine = np.isin(rings["ring"], fake.truth["ring"])
    sep = np.arccos(np.clip(np.sum(got[mine] * axis, axis=1), -1, 1)) / ARCSEC
    assert np.all(sep < 0.5)  # the mean of a linear drift is its middle (knots 10 s apart)


# -- pointing periods ----------------------------------------------------------


def test_periods_segmented_from_the_attitude_give_the_same_detections():
    """Periods of 58 min, one an hour: segmented from the attitude's
    repointings, numbered by the mission's hours."""
    fake = make_fake(n_periods=2, period_s=3480.0)
    src = fake.draw(np.random.default_rng(16), sigma=200.0 * fake.truth["sigma_white"])
    given = detect([src], LOW_SNR).detections
    bare = make_fake(n_periods=2, period_s=3480.0, with_periods=False)
    bare.data, bare.noisy = src.data, src.noisy
    seg = detect([bare], LOW_SNR)
    found = seg.detections
    assert len(found) == len(given) == 2
    assert np.all(np.diff(found["ring"]) > 0)
    dphi = (np.asarray(found["phase_deg"]) - np.asarray(given["phase_deg"])) * 3600
    assert np.all(np.abs(dphi) < 0.3 * np.asarray(given["phase_fit_err_arcsec"]))
    # rings numbered as the mission's hours from mission.start
    hours = (src.epoch.time(0.5 * (src.pointing_periods[1] + src.pointing_periods[2])).tdb
             - Config().start_time.tdb).to_value("hour")
    assert np.array_equal(np.asarray(found["ring"]), np.floor(hours).astype(int))


def test_two_segmented_periods_in_one_ring_hour_are_refused():
    bare = make_fake(n_periods=2, period_s=1500.0, with_periods=False)
    with pytest.raises(InputError, match="two pointing periods in ring"):
        detect([bare], LOW_SNR)


@pytest.mark.parametrize("drift", [162.0, 600.0])
def test_a_continuous_scan_is_refused(drift):
    """An axis that never stands still (600 arcsec/h: faster than a
    repointing's threshold throughout), or drifts slower than the
    threshold but 80 arcsec from its mean within the stretch (162/h)."""
    bare = make_fake(n_periods=1, period_s=3600.0, with_periods=False,
                     axis_drift_arcsec_per_hour=drift)
    with pytest.raises(InputError, match="continuous scan|no still spin axis"):
        detect([bare], LOW_SNR)


# -- bad input -----------------------------------------------------------------


class _NoTimes:
    def __init__(self, fake):
        self.f = fake
        for k in ("epoch", "detectors", "units", "t_start", "t_stop", "pointing_periods"):
            setattr(self, k, getattr(fake, k))

    def attitude(self, t0, t1):
        return self.f.attitude(t0, t1)

    def window(self, det, t0, t1):
        w = self.f.window(det, t0, t1)
        return Window(det, None, w.signal, w.good)


def test_a_stream_without_time_stamps_is_refused(fake):
    with pytest.raises(InputError, match="time stamps"):
        detect([_NoTimes(fake.draw(np.random.default_rng(1), sigma=1e-3))], LOW_SNR)


def test_pointing_that_does_not_cover_the_data_is_refused(fake):
    src = fake.draw(np.random.default_rng(1), sigma=1e-3)
    src.att_t, src.att_q = fake.att_t[:-200], fake.att_q[:-200]
    with pytest.raises(InputError, match="does not cover"):
        detect([src], LOW_SNR)


def test_a_detector_unknown_to_the_focal_plane_is_refused(fake):
    src = fake.draw(np.random.default_rng(1), sigma=1e-3)
    src.data = {"not-a-detector": src.data["143-1a"]}
    src.noisy = {"not-a-detector": src.noisy["143-1a"]}
    src.detectors = ("not-a-detector",)
    with pytest.raises(InputError, match="unknown to the focal plane"):
        detect([src], LOW_SNR)


def test_empty_windows_are_refused(fake):
    """The samples half a turn away from every crossing."""
    src = fake.draw(np.random.default_rng(1), sigma=1e-3)
    t, clean = src.data["143-1a"]
    src.data = {"143-1a": (t + 30.0, clean)}
    with pytest.raises(InputError, match="every window is empty"):
        detect([src], LOW_SNR)


def test_cli_refuses_a_litebird_file_without_a_time_scale(tmp_path, capsys):
    path = tmp_path / "obs.h5"
    with h5py.File(path, "w") as h5:
        h5.attrs["det_idx"] = [0]
        h5["tod"] = np.zeros((1, 10))
    assert main(["detect", str(path), "-o", str(tmp_path / "d.ecsv")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "time scale" in err and "--time-scale" in err


def test_cli_refuses_a_file_of_no_known_layout(tmp_path, capsys):
    path = tmp_path / "other.h5"
    with h5py.File(path, "w") as h5:
        h5.attrs["format"] = "something else"
    assert main(["detect", str(path), "-o", str(tmp_path / "d.ecsv")]) == 2
    err = capsys.readouterr().err
    assert "none of the package's TOD layout" in err and "TOAST 3's" in err


# -- outputs -------------------------------------------------------------------


def test_columns_start_with_the_simulators():
    from planck_bayes.simulation.storage import DETECTION_COLUMNS

    assert DETECT_COLUMNS[:len(DETECTION_COLUMNS)] == DETECTION_COLUMNS


def test_written_lists_read_back_as_lsq_and_sample_read_them(fake, tmp_path):
    from planck_bayes.detections.csv import read_detections_csv
    from planck_bayes.simulation.storage import read_simulation

    config = Config().override(mission__n_rings=20000, noise__snr_min=5.0)
    res = detect([fake.draw(np.random.default_rng(2), sigma=fake.truth["sigma_white"])], config)
    assert res.counts["clock_rings"] == [0, 19999]
    det_path, ring_path = write_detections(res, tmp_path / "d.ecsv")
    assert ring_path.name == "d.rings.ecsv"
    sim = read_simulation(det_path)
    assert sim.truth is None and list(sim.detections.colnames) == list(DETECT_COLUMNS)
    assert np.array_equal(sim.detections["phase_deg"], res.detections["phase_deg"])
    assert list(sim.rings["ring"]) == [0, 100, 101, 19999]
    csv_path, _ = write_detections(res, tmp_path / "d.csv")
    back = read_detections_csv(csv_path, rings=sim.rings)
    assert np.array_equal(np.asarray(back["phase_deg"]), np.asarray(res.detections["phase_deg"]))


# -- on simulate --tod's streams (planck_bayes/tod/simulate.py) ---------------

#: Jupiter (rings 2049-2237) and Neptune (2998-3067) of the default mission.
TOD_RINGS = 3100


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    """simulate's direct list and its streams, then detect through the CLI."""
    import json

    from planck_bayes.simulation.simulator import simulate
    from planck_bayes.simulation.storage import read_simulation
    from planck_bayes.tod.simulate import simulate_tod

    out = tmp_path_factory.mktemp("tod")
    config = Config().override(mission__n_rings=TOD_RINGS)
    sim = simulate(config)
    sim.write(out / "direct.ecsv")
    files = simulate_tod(config, out, simulation=sim)
    assert len(files) == 2
    det = out / "detected.ecsv"
    assert main(["detect", *map(str, files), "--rings", str(TOD_RINGS), "-o", str(det),
                 "--no-progress"]) == 0
    assert main(["lsq", str(det), "--json", str(out / "lsq.json")]) == 0
    return (read_simulation(out / "direct.ecsv"), read_simulation(det),
            json.loads((out / "lsq.json").read_text()), files)


def _matched(direct, detected):
    key = {(int(r), str(d), str(p)): i for i, (r, d, p) in
           enumerate(zip(direct["ring"], direct["detector"], direct["planet"]))}
    idx = np.array([key.get((int(r), str(d), str(p)), -1) for r, d, p in
                    zip(detected["ring"], detected["detector"], detected["planet"])])
    assert np.all(idx >= 0)  # every detection is one the simulator made
    return direct[idx], detected


@pytest.mark.slow
def test_detect_on_simulated_streams_agrees_with_the_direct_list(simulated):
    """Phases within the two lists' errors (the direct list's phase carries
    eq. 9's draw, sigma_nu included; detect's the streams' noise alone);
    amplitudes below SNR 1e4 likewise. Above it (errors below 1e-4 of the
    peak) the two models part by 4e-5 of the peak (measured; detect aligns
    the circles by the planet's motion over the ring, the direct list holds
    the planet at mid-ring), and the excess is held below 1e-4."""
    direct, detected = _matched(simulated[0].detections, simulated[1].detections)
    assert len(detected) > 0.9 * len(direct)
    dphase = np.mod((np.asarray(detected["phase_deg"]) - np.asarray(direct["phase_deg"])) * DEG
                    + np.pi, 2 * np.pi) - np.pi
    zp = dphase / ARCSEC / np.hypot(direct["phase_err_arcsec"], detected["phase_fit_err_arcsec"])
    assert _in_band(zp) and abs(np.mean(zp)) < 3 / np.sqrt(len(zp)), (_rms(zp), np.mean(zp))
    da = np.asarray(detected["amplitude_k"]) - np.asarray(direct["amplitude_k"])
    za = da / np.hypot(direct["amplitude_err_k"], detected["amplitude_err_k"])
    low = np.asarray(detected["snr"]) < 1e4
    assert low.sum() > 600
    assert _in_band(za[low]) and abs(np.mean(za[low])) < 3 / np.sqrt(low.sum()), _rms(za[low])
    e2 = np.square(direct["amplitude_err_k"]) + np.square(detected["amplitude_err_k"])
    excess = np.mean((da**2 - e2)[~low] / np.square(direct["amplitude_k"])[~low])
    assert np.sqrt(max(excess, 0.0)) < 1e-4
    assert abs(np.median(detected["chi2_red"]) - 1.0) < 0.15


@pytest.mark.slow
def test_lsq_on_detects_list_recovers_the_truth(simulated):
    truth = simulated[0].truth.calibration.as_arcsec()
    for row in simulated[2]:
        pull = (row["estimate_arcsec"] - truth[row["parameter"] + "_arcsec"]) / row["formal_error_arcsec"]
        assert abs(pull) < 3, (row, truth)


@pytest.mark.slow
def test_the_ring_table_is_the_direct_lists(simulated):
    """Mid epochs to the microsecond and the reported axes to 1e-6 arcsec
    on the data's rings; the mission's first and last rings added."""
    direct, detected = simulated[0].rings, simulated[1].rings
    assert detected["ring"][0] == 0 and detected["ring"][-1] == TOD_RINGS - 1
    j = np.searchsorted(direct["ring"], detected["ring"])
    assert np.all(direct["ring"][j] == detected["ring"])
    inner = slice(1, -1)
    assert np.abs(direct["mjd_tdb"][j] - detected["mjd_tdb"])[inner].max() * 86400 < 1e-6
    for col in ("spin_lon_deg", "spin_lat_deg"):
        assert np.abs(direct[col][j] - detected[col])[inner].max() * 3600 < 1e-6
    assert np.abs(direct["mjd_tdb"][j] - detected["mjd_tdb"]).max() * 86400 < 1e-6


def test_a_full_stream_is_read_window_by_window_and_detects_the_same():
    """The same crossings in a file holding every sample of the rings (as
    litebird_sim writes): the reader turns to window-by-window reads after
    the first span, and the detections equal the windows-only file's."""
    from planck_bayes.tod import detect as module

    windows = make_fake(n_periods=2, period_s=600.0)
    full = make_fake(n_periods=2, period_s=600.0, window_fwhm=1e4)
    assert len(full.data["143-1a"][0]) > 50 * len(windows.data["143-1a"][0])
    seen = []
    original = module._Reader.first_use

    def spy(self, det, n_read, n_used):
        original(self, det, n_read, n_used)
        seen.append(det in self.per_window)

    module._Reader.first_use = spy
    try:
        a = detect([windows], Config()).detections
        b = detect([full], Config()).detections
    finally:
        module._Reader.first_use = original
    assert seen == [False, True]
    assert len(a) == len(b) == 2
    for col in ("phase_deg", "amplitude_k", "n_samples"):
        assert np.allclose(a[col], b[col], rtol=1e-12, atol=0)


@pytest.mark.parametrize("eta_arcmin", [0.0, 1.0, 4.0, 8.0])
def test_noise_free_crossings_are_exact(eta_arcmin):
    """No noise: the phase to 1e-4 arcsec, the peak to 3e-5 of itself
    (measured 6e-5 arcsec and 1.1e-5: the planet's motion over the ring,
    from five ephemeris epochs, and each circle's gain from the nominal
    ordinate; with the planet held fixed, 2e-8 arcsec and 2.5e-6)."""
    fake = make_fake(n_periods=2, period_s=600.0, eta_arcmin=eta_arcmin)
    d = detect([fake], Config().override(noise__snr_min=1e-9)).detections
    assert len(d) == 2
    dphase = (np.asarray(d["phase_deg"]) * DEG - fake.truth["phase"]) / ARCSEC
    assert np.abs(dphase).max() < 1e-4
    assert np.abs(np.asarray(d["amplitude_k"]) / fake.truth["amplitude"] - 1).max() < 3e-5


@pytest.mark.slow
def test_memory_is_bounded_by_the_reader_not_the_files(simulated, monkeypatch):
    """detect on the 43 MiB of streams with the reader's budget cut to
    2e5 samples (and the fits' to 2e4) allocates at its peak less than a
    third of the files."""
    import tracemalloc

    from planck_bayes.tod import detect as module
    from planck_bayes.tod.hdf5 import open_tod

    files = simulated[3]
    size = sum(Path(f).stat().st_size for f in files)
    monkeypatch.setattr(module, "_READ_BUDGET", 200_000)
    monkeypatch.setattr(module, "_FIT_BUDGET", 20_000)
    config = Config().override(mission__n_rings=TOD_RINGS)
    sources = [open_tod(f) for f in files]
    try:
        detect(sources[:1], config)  # warm-up: ephemeris, focal plane
        tracemalloc.start()
        result = detect(sources, config)
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
    finally:
        for s in sources:
            s.close()
    assert len(result.detections) == len(simulated[1].detections)
    assert peak < size / 3, (peak / 2**20, size / 2**20)


@pytest.mark.slow
def test_a_file_larger_than_the_memory_it_is_allowed_is_streamed(tmp_path):
    """A full stream (every sample of 20 ten-minute rings at 200 Hz: 41 MB
    on disk, the crossings' windows 0.5 % of it) detected under
    tracemalloc with the package's budgets: the peak allocated is a fifth
    of the file at most (measured 3.9 MB), and every ring is detected."""
    import tracemalloc

    from planck_bayes.tod.hdf5 import TodWriter, open_tod

    period_s, rate_hz = 600.0, 200.0
    fake = make_fake(n_periods=20, period_s=period_s, rate_hz=rate_hz)
    det = fake.detectors[0]
    t_win, clean = fake.data[det]
    rng = np.random.default_rng(5)
    ring, starts, stops = fake.pointing_periods
    path = tmp_path / "full.h5"
    with TodWriter(path, epoch=fake.epoch, boresight_deg=85.0, spin_rpm=1.0) as w:
        w.append_attitude(fake.att_t, fake.att_q)
        w.pointing_periods(ring, starts, stops)
        for start in starts:  # the fake's grid of sample times, the planet where it keeps samples
            t = start + (np.arange(int(period_s * rate_hz)) + 0.37) / rate_hz
            y = 1e-3 * rng.standard_normal(len(t))
            i0, i1 = np.searchsorted(t_win, [t[0], t[-1] + 1e-9])
            y[np.searchsorted(t, t_win[i0:i1])] += clean[i0:i1]
            w.append(det, t, y)
    size = path.stat().st_size
    assert size > 40e6
    with open_tod(path) as source:
        detect([source], Config())  # warm-up: ephemeris, focal plane
        tracemalloc.start()
        try:
            result = detect([source], Config())
            peak = tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()
    assert len(result.detections) == len(starts)
    assert peak < size / 5, (peak / 1e6, size / 1e6)


@pytest.mark.parametrize("apart_deg, kept", [(0.3, ["jupiter"]), (30.0, ["jupiter", "neptune"])])
def test_a_fainter_planet_in_a_brighter_ones_window_is_not_fitted(apart_deg, kept):
    """Jupiter and Neptune crossing one detector on one ring (May 2009):
    Neptune's window would hold Jupiter's signal; it is dropped as
    confused, unless the crossings are far apart on the circle. A planet
    the table's noise cannot detect (Neptune 1.4 deg from the circle) is
    not a candidate."""
    from types import SimpleNamespace

    from planck_bayes.mission.focalplane import default_focal_plane
    from planck_bayes.tod.detect import _detectable

    fp = default_focal_plane()
    det_idx = np.array([fp.index("857-1"), fp.index("LFI-27M")])
    planets = ("jupiter", "neptune")
    geo = SimpleNamespace(radius=np.array([[20.0 * ARCSEC], [1.1 * ARCSEC]]))
    counts = {}
    P, D, Q = np.zeros(3, int), np.array([0, 0, 1]), np.array([0, 1, 1])
    psi = np.radians([100.0, 100.0 + apart_deg, 50.0])
    eta = np.array([0.5, 0.2, 84.0]) * ARCMIN
    out = _detectable(P, D, Q, psi, eta, det_idx, fp, geo, planets, Config(), 85 * DEG, 5.0, counts)
    assert [planets[q] for q in out[2]] == kept
    assert counts["undetectable"] == 1 and counts["confused"] == 2 - len(kept)


@pytest.mark.slow
def test_1f_noise_baselines_flags_and_glitches_in_simulated_streams_do_not_bias(tmp_path):
    """simulate --tod's Jupiter transit (2240 rings; the 143 and 217 GHz
    and 30 GHz detectors, the 1/f noise's FFT over every ring being the
    cost) with [tod] 1/f noise (knee 0.2 Hz), a baseline of 10 mK per
    ring, 5 % of the samples flagged and glitches of 30 sd at 0.5 Hz:
    phases and amplitudes (SNR < 1e4) within the two lists' errors of
    simulate's direct list."""
    from planck_bayes.simulation.simulator import simulate
    from planck_bayes.tod.hdf5 import open_tod
    from planck_bayes.tod.simulate import simulate_tod

    config = Config().override(mission__n_rings=2240, mission__channels=[30, 143, 217],
                               tod__knee_hz=0.2, tod__baseline_k=0.01,
                               tod__flagged_fraction=0.05, tod__glitch_rate_hz=0.5)
    sim = simulate(config)
    files = simulate_tod(config, tmp_path, simulation=sim)
    sources = [open_tod(f) for f in files]
    try:
        result = detect(sources, config)
    finally:
        for s in sources:
            s.close()
    direct, found = _matched(sim.detections, result.detections)
    assert len(found) > 0.9 * len(direct)
    assert abs(np.mean(found["flagged_fraction"]) - 0.05) < 0.005
    dphase = np.mod((np.asarray(found["phase_deg"]) - np.asarray(direct["phase_deg"])) * DEG
                    + np.pi, 2 * np.pi) - np.pi
    zp = dphase / ARCSEC / np.hypot(direct["phase_err_arcsec"], found["phase_fit_err_arcsec"])
    za = ((np.asarray(found["amplitude_k"]) - np.asarray(direct["amplitude_k"]))
          / np.hypot(direct["amplitude_err_k"], found["amplitude_err_k"]))
    low = np.asarray(found["snr"]) < 1e4
    assert low.sum() > 200
    for z in (zp, za[low]):
        assert _in_band(z) and abs(np.mean(z)) < 3 / np.sqrt(len(z)), (_rms(z), np.mean(z))


def test_periods_from_the_configurations_attitude_table(fake, tmp_path):
    """A file without pointing periods, the mission's [attitude] table
    giving them (its epochs in UTC, the file's in TDB): ring k is the
    table's row k, and the detections are those of the file's periods, the
    mid epochs to the millisecond of the table's ISO strings."""
    from planck_bayes.mission.attitude import AttitudeTable, write_attitude

    src = fake.draw(np.random.default_rng(17), sigma=200.0 * fake.truth["sigma_white"])
    given = detect([src], LOW_SNR).detections
    ring, t0, t1 = fake.pointing_periods
    lon = np.zeros(len(ring))
    table = AttitudeTable(fake.epoch.jd_tdb(t0), fake.epoch.jd_tdb(t1), lon, lon)
    path = write_attitude(table, tmp_path / "attitude.ecsv", time_scale="utc")
    config = LOW_SNR.override(attitude__file=str(path), mission__start="2009-10-01",
                              mission__n_rings=2)
    bare = fake.draw(np.random.default_rng(17), sigma=200.0 * fake.truth["sigma_white"])
    bare.pointing_periods = None
    found = detect([bare], config).detections
    assert list(found["ring"]) == [0, 1]
    assert np.allclose(found["phase_deg"], given["phase_deg"], rtol=0, atol=1e-9)
    assert np.abs(np.asarray(found["mjd_tdb"]) - np.asarray(given["mjd_tdb"])).max() * 86400 < 1e-3


def test_an_attitude_at_the_samples_rate_is_thinned_to_the_same_detections():
    """Quaternions every 5 ms (litebird_sim writes one per sample) give the
    detections of quaternions every 10 s."""
    coarse = make_fake(n_periods=2, period_s=600.0)
    dense = make_fake(n_periods=2, period_s=600.0, attitude_step_s=0.005)
    assert len(dense.att_t) > 1000 * len(coarse.att_t) / 10
    a = detect([coarse], Config()).detections
    b = detect([dense], Config()).detections
    assert len(a) == len(b) == 2
    assert np.abs(np.asarray(a["phase_deg"]) - np.asarray(b["phase_deg"])).max() * 3600 < 1e-6
    assert np.allclose(a["amplitude_k"], b["amplitude_k"], rtol=1e-9, atol=0)


def test_sources_without_a_context_manager_are_managed():
    from planck_bayes.tod.sources import managed

    class Plain:
        closed = False

    class Closable(Plain):
        def close(self):
            self.closed = True

    with managed(Plain()) as p:
        assert not p.closed
    c = Closable()
    with managed(c) as got:
        assert got is c
    assert c.closed


def _litebird_file(path, fake, *, rate_hz):
    """The fake's one ring as litebird_sim's write_observations lays it out
    (docs/interop.md): every sample of the ring, the attitude at 1 Hz from
    the ring's start, the start times as MJD strings (TDB)."""
    import json

    from planck_bayes.mission import focalplane_io as fio
    from planck_bayes.mission.focalplane import default_focal_plane

    det = fake.detectors[0]
    t, y = fake.data[det][0], fake.noisy[det][0]
    grid = np.round((t - t[0]) * rate_hz).astype(np.int64)
    tod = np.zeros((1, grid[-1] + 1), dtype=np.float64)
    tod[0, grid] = y  # the fake holds every sample (window_fwhm huge)
    att = "pointing_provider_rot_quaternion"
    t_q = np.arange(fake.att_t[0], fake.att_t[-1], 1.0)
    start = fake.epoch.time(t[0]).tdb
    start_q = fake.epoch.time(t_q[0]).tdb
    with h5py.File(path, "w") as f:
        f.create_dataset("tod", data=tod)
        f.create_dataset(att, data=slerp(fake.att_t, fake.att_q, t_q))
        fp = default_focal_plane().select(detectors=[det])
        f.create_dataset("rot_quaternion_0000", data=fio.to_quaternions(fp, frame="litebird"))
        f.attrs["det_idx"] = "[0]"
        f["tod"].attrs.update({"start_time": f"{start.mjd:.16f}", "mjd_time": True,
                               "sampling_rate_hz": rate_hz, "units": "K_CMB",
                               "detectors": json.dumps([{"name": det}])})
        f[att].attrs.update({"start_time": f"{start_q.mjd:.16f}", "mjd_time": True,
                             "sampling_rate_hz": 1.0})
    return path


def test_detect_reads_a_litebird_sim_file_through_the_cli(tmp_path, capsys):
    """A ring written in litebird_sim's layout (every sample, no pointing
    periods: segmented from the attitude) gives, through `planck-bayes
    detect --time-scale tdb`, the detection of the same ring in memory."""
    pytest.importorskip("planck_bayes.tod.litebird")
    from planck_bayes.simulation.storage import read_simulation

    fake = make_fake(n_periods=1, period_s=900.0, window_fwhm=1e4, phase0_deg=0.0)
    src = fake.draw(np.random.default_rng(21), sigma=200.0 * fake.truth["sigma_white"])
    path = _litebird_file(tmp_path / "obs.h5", src, rate_hz=200.0)
    src.pointing_periods = None
    config = LOW_SNR.override(mission__start="2009-10-01", mission__n_rings=10)
    want = detect([src], config).detections
    toml = tmp_path / "m.toml"
    toml.write_text('[mission]\nstart = "2009-10-01"\nn_rings = 10\n\n[noise]\nsnr_min = 5.0\n')
    out = tmp_path / "d.ecsv"
    assert main(["detect", str(path), "--config", str(toml), "--time-scale", "tdb",
                 "-o", str(out), "--no-progress"]) == 0, capsys.readouterr().err
    got = read_simulation(out).detections
    assert len(got) == len(want) == 1
    assert abs(float(got["phase_deg"][0]) - float(want["phase_deg"][0])) * 3600 < 0.05 * float(
        want["phase_fit_err_arcsec"][0])
    assert abs(float(got["amplitude_k"][0]) / float(want["amplitude_k"][0]) - 1) < 1e-3
