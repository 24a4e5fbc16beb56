"""The simulator's pointing-noise effects: a correlated star
tracker, gain drift, the planet at each detection's crossing time; each
off by default with the simulator's output unchanged, and bad values
refused with the field named."""

import subprocess
import sys

import numpy as np
import pytest

from planck_bayes.detections.observations import Observations
from planck_bayes.errors import InputError
from planck_bayes.config import Config, load_config
from planck_bayes.model.geometry import transit
from planck_bayes.simulation.simulator import ar1_series, prepare, simulate
from planck_bayes.units import ARCSEC

SHORT = dict(mission__start="2008-09-20", mission__n_rings=400)
OFF = dict(noise__star_tracker_corr_arcsec=0.0, noise__star_tracker_corr_rings=24.0,
           noise__gain_drift_percent=0.0, noise__gain_drift_per="ring",
           noise__planet_at_crossing=False)


@pytest.fixture(scope="module")
def base():
    config = Config().override(**SHORT)
    return config, prepare(config), simulate(config)


def test_defaults_write_the_same_files(tmp_path, base):
    config, _, sim = base
    off = config.override(**OFF)
    assert "star_tracker_corr_arcsec" not in config.to_dict()["noise"]
    assert "hyper_widths" not in config.to_dict()["priors"]
    a = sim.write(tmp_path / "a.ecsv")
    b = simulate(off).write(tmp_path / "b.ecsv")
    for pa, pb in zip(a, b):
        assert pa.read_text().replace("a.rings", "b.rings").replace("a.truth", "b.truth") == pb.read_text()
    # switched on, the key is written and the output differs
    on = config.override(noise__gain_drift_percent=1.0)
    assert on.to_dict()["noise"]["gain_drift_percent"] == 1.0
    assert not np.array_equal(simulate(on).detections["amplitude_k"], sim.detections["amplitude_k"])


def test_ar1_series_is_stationary_with_its_correlation():
    rng = np.random.default_rng(1)
    rho = np.exp(-1.0 / 10.0)
    x = ar1_series(rng.standard_normal((20000, 2)), rho)
    # sd of the variance estimate of a correlated series: ~ sqrt(2 (1 + rho^2)/(1 - rho^2) / n)
    n_eff = 20000 * (1 - rho**2) / (1 + rho**2)
    assert np.allclose(x.var(axis=0), 1.0, atol=4 * np.sqrt(2 / n_eff))
    lag1 = np.mean(x[1:] * x[:-1], axis=0) / x.var(axis=0)
    assert np.allclose(lag1, rho, atol=4 * np.sqrt(1 / n_eff))


def test_correlated_star_tracker_adds_to_the_white_one(base):
    config, prep, sim = base
    on = config.override(noise__star_tracker_corr_arcsec=2.0, noise__star_tracker_corr_rings=50.0)
    sim_on = simulate(on, prepared=prep)
    extra = (sim_on.truth.star_tracker - sim.truth.star_tracker) / ARCSEC  # the AR(1) part
    assert np.all(np.abs(np.diff(extra, axis=0)) < 2.0)  # slow: steps of 2 sqrt(1 - rho^2) ~ 0.4
    lag1 = np.mean(extra[1:] * extra[:-1]) / np.mean(extra**2)
    assert lag1 > 0.9  # exp(-1/50) = 0.98; white would give ~0 +- 0.05
    # the ring table reports the axis moved by the total error
    assert not np.allclose(sim_on.rings["spin_lat_deg"], sim.rings["spin_lat_deg"])


