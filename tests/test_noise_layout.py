"""planck_bayes/bayes/noise/layout.py and the rebuilds that use it: a
sparse matrix refilled in its pattern, and the ring-noise operator refilled
with other amplitude responses and prior variances
(:meth:`RingNoise.with_ring_amplitudes`, the ring-error widths' nodes),
equal value for value, bit for bit, to the operator built afresh."""

import numpy as np
import pytest
from scipy import sparse

from planck_bayes.bayes.noise import RingNoise
from planck_bayes.bayes.noise.layout import Layout

from _noise_cases import CASES, arguments, outputs


def _same_state(a, b, path="op"):
    """Every array, sparse matrix (its stored entries, their order and
    pattern) and number of two objects' states equal, bit for bit."""
    if sparse.issparse(a):
        assert sparse.issparse(b) and a.format == b.format and a.shape == b.shape, path
        assert np.array_equal(a.indptr, b.indptr) and np.array_equal(a.indices, b.indices), path
        assert a.data.tobytes() == b.data.tobytes(), path
    elif isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray) and a.shape == b.shape, path
        assert a.tobytes() == b.tobytes(), path
    elif isinstance(a, (list, tuple)):
        assert type(a) is type(b) and len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b)):
            _same_state(x, y, f"{path}[{i}]")
    elif isinstance(a, (float, int, bool, np.generic)) or a is None:
        assert a == b or (a != a and b != b), (path, a, b)
    elif hasattr(a, "__dict__") and not callable(a):
        assert type(a) is type(b), path
        own = {k for k in vars(a) if k not in ("_layouts", "_placed")}
        assert own <= set(vars(b)), (path, own - set(vars(b)))
        for k in sorted(own):
            _same_state(vars(a)[k], vars(b)[k], f"{path}.{k}")


def test_layout_places_values_as_scipy_builds_them():
    """From (row, column) pairs in any order, explicit zeros kept, and
    through a transpose and a stack: the refilled matrix is scipy's, entry
    for entry and in the same order; a build that drops zeros or adds
    duplicates has no layout."""
    rng = np.random.default_rng(1)
    rows, cols = np.divmod(rng.permutation(40 * 30)[:300], 30)
    values = rng.standard_normal(300)
    values[::7] = 0.0
    builds = [lambda v: sparse.csr_matrix((v, (rows, cols)), shape=(40, 30)),
              lambda v: sparse.csr_matrix((v, (rows, cols)), shape=(40, 30)).T.tocsr(),
              lambda v: sparse.hstack([sparse.csr_matrix((v[:100], (rows[:100], cols[:100])),
                                                         shape=(40, 30)),
                                       sparse.csr_matrix((v[100:], (rows[100:], cols[100:])),
                                                         shape=(40, 30))]).tocsr()]
    for build in builds:
        want, got = build(values), Layout(build, 300).fill(values)
        _same_state(want, got, "matrix")
        assert want.nnz == 300  # the zeros are stored: the control of the comparison
    with pytest.raises(ValueError, match="adds or drops"):
        Layout(lambda v: sparse.csr_matrix((v, (rows % 3, cols % 3)), shape=(3, 3)), 300)
    with pytest.raises(ValueError, match="adds or drops"):
        Layout(lambda v: sparse.csr_matrix((v - 1.0, (rows, cols)), shape=(40, 30))
               @ sparse.eye(30), 300)


def test_a_changed_value_shows_in_the_state_comparison():
    """The negative control of :func:`_same_state`: one bit off in one
    stored entry of one sparse matrix deep in the operator is seen."""
    args, kw, _, _ = arguments("rings_groups_extra")
    a, b = RingNoise(*args, **kw), RingNoise(*args, **kw)
    _same_state(a, b)
    data = b._white.p.data
    data[3] = np.nextafter(data[3], np.inf)
    with pytest.raises(AssertionError):
        _same_state(a, b)


@pytest.mark.parametrize("name", [n for n, o in CASES.items() if o["rings"] and o["amplitudes"]])
def test_refilled_operator_is_the_one_built_afresh(name):
    """Every case with ring nuisances and amplitudes: the operator refilled
    with other amplitude responses (some exactly zero, as the second-order
    columns clipped at a zero eigenvalue are) and prior variances has the
    state of the one built with them, and its public methods give the same
    bytes; twice in a row from the same operator, and once from a refilled
    one."""
    args, kw, r_psi, r_amp = arguments(name)
    base = RingNoise(*args, **kw)
    rng = np.random.default_rng(5)
    current = base
    for step in range(3):
        j_amp = kw["j_amp"] * rng.uniform(0.5, 1.5, kw["j_amp"].shape)
        if step == 1:
            j_amp[:, -1] = 0.0
        prior_var = kw["prior_var"] * rng.uniform(0.5, 2.0, len(kw["prior_var"]))
        fresh = RingNoise(*args, **{**kw, "j_amp": j_amp, "prior_var": prior_var})
        refilled = (base if step < 2 else current).with_ring_amplitudes(j_amp, prior_var)
        _same_state(fresh, refilled)
        want, got = outputs(fresh, r_psi, r_amp), outputs(refilled, r_psi, r_amp)
        assert want.keys() == got.keys()
        for key in want:
            if isinstance(want[key], str):
                assert want[key] == got[key], key
            else:
                assert np.asarray(want[key]).tobytes() == np.asarray(got[key]).tobytes(), key
        current = refilled
    # the operator refilled from is left as it was
    _same_state(RingNoise(*args, **kw), base)


def test_refill_refuses_another_shape_or_no_ring_amplitudes():
    args, kw, _, _ = arguments("rings_groups")
    op = RingNoise(*args, **kw)
    with pytest.raises(ValueError, match="j_amp"):
        op.with_ring_amplitudes(kw["j_amp"][:, :2], kw["prior_var"])
    with pytest.raises(ValueError, match="prior_var"):
        op.with_ring_amplitudes(kw["j_amp"], kw["prior_var"][:2])
    args, kw, _, _ = arguments("rings_phases")
    with pytest.raises(ValueError, match="no ring nuisances"):
        RingNoise(*args, **kw).with_ring_amplitudes(np.ones((len(args[0]), 4)), kw["prior_var"])


@pytest.mark.parametrize("extra", [{}, {"star_tracker_corr": (1.0, 24.0), "ring_gain": 0.01}],
                         ids=["white", "ar1_gain"])
def test_posterior_at_other_widths_is_the_one_built_there(short_mission, extra):
    """``Posterior.with_widths`` refills the noise operator: its state and
    its log-likelihood over walkers are those of the operator built afresh
    at the new widths (the widths of the hyperparameters' nodes, both moved),
    with the white and with the correlated star tracker and a ring gain.
    ``fresh.quad`` and ``noise.quad`` take the hot path, as the likelihood does."""
    from planck_bayes.bayes.posterior.density import Posterior

    _, obs, lsq = short_mission
    post = Posterior(obs, detectors=("217-1",), reference=lsq.calibration, **extra)
    x = post.reference_params + np.random.default_rng(2).normal(0.0, 0.3, (7, post.ndim))
    for k in range(2):
        node = post.with_widths(post.sigma_star_tracker * (1.4 - 0.5 * k),
                                post.sigma_nutation * (0.6 + 0.7 * k))
        fresh = node._noise(node.peak_amplitudes)
        _same_state(fresh, node.noise)
        assert fresh.logdet() == node.noise.logdet()
        residuals = node.residuals(x)
        assert node.noise.quad(*residuals).tobytes() == fresh.quad(*residuals).tobytes()
