"""The paper's least-squares method: normal equations, cross-scan fits,
recovery of the truth, degenerate inputs, and the cross-scan bias."""

from dataclasses import replace

import numpy as np
import pytest

from planck_bayes.config import Config
from planck_bayes.model.geometry import CalibrationParameters
from planck_bayes.lsq.method import (
    NotConstrainedError,
    _wrap,
    disc_factor,
    fit_cross_scan,
    fit_phases,
    predict,
    solve,
    solve_single_transit,
)
from planck_bayes.studies.montecarlo import run_monte_carlo
from planck_bayes.detections.observations import Observations
from planck_bayes.simulation.simulator import prepare, simulate
from planck_bayes.units import ARCSEC


#: module fixtures built once under -n: their tests on one worker (tests/conftest.py)
XDIST_SHARED = ("monte_carlo", "mission")


@pytest.fixture(scope="module")
def mission():
    config = Config()
    prep = prepare(config)
    sim = simulate(config, prepared=prep)
    return config, prep, Observations.from_simulation(sim, focal_plane=prep.geometry.focal_plane)


def test_observations_join(mission):
    _, prep, obs = mission
    assert len(obs) > 3000 and obs.n_transits == 8
    assert set(obs.transit_planet) == {"jupiter", "saturn", "uranus", "neptune"}
    # the reported spin axes are unit vectors within arcsec of the nominal ones
    sep = np.arccos(np.clip(np.sum(obs.spin * prep.geometry.spin_axis[obs.ring], 1), -1, 1))
    assert sep.max() < 6 * ARCSEC


def test_phase_fit_satisfies_normal_equations(mission):
    """At the solution the weighted residuals are orthogonal to every
    column of the Jacobian (the normal equations), and the solution does
    not depend on the starting point."""
    _, prep, obs = mission
    theta, cov, names = fit_phases(obs, CalibrationParameters())
    theta2, _, _ = fit_phases(obs, CalibrationParameters.from_arcsec(psi_ref0=100, rho0=-300))
    for n in names:
        assert abs(getattr(theta, n) - getattr(theta2, n)) < 1e-4 * np.sqrt(cov[names.index(n), names.index(n)])
    phase_e, _ = predict(obs, theta)
    r = _wrap(obs.phase - phase_e)
    w = 1 / obs.phase_err**2
    h = 1e-6
    up, _ = predict(obs, replace(theta, rho0=theta.rho0 + h))
    g = _wrap(up - phase_e) / h
    for col in (np.ones_like(obs.t), obs.t, g, g * obs.t):
        # relative to the size of the terms in the sum
        assert abs(np.sum(w * r * col)) < 1e-6 * np.sum(w * np.abs(r * col))
    assert np.all(np.linalg.eigvalsh(cov) > 0)


def test_cross_scan_fit_recovers_a_known_peak(mission):
    """Noise-free Gaussian amplitudes with a known peak shift: recovered
    to rounding; with noise, the pulls have unit spread."""
    _, _, obs = mission
    rng = np.random.default_rng(3)
    eta = rng.normal(0, 1, len(obs)) * obs.sigma_beam
    shift = 7 * ARCSEC
    truth = 0.5 * np.exp(-((eta - shift) ** 2) / (2 * obs.sigma_beam**2))
    o = replace(obs, amp=truth, amp_err=np.full(len(obs), 1e-3), sigma_pointing=0.0)
    f = fit_cross_scan(o, eta)
    assert f.ok.sum() > 100
    assert np.allclose(f.delta[f.ok], shift, atol=1e-6 * ARCSEC)
    noisy = replace(o, amp=truth + 1e-3 * rng.standard_normal(len(obs)))
    f = fit_cross_scan(noisy, eta)
    pull = (f.delta[f.ok] - shift) / f.delta_err[f.ok]
    n = len(pull)
    assert abs(pull.std() - 1) < 5 / np.sqrt(2 * n)


def test_solution_near_truth_and_converged(mission):
    _, prep, obs = mission
    res = solve(obs)
    assert res.converged and res.n_iterations < 10
    truth = prep.truth.calibration
    for n in ("psi_ref0", "psi_ref1", "rho0", "rho1"):
        # the phase fit's formal errors are honest (see the Monte Carlo test)
        assert abs(res.estimate(n) - getattr(truth, n)) < 5 * res.errors[n], n
    for n in ("alpha_frp0", "alpha_frp1"):
        # the boresight's formal error misses the ring-common pointing errors;
        # allow for the factor ~3 the Monte Carlo measures
        assert abs(res.estimate(n) - getattr(truth, n)) < 15 * res.errors[n], n
    assert res.covariance.shape == (6, 6) and res.names == CalibrationParameters.NAMES
    fp = res.focal_plane
    assert np.all(np.isfinite(fp.dx)) and np.all(fp.n_transits >= 1)


