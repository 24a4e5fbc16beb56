"""The pointwise (per ring) log-likelihood and the complete InferenceData:
the ring split against dense algebra and against the total, az.loo on the
output, the data groups' coordinates, units and truth, and (slow)
``compare --loo`` ranking the full model first."""

import json
import warnings

import numpy as np
import pytest

from planck_bayes.bayes.sampling.inference import (ARVIZ_1, LOG_LIKELIHOOD, LOG_LIKELIHOOD_TRANSIT, az,
                                          load_netcdf, save_netcdf, summary, summary_frame,
                                          loo_pit, to_inference_data, transit_groups)
from planck_bayes.bayes.sampling.inference import _groups  # InferenceData's groups, or a DataTree's children
from planck_bayes.bayes.job import (detection_data, posterior_predictive, ring_loglike_draws,
                                   truth_arcsec)
from planck_bayes.bayes.noise import RingNoise
from planck_bayes.bayes.posterior.density import Posterior
from planck_bayes.units import ARCSEC


#: az.loo's effective number of parameters (arviz 1.x calls it "p")
P_LOO = "p" if ARVIZ_1 else "p_loo"


def _dense_problem(seed, extra):
    """A small ring-noise problem and its dense pieces: the ring-block
    covariance C (block-diagonal by ring), K = [S, E] and the prior
    precision of K's columns (0 for the flat amplitudes)."""
    rng = np.random.default_rng(seed)
    n_rings, per_ring, m = 6, 5, 3
    n = n_rings * per_ring
    ring = np.repeat(np.arange(n_rings) * 2 + 7, per_ring)
    rng.shuffle(ring)
    phase_var, amp_var = rng.uniform(0.5, 2.0, n), rng.uniform(0.5, 2.0, n)
    j_psi, j_amp = rng.normal(size=(n, m)), 3 * rng.normal(size=(n, m))
    prior_var = rng.uniform(0.5, 3.0, m)
    det = rng.integers(0, 3, n)
    block = (ring >= 13).astype(int)
    keys, groups = np.unique(det * 2 + block, return_inverse=True)
    profile = rng.uniform(0.2, 1.0, n)
    kw = dict(j_psi=j_psi, j_amp=j_amp, prior_var=prior_var, groups=groups, profile=profile,
              group_block=keys % 2)
    e_psi = rng.normal(size=(n, extra)) * (det[:, None] == np.arange(extra) % 3)
    e_amp = rng.normal(size=(n, extra)) * (det[:, None] == np.arange(extra) % 3)
    e_var = rng.uniform(0.5, 2.0, extra)
    if extra:
        kw.update(extra_psi=e_psi, extra_amp=e_amp, extra_var=e_var)
    op = RingNoise(ring, phase_var, amp_var, **kw)
    rings = np.unique(ring)
    big_j = np.zeros((2 * n, m * n_rings))
    for i in range(n):
        k = np.searchsorted(rings, ring[i])
        big_j[i, m * k:m * (k + 1)] = j_psi[i]
        big_j[n + i, m * k:m * (k + 1)] = j_amp[i]
    c = (np.diag(np.concatenate([phase_var, amp_var]))
         + big_j @ np.diag(np.tile(prior_var, n_rings)) @ big_j.T)
    s = np.zeros((2 * n, len(keys)))
    s[n + np.arange(n), groups] = profile
    k_mat = np.concatenate([s, np.concatenate([e_psi, e_amp])], axis=1)
    prec = np.concatenate([np.zeros(len(keys)), 1.0 / e_var])
    return op, c, k_mat, prec, np.concatenate([ring, ring]), rng, n


