"""The drift models (planck_bayes/model/drift.py): their bases, the
[drift] section's bad values, the simulator's and the posterior's use of
the same basis, and the evidence that ranks them (planck_bayes/bayes/posterior/evidence.py)."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from planck_bayes.errors import InputError
from planck_bayes.config import Config, load_config
from planck_bayes.model.drift import DriftModel, calibration_at
from planck_bayes.model.clock import MissionClock
from planck_bayes.model.geometry import CalibrationParameters
from planck_bayes.units import ARCSEC

ROOT = Path(__file__).resolve().parents[1]
SHORT = Config().override(mission__start="2008-09-15", mission__n_rings=1500)
DRIFT = {"breakpoints_days": [30.0], "jumps_days": [16.5], "knots_days": [16.5, 30.0]}
PIECEWISE = {"psi_ref": [20.0, 3.0], "alpha_frp": [-10.0, 2.0], "rho": [40.0, 5.0]}


def drifting(model="piecewise", coefficients=PIECEWISE, **changes):
    data = SHORT.to_dict()
    data["drift"] = dict(DRIFT, model=model, **changes)
    data["truth"]["drift_arcsec"] = coefficients
    return Config.from_dict(data)


def model(kind, **kw):
    return DriftModel(model=kind, n_rings=1500, ring_hours=1.0, **{**DRIFT, **kw})


def days(ring):
    """Mid-ring days of hourly rings from the start [days]."""
    return (np.asarray(ring, dtype=float) + 0.5) / 24.0


def paper_t(ring, ring_max):
    """The paper's eq. (1), written out: (ring - ring_max / 2) / ring_max."""
    return (np.asarray(ring, dtype=float) - 0.5 * ring_max) / ring_max


# -- the bases ---------------------------------------------------------------
def test_linear_basis_is_eq1():
    ring = np.arange(0, 1500, 7)
    b = model("linear").basis(days(ring))
    assert b.shape == (len(ring), 2)
    assert np.array_equal(b[:, 0], np.ones(len(ring)))
    assert np.max(np.abs(b[:, 1] - paper_t(ring, 1499))) < 1e-14
    assert model("linear").names == list(CalibrationParameters.NAMES)


@pytest.mark.parametrize("kind, m", [("piecewise", 2), ("bspline", 4)])
def test_extra_columns_orthogonal_to_the_line(kind, m):
    """gamma0 and gamma1 keep their meaning: the mission mean and slope."""
    d = model(kind)
    ring = np.arange(1500)
    b = d.basis(days(ring))
    assert d.n_extra == m and b.shape == (1500, 2 + m) and d.n_globals == 6 + 3 * m
    assert np.max(np.abs(b[:, :2].T @ b[:, 2:])) < 1e-9 * 1500
    assert np.linalg.matrix_rank(b) == 2 + m
    assert d.names[6:8] == ["psi_ref_c2", "psi_ref_c3"] and d.names[-1] == f"rho_c{m + 1}"


def test_piecewise_hinge_and_jump():
    """The hinge is continuous with a change of slope (per unit of t); the
    step jumps by exactly 1 at its day."""
    d = model("piecewise")
    day = days(np.arange(1500))
    b = d.extra_basis(day)
    k = np.searchsorted(day, 16.5)  # first ring after the jump
    steps = np.diff(b, axis=0)
    assert steps[k - 1, 1] == pytest.approx(1.0 + steps[k - 2, 1], abs=1e-12)
    assert np.allclose(steps[:k - 1, 1], steps[0, 1]) and np.allclose(steps[k:, 1], steps[0, 1])
    j = np.searchsorted(day, 30.0)
    dt = 1.0 / 1499
    slope = steps[:, 0] / dt
    assert slope[j + 1] - slope[j - 2] == pytest.approx(1.0, abs=1e-9)
    assert np.max(np.abs(steps[:, 0])) < 2 * dt  # no jump


