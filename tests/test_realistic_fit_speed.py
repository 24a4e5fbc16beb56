"""The realistic validation's fits: the cheaper paths compute what the
paths they replaced computed. Each speed-up is checked against the path it
replaced, kept here as the reference (benchmarks/bench_realistic_fit.py
times both and compares whole records against an older commit).

* :class:`~planck_bayes.model.beams.BeamResponse`: the stand-in solves each
  beam's time-constant peak once per set of beams instead of at every
  ordinate it evaluates; the responses, and the realistic posterior built
  on them, are the same to the last bit.
* :func:`~planck_bayes.model.beams.time_constant_peak`: each detection's
  Newton steps stop once converged (the earlier loop's tolerance, 1e-15 of
  z, is below the steps' own rounding noise, so it always ran its 60
  steps). The peaks agree with the earlier ones to rounding (5e-15); the
  realistic records then move by rounding amplified through the fit, less
  than they move when the same code runs other BLAS kernels (below).
* :func:`~planck_bayes.model.photometry.disc_beam_response` evaluates
  ``i0e`` only where the Gaussian factor has not underflowed (most of the
  simulator's candidate crossings are far from the beam): the same bits.
* :class:`~planck_bayes.bayes.posterior.density.Posterior` refits the beams' widths
  on one stand-in's geometry (:meth:`ForwardExpansion.with_width_scale`)
  instead of building the stand-in again: the same bits.
* the stand-in's exact profile of some detections (those beyond the
  series' range) takes their part of its BeamResponse
  (:meth:`BeamResponse.subset`) instead of solving their peaks again: the
  same bits, each detection's Newton solve being its own.
* the noise operator's Schur complement of the beam nuisances applies
  ``C^-1`` to the nuisances' columns for their amplitude part alone where
  only that is used: the same bits.
* that Schur complement leaves out the eigen-decomposition that clips the
  data part's negative eigenvalues where the data part has a Cholesky
  factor (what clipping removes is then within its rounding): not bit for
  bit, the records within :data:`FLOOR`; where it has none (a nuisance no
  detection sees) the clipping is the same, bit for bit.

The records of the realistic fit are not defined to the bit: the same code
with OpenBLAS's Sandybridge kernels instead of Haswell's moves the means of
two realisations by 2.2e-6 of their sd, the sd by 2.8e-7 relative and z by
2e-6 (``OPENBLAS_CORETYPE=Sandybridge``; README, "Reproducibility", for
the default mission). That is the yardstick of a change that is not bit
for bit: :data:`FLOOR`.
"""

import copy
from pathlib import Path

import numpy as np
import pytest

from planck_bayes.bayes.model import surrogate
from planck_bayes.studies.validate import ValidationOptions, realisation
from planck_bayes.config import load_config
from planck_bayes.model.beams import (BeamResponse, beam_covariance, compress, detection_response,
                                      time_constant_peak)
from planck_bayes.model.photometry import disc_beam_response
from planck_bayes.units import ARCMIN, DEG

# the realistic validation's mission: examples/realistic_beams.toml, 1500 rings from 2008-09-15
REALISTIC = load_config(Path(__file__).resolve().parents[1] / "examples" / "realistic_beams.toml"
                        ).override(mission__start="2008-09-15", mission__n_rings=1500)
LAPLACE = ValidationOptions(method="laplace")
#: How far the realistic records may move with a change at rounding: what
#: other BLAS kernels do to them (module notes), rounded up. Ranks and
#: coverage flags are equal.
FLOOR = {"mean_in_sd": 5e-6, "sd_relative": 1e-6, "z": 5e-6, "chi2_relative": 2e-6}


def _time_constant_peak_before(sigma_t, tau, *, iterations=60):
    """time_constant_peak as it was before (commit fe1a1c4): every
    detection's Newton steps until all are below 1e-15 of z."""
    from scipy.special import erfcx

    sigma_t, tau = np.broadcast_arrays(np.asarray(sigma_t, dtype=float),
                                       np.asarray(tau, dtype=float))
    on = tau > 0
    k = np.where(on, sigma_t / np.where(on, tau, 1.0), 1.0)
    log_c = np.log(np.sqrt(2.0 / np.pi) / k)
    z = 1.0 / k
    for _ in range(iterations):
        w = (k - z) / np.sqrt(2.0)
        ex = erfcx(w)
        g = np.log(ex) - log_c
        dg = -(2.0 * w - 2.0 / (np.sqrt(np.pi) * ex)) / np.sqrt(2.0)
        step = g / dg
        z = z - step
        if np.all(np.abs(step) <= 1e-15 * np.maximum(np.abs(z), 1e-300)):
            break
    z = np.where(on, z, 0.0)
    return z * sigma_t, np.exp(-0.5 * z * z)