@pytest.mark.parametrize("extra", [0, 3])
def test_ring_split_matches_dense_algebra(extra):
    """Per ring, e_r^T C_r^-1 e_r at the linear nuisances' conditional mean
    and log det C_r against dense algebra; the split adds up to quad and
    logdet."""
    op, c, k_mat, prec, ring2, rng, n = _dense_problem(1, extra)
    r = rng.normal(size=(4, 2 * n))
    ci = np.linalg.inv(c)
    g = np.linalg.solve(k_mat.T @ ci @ k_mat + np.diag(prec), k_mat.T @ ci @ r.T).T  # (W, K)
    e = r - g @ k_mat.T
    chi2, penalty = op.ring_quad(r[:, :n], r[:, n:])
    for j, lab in enumerate(op.rings):
        idx = np.nonzero(ring2 == lab)[0]
        block = np.linalg.inv(c[np.ix_(idx, idx)])
        assert np.allclose(chi2[:, j], np.einsum("wi,ij,wj->w", e[:, idx], block, e[:, idx]),
                           rtol=1e-10)
        assert np.isclose(op.ring_logdet()[j], np.linalg.slogdet(c[np.ix_(idx, idx)])[1],
                          rtol=1e-12)
    assert np.allclose(penalty, np.sum(g**2 * prec, axis=1), rtol=1e-10, atol=1e-14)
    assert (penalty > 0).all() if extra else (penalty == 0).all()
    assert np.allclose(chi2.sum(1) + penalty, op.quad(r[:, :n], r[:, n:]), rtol=1e-12)
    assert np.isclose(op.ring_logdet().sum() + op.shared_logdet(), op.logdet(), rtol=1e-14)


#: module fixtures built once under -n: their tests on one worker (tests/conftest.py)
XDIST_SHARED = ("laplace_draws",)


@pytest.fixture(scope="module")
def laplace_draws(short_mission):
    """The short mission's posterior (one detector's offsets sampled) at
    its mode, and 16 walkers x 40 draws from its Laplace approximation."""
    _, obs, lsq = short_mission
    post = Posterior(obs, detectors=("217-1",), reference=lsq.calibration)
    post = post.recentred(post.mode()[0])
    mode, cov = post.mode()
    x = np.random.default_rng(3).multivariate_normal(mode, cov, size=(40, 16))
    return post, x


def test_ring_loglike_sums_to_the_total(laplace_draws):
    """The rings' terms add up to the normalised log-likelihood, to 1e-8 of
    it, and their draw-to-draw change to 1e-8 of the chi-square's."""
    post, x = laplace_draws
    flat = x.reshape(-1, post.ndim)[:64]
    ll = post.ring_loglike(flat)
    assert ll.shape == (64, len(np.unique(post.obs.ring)))
    total = post.log_likelihood(flat) + post.log_likelihood_constant()
    assert np.max(np.abs(ll.sum(1) - total) / np.abs(total)) < 1e-8
    quad = -2 * post.log_likelihood(flat)
    change = (ll.sum(1) - ll.sum(1)[0]) - (total - total[0])
    assert np.max(np.abs(change) / quad) < 1e-8
    # the normalisation is the model's: without the ring errors it differs
    indep = Posterior(post.obs, detectors=post.detectors, reference=post.reference,
                      reference_offsets_arcsec=post.reference_offsets / ARCSEC, ring_errors=False)
    assert not np.isclose(indep.log_likelihood_constant(), post.log_likelihood_constant())
    assert np.allclose(indep.ring_loglike(flat).sum(1),
                       indep.log_likelihood(flat) + indep.log_likelihood_constant(), rtol=1e-8)


@pytest.fixture(scope="module")
def idata(laplace_draws, short_mission, tmp_path_factory):
    """What sample_posterior writes, from the Laplace draws, through NetCDF."""
    post, x = laplace_draws
    prep, _, _ = short_mission
    truth = truth_arcsec(prep, post.names)  # the prepared mission's truth, as simulated
    lsq = dict(zip(post.names, post.reference_params))
    o = post.obs
    ring_transit, transits = transit_groups(o.ring, o.transit, o.transit_planet, post.rings)
    data = to_inference_data(
        x, np.zeros(x.shape[:2]), np.full(x.shape[1], 0.3), post.names, tau=np.full(8, 2.0),
        log_likelihood=ring_loglike_draws(post, x, chunk=100), rings=post.rings,
        ring_transit=ring_transit, transits=transits,
        posterior_predictive=posterior_predictive(post, x, np.random.default_rng(5)),
        parameter_data={"truth": truth, "lsq_estimate": lsq, "lsq_sd": None},
        **detection_data(post.obs))
    return post, x, load_netcdf(save_netcdf(data, tmp_path_factory.mktemp("idata") / "r.nc"))