def test_single_transit_mode(mission):
    _, prep, obs = mission
    res = solve_single_transit(obs, 0)
    assert res.names == ("psi_ref0", "alpha_frp0", "rho0")
    t0 = obs.t[obs.transit == 0].mean()
    psi, da, rho = prep.truth.calibration.at(t0)
    assert abs(res.estimate("psi_ref0") - psi) < 5 * res.errors["psi_ref0"]
    assert abs(res.estimate("rho0") - rho) < 5 * res.errors["rho0"]
    with pytest.raises(NotConstrainedError, match="transit"):
        solve_single_transit(obs, 99)


def test_degenerate_inputs_name_the_parameter(mission):
    _, _, obs = mission
    one = obs.subset(obs.transit == 0)
    with pytest.raises(NotConstrainedError) as info:
        solve(one, drifts=True)
    assert info.value.parameter in ("psi_ref1", "rho1", "alpha_frp1")
    with pytest.raises(NotConstrainedError) as info:
        solve(obs, channels=(999,))
    assert info.value.parameter == "alpha_frp0" and "999" in str(info.value)
    # one detector alone: its roll term is a constant phase shift, so the
    # phase normal matrix is singular between psi_ref and rho
    single = obs.subset(obs.det == obs.det[0])
    with pytest.raises(NotConstrainedError) as info:
        fit_phases(single, CalibrationParameters())
    assert info.value.parameter in ("psi_ref0", "psi_ref1", "rho0", "rho1")
    assert "singular" in str(info.value)
    with pytest.raises(NotConstrainedError, match="no detections"):
        solve(obs.subset(np.zeros(len(obs), bool)))


@pytest.fixture(scope="module")
def monte_carlo():
    return {corr: run_monte_carlo(Config(), realisations=30, single_transit=False,
                                  correct_diameter=corr, progress=False)
            for corr in (False, True)}


@pytest.mark.slow
def test_monte_carlo_unbiased_globals_and_honest_phase_errors(monte_carlo):
    mc = monte_carlo[False]
    r = mc.realisations
    assert mc.converged.all()
    for k, name in enumerate(CalibrationParameters.NAMES):
        disp = mc.theta[:, k].std(ddof=1)
        assert abs(mc.theta[:, k].mean() - mc.truth[k]) < 4 * disp / np.sqrt(r), name
    # phase-fit formal errors agree with the dispersion (chi-square spread
    # of a 30-sample standard deviation: about 13 %)
    for name in ("psi_ref0", "rho0"):
        k = CalibrationParameters.NAMES.index(name)
        assert 0.6 < mc.err[:, k].mean() / mc.theta[:, k].std(ddof=1) < 1.5


def _channel_bias(mc, channel):
    from planck_bayes.mission.focalplane import default_focal_plane

    fp = default_focal_plane()
    idx = np.nonzero(fp.channel_ghz == channel)[0]
    per_real = np.mean(mc.dy[:, idx] - mc.true_dy[idx], axis=1)
    return per_real.mean() / ARCSEC, per_real.std(ddof=1) / np.sqrt(len(per_real)) / ARCSEC


@pytest.mark.slow
def test_cross_scan_bias_grows_with_beam_and_goes_with_diameter_correction(monte_carlo):
    """The paper's method biases the 30 GHz cross-scan offsets by about an
    arcsec (the paper: 1.45 arcsec); taking the planet's changing diameter
    out of the fits removes it."""
    b30, e30 = _channel_bias(monte_carlo[False], 30)
    b217, e217 = _channel_bias(monte_carlo[False], 217)
    assert b30 < -0.5 and abs(b30) > 5 * e30
    assert abs(b217) < 0.15
    c30, ce30 = _channel_bias(monte_carlo[True], 30)
    assert abs(c30) < 4 * ce30 + 0.05
    assert abs(c30) < 0.2 * abs(b30)


def test_disc_factor_changes_across_a_transit(mission):
    """The cause of the bias: the planet's disc changes by a fraction of a
    percent between the first and the last ring of a 30 GHz transit."""
    _, _, obs = mission
    f = disc_factor(obs)
    sel = (obs.transit == 0) & (obs.focal_plane.channel_ghz[obs.det] == 30)
    d = obs.det[sel][0]
    g = sel & (obs.det == d)
    change = (f[g].max() - f[g].min()) / f[g].mean()
    assert 1e-3 < change < 3e-2