def _detection_response_before(eta, radius, t_b, *, sigma, opening_angle, ellipticity=1.0,
                               angle=0.0, tau=0.0, spin_rpm=1.0, a_sat=np.inf):
    """detection_response as it was before BeamResponse (commit fe1a1c4),
    with disc_beam_peak inlined as it was then."""
    eta = np.asarray(eta, dtype=float)
    radius = np.asarray(radius, dtype=float)
    sigma = np.asarray(sigma, dtype=float)
    s_aa, s_ac, s_cc = beam_covariance(sigma, ellipticity, angle)
    disc = 0.25 * radius * radius
    s_aa, s_cc = s_aa + disc, s_cc + disc
    det = s_aa * s_cc - s_ac * s_ac
    circ = sigma * sigma + disc
    eta_eq = eta * np.sqrt(circ / s_cc)
    amplitude = disc_beam_response(eta_eq, radius, sigma, t_b) * (circ / np.sqrt(det))
    a_peak, sigma_along = s_ac / s_cc * eta, np.sqrt(det / s_cc)
    sin_a = np.sin(np.asarray(opening_angle, dtype=float))
    omega = 2.0 * np.pi * spin_rpm / 60.0
    delay, gain = time_constant_peak(sigma_along / (omega * sin_a), tau)
    dphase = -a_peak / sin_a + omega * delay
    return dphase, compress(amplitude * gain, a_sat)


def _beams(rng, n):
    """``n`` detections' discs and beams, a mix of every effect: time
    constants on some (0 on the others), ellipticities, orientations,
    nonlinearity on some."""
    return dict(radius=rng.uniform(0.05, 0.4, n) * ARCMIN,
                sigma=rng.uniform(2.0, 14.0, n) * ARCMIN,
                opening_angle=rng.uniform(80.0, 90.0, n) * DEG,
                ellipticity=rng.uniform(1.0, 1.4, n), angle=rng.uniform(-np.pi, np.pi, n),
                tau=np.where(rng.random(n) < 0.7, rng.uniform(4e-3, 8e-3, n), 0.0),
                a_sat=np.where(rng.random(n) < 0.3, 100.0, np.inf))


def test_beam_response_is_detection_response_as_before():
    """At several ordinates, BeamResponse's phase and amplitude and
    detection_response's are the earlier detection_response's, bit for bit
    (arrays, a scalar detection, and the broadcast of one ordinate)."""
    rng = np.random.default_rng(20)
    kw = _beams(rng, 800)
    radius = kw.pop("radius")
    t_b = rng.uniform(10.0, 200.0, 800)
    response = BeamResponse(radius, **kw)
    for scale in (0.0, 0.3, 1.0, 3.0):
        eta = rng.normal(0.0, scale, 800) * kw["sigma"]
        before = _detection_response_before(eta, radius, t_b, **kw)
        now = detection_response(eta, radius, t_b, **kw)
        for a, b in zip(before, now):
            assert np.array_equal(a, b)
        assert np.array_equal(response.phase(eta), before[0])
        assert np.array_equal(response.amplitude(eta, t_b), before[1])
    one = dict(sigma=5 * ARCMIN, opening_angle=85 * DEG, ellipticity=1.2, angle=0.4, tau=4.4e-3)
    for eta in (0.0, 1e-3, np.array([0.0, 1e-4, -2e-3])):
        before = _detection_response_before(eta, 1e-4, 150.0, **one)
        now = detection_response(eta, 1e-4, 150.0, **one)
        assert all(np.array_equal(a, b) and np.shape(a) == np.shape(b) for a, b in zip(before, now))


class _ResponseBefore:
    """The stand-in's beam response as it was before BeamResponse: every
    evaluation the earlier detection_response, from scratch."""

    built = 0

    def __init__(self, radius, **kw):
        self.radius, self.kw = radius, kw
        _ResponseBefore.built += 1

    def subset(self, rows):
        return _ResponseBefore(self.radius[rows], **{k: v[rows] if np.ndim(v) else v
                                                     for k, v in self.kw.items()})

    def phase(self, eta):
        return _detection_response_before(eta, self.radius, 1.0, **self.kw)[0]

    def amplitude(self, eta, t_b):
        return _detection_response_before(eta, self.radius, t_b, **self.kw)[1]


