"""The forecast (planck_bayes/studies/forecast.py, forecast_plots.py and the
``forecast`` command): the noise-free list sits on the model, the shared
planets are the simulator's, the gaps, and the forecast sd against the
Monte Carlo dispersion of the posterior's means (with a negative control)."""

import json
import subprocess
import sys

import numpy as np
import pytest
from matplotlib.figure import Figure

from conftest import SHORT
from planck_bayes.studies.forecast import (
    Grid,
    SharedPlanets,
    end_anchor,
    forecast,
    forecast_point,
    monte_carlo_means,
    noise_free_simulation,
    transit_gaps,
)
from planck_bayes.studies.forecast_plots import plot_gaps, plot_sd_vs_start
from planck_bayes.bayes.posterior.density import Posterior
from planck_bayes.cli import main
from planck_bayes.detections.observations import Observations
from planck_bayes.config import Config
from planck_bayes.model.photometry import phase_error
from planck_bayes.simulation.simulator import mission_geometry, simulate, uniform_ring_epochs
from planck_bayes.units import ARCSEC

TINY = Config().override(mission__start="2008-09-15", mission__n_rings=600)


#: module fixtures built once under -n: their tests on one worker (tests/conftest.py)
XDIST_SHARED = ("means",)


@pytest.fixture(scope="module")
def short_noise_free():
    return noise_free_simulation(SHORT)


def test_noise_free_list_sits_on_the_model(short_noise_free):
    sim = short_noise_free
    det = sim.detections
    assert len(det) > 100
    # errors and selection from the noise-free SNR
    snr = np.asarray(det["amplitude_k"]) / np.asarray(det["amplitude_err_k"])
    assert np.allclose(snr, det["snr"], rtol=1e-12)
    assert det["snr"].min() >= SHORT.noise.snr_min
    assert np.all(sim.truth.star_tracker == 0) and np.all(np.isnan(sim.truth.nutation_phase))
    # the posterior's phase residuals at the truth: far below the errors
    obs = Observations.from_simulation(sim)
    post = Posterior(obs, reference=sim.truth.calibration, priors=SHORT.priors)
    r_psi, _ = post.residuals(sim.truth.calibration.as_vector()[None] / ARCSEC)
    assert np.max(np.abs(r_psi[0]) / post.obs.phase_err) < 1e-3
    # against a noisy draw of the same mission, the noise is what differs
    noisy = simulate(SHORT)
    assert abs(len(noisy.detections) - len(det)) < 0.05 * len(det)
    assert not np.allclose(noisy.rings["spin_lat_deg"], sim.rings["spin_lat_deg"])


def test_noise_free_phase_errors_are_eq9(short_noise_free):
    det = short_noise_free.detections
    obs = Observations.from_simulation(short_noise_free)
    n = SHORT.noise
    alpha = obs.boresight + obs.y  # the simulator's first-order opening angle (zero truth offsets)
    expected = phase_error(np.asarray(det["snr"]), obs.sigma_beam, sigma_nu=n.sigma_nu_arcsec * ARCSEC,
                           coefficient=n.phase_coefficient) / np.sin(alpha)
    assert np.allclose(obs.phase_err, expected, rtol=1e-6)


def test_shared_planets_are_the_simulators():
    configs = [SHORT, SHORT.override(mission__start="2008-09-22"),
               SHORT.override(mission__start="2009-02-01")]  # across the 2008-12-31 leap second
    shared = SharedPlanets(configs)
    for c in configs:
        jd, planets = shared.epochs_and_planets(c)
        assert np.max(np.abs(jd - uniform_ring_epochs(c))) * 86400 < 0.003
        geo = mission_geometry(c, ring_epochs=jd)
        assert np.max(np.abs(planets.vectors - geo.planet_vectors)) < 1e-12
    a = forecast_point(SHORT, shared=shared, lsq=False)
    b = forecast_point(SHORT, lsq=False)
    assert np.allclose(a.sd, b.sd, rtol=1e-4)


def test_shared_planets_follow_the_configured_orbit():
    # off the L2 point the forecast sees the planets where the simulator does
    liss = SHORT.override(orbit__kind="lissajous")
    shared = SharedPlanets([SHORT, liss])
    _, at_l2 = shared.epochs_and_planets(SHORT)
    jd, planets = shared.epochs_and_planets(liss)
    geo = mission_geometry(liss, ring_epochs=jd)
    assert np.max(np.abs(planets.vectors - geo.planet_vectors)) < 1e-12
    assert np.max(np.abs(planets.vectors - at_l2.vectors)) > 1e-5  # the orbit moved them


def test_transit_gaps_merge_and_edges():
    transits = [{"first_ring": 240, "last_ring": 479}, {"first_ring": 400, "last_ring": 719},
                {"first_ring": 1440, "last_ring": 1679}]
    assert transit_gaps(transits, 2400, 1.0) == [(0, 10), (30, 60), (70, 100)]
    assert transit_gaps([{"first_ring": 0, "last_ring": 2399}], 2400, 1.0) == []
    assert transit_gaps([], 48, 1.0) == [(0, 2)]