def _ring_derivatives(post, mode, cov):
    """Each ring's log-likelihood gradient and Hessian at the mode, by
    central differences of one posterior sd in each parameter, in units of
    those sd: (rings, ndim) and (rings, ndim, ndim), and the posterior's
    correlation matrix, the covariance in the same units."""
    sd = np.sqrt(np.diag(cov))
    n = len(sd)
    step = np.eye(n) * sd
    pairs = [(i, j) for i in range(n) for j in range(i + 1, n)]
    points = [mode] + [mode + s * step[i] for i in range(n) for s in (1, -1)]
    points += [mode + si * step[i] + sj * step[j] for i, j in pairs
               for si, sj in ((1, 1), (1, -1), (-1, 1), (-1, -1))]
    ll = post.ring_loglike(np.array(points))
    grad = np.zeros((ll.shape[1], n))
    hess = np.zeros((ll.shape[1], n, n))
    for i in range(n):
        up, down = ll[1 + 2 * i], ll[2 + 2 * i]
        grad[:, i] = (up - down) / 2
        hess[:, i, i] = up - 2 * ll[0] + down
    for k, (i, j) in enumerate(pairs):
        pp, pm, mp, mm = ll[1 + 2 * n + 4 * k:5 + 2 * n + 4 * k]
        hess[:, i, j] = hess[:, j, i] = (pp - pm - mp + mm) / 4
    return grad, hess, cov / np.outer(sd, sd)


def test_loo_runs_on_the_output(idata):
    """az.loo on the output, against what the rings' log-likelihoods
    predict. With ``g_i``, ``H_i`` ring i's gradient and Hessian at the
    mode and ``S`` the posterior covariance (the draws are Laplace draws):

    * the rings' terms carry all the information: ``sum_i tr(-H_i S)`` is
      the number of parameters (8), less the priors' share;
    * ``p_loo`` is near it: over data sets, ``sum_i Var(ll_i)`` has the mean
      ``tr(F S)`` and the variance ``2 sum_i tr((H_i S)^2)``, plus the
      draws' Monte Carlo variance ``2 tr((G^T G S)^2) / (S_draws - 1)``
      (G the rows ``g_i``); within 4 sd of both;
    * for this data set, the draws' ``sum_i Var(ll_i)`` equals the
      linearised ``sum_i (g_i^T S g_i + tr((H_i S)^2) / 2)`` within 4 of the
      Monte Carlo sd;
    * Pareto k is high only where leaving a ring out halves the information
      in some direction (for a Gaussian, k is about the largest eigenvalue
      of ``-H_i S``): every ring below 0.5 there has k < 0.7.
    """
    post, x, data = idata
    ll = data.log_likelihood[LOG_LIKELIHOOD]
    assert ll.dims == ("chain", "draw", "ring")
    assert list(np.asarray(ll["ring"])) == list(np.unique(post.obs.ring))
    total = post.log_likelihood(x[3, 5][None]) + post.log_likelihood_constant()
    stored = np.asarray(ll.sel(chain=5, draw=3), dtype=float)  # float32: 2^-24 of each value
    assert abs(stored.sum() - total[0]) < 1e-8 * abs(total[0]) + np.abs(stored).sum() * 2.0**-24
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        loo = az.loo(data, pointwise=True, var_name=LOG_LIKELIHOOD)
    elpd = loo["elpd"] if ARVIZ_1 else loo["elpd_loo"]  # 1.x renamed it
    assert np.isfinite(elpd) and loo["n_data_points"] == len(post.rings)

    mode, cov = post.mode()
    grad, hess, corr = _ring_derivatives(post, mode, cov)
    prior_share = np.sum(np.diag(cov)[:6]) / post.priors.global_sd_arcsec**2 + np.sum(
        np.diag(cov)[6:]) / post.priors.offset_sd_arcsec**2
    info = np.trace(-hess.sum(0) @ corr)
    assert abs(info - (post.ndim - prior_share)) < 0.05 * post.ndim, info
    n_draws = x.shape[0] * x.shape[1]
    hs = np.einsum("rij,jk->rik", hess, corr)
    second = np.einsum("rij,rji->", hs, hs)  # sum_i tr((H_i S)^2)
    gg = grad.T @ grad @ corr
    mc_var = 2 * np.trace(gg @ gg) / (n_draws - 1)
    p_loo = loo[P_LOO]
    assert abs(p_loo - info) < 4 * np.sqrt(2 * second + mc_var), (p_loo, info)
    p_lin = np.einsum("ri,ij,rj->", grad, corr, grad) + 0.5 * second
    p_var = float(np.sum(np.asarray(ll).reshape(n_draws, -1).var(axis=0, ddof=1)))
    assert abs(p_var - p_lin) < 4 * np.sqrt(mc_var), (p_var, p_lin)
    k = np.asarray(loo["pareto_k"])
    lam = np.array([np.max(np.linalg.eigvals(-h).real) for h in hs])
    assert np.all(k[lam < 0.5] < 0.7), (k[lam < 0.5].max(), np.sum(lam >= 0.5))
    assert np.mean(k < 0.7) > 0.95