#: module fixtures built once under -n: their tests on one worker (tests/conftest.py)
XDIST_SHARED = ("records_now", "realistic_posterior")


@pytest.fixture(scope="module")
def records_now():
    """Validate's records of two realistic realisations, as the code is."""
    return [realisation(REALISTIC, i, LAPLACE) for i in (0, 1)]


def _strip(record):
    return {k: v for k, v in record.items() if k != "seconds"}


@pytest.mark.slow
def test_realistic_records_as_with_the_beam_response_of_before(records_now, monkeypatch):
    """The realistic validation's records (the posterior's mode, its
    Laplace covariance's sd, ranks, chi-squares, the fit's chi-square) with
    the stand-in's beams evaluated as before: the same, bit for bit."""
    monkeypatch.setattr(surrogate, "BeamResponse", _ResponseBefore)
    before = [realisation(REALISTIC, i, LAPLACE) for i in (0, 1)]
    assert _ResponseBefore.built > 0  # the earlier path was the one taken
    assert [_strip(r) for r in before] == [_strip(r) for r in records_now]


def test_time_constant_peak_converges_to_the_earlier_peaks():
    """Against the earlier 60 Newton steps: where the realistic beams are
    (sigma_t / tau about 0.9-1.8: 1 in 0.5-3) to 2e-14 relative in the
    delay and the gain, over sigma_t / tau 0.03-1000 to 1e-11 (towards
    1000 the earlier steps' own rounding noise is a few 1e-12); within 10
    steps (the docstring's claim), and the unfiltered detections at 0 and 1."""
    rng = np.random.default_rng(8)
    for lo, hi, tol in ((0.5, 3.0, 2e-14), (0.03, 1000.0, 1e-11)):
        k = 10 ** rng.uniform(np.log10(lo), np.log10(hi), 20000)
        sigma_t = rng.uniform(1e-3, 1e-2, k.size)
        before = _time_constant_peak_before(sigma_t, sigma_t / k)
        now = time_constant_peak(sigma_t, sigma_t / k)
        for a, b in zip(before, now):
            assert np.max(np.abs(a - b) / np.abs(a)) < tol
        ten = time_constant_peak(sigma_t, sigma_t / k, iterations=10)
        assert all(np.array_equal(a, b) for a, b in zip(ten, now))
    tau = np.array([0.0, 5e-3, 0.0])
    delay, gain = time_constant_peak(np.full(3, 4e-3), tau)
    assert delay[0] == delay[2] == 0.0 and gain[0] == gain[2] == 1.0
    assert delay[1] > 0 and abs(delay[1] / _time_constant_peak_before(4e-3, 5e-3)[0] - 1) < 2e-14
    assert np.shape(time_constant_peak(1.0, 0.7)[0]) == ()


def _moved(before, now):
    """How far records moved: the largest |mean change| / sd, relative sd
    change, |z change| and relative chi-square change."""
    out = dict.fromkeys(FLOOR, 0.0)
    for b, n in zip(before, now):
        sd = np.array(b["sd"])
        shift = np.abs(np.subtract(n["mean"], b["mean"])) / sd
        out["mean_in_sd"] = max(out["mean_in_sd"], np.max(shift))
        out["sd_relative"] = max(out["sd_relative"], np.max(np.abs(np.subtract(n["sd"], sd)) / sd))
        out["z"] = max(out["z"], np.max(np.abs(np.subtract(n["z"], b["z"]))))
        out["chi2_relative"] = max(out["chi2_relative"], abs(n["chi2"] / b["chi2"] - 1))
    return out


@pytest.mark.slow
def test_realistic_records_with_the_earlier_time_constant_peaks(records_now, monkeypatch):
    """The realistic validation's records (simulator and posterior) with
    the earlier time_constant_peak: the ranks, coverage flags and names the
    same, the means, sd, z and chi-squares within :data:`FLOOR` of what
    other BLAS kernels give -- and not the same bits (the comparison sees
    the change)."""
    from planck_bayes.model import beams

    monkeypatch.setattr(beams, "time_constant_peak", _time_constant_peak_before)
    before = [realisation(REALISTIC, i, LAPLACE) for i in (0, 1)]
    for b, n in zip(before, records_now):
        for key in ("index", "names", "truth", "rank", "in68", "in95", "n_detections"):
            assert b[key] == n[key]
    moved = _moved(before, records_now)
    assert all(moved[k] < FLOOR[k] for k in FLOOR), moved
    assert max(moved.values()) > 0


