"""The ring-noise operator against dense algebra, and the second-order ring
nuisances against draws."""

import numpy as np
import pytest

from planck_bayes.bayes.noise import RingNoise, second_order_columns


def _problem(seed=0, n_rings=5, per_ring=7, m=4, amplitudes=True, extra=0):
    """A random problem with its dense covariance and profile matrix."""
    rng = np.random.default_rng(seed)
    n = n_rings * per_ring
    ring = np.repeat(np.arange(n_rings) * 3 + 10, per_ring)  # labels need not be 0..R-1
    rng.shuffle(ring)
    phase_var = rng.uniform(0.5, 2.0, n)
    amp_var = rng.uniform(0.5, 2.0, n)
    j_psi = rng.normal(size=(n, m))
    j_amp = rng.normal(size=(n, m)) * 3
    prior_var = rng.uniform(0.5, 3.0, m)
    det = rng.integers(0, 3, n)
    block = (ring >= 16).astype(int)  # two blocks of rings
    key = det * 2 + block
    keys, groups = np.unique(key, return_inverse=True)
    group_block = keys % 2
    profile = rng.uniform(0.2, 1.0, n)
    kw = dict(j_psi=j_psi, j_amp=j_amp, prior_var=prior_var)
    if amplitudes:
        kw.update(groups=groups, profile=profile, group_block=group_block)
    if extra:  # Gaussian-prior nuisances, each seen by one detector across blocks
        e_psi = rng.normal(size=(n, extra)) * (det[:, None] == np.arange(extra) % 3)
        e_amp = rng.normal(size=(n, extra)) * (det[:, None] == np.arange(extra) % 3)
        e_var = rng.uniform(0.5, 2.0, extra)
        kw.update(extra_psi=e_psi, extra_amp=e_amp if amplitudes else None, extra_var=e_var)
    op = RingNoise(ring, phase_var, amp_var if amplitudes else None, **kw)
    # dense: residual vector [phases, amplitudes]
    rings = np.unique(ring)
    big_j = np.zeros((2 * n, m * len(rings)))
    for i in range(n):
        k = np.searchsorted(rings, ring[i])
        big_j[i, m * k:m * (k + 1)] = j_psi[i]
        big_j[n + i, m * k:m * (k + 1)] = j_amp[i]
    c = np.diag(np.concatenate([phase_var, amp_var])) + big_j @ np.diag(np.tile(prior_var, len(rings))) @ big_j.T
    s = np.zeros((2 * n, len(keys)))
    s[n + np.arange(n), groups] = profile
    if extra:  # marginalised Gaussian nuisances: part of the covariance
        e = np.concatenate([e_psi, e_amp])
        c = c + e @ np.diag(e_var) @ e.T
    if not amplitudes:
        c, s = c[:n, :n], None
    return op, c, s, rng, n


@pytest.mark.parametrize("amplitudes", [True, False])
@pytest.mark.parametrize("extra", [0, 4])
def test_operator_matches_dense_algebra(amplitudes, extra):
    """Pi r, r^T Pi r, the log-determinant and the amplitude fit against
    dense algebra, with and without amplitudes and Gaussian-prior
    nuisances (which the dense side adds to the covariance)."""
    op, c, s, rng, n = _problem(amplitudes=amplitudes, extra=extra)
    r, _ = _check_against_dense(op, c, s, rng, n, amplitudes, extra, rtol=1e-10, atol=1e-12,
                                logdet_tol=(1e-12, 1e-10))
    if s is not None:
        r_psi, r_amp = r[:, :n], (r[:, n:] if amplitudes else None)
        ci = np.linalg.inv(c)
        assert np.allclose(op.amplitude_fit(r_psi, r_amp),
                           np.linalg.solve(s.T @ ci @ s, s.T @ ci @ r.T).T, rtol=1e-10)


def _check_against_dense(op, c, s, rng, n, amplitudes, extra, *, rtol, atol, logdet_tol):
    """``Pi r``, ``r^T Pi r``, the log-determinant and (without
    Gaussian-prior nuisances) ``C^-1 r`` of ``op`` against the dense
    covariance ``c`` and amplitude design ``s``; returns ``r`` and ``Pi``."""
    r = rng.normal(size=(3, c.shape[0]))
    ci = np.linalg.inv(c)
    pi = ci if s is None else ci - ci @ s @ np.linalg.solve(s.T @ ci @ s, s.T @ ci)
    r_psi, r_amp = r[:, :n], (r[:, n:] if amplitudes else None)
    u_psi, u_amp = op.apply_inverse(r_psi, r_amp)
    u = u_psi if u_amp is None else np.concatenate([u_psi, u_amp], axis=1)
    assert np.allclose(u, r @ pi, rtol=rtol, atol=atol)
    assert np.allclose(op.quad(r_psi, r_amp), np.einsum("wi,ij,wj->w", r, pi, r), rtol=rtol)
    logdet = np.linalg.slogdet(c)[1]
    if s is not None:
        logdet += np.linalg.slogdet(s.T @ ci @ s)[1]
    assert np.isclose(op.logdet(), logdet, rtol=logdet_tol[0], atol=logdet_tol[1])
    if not extra:  # C^-1 without the projection
        u_psi, u_amp = op.apply_inverse(r_psi, r_amp, project=False)
        u = u_psi if u_amp is None else np.concatenate([u_psi, u_amp], axis=1)
        assert np.allclose(u, r @ ci, rtol=rtol, atol=atol)
    return r, pi


