"""The stand-in of the forward model against the forward model itself."""

import numpy as np
import pytest

from planck_bayes.bayes.posterior.density import Posterior
from planck_bayes.bayes.model.surrogate import PROFILE_RANGE
from planck_bayes.model.photometry import disc_beam_response
from planck_bayes.units import ARCSEC


@pytest.fixture(scope="module")
def post(short_mission):
    _, obs, lsq = short_mission
    return Posterior(obs, detectors=("217-1", "LFI-27M"), reference=lsq.calibration)


def _points(post, rng, scale, n=3, zero_offsets=False):
    theta = post.reference_params[:6] + rng.normal(0, 3.0 * scale, (n, 6))
    offs = np.zeros((n, post.ndim - 6)) if zero_offsets else rng.normal(0, 2.0 * scale, (n, post.ndim - 6))
    return np.concatenate([theta, offs], axis=1)


@pytest.mark.parametrize("scale", [1.0, 20.0])
@pytest.mark.parametrize("zero_offsets", [False, True])
def test_phases_and_ordinates_match_the_exact_model(post, scale, zero_offsets):
    """Phase residuals and ordinates within 1e-10 rad of the exact
    `transit`, from arcsec to arcmin away from the reference, on the
    monomial path (offsets at zero) and the series path."""
    p = _points(post, np.random.default_rng(0), scale, zero_offsets=zero_offsets)
    r_psi, _, eta = post.model(p)
    r_exact, _, eta_exact = post.model(p, exact=True)
    assert np.max(np.abs(eta - eta_exact)) < 1e-10
    assert np.max(np.abs(r_psi - r_exact)) < 1e-10
    # and the test can fail: a 1e-9 rad error would show
    assert np.max(np.abs(eta - eta_exact)) < 1e-9 < 1e-3 * np.abs(eta_exact).max()


def test_profile_series_within_its_range(post):
    """The third-order profile is within 1e-6 of the peak up to 5 arcsec
    from the reference ordinate; beyond, the stand-in is the exact profile."""
    e, o = post.expansion, post.obs
    peak = disc_beam_response(np.zeros(len(o)), e.radius, e.sigma_beam, 1.0)
    for de in (-PROFILE_RANGE, 1 * ARCSEC, PROFILE_RANGE * 0.999):
        series = e.profile((e.eta_ref + de)[None])[0]
        exact = disc_beam_response(e.eta_ref + de, e.radius, e.sigma_beam, 1.0)
        assert np.max(np.abs(series - exact) / peak) < 1e-6
    far = e.eta_ref + 60 * ARCSEC
    assert np.array_equal(e.profile(far[None])[0],
                          disc_beam_response(far, e.radius, e.sigma_beam, 1.0))


def test_amplitudes_match_the_exact_model(post):
    """Model amplitudes of the stand-in against the exact forward model,
    in units of their noise, within the posterior's reach (a tenth of an
    arcsec about the reference): below 0.1 sigma for every detection (the
    profile series' 1e-6 of the peak, at signal-to-noise up to 4e5, could
    reach 0.4 sigma at the edge of its 5 arcsec range)."""
    p = _points(post, np.random.default_rng(4), 0.1)
    _, profile, _ = post.model(p)
    _, exact, _ = post.model(p, exact=True)
    c = post.peak_amplitudes[post.groups]
    assert np.max(np.abs(c * (profile - exact)) / post.obs.amp_err) < 0.1


def test_monomial_path_equals_the_series(post, short_mission):
    """The detectors-at-nominal path (one matrix product over the globals'
    monomials) against the general series: 1e-11 rad (the roll's dropped
    third-order terms), amplitudes to 1e-3 of their noise."""
    _, obs, lsq = short_mission
    for q in (Posterior(obs, reference=lsq.calibration), post):
        p = _points(q, np.random.default_rng(2), 1.0, n=6)
        theta, offsets = q.split(p)
        r1, p1, e1 = q.expansion(theta, offsets)
        r2, p2, e2 = q.expansion(theta, offsets, path="series")
        assert np.abs(r1 - r2).max() < 1e-11 and np.abs(e1 - e2).max() < 1e-11
        c = q.peak_amplitudes[q.groups]
        assert np.max(np.abs(c * (p1 - p2)) / q.obs.amp_err) < 1e-3
    assert 0 < len(post.expansion.offset_rows) < len(post.expansion)
    with pytest.raises(ValueError, match="path"):
        post.expansion(theta, offsets, path="fast")


@pytest.mark.parametrize("beams", ["circular", "extended"])
def test_stacked_residuals_are_the_residuals_weighted_and_stacked(short_mission, beams):
    """The likelihood's hot path (:meth:`ForwardExpansion.stacked`: the
    weights, the beams' phase shift and the reference ordinate folded into
    the monomial product) against the residuals weighted and stacked, to
    1e-8 of the noise: near the reference, beyond the profile series' range
    (20 arcsec: the exact profile), with the sampled offsets at zero and
    not, and with a roll beyond the monomial product's reach (the general
    series)."""
    from conftest import SHORT, realistic_beams
    from planck_bayes.bayes.job import build_posterior
    from planck_bayes.simulation.simulator import simulate

    if beams == "circular":
        sim = simulate(SHORT, prepared=short_mission[0])
    else:
        sim = simulate(realistic_beams().override(mission__start=SHORT.mission.start,
                                                  mission__n_rings=SHORT.mission.n_rings))
    post = build_posterior(sim, detectors=("217-1", "LFI-27M"), beams=beams).posterior
    weight = post.noise.whitening()
    n = len(post.obs)
    c = post.peak_amplitudes[post.groups]
    offset = post.obs.amp - post._shift[1] - c * post.blur
    rng = np.random.default_rng(5)
    cases = [(0.1, False), (0.1, True), (20.0, False), (20.0, True), ("roll", False)]
    for scale, zero in cases:
        if scale == "roll":  # 400 arcsec of roll: past the monomial product's 1e-3 rad
            p = _points(post, rng, 0.1)
            p[:, 4] += 400.0
        else:
            p = _points(post, rng, scale, zero_offsets=zero)
        theta, offsets = post.split(p)
        x = post.expansion.stacked(theta, offsets, weight=weight, scale=-c, offset=offset,
                                   phase_offset=post._shift[0])
        r_psi, r_amp = post.residuals(p)
        ref = np.concatenate([r_psi.T, r_amp.T]) * weight[:, None]
        assert np.max(np.abs(x - ref)) < 1e-8, (scale, zero, np.abs(x - ref).max())
        if scale == 20.0:  # the far branch was taken, and it matters
            de = post.model(p)[2] - post.expansion.eta_ref
            assert np.abs(de).max() > PROFILE_RANGE
        assert np.abs(ref).max() > 1.0  # residuals of several sigma: the test can fail
    assert n == x.shape[0] // 2