def _disc_beam_response_before(eta, radius, sigma_beam, t_b):
    """disc_beam_response as it was before (commit fe1a1c4)."""
    from scipy.special import i0e

    from planck_bayes.model.photometry import _GL_W, _GL_X

    eta = np.abs(np.asarray(eta, dtype=float))
    radius = np.asarray(radius, dtype=float)
    sigma = np.asarray(sigma_beam, dtype=float)
    r = radius[..., None] * _GL_X
    s2 = (sigma * sigma)[..., None]
    e = eta[..., None]
    f = r * np.exp(-((r - e) ** 2) / (2.0 * s2)) * i0e(r * e / s2)
    integral = np.sum(f * _GL_W, axis=-1) * radius
    return t_b * integral / (sigma * sigma)


def test_disc_beam_response_as_before():
    """Near the beam, far from it (the Gaussian underflowed: the
    simulator's candidates up to degrees away), a zero radius, a scalar,
    and an infinite ordinate: the earlier function's values, bit for bit."""
    rng = np.random.default_rng(3)
    n = 5000
    sigma = rng.uniform(2.0, 14.0, n) * ARCMIN / 2.355
    radius = np.where(rng.random(n) < 0.05, 0.0, rng.uniform(0.0, 0.4, n) * ARCMIN)
    for spread in (0.5, 5.0, 60.0, 480.0):  # arcmin: near the beam to the coarse band
        eta = rng.normal(0.0, spread, n) * ARCMIN
        before = _disc_beam_response_before(eta, radius, sigma, 150.0)
        assert np.array_equal(disc_beam_response(eta, radius, sigma, 150.0), before)
    assert np.mean(before == 0.0) > 0.5  # far away: most underflowed
    for eta in (0.0, 3e-4, np.inf):
        assert np.array_equal(disc_beam_response(eta, 1e-4, 2e-3, 1.0),
                              _disc_beam_response_before(eta, 1e-4, 2e-3, 1.0))


def _expand_before(self):
    """Posterior._expand as it was before (commit fe1a1c4): the stand-in
    built again at every refit of the widths."""
    from planck_bayes.bayes.model.surrogate import ForwardExpansion

    self.expansion = ForwardExpansion(
        self.obs, sampled=self.sampled, reference=self.reference,
        reference_offsets=self.reference_offsets, model_diameter=self.model_diameter,
        groups=self.groups, beams=self.beams, width_scale=self.width_scale,
        drift=self.drift, reference_drift=self.reference_drift)
    self._ring_responses()


def test_with_width_scale_is_the_stand_in_built_again():
    """The stand-in at other widths by with_width_scale against one built
    at those widths: its series, phase shift, beam responses and the hot
    path's stacked residuals, bit for bit."""
    from planck_bayes.bayes.posterior.density import Posterior
    from planck_bayes.bayes.model.surrogate import ForwardExpansion
    from planck_bayes.studies.validate import simulate_realisation
    from planck_bayes.detections.observations import Observations
    from planck_bayes.model.beams import nominal_beams

    sim = simulate_realisation(REALISTIC, 2)[0]
    obs = Observations.from_simulation(sim)
    beams = nominal_beams(REALISTIC.beams, obs.focal_plane)
    post = Posterior(obs, detectors=("217-1",), beams=beams)
    e = post.expansion
    widths = 1.0 + np.random.default_rng(1).normal(0.0, 0.02, len(obs.focal_plane))
    kw = dict(sampled=e.sampled, reference=e.reference, reference_offsets=e.reference_offsets,
              groups=post.groups, beams=beams)
    fresh = ForwardExpansion(post.obs, width_scale=widths, **kw)
    args = dict(weight=np.ones(2 * len(obs)), scale=np.ones(len(obs)), offset=np.zeros(len(obs)))
    e.stacked(np.zeros((1, 6)), np.zeros((1, 1, 2)), **args)  # the hot path's matrix, kept
    moved = e.with_width_scale(widths)
    for name in ("s0", "s1", "s2", "s3", "_phase0", "_phase1", "sigma_beam", "eta_ref"):
        assert np.array_equal(getattr(moved, name), getattr(fresh, name)), name
    for a, b in zip(moved.beam_responses(), fresh.beam_responses()):
        assert np.array_equal(a, b)
    theta = np.random.default_rng(2).normal(0.0, 1e-5, (3, 6))
    off = np.random.default_rng(3).normal(0.0, 1e-5, (3, 1, 2))
    assert np.array_equal(moved.stacked(theta, off, **args), fresh.stacked(theta, off, **args))
    assert not np.array_equal(moved.s0, e.s0)  # the widths did change the profile