def test_white_noise_only():
    rng = np.random.default_rng(3)
    var = rng.uniform(1, 2, 20)
    op = RingNoise(np.arange(20), var)
    r = rng.normal(size=(2, 20))
    assert np.allclose(op.quad(r), np.sum(r**2 / var, axis=1))
    assert np.isclose(op.logdet(), np.sum(np.log(var)))


def test_second_order_nuisance_covariance_matches_draws():
    """The covariance of the features v^2 and v w for the mixed ring errors
    (two Gaussian, two fixed-amplitude nutation components) against draws."""
    rng = np.random.default_rng(11)
    prior_var = np.array([1.0, 1.0, 0.5, 0.5])
    nutation = np.array([False, False, True, True])
    # one ring, two detections whose responses differ by 5 %, as in a ring
    j = rng.normal(size=4) + 0.05 * rng.normal(size=(2, 4))
    cols = second_order_columns(j, prior_var, nutation, np.ones(2), np.zeros(2, int), 1)
    model = cols @ cols.T
    n = 400_000
    u = rng.standard_normal((n, 4))
    phi = rng.uniform(0, 2 * np.pi, n)
    u[:, 2], u[:, 3] = np.cos(phi), np.sin(phi)  # amplitude 1: variance 1/2 each
    d2 = (u @ j.T) ** 2
    drawn = np.cov(d2.T)
    assert np.allclose(model, drawn, rtol=0.02, atol=0.02 * drawn.max())
    # the Gaussian fourth moments for the nutation are 10 % off: outside
    # the tolerance, so the test can tell the two apart
    gauss = second_order_columns(j, prior_var, np.zeros(4, bool), np.ones(2), np.zeros(2, int), 1)
    assert not np.allclose(gauss @ gauss.T, drawn, rtol=0.02, atol=0.02 * drawn.max())


def test_second_order_nuisances_absorb_the_beam_curvature(short_mission):
    """The ring errors' second-order effect on the amplitudes,
    ``S'' (j_d . u)^2 / 2`` per detection, lies in the span of each ring's
    second-order nuisances to a small fraction of the amplitude noise, for
    ring errors drawn as the simulator draws them (Gaussian star tracker,
    fixed-amplitude nutation); without them it is many sigma."""
    from planck_bayes.bayes.posterior.density import Posterior

    _, obs, lsq = short_mission
    post = Posterior(obs, reference=lsq.calibration)
    _, j_eta, prior_var, nutation = post.responses
    ring = np.unique(post.obs.ring, return_inverse=True)[1]
    n_rings = ring.max() + 1
    err = post.obs.amp_err
    coef2 = 0.5 * post.peak_amplitudes[post.groups] * post.expansion.s2
    cols = coef2[:, None] * second_order_columns(j_eta, prior_var, nutation, coef2**2 / err**2,
                                                 ring, n_rings)
    var_eta = np.sum(j_eta**2 * prior_var, axis=1)
    rng = np.random.default_rng(3)
    worst, worst_without = 0.0, 0.0
    for _ in range(10):
        u = rng.standard_normal((n_rings, len(prior_var))) * np.sqrt(prior_var)
        phi = rng.uniform(0, 2 * np.pi, n_rings)
        amp = np.sqrt(2 * prior_var[nutation][0])
        u[:, nutation] = amp * np.stack([np.cos(phi), np.sin(phi)], axis=1)
        exact = coef2 * (np.sum(j_eta * u[ring], axis=1) ** 2 - var_eta)
        for k in range(n_rings):
            idx = np.flatnonzero(ring == k)
            fit = np.linalg.lstsq(cols[idx] / err[idx, None], exact[idx] / err[idx], rcond=None)[0]
            worst = max(worst, np.abs(exact[idx] - cols[idx] @ fit).max() / err[idx].min())
        worst_without = max(worst_without, np.abs(exact / err).max())
    assert worst_without > 10
    assert worst < 0.1