@pytest.mark.parametrize("extra", [0, 3])
def test_noise_draws_have_the_likelihoods_covariance(extra):
    """RingNoise.draw's errors, whitened by the dense ring-block covariance
    C (white and ring errors; the linear nuisances are not drawn), have the
    identity covariance: every entry of the 60 x 60 sample covariance of
    20000 draws within 5.5 of its sampling sd (1/sqrt(n) off the diagonal,
    sqrt(2/n) on it). Leaving out the ring part, or drawing it per
    detection, puts entries hundreds of sd off."""
    op, c, _, _, _, rng, n = _dense_problem(7, extra)
    d_psi, d_amp = op.draw(np.random.default_rng(11), 20000)
    d = np.concatenate([d_psi, d_amp], axis=1)
    z = np.linalg.solve(np.linalg.cholesky(c), d.T)
    emp = z @ z.T / z.shape[1]
    sd = np.where(np.eye(len(emp), dtype=bool), np.sqrt(2.0), 1.0) / np.sqrt(z.shape[1])
    assert np.max(np.abs(emp - np.eye(len(emp))) / sd) < 5.5
    assert np.max(np.abs(z.mean(axis=1))) * np.sqrt(z.shape[1]) < 5.5


def test_replicates_centre_on_the_model_with_its_nuisances(laplace_draws, monkeypatch):
    """Without the error draw, a replicate is the model at the parameters
    with the linear nuisances at their conditional mean: refitted, its
    chi-square ``r^T Pi r`` is zero (to 1e-9 of the data's), so neither the
    sign nor a shift of the residuals is off."""
    import dataclasses

    post, x = laplace_draws
    params = x[0, :4]
    n = len(post.obs.phase)
    monkeypatch.setattr(post.noise, "draw", lambda rng, size: (np.zeros((size, n)),) * 2)
    phase, amp = post.replicate(params, np.random.default_rng(0))
    chi2_data = -2 * post.log_likelihood(params)
    for w in range(len(params)):
        obs = dataclasses.replace(post.obs, phase=phase[w], amp=amp[w])
        again = Posterior(obs, detectors=post.detectors, reference=post.reference,
                          reference_offsets_arcsec=post.reference_offsets / ARCSEC)
        chi2 = -2 * again.log_likelihood(params[w][None])[0]
        assert abs(chi2) < 1e-9 * chi2_data[w], (chi2, chi2_data[w])