@pytest.mark.slow
def test_realistic_records_with_the_stand_in_built_again(records_now, monkeypatch):
    """The realistic validation's records with the stand-in built again at
    every refit of the widths, and the earlier disc_beam_response in the
    simulator and the stand-in: the same, bit for bit."""
    from planck_bayes.bayes.posterior.density import Posterior
    from planck_bayes.model import beams, photometry
    from planck_bayes.simulation import simulator

    monkeypatch.setattr(Posterior, "_expand", _expand_before)
    monkeypatch.setattr(photometry, "disc_beam_response", _disc_beam_response_before)
    monkeypatch.setattr(beams, "disc_beam_response", _disc_beam_response_before)
    monkeypatch.setattr(simulator, "disc_beam_response", _disc_beam_response_before)
    monkeypatch.setattr(surrogate, "disc_beam_response", _disc_beam_response_before)
    before = [realisation(REALISTIC, i, LAPLACE) for i in (0, 1)]
    assert [_strip(r) for r in before] == [_strip(r) for r in records_now]


@pytest.fixture(scope="module")
def realistic_posterior():
    """The realistic posterior of realisation 1, as validate builds it."""
    from planck_bayes.studies import validate

    sim, truth, _, _ = validate.simulate_realisation(REALISTIC, 1)
    fp = validate._geometry(REALISTIC).focal_plane
    detectors = validate.DEFAULT_DETECTORS
    from planck_bayes.bayes.job import build_posterior

    return build_posterior(sim, detectors=detectors,
                           focal_plane=validate._known_positions(fp, truth, detectors)).posterior


@pytest.mark.slow
def test_c_inv_of_the_amplitudes_alone(realistic_posterior):
    """_c_inv(phases=False)'s amplitude part is _c_inv's, bit for bit, for
    the beam nuisances' columns and for random residuals."""
    noise = realistic_posterior.noise
    bn = realistic_posterior.beam_nuisances
    rng = np.random.default_rng(5)
    n = len(realistic_posterior.obs)
    for r_psi, r_amp in ((bn.e_psi.T.toarray(), bn.e_amp.T.toarray()),
                         (rng.normal(size=(7, n)), rng.normal(size=(7, n)))):
        u_psi, u_amp = noise._c_inv(r_psi, r_amp, phases=False)
        assert u_psi is None
        assert np.array_equal(u_amp, noise._c_inv(r_psi, r_amp)[1])


def _add_extra_before(self, d, m_t, var):
    """LinearNuisances.add_extra as it was before (commit fe1a1c4): the data
    part's eigenvalues always clipped."""
    from scipy import sparse

    w, v = np.linalg.eigh(0.5 * (d + d.T))
    d = (v * np.clip(w, 0.0, None)) @ v.T + np.diag(1.0 / var)
    d = 0.5 * (d + d.T)
    chol = np.linalg.cholesky(d)
    self.var, self._linv = var, np.linalg.inv(chol)
    self.logdet += 2.0 * np.sum(np.log(np.diag(chol))) + np.sum(np.log(var))
    if m_t is not None:
        self._m_t = sparse.csr_matrix(m_t)
        self._m = self._m_t.T.tocsr()


def test_schur_complement_as_with_the_eigenvalues_clipped(realistic_posterior):
    """The beam nuisances' Schur complement without the eigen-decomposition
    against the earlier one with it: its inverse factor to 1e-8 relative
    (its condition is about 3e7) and its log-determinant to 1e-12; and where
    a nuisance no detection sees makes the data part singular (no Cholesky
    factor) the two are the same, bit for bit."""
    from scipy import sparse

    from planck_bayes.bayes.noise.linear import LinearNuisances, extra_schur

    noise, bn = realistic_posterior.noise, realistic_posterior.beam_nuisances
    n = len(realistic_posterior.obs)
    s = sparse.csr_matrix((noise._s0, (np.arange(n), noise._g)), shape=(n, noise.n_groups))

    def both(e_psi, e_amp, var):
        old, new = (copy.deepcopy(noise._linear) for _ in range(2))
        old.logdet = new.logdet = 0.0  # the Gaussian-prior nuisances' part alone
        d, m_t = extra_schur(noise._c_inv, s, noise._linear.solve_groups, sparse.csr_matrix(e_psi),
                             sparse.csr_matrix(e_amp))
        _add_extra_before(old, d, m_t, var)
        LinearNuisances.add_extra(new, d, m_t, var)
        return old, new

    old, new = both(bn.e_psi, bn.e_amp, bn.var)
    a, b = old._linv, new._linv
    assert np.max(np.abs(a - b)) < 1e-8 * np.max(np.abs(a))
    assert new.logdet == pytest.approx(old.logdet, rel=1e-12)
    # a nuisance no detection sees: a zero column
    e_psi = sparse.hstack([bn.e_psi, sparse.csr_matrix((n, 1))])
    e_amp = sparse.hstack([bn.e_amp, sparse.csr_matrix((n, 1))])
    old, new = both(e_psi, e_amp, np.append(bn.var, 1e-4))
    assert np.array_equal(old._linv, new._linv)