def test_bspline_spans_the_spline_space():
    """[1, t, extras] reproduce any cubic spline of those knots exactly."""
    from scipy.interpolate import BSpline

    d = model("bspline")
    ring = np.arange(0, 1500, 3)
    knots = np.r_[[0.0] * 4, 16.5, 30.0, [62.5] * 4]
    coef = np.random.default_rng(1).normal(size=6)
    f = BSpline(knots, coef, 3)(days(ring))
    b = d.basis(days(ring))
    fit = b @ np.linalg.lstsq(b, f, rcond=None)[0]
    assert np.max(np.abs(fit - f)) < 1e-10
    # while the linear and piecewise bases do not
    lin = model("linear").basis(days(ring))
    assert np.max(np.abs(lin @ np.linalg.lstsq(lin, f, rcond=None)[0] - f)) > 0.01


def test_calibration_at_linear_is_exactly_eq1():
    cal = CalibrationParameters.from_arcsec(psi_ref0=10, psi_ref1=5, rho0=60, rho1=30)
    day = days(np.arange(0, 1500, 11))
    clock = MissionClock.regular(1500, 1.0)
    t = clock.t(day)
    for d, extra in ((None, None), (model("linear"), np.zeros((3, 0))),
                     (model("piecewise"), np.zeros((3, 2)))):
        assert all(np.array_equal(a, b) for a, b in zip(calibration_at(cal, extra, d, day, clock),
                                                         cal.at(t)))


# -- bad input -------------------------------------------------------------------
@pytest.mark.parametrize("section, field, value", [
    ({"model": "spline"}, "drift.model", "spline"),
    ({"model": "piecewise", "breakpoints_days": [70.0]}, "drift.breakpoints_days", 70.0),
    ({"model": "piecewise", "breakpoints_days": [-1.0]}, "drift.breakpoints_days", -1.0),
    ({"model": "piecewise", "breakpoints_days": [30.0, 20.0]}, "drift.breakpoints_days", [30.0, 20.0]),
    ({"model": "piecewise", "jumps_days": [10.0, 10.0]}, "drift.jumps_days", [10.0, 10.0]),
    ({"model": "piecewise"}, "drift.breakpoints_days", []),
    ({"model": "bspline"}, "drift.knots_days", []),
    ({"model": "bspline", "knots_days": [40.0, 63.0]}, "drift.knots_days", 63.0),
    ({"model": "bspline", "knots_days": [10.0], "degree": 0}, "drift.degree", 0),
    ({"knots_days": "10"}, "drift.knots_days", "10"),
    ({"model": "bspline", "knots_days": [10.0, 10.01]}, "drift.knots_days", [10.0, 10.01]),
])
def test_bad_drift_names_field_and_value(tmp_path, section, field, value):
    data = SHORT.to_dict()
    data["drift"] = section
    with pytest.raises(InputError) as err:
        Config.from_dict(data)
    assert err.value.field.endswith(field) and err.value.value == value


def test_bad_truth_coefficients():
    with pytest.raises(InputError, match="truth.drift_arcsec.psi_ref.*must have 2 coefficients"):
        drifting(coefficients={"psi_ref": [1.0]})
    with pytest.raises(InputError, match="truth.drift_arcsec.roll.*unknown calibration parameter"):
        drifting(coefficients={"roll": [1.0, 2.0]})
    with pytest.raises(InputError, match="truth.drift_arcsec.*must have 0 coefficients"):
        drifting(model="linear")