def test_grid_points_and_bad_axis():
    grid = Grid(TINY, {"mission__start": ["2008-09-15", "2008-09-22"],
                       "mission__strategy": ["sinusoidal", "precessional"]})
    points = grid.points()
    assert len(points) == len(grid) == 4
    assert [o["mission__strategy"] for o, _ in points] == ["sinusoidal", "precessional"] * 2
    assert points[3][1].mission.start == "2008-09-22"
    with pytest.raises(ValueError, match="mission.strategy"):
        Grid(TINY, {"mission__strategy": ["spiral"]}).points()


def test_end_anchor_limits():
    p = forecast_point(SHORT, lsq=False)
    assert np.allclose(end_anchor(p, 1e6), p.sd, rtol=1e-6)
    tight = end_anchor(p, 1e-3)
    assert np.all(tight <= p.sd * (1 + 1e-9))
    assert tight[1] < 0.2 * p.sd[1]  # a drift pinned at both ends
    with pytest.raises(ValueError, match="sigma_arcsec"):
        end_anchor(p, 0.0)


# -- the forecast against the Monte Carlo ------------------------------------

R = 48


@pytest.fixture(scope="module")
def means():
    return monte_carlo_means(SHORT, R)


def _within(sd_mc, sd_fc, realisations, n_sigma=3.5):
    """|log(sd_mc / sd_fc)| below n_sigma of its sampling sd, 1/sqrt(2 (R - 1))."""
    return np.abs(np.log(sd_mc / sd_fc)) < n_sigma / np.sqrt(2 * (realisations - 1))


def _joint_within(means, cov, n_sigma=3.5):
    """The whitened deviations of the means from their average: chi^2 with
    6 (R - 1) dof, its ratio to them within n_sigma of 1 (sd sqrt(2 / dof))."""
    d = means - means.mean(axis=0)
    dof = d.size - d.shape[1]
    chi2 = np.einsum("ri,ij,rj->", d, np.linalg.inv(cov), d) / dof
    return abs(chi2 - 1) < n_sigma * np.sqrt(2 / dof), chi2


@pytest.mark.slow
def test_forecast_matches_posterior_mean_dispersion(means):
    """The forecast sd against the Monte Carlo sd of the posterior's means,
    at R = 48: a weak check, not the documented 10 % (that is the slow
    test below). Per parameter the band is 3.5 / sqrt(2 (R - 1)) = 0.36 in
    log sd, a ratio between 0.70 and 1.43; the whole covariance (chi^2 with
    6 (R - 1) = 282 dof, within 3.5 sd of its mean) catches a forecast sd
    off by a common factor outside about 0.88-1.19, and does catch one off
    by 25 % either way on these realisations."""
    fc = forecast_point(SHORT, lsq=False)
    sd_mc = means.std(axis=0, ddof=1)
    assert np.all(_within(sd_mc, fc.sd, R)), (sd_mc, fc.sd)
    ok, chi2 = _joint_within(means, fc.cov)
    assert ok, chi2
    for k in (0.75, 1.25):  # the power claimed: a common 25 % error fails
        assert not _joint_within(means, k**2 * fc.cov)[0], k


@pytest.mark.slow
def test_forecast_within_10_percent_in_scale_of_posterior_mean_dispersion():
    """docs/forecast.md's 10 %, as far as a test can afford it: the number
    of realisations is the one that makes the band of the whole-covariance
    test (chi^2 of the whitened deviations, 6 (R - 1) dof, its ratio to
    them within 3.5 sd = 3.5 sqrt(2 / dof) of 1) no wider than what a
    forecast whose sd are all 10 % too large does to the ratio, 1 - 1/1.1^2
    = 0.17: R = 137, 21 s on an idle machine. So an observed common
    disagreement beyond 10 % fails; a true one of exactly 10 % only about
    half the time. The power is checked on these realisations: the forecast
    scaled by the factors that move the ratio by 5.5 sd (3.5 for the band,
    2 for 98 % power), 1.17 and 0.887, must fail. Per parameter the band
    at this R is 3.5 / sqrt(2 (R - 1)) = 0.21 in log sd, 24 %: checking
    each of the six to 10 % takes R = 676 (passed once, 140 s with two
    workers on a loaded 2-core machine; not kept for its cost), and the 18
    ratios of the default missions to 10 % are
    benchmarks/forecast_validation.py's, at R = 500."""
    dof_needed = 2 * (3.5 / (1 - 1 / 1.1**2)) ** 2
    r10 = int(np.ceil(1 + dof_needed / 6))
    assert 3.5 * np.sqrt(2 / (6 * (r10 - 1))) <= 1 - 1 / 1.1**2
    means = monte_carlo_means(SHORT, r10)
    assert means.shape == (r10, 6)
    fc = forecast_point(SHORT, lsq=False)
    assert np.all(_within(means.std(axis=0, ddof=1), fc.sd, r10)), means.std(axis=0, ddof=1) / fc.sd
    ok, chi2 = _joint_within(means, fc.cov)
    assert ok, chi2
    shift = 5.5 * np.sqrt(2 / (6 * (r10 - 1)))  # the band's 3.5 sd and 2 sd of power
    for k in (1 / np.sqrt(1 - shift), 1 / np.sqrt(1 + shift)):  # 1.17 and 0.887
        assert not _joint_within(means, k**2 * fc.cov)[0], (k, chi2)