def test_posterior_predictive_group(idata):
    """Replicates of every detection, in observed_data's names, units and
    coordinates, at every walker of a subset of the posterior's draws; the
    phases spread about the data by about their errors (the ring errors
    add a little), not by a wrong unit."""
    post, x, data = idata
    pp = data.posterior_predictive
    assert set(pp.data_vars) == {"phase", "amplitude"}
    assert pp["phase"].dims == ("chain", "draw", "detection")
    assert pp.sizes["chain"] == x.shape[1] and pp.sizes["draw"] * x.shape[1] >= 128
    assert set(np.asarray(pp["draw"])) <= set(np.asarray(data.posterior["draw"]))
    assert pp["phase"].attrs["units"] == "arcsec" and pp["amplitude"].attrs["units"] == "K"
    assert pp["phase"].dtype == np.float64
    assert (np.asarray(pp["ring"]) == np.asarray(data.observed_data["ring"])).all()
    spread = np.asarray(pp["phase"] - data.observed_data["phase"]).std(axis=(0, 1))
    ratio = np.median(spread / np.asarray(data.constant_data["phase_err"]))
    assert 0.9 < ratio < 1.5, ratio


def _pit_data(rng, scale_rep, n_rings=40, per_ring=5, chains=4, draws=100):
    """Observations y ~ N(0, 1) and replicates N(0, scale_rep^2); per-ring
    log-likelihoods flat (every draw alike): the PITs' distribution is the
    replicates' calibration alone."""
    n = n_rings * per_ring
    y = rng.standard_normal(n)
    y_rep = scale_rep * rng.standard_normal((chains, draws, n))
    ring = np.repeat(np.arange(n_rings), per_ring)
    groups = {"posterior": {"a": rng.standard_normal((chains, draws))},
              "log_likelihood": {LOG_LIKELIHOOD: np.zeros((chains, draws, n_rings))},
              "posterior_predictive": {"phase": y_rep},
              "observed_data": {"phase": y}}
    dims = {LOG_LIKELIHOOD: ["ring"], "phase": ["detection"]}
    coords = {"ring": np.arange(n_rings), "detection": np.arange(n)}
    data = (az.from_dict(groups, dims=dims, coords=coords) if ARVIZ_1
            else az.from_dict(**groups, dims=dims, coords=coords))
    import xarray as xr

    data.observed_data["ring"] = xr.DataArray(ring, dims=["detection"])  # as RUN.nc holds it
    return data


@pytest.mark.parametrize("scale, verdict", [(1.0, "uniform"), (0.5, "too narrow"),
                                            (2.0, "too wide")])
def test_loo_pit_tells_narrow_from_wide_replicates(scale, verdict):
    """The PITs of 200 observations against 400 replicates: uniform when the
    replicates are right (a fifth in the outer fifths, 0.2 +- 0.06 at 200
    draws' 3 sd); half of them there when the replicates are twice too
    narrow; almost none when twice too wide."""
    pit, _ = loo_pit(_pit_data(np.random.default_rng(4), scale))
    outer = np.mean((pit < 0.1) | (pit > 0.9))
    if verdict == "uniform":
        assert 0.14 < outer < 0.26 and abs(pit.mean() - 0.5) < 0.06, (outer, pit.mean())
    elif verdict == "too narrow":
        assert outer > 0.4, outer
    else:
        assert outer < 0.06, outer


def test_loo_pit_of_the_run_phases(idata):
    """On data the model made, the phases' leave-one-ring-out PITs are
    uniform to the band above (the rings' shared errors clump them, so the
    band is the loose one: it still fails for replicates a factor 2 off)."""
    post, x, data = idata
    pit, k = loo_pit(data, "phase")
    assert pit.shape == (len(post.obs.phase),)
    assert np.all((pit >= 0) & (pit <= 1))
    outer = np.mean((pit < 0.1) | (pit > 0.9))
    assert 0.14 < outer < 0.26 and abs(pit.mean() - 0.5) < 0.06, (outer, pit.mean())
    assert k is None or k.shape == (len(post.rings),)