@pytest.mark.slow
def test_realistic_records_with_the_eigenvalues_clipped(records_now, monkeypatch):
    """The realistic validation's records with the earlier Schur
    complement: the ranks and coverage flags the same, the rest within
    :data:`FLOOR`."""
    from planck_bayes.bayes.noise.linear import LinearNuisances

    monkeypatch.setattr(LinearNuisances, "add_extra", _add_extra_before)
    before = [realisation(REALISTIC, i, LAPLACE) for i in (0, 1)]
    for b, n in zip(before, records_now):
        for key in ("names", "truth", "rank", "in68", "in95", "n_detections"):
            assert b[key] == n[key]
    moved = _moved(before, records_now)
    assert all(moved[k] < FLOOR[k] for k in FLOOR), moved
    assert max(moved.values()) > 0


def test_beam_response_subset_is_the_response_of_the_subset():
    """BeamResponse(...).subset(rows) against BeamResponse of the rows'
    arguments (rows in any order, repeated), at several ordinates: the
    same bits; and a scalar nonlinearity broadcast."""
    rng = np.random.default_rng(11)
    kw = _beams(rng, 600)
    radius = kw.pop("radius")
    full = BeamResponse(radius, **kw)
    rows = rng.integers(0, 600, 900)
    sub = BeamResponse(radius[rows], **{k: v[rows] for k, v in kw.items()})
    picked = full.subset(rows)
    for scale in (0.0, 1.0, 4.0):
        eta = rng.normal(0.0, scale, 900) * kw["sigma"][rows]
        assert np.array_equal(picked.phase(eta), sub.phase(eta))
        assert np.array_equal(picked.amplitude(eta, 2.0), sub.amplitude(eta, 2.0))
    kw["a_sat"] = np.inf
    scalar = BeamResponse(radius, **kw).subset(rows[:5])
    one = BeamResponse(radius[rows[:5]], **{k: (v if np.ndim(v) == 0 else v[rows[:5]])
                                            for k, v in kw.items()})
    assert np.array_equal(scalar.amplitude(1e-4, 1.0), one.amplitude(1e-4, 1.0))


def _exact_profile_before(self, eta, rows=slice(None)):
    """ForwardExpansion.exact_profile before BeamResponse.subset: a subset's
    response built from its arguments."""
    if self.beams is None:
        return disc_beam_response(eta, self.radius[rows], self.sigma_beam[rows], 1.0)
    if isinstance(rows, slice) and rows == slice(None):
        return self._response.amplitude(eta, 1.0)
    return self._beam_response(rows).amplitude(eta, 1.0)


def test_mode_from_afar_as_with_the_subset_solved_again(realistic_posterior, monkeypatch):
    """The posterior's mode and Laplace covariance from an arcmin-off start
    (the series' range exceeded for many detections): the same bits with
    the far detections' responses solved again."""
    from planck_bayes.bayes.model.surrogate import ForwardExpansion

    post = realistic_posterior
    start = post.reference_params + np.r_[30.0, 0.0, -20.0, 0.0, 60.0, 0.0, np.zeros(post.ndim - 6)]
    now = post.mode(start)
    subsets = []

    def counted(self, eta, rows=slice(None)):
        subsets.append(not isinstance(rows, slice))
        return _exact_profile_before(self, eta, rows)

    monkeypatch.setattr(ForwardExpansion, "exact_profile", counted)
    before = post.mode(start)
    assert any(subsets)  # the far detections' path was taken
    assert all(np.array_equal(a, b) for a, b in zip(now, before))