@pytest.mark.slow
def test_negative_control_independent_detections_fail(means):
    fc = forecast_point(SHORT, lsq=False, ring_errors=False)
    assert not np.all(_within(means.std(axis=0, ddof=1), fc.sd, R))


# -- plots and the command line -----------------------------------------------

def test_plots_return_figures():
    pts = forecast(Grid(TINY, {"mission__start": ["2008-09-08", "2008-09-15"]}), lsq=False)
    fig = plot_sd_vs_start(pts)
    assert isinstance(fig, Figure) and len(fig.axes) == 2
    assert len(fig.axes[0].lines) == 6 and fig.axes[1].patches
    gaps = plot_gaps(pts)
    assert isinstance(gaps, Figure) and gaps.axes[0].lines


def test_cli_forecast_writes_markdown_json_pngs(tmp_path, capsys):
    rc = main(["forecast", "--rings", "600", "--start-dates", "2008-09-08:2008-09-15:7",
               "--detectors", "217-1", "--focal-plane", "fixed", "--output-dir", str(tmp_path)])
    assert rc == 0
    text = capsys.readouterr().out
    assert "| start | detections |" in text and "## Transit calendar" in text
    rows = json.loads((tmp_path / "forecast.json").read_text())
    assert [r["start"] for r in rows] == ["2008-09-08", "2008-09-15"]
    assert set(rows[0]["sd_arcsec"]) == {"psi_ref0", "psi_ref1", "alpha_frp0", "alpha_frp1",
                                         "rho0", "rho1"}
    assert rows[0]["offsets"]["fixed"]["dy_sd_arcsec"]["217-1"] > 0
    assert rows[0]["longest_gap_days"] > 0 and rows[0]["transits"]
    for png in ("forecast_sd.png", "forecast_gaps.png"):
        assert (tmp_path / png).read_bytes()[:4] == b"\x89PNG"


@pytest.mark.parametrize("args, needle", [
    (["--start-dates", "2008-13-01:2009-01-01:7"], "--start-dates"),
    (["--start-dates", "2008-01-01:2008-02-01:0"], "--start-dates"),
    (["--start-dates", "2008-01-01:2008-02-01"], "--start-dates"),
    (["--vary", "noise.bogus=1,2"], "--vary"),
    (["--vary", "noise.star_tracker_arcsec=1,x"], "--vary noise.star_tracker_arcsec"),
    (["--vary", "noise.star_tracker_arcsec=-1"], "noise.star_tracker_arcsec"),
    (["--lengths", "10,0"], "mission.n_rings"),
    (["--planet-sets", "pluto"], "mission.planets"),
    (["--detectors", "999-9"], "detectors"),
])
def test_cli_forecast_bad_input(tmp_path, capsys, args, needle):
    rc = main(["forecast", "--rings", "600", "--start", "2008-09-15",
               "--output-dir", str(tmp_path), *args])
    assert rc == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0]
    assert not list(tmp_path.iterdir())


@pytest.mark.slow
def test_cli_forecast_bad_input_no_traceback(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "planck_bayes", "forecast", "--rings", "600",
                           "--vary", "noise.bogus=1", "--output-dir", str(tmp_path)],
                          capture_output=True, text=True)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


# -- a non-linear drift ---------------------------------------------------------

def _drift_config():
    from pathlib import Path

    from planck_bayes.config import load_config

    return load_config(Path(__file__).resolve().parents[1] / "examples" / "drift.toml")


@pytest.mark.slow
def test_forecast_with_a_drift_model_matches_the_posterior_means():
    """examples/drift.toml (a jump on day 16.5, a change of slope on day
    30): the forecast marginalises the drift's 6 coefficients, its sd of
    all 12 parameters matches the dispersion of the posterior's means over
    40 noise draws, and every global's sd grows against the linear
    model's on the same mission (by 21-64 %, the slopes most)."""
    cfg = _drift_config()
    fc = forecast_point(cfg, lsq=False)
    assert fc.names[6:] == ["psi_ref_c2", "psi_ref_c3", "alpha_frp_c2", "alpha_frp_c3",
                            "rho_c2", "rho_c3"]
    r = 40
    means = monte_carlo_means(cfg, r, max_workers=2)
    assert means.shape == (r, 12)
    sd_mc = means.std(axis=0, ddof=1)
    assert np.all(_within(sd_mc, fc.sd, r)), (sd_mc, fc.sd)
    linear = forecast_point(cfg.override(drift__model="linear", truth__drift_arcsec={}), lsq=False)
    assert linear.names == fc.names[:6]
    assert np.all(fc.sd[:6] > 1.15 * linear.sd)  # measured: 21-64 % larger
    # the end anchor sees the model's columns: a measurement at the end pins the slopes
    tight = end_anchor(fc, 1e-3)
    assert tight.shape == (12,) and np.all(tight <= fc.sd * (1 + 1e-9))