@pytest.mark.parametrize("per", ["ring", "transit", "detection"])
def test_gain_drift_scales_the_amplitudes(base, per):
    config, prep, sim = base
    on = simulate(config.override(noise__gain_drift_percent=2.0, noise__gain_drift_per=per), prepared=prep)
    a, b = sim.detections, on.detections
    # match the rows by (ring, detector): same phases, amplitudes times 1 + g
    pa = {(int(r), str(d)): v for r, d, v in zip(a["ring"], a["detector"], a["phase_deg"])}
    assert all(pa[(int(r), str(d))] == v for r, d, v in zip(b["ring"], b["detector"], b["phase_deg"])
               if (int(r), str(d)) in pa)
    ka = {(int(r), str(d)): v for r, d, v in zip(a["ring"], a["detector"], a["amplitude_k"])}
    gain = np.array([v / ka[(int(r), str(d))] - 1.0 for r, d, v in
                     zip(b["ring"], b["detector"], b["amplitude_k"]) if (int(r), str(d)) in ka])
    assert len(gain) > 300
    if per == "transit":  # one transit here: one draw
        assert 0 < np.abs(gain[0]) < 0.1
    else:
        assert 0.01 < gain.std() < 0.03  # 2 %
    ring = np.array([int(r) for r, d in zip(b["ring"], b["detector"]) if (int(r), str(d)) in ka])
    spread = np.max([np.ptp(gain[ring == r]) for r in np.unique(ring)])
    if per == "detection":
        assert spread > 1e-3
    else:  # one gain per ring (or per transit: one transit here)
        assert spread < 1e-12
    if per == "transit":
        assert np.ptp(gain) < 1e-12


def test_planet_at_crossing_is_one_forward_model():
    """Noise-free: the exact model at the truth reproduces the phases to
    1e-6 arcsec when the estimator places the planet as the simulator did,
    and misses when it keeps it at mid-ring (by Jupiter's motion in up to
    half a minute, about 0.1 arcsec in autumn 2008, mostly across the scan)."""
    config = Config().override(**SHORT, noise__planet_at_crossing=True)
    sim = simulate(config, noise_free=True)
    cal = sim.truth.calibration
    worst, vec = {}, {}
    for flag in (True, False):
        obs = Observations.from_tables(sim.detections, sim.rings,
                                       config.override(noise__planet_at_crossing=flag))
        psi_ref, d_alpha, rho = cal.at(obs.t)
        phase, _ = transit(obs.spin, obs.planet_vec, obs.x, obs.y, boresight=obs.boresight + d_alpha,
                           roll=rho, psi_ref=psi_ref)
        d = np.mod(phase - obs.phase + np.pi, 2 * np.pi) - np.pi
        worst[flag] = np.max(np.abs(d)) / ARCSEC
        vec[flag] = obs.planet_vec
    assert worst[True] < 1e-6
    assert worst[False] > 1e-3
    moved = np.linalg.norm(vec[True] - vec[False], axis=1) / ARCSEC
    assert 0.01 < moved.max() < 0.5


@pytest.mark.parametrize("key, value", [("noise.star_tracker_corr_rings", 0.0),
                                        ("noise.star_tracker_corr_rings", -3.0),
                                        ("noise.star_tracker_corr_arcsec", -1.0),
                                        ("noise.gain_drift_percent", -0.5),
                                        ("priors.width_log_sd", 0.0),
                                        ("priors.width_log_sd", -1.0)])
def test_bad_noise_values_name_the_field(tmp_path, key, value):
    section, name = key.split(".")
    path = tmp_path / "bad.toml"
    path.write_text(f"[{section}]\n{name} = {value}\n")
    with pytest.raises(InputError) as err:
        load_config(path)
    assert key in str(err.value) and str(value) in str(err.value)


def test_bad_hyperparameters_and_gain_mode(tmp_path):
    path = tmp_path / "bad.toml"
    for text, needle in (('[priors]\nhyper_widths = ["spin"]\n', "priors.hyper_widths"),
                         ('[noise]\nnutation_arcsec = 0.0\n[priors]\nhyper_widths = ["nutation"]\n',
                          "noise.nutation_arcsec"),
                         ('[noise]\ngain_drift_per = "year"\n', "noise.gain_drift_per")):
        path.write_text(text)
        with pytest.raises(InputError, match=needle):
            load_config(path)


def test_cli_refuses_a_bad_correlation_length(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[noise]\nstar_tracker_corr_rings = -2.0\n")
    r = subprocess.run([sys.executable, "-m", "planck_bayes", "simulate", "--config", str(bad),
                        "-o", str(tmp_path / "o.ecsv")], capture_output=True, text=True)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "noise.star_tracker_corr_rings" in r.stderr and "-2.0" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "o.ecsv").exists()