def test_a_nuisance_that_is_nearly_an_amplitude():
    """A Gaussian-prior nuisance whose amplitude response is a group's
    profile (a beam width seen near the peak only) and that the data fix
    far better than its prior: the operator stays positive definite and
    equal to dense algebra. (At this test's scale the former Schur
    complement, formed as a difference, passed too; it failed only on a
    realistic mission, in benchmarks/robustness.py's last row.)"""
    op0, c, s, rng, n = _problem(seed=5)
    ring = np.repeat(np.arange(5) * 3 + 10, 7)
    rng.shuffle(ring)
    groups = np.argmax(s[n:], axis=1)
    profile = s[n:][np.arange(n), groups]
    e_amp = np.zeros((n, 1))
    e_amp[groups == 0, 0] = 1e6 * profile[groups == 0] * (1 + 1e-9 * rng.normal(size=(groups == 0).sum()))
    e_var = np.array([1e-6])
    kw = dict(groups=groups, profile=profile, group_block=np.zeros(groups.max() + 1, int),
              extra_psi=None, extra_amp=e_amp, extra_var=e_var)
    var = np.diag(c)
    op = RingNoise(np.arange(n), var[:n], var[n:], **kw)
    r = rng.normal(size=(2, 2 * n))
    e = np.concatenate([np.zeros((n, 1)), e_amp])
    dense_c = np.diag(var) + e @ np.diag(e_var) @ e.T
    ci = np.linalg.inv(dense_c)
    ss = np.zeros((2 * n, groups.max() + 1))
    ss[n + np.arange(n), groups] = profile
    pi = ci - ci @ ss @ np.linalg.solve(ss.T @ ci @ ss, ss.T @ ci)
    assert np.isfinite(op.logdet())
    assert np.allclose(op.quad(r[:, :n], r[:, n:]), np.einsum("wi,ij,wj->w", r, pi, r), rtol=1e-6)


def _ar1_problem(seed=3, amplitudes=True, gap=2000, extra=0):
    """A small problem with an AR(1) part on the first two ring nuisances,
    its rings in two runs ``gap`` apart (the chain cut there), and the
    dense covariance."""
    rng = np.random.default_rng(seed)
    labels = np.concatenate([[3, 4, 6, 9, 10, 14], gap + np.array([0, 1, 2, 5, 7])])
    per_ring, m = 5, 4
    ring = np.repeat(labels, per_ring)
    rng.shuffle(ring)
    n = len(ring)
    phase_var, amp_var = rng.uniform(0.5, 2.0, n), rng.uniform(0.5, 2.0, n)
    j_psi, j_amp = rng.normal(size=(n, m)), rng.normal(size=(n, m)) * 3
    prior_var = rng.uniform(0.5, 3.0, m)
    var, length = 1.7, 4.0
    det = rng.integers(0, 3, n)
    block = (ring >= gap).astype(int)
    keys, groups = np.unique(det * 2 + block, return_inverse=True)
    profile = rng.uniform(0.2, 1.0, n)
    kw = dict(j_psi=j_psi, j_amp=j_amp, prior_var=prior_var, ar1=((0, 1), var, length))
    if amplitudes:
        kw.update(groups=groups, profile=profile, group_block=keys % 2)
    if extra:  # Gaussian-prior nuisances, each seen by one detector across the runs
        e_psi = rng.normal(size=(n, extra)) * (det[:, None] == np.arange(extra) % 3)
        e_amp = rng.normal(size=(n, extra)) * (det[:, None] == np.arange(extra) % 3)
        e_var = rng.uniform(0.5, 2.0, extra)
        kw.update(extra_psi=e_psi, extra_amp=e_amp, extra_var=e_var)
    op = RingNoise(ring, phase_var, amp_var if amplitudes else None, **kw)
    rings = np.unique(ring)
    big_j = np.zeros((2 * n, m * len(rings)))
    big_c = np.zeros((2 * n, 2 * len(rings)))  # the AR(1) components' responses
    for i in range(n):
        k = np.searchsorted(rings, ring[i])
        big_j[i, m * k:m * (k + 1)] = j_psi[i]
        big_j[n + i, m * k:m * (k + 1)] = j_amp[i]
        big_c[i, 2 * k:2 * k + 2] = j_psi[i, :2]
        big_c[n + i, 2 * k:2 * k + 2] = j_amp[i, :2]
    corr = var * np.exp(-np.abs(rings[:, None] - rings[None, :]) / length)
    sigma_c = np.kron(corr, np.eye(2))
    c = (np.diag(np.concatenate([phase_var, amp_var])) + big_j @ np.diag(np.tile(prior_var, len(rings))) @ big_j.T
         + big_c @ sigma_c @ big_c.T)
    if extra:
        e = np.concatenate([e_psi, e_amp])
        c = c + e @ np.diag(e_var) @ e.T
    s = np.zeros((2 * n, len(keys)))
    s[n + np.arange(n), groups] = profile
    if not amplitudes:
        c, s = c[:n, :n], None
    return op, c, s, rng, n


