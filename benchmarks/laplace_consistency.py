"""The mode's Laplace approximation against the likelihood's hot path, on
the extended model (examples/realistic_beams.toml's beams, the offsets of
217-1 and LFI-27M sampled).

    python benchmarks/laplace_consistency.py

`Posterior.mode` builds its Gauss-Newton Hessian and gradient through the
noise operator's general `apply_inverse`; the sampler evaluates the
log-posterior through its hot path (`RingNoise.quad_whitened`). This
prints, per parameter, the ratio of the mode's Laplace sd to the sd from
the Hessian of the hot log-posterior by central differences (steps of 0.3
sd), and the hot log-posterior's gradient at the mode times the sd (zero
at its maximum).
"""

import os
import sys
from pathlib import Path

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from planck_bayes.bayes.job import build_posterior  # noqa: E402
from planck_bayes.simulation.simulator import prepare, simulate  # noqa: E402

from _realistic import realistic_beams  # noqa: E402  (benchmarks/_realistic.py)


def main():
    config = realistic_beams()
    sim = simulate(config, prepared=prepare(config))
    post = build_posterior(sim, detectors=("217-1", "LFI-27M"), beams="extended").posterior
    x0, cov = post.mode()
    sd = np.sqrt(np.diag(cov))
    n = len(x0)
    step = np.diag(0.3 * sd)
    hess = np.zeros((n, n))
    for i in range(n):
        for j in range(i, n):
            f = post(np.array([x0 + step[i] + step[j], x0 + step[i] - step[j],
                               x0 - step[i] + step[j], x0 - step[i] - step[j]]))
            hess[i, j] = hess[j, i] = -(f[0] - f[1] - f[2] + f[3]) / (4 * step[i, i] * step[j, j])
    sd_fd = np.sqrt(np.diag(np.linalg.inv(hess)))
    grad = np.array([(post(x0 + step[i]) - post(x0 - step[i])) / (2 * step[i, i]) for i in range(n)])
    for name, r, g in zip(post.names, sd / sd_fd, grad * sd):
        print(f"{name}: Laplace sd / finite-difference sd {r:.4f}; gradient x sd at the mode {g:+.4f}")


if __name__ == "__main__":
    main()