def test_transit_groups_merge_transits_that_share_a_ring():
    """Rings 1-3 are transit 0's, ring 4 holds detections of transits 1 and
    2 (two planets on one ring), rings 5-6 transit 2's, ring 9 transit 3's:
    three groups, the shared ring's two transits one of them."""
    ring = np.array([1, 1, 2, 3, 4, 4, 5, 6, 9, 4])
    transit = np.array([0, 0, 0, 0, 1, 2, 2, 2, 3, 1])
    planets = ("jupiter", "saturn", "jupiter", "neptune")
    group, labels = transit_groups(ring, transit, planets, np.array([1, 2, 3, 4, 5, 6, 9]))
    assert labels == ["0 jupiter", "1 saturn + 2 jupiter", "3 neptune"]
    assert group.tolist() == [0, 0, 0, 1, 1, 1, 2]
    with pytest.raises(ValueError, match="rings without detections"):
        transit_groups(ring, transit, planets, np.array([1, 7]))


def test_per_transit_log_likelihood_sums_its_rings(idata):
    """The transit variable is the sum of its rings' terms (to float32's
    rounding of each), one per transit of the mission, and az.loo leaves
    out one transit at a time on it."""
    post, x, data = idata
    ll = data.log_likelihood
    per_ring = np.asarray(ll[LOG_LIKELIHOOD], dtype=float)
    per_transit = np.asarray(ll[LOG_LIKELIHOOD_TRANSIT], dtype=float)
    assert ll[LOG_LIKELIHOOD_TRANSIT].dims == ("chain", "draw", "transit")
    o = post.obs
    assert per_transit.shape[-1] == o.n_transits >= 2  # no ring is shared in this mission
    assert list(np.asarray(ll["transit"])) == [f"{k} {p}" for k, p in enumerate(o.transit_planet)]
    ring_of = {int(r): i for i, r in enumerate(post.rings)}
    for k in range(o.n_transits):
        cols = sorted({ring_of[int(r)] for r in o.ring[o.transit == k]})
        want = per_ring[..., cols].sum(-1)
        tol = np.abs(per_ring[..., cols]).sum(-1) * 2.0**-23 + np.abs(want) * 2.0**-23
        assert np.all(np.abs(per_transit[..., k] - want) <= tol)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        loo = az.loo(data, var_name=LOG_LIKELIHOOD_TRANSIT)
    assert loo["n_data_points"] == o.n_transits


def test_log_likelihood_float32_and_its_loo_the_float64_one(idata):
    """The group is float32, and az.loo's elpd on it is the float64 one's.

    Storage: rounding moves each value by at most 2^-24 of it, so each
    ring's elpd by at most its largest such move (twice that, for the
    Pareto smoothing's refit), summed over the rings. arviz then computes
    in float32: each ring's log-sum-exp over the S draws adds at most S
    roundings of the sum (naive summation's bound) and one of the largest
    value, 2 (S + max |ll|) 2^-24 with the same margin."""
    post, x, data = idata
    ll = data.log_likelihood[LOG_LIKELIHOOD]
    assert ll.dtype == np.float32
    exact = np.swapaxes(ring_loglike_draws(post, x, chunk=100), 0, 1)  # (chain, draw, ring)

    def loo(values):
        groups = {"posterior": {"rho0": values[..., 0]}, "log_likelihood": {LOG_LIKELIHOOD: values}}
        dims = {LOG_LIKELIHOOD: ["ring"]}
        ref = az.from_dict(groups, dims=dims) if ARVIZ_1 else az.from_dict(**groups, dims=dims)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return az.loo(ref)

    key = "elpd" if ARVIZ_1 else "elpd_loo"
    largest = np.abs(exact).max(axis=(0, 1))
    stored = loo(np.asarray(ll, dtype=float))  # the file's values, float64 arithmetic
    in32 = loo(np.asarray(ll))  # what az.loo(RUN.nc) computes
    reference = loo(exact)
    storage = 2 * np.sum(largest) * 2.0**-24
    arithmetic = 2 * np.sum(exact.shape[0] * exact.shape[1] + largest) * 2.0**-24
    assert abs(stored[key] - reference[key]) < storage, (stored[key], reference[key], storage)
    assert abs(in32[key] - reference[key]) < storage + arithmetic, (in32[key], reference[key])
    assert abs(in32[P_LOO] - reference[P_LOO]) < storage + arithmetic


