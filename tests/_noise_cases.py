"""Small ring-noise problems that between them take every path of
:class:`~planck_bayes.bayes.noise.RingNoise`, and the outputs of its public
methods on them: what tests/data/make_noise_reference.py records and
tests/test_noise_reference.py checks against the record."""

import numpy as np

from planck_bayes.bayes.noise import RingNoise

#: name -> options of :func:`build`: rings (ring nuisances), amplitudes,
#: groups (the amplitude projection), extra (Gaussian-prior nuisances),
#: ar1 (None, "cut": two independent segments, "joined": one)
CASES = {
    "white_phases": dict(rings=False, amplitudes=False, groups=False, extra=0, ar1=None),
    "white_groups": dict(rings=False, amplitudes=True, groups=True, extra=0, ar1=None),
    "white_groups_extra": dict(rings=False, amplitudes=True, groups=True, extra=3, ar1=None),
    "rings_phases": dict(rings=True, amplitudes=False, groups=False, extra=0, ar1=None),
    "rings_phases_extra": dict(rings=True, amplitudes=False, groups=False, extra=3, ar1=None),
    "rings_amplitudes": dict(rings=True, amplitudes=True, groups=False, extra=0, ar1=None),
    "rings_amplitudes_extra": dict(rings=True, amplitudes=True, groups=False, extra=3, ar1=None),
    "rings_groups": dict(rings=True, amplitudes=True, groups=True, extra=0, ar1=None),
    "rings_groups_extra": dict(rings=True, amplitudes=True, groups=True, extra=4, ar1=None),
    "ar1_phases": dict(rings=True, amplitudes=False, groups=False, extra=0, ar1="joined"),
    "ar1_groups_cut": dict(rings=True, amplitudes=True, groups=True, extra=0, ar1="cut"),
    "ar1_groups_joined": dict(rings=True, amplitudes=True, groups=True, extra=0, ar1="joined"),
    "ar1_groups_extra": dict(rings=True, amplitudes=True, groups=True, extra=3, ar1="cut"),
}

#: the public methods recorded, by the names :func:`outputs` gives them
W = 5


def build(name, seed=0):
    """The operator of case ``name`` and (W, N) residuals for it."""
    args, kw, r_psi, r_amp = arguments(name, seed)
    return RingNoise(*args, **kw), r_psi, r_amp


def arguments(name, seed=0):
    """The arguments of case ``name``'s operator, ``(ring, phase_var,
    amp_var)`` and its keywords, and (W, N) residuals for it."""
    o = CASES[name]
    rng = np.random.default_rng(seed)
    n_rings, per_ring, m = 6, 7, 4
    n = n_rings * per_ring
    if o["ar1"] is None:
        labels = np.arange(n_rings) * 3 + 10
    else:  # a gap of 2000 rings cuts the chain (correlation exp(-500)), 30 does not
        gap = 2000 if o["ar1"] == "cut" else 30
        labels = np.concatenate([np.arange(3) * 2, 3 * 2 + gap + np.arange(3) * 2])
    ring = np.repeat(labels, per_ring)
    rng.shuffle(ring)
    phase_var = rng.uniform(0.5, 2.0, n)
    amp_var = rng.uniform(0.5, 2.0, n)
    j_psi = rng.normal(size=(n, m))
    j_amp = rng.normal(size=(n, m)) * 3
    prior_var = rng.uniform(0.5, 3.0, m)
    det = rng.integers(0, 3, n)
    block = (ring >= labels[n_rings // 2]).astype(int)  # two blocks of rings
    keys, groups = np.unique(det * 2 + block, return_inverse=True)
    profile = rng.uniform(0.2, 1.0, n)
    kw = {}
    if o["rings"]:
        kw.update(j_psi=j_psi, j_amp=j_amp if o["amplitudes"] else None, prior_var=prior_var)
    if o["groups"]:
        kw.update(groups=groups, profile=profile, group_block=keys % 2)
    if o["extra"]:
        q = o["extra"]
        seen = det[:, None] == np.arange(q) % 3
        kw.update(extra_psi=rng.normal(size=(n, q)) * seen,
                  extra_amp=rng.normal(size=(n, q)) * seen if o["amplitudes"] else None,
                  extra_var=rng.uniform(0.5, 2.0, q))
    if o["ar1"] is not None:
        kw.update(ar1=((0, 2), 0.7, 5.0))
    r_psi = rng.normal(size=(W, n))
    r_amp = rng.normal(size=(W, n)) * 2 if o["amplitudes"] else None
    return (ring, phase_var, amp_var if o["amplitudes"] else None), kw, r_psi, r_amp


def _call(f, *args, **kwargs):
    try:
        return f(*args, **kwargs)
    except (ValueError, TypeError, AttributeError) as exc:
        return f"raises {type(exc).__name__}"


def outputs(op, r_psi, r_amp):
    """Every public method's output on the residuals, flattened to
    name -> array (or the string ``raises <Error>``)."""
    out = {
        "logdet": op.logdet(),
        "quad": op.quad(r_psi, r_amp),
        "quad_general": op._quad_general(r_psi, r_amp),
        "apply_inverse": op.apply_inverse(r_psi, r_amp),
        "apply_inverse_c": op.apply_inverse(r_psi, r_amp, project=False),
        "has_hot_path": op.has_hot_path,
        "coupled_rings": op.coupled_rings,
        "rings": op.rings,
        "ring_sizes": op.ring_sizes(),
        "n_flat": op.n_flat(),
        "n": op.n,
        "use_amplitudes": op.use_amplitudes,
        "linear_fit": op.linear_fit(r_psi, r_amp),
        "nuisance_fit": _call(op.nuisance_fit, r_psi, r_amp),
        "amplitude_fit": _call(op.amplitude_fit, r_psi, r_amp),
        "linear_part": op.linear_part(r_psi, r_amp),
        "ring_logdet": _call(op.ring_logdet),
        "shared_logdet": _call(op.shared_logdet),
        "ring_quad": _call(op.ring_quad, r_psi, r_amp),
        "draw": _call(op.draw, np.random.default_rng(7), 3),
        "whitening": _call(op.whitening),
    }
    if op.has_hot_path:
        w = op.whitening()
        x = np.concatenate([r_psi.T, r_amp.T]) * w[:, None]
        out["quad_whitened"] = op.quad_whitened(x)
    else:
        out["quad_whitened"] = _call(op.quad_whitened, np.zeros((2 * op.n, W)))
    flat = {}
    for key, value in out.items():
        if isinstance(value, tuple):
            for i, v in enumerate(value):
                flat[f"{key}.{i}"] = "None" if v is None else v
        else:
            flat[key] = "None" if value is None else value
    return flat
