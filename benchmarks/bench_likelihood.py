"""Log-likelihood of the full-mission detection list for 64 walkers at once,
today's model and the extended (real-beam) model.

    python benchmarks/bench_likelihood.py

Prints detection-evaluations per second per core (walkers x detections /
time of one vectorised call, best of 50, on one thread), the ratio against
the same 64 walkers one by one, and the ratio against a direct
implementation in the same run: the exact forward model evaluated walker
by walker (``Posterior.model(exact=True)``: ``transit`` and the beam
functions) and the ring errors' covariance as one dense Cholesky factor
per ring (built once), which is what a user would write. The direct
version leaves out the amplitude projection, the second-order ring
nuisances and the beam nuisances, so it is cheaper than the model it is
compared with: the ratio is a lower bound. Targets: 2e7
detection-evaluations per second per core, 100 times the direct
implementation.

``--chunks`` times instead one call of 64 walkers for several values of
:data:`planck_bayes.bayes.posterior.density.CHUNK_ELEMENTS` (the walkers are split
into equal chunks of at most that many detection-evaluations), interleaved
in one process: the figure behind the default.

The extended rows take examples/realistic.toml's real beams alone
(``[beams]``, ``[priors.beams]``; benchmarks/_realistic.py), not its pointing
noise and drift: the instrument of docs/robustness.md's figures.
"""

import argparse
import os
import sys
import time
from pathlib import Path

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402
from scipy.linalg import cho_factor, cho_solve  # noqa: E402

from planck_bayes.bayes.posterior import density as posterior_module  # noqa: E402
from planck_bayes.bayes.job import build_posterior  # noqa: E402
from planck_bayes.config import Config  # noqa: E402
from planck_bayes.simulation.simulator import prepare, simulate  # noqa: E402

from _realistic import realistic_beams  # noqa: E402  (benchmarks/_realistic.py)


def best(f, n):
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        f()
        times.append(time.perf_counter() - t0)
    return min(times)


class Direct:
    """The direct implementation: exact model per walker, dense per ring."""

    def __init__(self, post):
        self.post = post
        o = post.obs
        j_psi, j_eta, prior_var, _ = post.responses
        k_amp = (post.peak_amplitudes[post.groups] * post.expansion.s1)[:, None] * j_eta
        self.rings = [np.flatnonzero(o.ring == r) for r in np.unique(o.ring)]
        self.factors = []
        for rows in self.rings:
            jac = np.concatenate([j_psi[rows], k_amp[rows]])
            cov = np.diag(np.concatenate([o.phase_err[rows]**2, o.amp_err[rows]**2]))
            self.factors.append(cho_factor(cov + jac @ np.diag(prior_var) @ jac.T))

    def __call__(self, p):
        post = self.post
        r_psi, profile, _ = post.model(p[None], exact=True)
        r_amp = post.obs.amp - post.peak_amplitudes[post.groups] * profile[0]
        chi2 = 0.0
        for rows, f in zip(self.rings, self.factors):
            r = np.concatenate([r_psi[0, rows], r_amp[rows]])
            chi2 += r @ cho_solve(f, r)
        return -0.5 * chi2


def chunk_sizes(post, p, sizes=(2**15, 2**16, 2**17, 2**18), rounds=5):
    """Best time of one call [ms] for each chunk size, the sizes interleaved."""
    default = posterior_module.CHUNK_ELEMENTS
    times = {c: [] for c in sizes}
    try:
        for _ in range(rounds):
            for c in sizes:
                posterior_module.CHUNK_ELEMENTS = c
                times[c].append(best(lambda: post(p), 8))
    finally:
        posterior_module.CHUNK_ELEMENTS = default
    return {c: 1e3 * min(t) for c, t in times.items()}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--chunks", action="store_true",
                    help="time one call for several chunk sizes instead")
    args = ap.parse_args(argv)
    rng = np.random.default_rng(0)
    cases = [("today's model", Config(), "circular"),
             ("extended model, examples/realistic.toml's beams", realistic_beams(), "extended")]
    for label, config, beams in cases:
        sim = simulate(config, prepared=prepare(config))
        for detectors in ((), ("217-1", "LFI-27M")):
            setup = build_posterior(sim, detectors=detectors, beams=beams)
            post = setup.posterior
            n = len(post.obs)
            p = post.reference_params + 0.05 * rng.standard_normal((64, post.ndim))
            post(p)
            what = "6 globals" + (" + 2 detectors" if detectors else "")
            if args.chunks:
                cells = ", ".join(f"{c} ({-(-64 * n // c)} chunk(s)): {t:.1f} ms"
                                  for c, t in chunk_sizes(post, p).items())
                print(f"{label}, {what}: 64 walkers x {n} detections, per call with chunks of "
                      f"at most: {cells} (default {posterior_module.CHUNK_ELEMENTS})", flush=True)
                continue
            t_vec = best(lambda: post(p), 50)
            t_loop = best(lambda: [post(q) for q in p], 3)
            direct = Direct(post)
            t_direct = best(lambda: [direct(q) for q in p[:4]], 3) * 16  # 64 walkers
            rate = 64 * n / t_vec
            print(f"{label}, {what}: {n} detections x 64 walkers: {t_vec * 1e3:.1f} ms per call, "
                  f"{rate:.2e} detection-evaluations/s/core (target 2e7); one by one "
                  f"{t_loop / t_vec:.1f}x slower; direct implementation {t_direct:.1f} s, "
                  f"{t_direct / t_vec:.0f}x slower (target 100)", flush=True)


if __name__ == "__main__":
    main()