def test_data_groups_coordinates_units_and_truth(idata):
    post, _, data = idata
    obs = post.obs
    od, cd = data.observed_data, data.constant_data
    assert od["phase"].dims == ("detection",) and od.sizes["detection"] == len(obs)
    assert np.array_equal(od["ring"], obs.ring) and np.array_equal(cd["ring"], obs.ring)
    names = np.asarray(obs.focal_plane.names).astype(str)
    assert list(np.asarray(od["detector"])) == list(names[obs.det])
    assert set(np.asarray(od["planet"]).astype(str)) <= set(obs.planets)
    # every angle in arcsec, the phase too, as its error
    assert np.allclose(np.asarray(od["phase"]) / 3600, np.degrees(obs.phase), rtol=1e-14)
    assert np.allclose(np.asarray(cd["phase_err"]) / 3600, np.degrees(obs.phase_err))
    assert np.allclose(np.asarray(cd["amplitude_err"]), obs.amp_err)
    units = {"phase": "arcsec", "amplitude": "K"}
    for var, unit in units.items():
        assert od[var].attrs["units"] == unit
    for var, unit in {"phase_err": "arcsec", "amplitude_err": "K"}.items():
        assert cd[var].attrs["units"] == unit
    for group in ("posterior", "truth", "lsq_estimate"):
        for var in data[group].data_vars:
            assert data[group][var].attrs["units"] == "arcsec", (group, var)
    assert data.log_likelihood[LOG_LIKELIHOOD].attrs["units"] == "nat"
    assert "parameter" not in cd.dims and "truth" not in cd.data_vars


def test_truth_and_lsq_in_the_posteriors_variables(idata):
    """The truth and the least-squares estimate are groups with the
    posterior's variables and dimensions (but chain and draw), so that
    they line up with it: ``posterior - truth`` keeps the posterior's
    dimensions."""
    post, x, data = idata
    for group in ("truth", "lsq_estimate"):
        ds = data[group]
        assert set(ds.data_vars) == set(data.posterior.data_vars), group
        for var in ds.data_vars:
            assert ds[var].dims == data.posterior[var].dims[2:], (group, var)
        assert list(np.asarray(ds["detector"])) == list(np.asarray(data.posterior["detector"]))
    truth, lsq = data["truth"], data["lsq_estimate"]
    # the truth as simulated (offsets: 217-1's, zero by default)
    assert float(truth["rho0"]) == 60.0 and float(truth["psi_ref1"]) == 5.0
    assert np.isfinite(float(truth["dx"].sel(detector="217-1")))
    for k, name in enumerate(post.names):
        var, _, det = name.rstrip("]").partition("[")
        value = lsq[var].sel(detector=det) if det else lsq[var]
        assert float(value) == post.reference_params[k], name
    diff = data.posterior - truth
    assert diff["dx"].dims == data.posterior["dx"].dims
    assert np.allclose(diff["rho0"], x[:, :, post.names.index("rho0")].T - 60.0)
    assert "lsq_sd" not in _groups(data)  # given as None: no group


def test_library_and_package_attributes(idata):
    """arviz's ``inference_library`` and its version, and the package's
    version, on every group."""
    import emcee

    from planck_bayes import __version__

    _, _, data = idata
    for group in _groups(data):
        attrs = data[group].attrs
        assert attrs["inference_library"] == "emcee", group
        assert attrs["inference_library_version"] == emcee.__version__, group
        assert attrs["planck_bayes_version"] == __version__, group