def test_bad_drift_toml_and_cli_exit_2(tmp_path, capsys):
    from planck_bayes.cli import main

    bad = tmp_path / "bad.toml"
    bad.write_text('[mission]\nn_rings = 1500\n[drift]\nmodel = "piecewise"\n'
                   "breakpoints_days = [20.0, 90.0]\n")
    with pytest.raises(InputError, match=r"drift.breakpoints_days = 90.0: outside the mission"):
        load_config(bad)
    capsys.readouterr()
    assert main(["simulate", "--config", str(bad), "-o", str(tmp_path / "x.ecsv")]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "drift.breakpoints_days = 90.0" in lines[0]
    assert not (tmp_path / "x.ecsv").exists()


def test_default_drift_writes_nothing():
    """A linear-drift configuration's files stay as they were."""
    d = Config().to_dict()
    assert "drift" not in d and "drift_arcsec" not in d["truth"]
    assert "drift_sd_arcsec" not in d["priors"]
    c = drifting()
    assert Config.from_dict(c.to_dict()) == c


# -- one forward model ------------------------------------------------------------
def test_simulated_phases_carry_the_drift():
    """Only psi_ref's non-linear part switched on: every detection's phase
    moves by exactly B_extra(ring) @ c (the phase is linear in psi_ref),
    and nothing else changes."""
    from planck_bayes.simulation.simulator import simulate

    coef = {"psi_ref": [20.0, 3.0]}
    a = simulate(drifting(coefficients=coef))
    b = simulate(drifting(coefficients={}))
    assert len(a.detections) == len(b.detections)
    ring = np.asarray(a.detections["ring"])
    shift = model("piecewise").extra_basis(days(ring)) @ np.array(coef["psi_ref"])
    d = np.angle(np.exp(1j * np.radians(a.detections["phase_deg"] - b.detections["phase_deg"])))
    assert np.max(np.abs(d / ARCSEC - shift)) < 1e-6
    assert np.array_equal(a.detections["amplitude_k"], b.detections["amplitude_k"])
    assert np.ptp(shift) > 2.0  # arcsec: far above the 1e-6 tolerance


def test_truth_file_round_trip(tmp_path):
    from planck_bayes.simulation.simulator import simulate
    from planck_bayes.simulation.storage import read_simulation

    sim = simulate(drifting())
    assert np.allclose(sim.truth.drift / ARCSEC, [PIECEWISE[p] for p in ("psi_ref", "alpha_frp", "rho")])
    sim.write(tmp_path / "d.ecsv")
    back = read_simulation(tmp_path / "d.ecsv")
    assert np.allclose(back.truth.drift, sim.truth.drift, rtol=1e-14)
    assert back.config.drift == sim.config.drift


@pytest.fixture(scope="module")
def piecewise_sim():
    from planck_bayes.simulation.simulator import simulate

    return simulate(drifting())


def test_posterior_linear_model_is_unchanged(piecewise_sim):
    """drift=linear is the posterior without a drift model, bit for bit;
    the piecewise model at zero non-linear coefficients gives the same
    residuals through its own code path."""
    from planck_bayes.bayes.posterior.density import Posterior
    from planck_bayes.detections.observations import Observations

    obs = Observations.from_simulation(piecewise_sim)
    ref = CalibrationParameters.from_arcsec(psi_ref0=10, psi_ref1=5, alpha_frp0=20,
                                            alpha_frp1=-10, rho0=60, rho1=30)
    kw = dict(detectors=("217-1",), reference=ref, amplitude_iterations=0)
    plain = Posterior(obs, **kw)
    lin = Posterior(obs, drift=model("linear"), **kw)
    pw = Posterior(obs, drift=model("piecewise"), **kw)
    x = plain.reference_params + np.random.default_rng(2).normal(0, 1.0, (5, plain.ndim))
    assert np.array_equal(plain(x), lin(x)) and lin.names == plain.names
    xp = np.concatenate([x[:, :6], np.zeros((5, 6)), x[:, 6:]], axis=1)
    assert pw.ndim == plain.ndim + 6
    (r1, p1, e1), (r2, p2, e2) = plain.model(x), pw.model(xp)
    assert np.max(np.abs(r1 - r2)) < 1e-15 and np.max(np.abs(e1 - e2)) < 1e-15  # [rad]
    assert np.max(np.abs(p1 - p2)) < 1e-12 * np.max(p1)
    # rounding of 1e-16 rad in the ordinate, against Jupiter's amplitudes
    # measured to 1 part in 2e5 (a chi-square of 1e4): 1e-10 of the log posterior
    assert np.allclose(pw(xp), plain(x), rtol=1e-9, atol=0)


def test_posterior_drift_stand_in_matches_exact(piecewise_sim):
    from planck_bayes.bayes.posterior.density import Posterior
    from planck_bayes.detections.observations import Observations

    obs = Observations.from_simulation(piecewise_sim)
    pw = Posterior(obs, detectors=("217-1",), drift=model("piecewise"), amplitude_iterations=0)
    x = pw.reference_params + np.random.default_rng(3).normal(0, 5.0, (2, pw.ndim))
    (r1, p1, e1), (r2, p2, e2) = pw.model(x), pw.model(x, exact=True)
    assert np.max(np.abs(r1 - r2)) < 1e-10 and np.max(np.abs(e1 - e2)) < 1e-10  # [rad]
    assert np.max(np.abs(p1 - p2)) < 1e-6 * np.max(p2)
    # and the drift moves them: the same parameters without the non-linear part differ
    x0 = x.copy()
    x0[:, 6:12] = 0.0
    assert np.max(np.abs(pw.model(x0)[0] - r1)) > 1.0 * ARCSEC


def test_posterior_drift_log_likelihood_by_the_hot_route(piecewise_sim):
    """With a non-linear drift the stand-in's stacked residuals fall back
    on its general evaluation: within 3 posterior sd of the mode the
    log-likelihood equals the general operations' to 1e-5 (measured 3e-7;
    1e-10 of it at chi-squares of 7e5, hundreds of sd out)."""
    from planck_bayes.bayes.posterior.density import Posterior
    from planck_bayes.detections.observations import Observations

    obs = Observations.from_simulation(piecewise_sim)
    pw = Posterior(obs, detectors=("217-1",), drift=model("piecewise"))
    assert pw.noise.has_hot_path
    mode, cov = pw.mode()
    x = np.random.default_rng(4).multivariate_normal(mode, 9 * cov, size=5)  # 3 sd
    ref = -0.5 * pw.noise._quad_general(*pw.residuals(x))
    assert np.max(np.abs(pw.log_likelihood(x) - ref)) < 1e-5
    assert np.ptp(ref) > 1.0  # the points differ: the test can fail


@pytest.mark.slow
def test_right_model_recovers_the_truth(piecewise_sim):
    """The piecewise fit's non-linear coefficients within 4 sd of the truth;
    the linear fit's slope of psi_ref far off."""
    from planck_bayes.bayes.job import build_posterior, truth_arcsec

    s = build_posterior(piecewise_sim, detectors=("217-1",))
    post = s.posterior
    assert post.names[6:8] == ["psi_ref_c2", "psi_ref_c3"]
    mode, cov = post.mode()
    truth = truth_arcsec(piecewise_sim, post.names, post.drift)
    z = (mode - np.array([truth[n] for n in post.names])) / np.sqrt(np.diag(cov))
    assert np.all(np.abs(z) < 4), dict(zip(post.names, z))
    lin = build_posterior(piecewise_sim, detectors=("217-1",), drift=model("linear")).posterior
    m, c = lin.mode()
    assert set(truth_arcsec(piecewise_sim, lin.names, lin.drift)) == set(lin.names)
    assert abs(m[1] - 5.0) / np.sqrt(c[1, 1]) > 4


# -- the evidence -------------------------------------------------------------------
def test_laplace_evidence_against_importance_sampling(piecewise_sim):
    """log Z by importance sampling from the Laplace Gaussian, against the
    Laplace value: they agree to a few 0.01 when the posterior is near
    Gaussian, which checks the normalisations of evidence.py."""
    from planck_bayes.bayes.posterior.evidence import laplace_evidence
    from planck_bayes.bayes.job import build_posterior
    from planck_bayes.bayes.model.priors import prior_precision

    post = build_posterior(piecewise_sim, detectors=()).posterior
    mode, cov = post.mode()
    ev = laplace_evidence(post, mode, cov)
    lam = prior_precision(post.priors, 0, None, n_globals=post.n_globals)
    n, k = ev["n_data"], ev["k"]
    const = (-0.5 * post.noise.logdet() - 0.5 * n * np.log(2 * np.pi)
             + 0.5 * np.linalg.slogdet(lam)[1] - 0.5 * k * np.log(2 * np.pi))
    rng = np.random.default_rng(4)
    chol = np.linalg.cholesky(cov)
    z = rng.standard_normal((500, k))
    x = mode + z @ chol.T
    log_q = (-0.5 * np.sum(z**2, 1) - np.sum(np.log(np.diag(chol))) - 0.5 * k * np.log(2 * np.pi))
    w = post(x) + const - log_q
    log_z = np.log(np.mean(np.exp(w - w.max()))) + w.max()
    spread = np.std(np.exp(w - w.max())) / np.mean(np.exp(w - w.max())) / np.sqrt(len(w))
    assert abs(log_z - ev["log_evidence"]) < max(0.05, 4 * spread)
    # and it is not a tautology: a wrong prior normalisation would show
    assert abs(log_z - (ev["log_evidence"] + 0.5 * np.log(2 * np.pi))) > 0.5


@pytest.mark.slow
def test_compare_ranks_the_right_model_first(piecewise_sim):
    """Piecewise data: piecewise first, far ahead of the linear model.
    Linear data (the same noise): the linear model first (could fail: the
    evidence of the others is not far behind when the prior is narrow)."""
    from planck_bayes.bayes.posterior.evidence import compare_drift_models
    from planck_bayes.simulation.simulator import simulate

    models = {k: model(k) for k in ("linear", "piecewise", "bspline")}
    rows = compare_drift_models(piecewise_sim, models)
    assert rows[0]["model"] == "piecewise" and rows[-1]["delta"] < -50
    assert next(r for r in rows if r["model"] == "linear")["delta"] < -50
    linear_sim = simulate(drifting(model="linear", coefficients={}))
    rows = compare_drift_models(linear_sim, models)
    assert rows[0]["model"] == "linear"


def test_compare_cli_bad_input(tmp_path, capsys, piecewise_sim):
    from planck_bayes.cli import main

    piecewise_sim.write(tmp_path / "d.ecsv")
    assert main(["compare", str(tmp_path / "d.ecsv"), "--drift", "linear,cubic"]) == 2
    assert "--drift = 'cubic'" in capsys.readouterr().err
    cfg = tmp_path / "c.toml"
    cfg.write_text('[mission]\nstart = "2008-09-15"\nn_rings = 1500\n')
    assert main(["compare", str(tmp_path / "d.ecsv"), "--drift", "bspline", "--config", str(cfg)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "drift.knots_days = []" in err[0]


@pytest.mark.slow
def test_compare_cli(tmp_path, piecewise_sim):
    piecewise_sim.write(tmp_path / "d.ecsv")
    run = subprocess.run([sys.executable, "-m", "planck_bayes", "compare", str(tmp_path / "d.ecsv"),
                          "--drift", "linear,piecewise", "--json", str(tmp_path / "r.json")],
                         capture_output=True, text=True, cwd=ROOT)
    assert run.returncode == 0, run.stderr
    table = [line for line in run.stdout.splitlines() if line.startswith("| 1 |")]
    assert len(table) == 1 and "| piecewise |" in table[0]


def test_example_drift_toml():
    c = load_config(ROOT / "examples" / "drift.toml")
    assert c.drift.model == "piecewise" and Config.from_dict(c.to_dict()) == c
    d = DriftModel.from_config(c.drift, c.mission)
    assert d.n_extra == 2 and dict(c.truth.drift_arcsec)["psi_ref"] == tuple(PIECEWISE["psi_ref"])
    assert c.drift == drifting().drift  # the tests' mission is the example's


def test_example_flight_drift_toml():
    c = load_config(ROOT / "examples" / "flight_drift.toml")
    d = DriftModel.from_config(c.drift, c.mission)
    assert d.jumps_days == (455.0, 818.0) and d.n_extra == 3 and d.span_days == 880.0
    assert Config.from_dict(c.to_dict()) == c


@pytest.mark.slow
def test_sample_posterior_with_a_drift_model(tmp_path, piecewise_sim):
    """The TOML's [drift] reaches the chain: names, truth and identity."""
    import json

    from planck_bayes.bayes.job import sample_posterior

    run = sample_posterior(piecewise_sim, run="d", chains_dir=tmp_path, progress=False,
                           max_steps=250)
    names = list(run.idata.posterior.data_vars)
    assert names[6:8] == ["psi_ref_c2", "psi_ref_c3"] and len(names) == 12
    assert run.truth["psi_ref_c3"] == pytest.approx(3.0)
    identity = json.loads(run.idata.posterior.attrs["identity"])
    assert identity["drift"]["model"] == "piecewise"
    with pytest.raises(InputError, match="drift.model"):
        sample_posterior(piecewise_sim, run="m", chains_dir=tmp_path, progress=False,
                         detectors=("217-1",), marginalise_offsets=True, max_steps=250)