@pytest.mark.parametrize("amplitudes, extra", [(True, 0), (False, 0), (True, 3)])
@pytest.mark.parametrize("gap", [2000, 30])
def test_ar1_operator_matches_dense_algebra(amplitudes, extra, gap):
    """The banded AR(1) coupling of the ring blocks against the dense
    covariance (exp(-|dring| / length) between every pair of rings), cut
    (gap 2000: correlation exp(-500)) and not cut (gap 30), with and
    without amplitudes and Gaussian-prior nuisances."""
    op, c, s, rng, n = _ar1_problem(amplitudes=amplitudes, gap=gap, extra=extra)
    assert len(op._factor.segments) == (2 if gap == 2000 else 1)
    _check_against_dense(op, c, s, rng, n, amplitudes, extra, rtol=1e-8, atol=1e-10,
                         logdet_tol=(1e-8, 1e-8))


def test_ar1_cost_is_linear_in_the_rings():
    """Building and applying the operator for 4000 rings takes about twice
    the memory that 2000 do, at its peak (a dense or block-dense coupling
    would take 4 times): counted by tracemalloc, which sees numpy's
    allocations, so the verdict does not depend on the machine's speed or
    load. The time it takes: benchmarks/bench_likelihood.py."""
    import tracemalloc

    def build(n_rings):
        rng = np.random.default_rng(0)
        ring = np.repeat(np.arange(n_rings), 3)
        n = len(ring)
        j = rng.normal(size=(n, 4))
        x, y = rng.normal(size=(8, n)), rng.normal(size=(8, n))
        tracemalloc.start()
        try:
            op = RingNoise(ring, np.ones(n), np.ones(n), j_psi=j, j_amp=j, prior_var=np.ones(4),
                           ar1=((0, 1), 1.0, 50.0))
            op.quad(x, y)
            return tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()

    small, large = build(2000), build(4000)
    assert 1.5 < large / small < 2.5


@pytest.mark.parametrize("beams", ["circular", "extended", "extended+ar1"])
def test_hot_path_matches_the_sum_of_positive_terms_on_a_mission(short_mission, beams):
    """On a simulated mission, where the terms of the hot path's closed-form
    ring minimum are 1e4-1e5 times the chi-square (the ring errors'
    signature in Jupiter's amplitudes), it agrees with the general
    operations' sum of positive terms to 1e-5 in the chi-square (measured:
    below 1e-6) from the mode out to 10 posterior sd: today's model, and
    the real beams with their nuisances nearly degenerate with the
    amplitudes (which the hot path fits before it forms anything in closed
    form), and with the AR(1) star tracker coupling the rings (the banded
    factor's half solve)."""
    from planck_bayes.bayes.job import build_posterior
    from planck_bayes.simulation.simulator import simulate

    from conftest import SHORT, realistic_beams

    config = SHORT if beams == "circular" else realistic_beams().override(
        mission__start=SHORT.mission.start, mission__n_rings=SHORT.mission.n_rings)
    if beams.endswith("+ar1"):  # the correlated star tracker: the rings coupled
        config = config.override(noise__star_tracker_corr_arcsec=1.0, noise__star_tracker_corr_rings=24)
    prep = short_mission[0] if beams == "circular" else None
    sim = simulate(config, prepared=prep)
    post = build_posterior(sim, detectors=("217-1",), beams=beams.split("+")[0]).posterior
    x0, cov = post.mode()
    rng = np.random.default_rng(2)
    op = post.noise
    assert op.has_hot_path and (op._linear.n_extra > 0) == (beams != "circular")
    assert op.coupled_rings == beams.endswith("+ar1")
    for scale in (0.0, 1.0, 3.0, 10.0):
        p = rng.multivariate_normal(x0, scale**2 * cov, size=8)
        r_psi, r_amp = post.residuals(p)
        hot = op.quad(r_psi, r_amp)
        ref = op._quad_general(r_psi, r_amp)
        big = np.einsum("wi,i,wi->w", r_amp, op._w_a, r_amp)
        assert np.all(big > 1e4 * ref)  # the cancellation is there
        assert np.max(np.abs(hot - ref)) < 1e-5, (scale, np.abs(hot - ref).max())
        # and the posterior's own route (the stand-in's whitened, stacked residuals)
        assert np.max(np.abs(-2 * post.log_likelihood(p) - ref)) < 1e-5