def test_draws_numbered_by_their_step():
    """``draw`` is the emcee step of each kept draw, in every group."""
    rng = np.random.default_rng(0)
    steps = np.arange(100)[26::5]
    n = len(steps)
    data = to_inference_data(rng.normal(size=(n, 4, 2)), rng.normal(size=(n, 4)), np.ones(4),
                             ["rho0", "rho1"], steps=steps,
                             log_likelihood=rng.normal(size=(n, 4, 3)), rings=np.arange(3))
    for group in ("posterior", "sample_stats", "log_likelihood"):
        assert np.array_equal(data[group]["draw"], steps), group
    with pytest.raises(ValueError, match="steps for"):
        to_inference_data(rng.normal(size=(n, 4, 2)), rng.normal(size=(n, 4)), np.ones(4),
                          ["rho0", "rho1"], steps=steps[1:])


def test_summary_through_arviz_with_tau_and_truth(idata):
    post, x, data = idata
    df = summary_frame(data)
    assert list(df.index) == post.names
    assert {"mean", "sd", "hdi_low", "hdi_high", "ess_bulk", "r_hat", "tau", "truth"} <= set(df)
    ref = az.summary(data, round_to="none")  # the same numbers as arviz's own
    assert np.allclose(df["mean"], ref.loc[post.names, "mean"])
    assert np.allclose(df["ess_bulk"], ref.loc[post.names, "ess_bulk"])
    assert np.allclose(df["mean"], x.reshape(-1, post.ndim).mean(0))
    assert (df["tau"] == 2.0).all() and df.loc["rho0", "truth"] == 60.0
    rows = summary(data)
    assert rows[4]["parameter"] == "rho0" and rows[4]["truth"] == 60.0
    json.dumps(rows)  # JSON-ready


@pytest.mark.slow
def test_compare_loo_ranks_the_full_model_first(tmp_path, capsys):
    """On a short mission simulated with the full model, ``compare --loo``
    ranks the full model above the fixed disc and the independent
    detections (could fail: a wrong pointwise likelihood, or a disc change
    too small to tell)."""
    from planck_bayes.cli import main

    from conftest import SHORT

    from planck_bayes.simulation.simulator import simulate

    det = tmp_path / "short.ecsv"
    simulate(SHORT).write(det)
    out = tmp_path / "loo.json"
    assert main(["compare", "--loo", str(det), "--chains-dir", str(tmp_path), "--max-steps",
                 "500", "--no-progress", "--json", str(out)]) == 0
    rows = json.loads(out.read_text())
    assert [r["model"] for r in rows][0] == "full"
    assert rows[-1]["model"] == "independent"
    assert rows[0]["elpd_diff"] == 0 and 0 < rows[1]["elpd_diff"] < rows[2]["elpd_diff"]
    assert "| full | 0 |" in capsys.readouterr().out
    for name in ("short", "short_independent", "short_fixed_diameter"):
        assert (tmp_path / f"{name}.nc").exists()


def test_compare_loo_refuses_a_missing_file_or_a_run_nc(tmp_path, capsys):
    from planck_bayes.cli import main

    assert main(["compare", "--loo", str(tmp_path / "none.ecsv")]) == 2
    assert "DETECTIONS" in capsys.readouterr().err
    nc = tmp_path / "run.nc"
    nc.write_bytes(b"x")
    assert main(["compare", "--loo", str(nc)]) == 2
    assert "not a RUN.nc" in capsys.readouterr().err


def test_no_ring_terms_where_the_ar1_couples_the_rings():
    """The AR(1) star tracker couples the rings: the per-ring terms are
    refused (not silently computed as if the rings were independent)."""
    from planck_bayes.bayes.noise import RingNoise

    rng = np.random.default_rng(3)
    n, ring = 12, np.repeat(np.arange(6), 2)
    j = rng.normal(size=(n, 2))
    op = RingNoise(ring, np.ones(n), np.ones(n), j_psi=j, j_amp=j, prior_var=np.ones(2),
                   ar1=(np.array([0, 1]), 1.0, 5.0))
    assert op.coupled_rings
    with pytest.raises(ValueError, match="couples the rings"):
        op.ring_quad(rng.normal(size=(2, n)), rng.normal(size=(2, n)))
    with pytest.raises(ValueError, match="couples the rings"):
        op.ring_logdet()
