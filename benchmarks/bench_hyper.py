"""The six globals with the noise hyperparameters and the correlated star
tracker: time to ESS >= 1000 each with emcee.

    python benchmarks/bench_hyper.py [WIDTHS] [NODES]

Simulates the default mission with a correlated star tracker on top of the
white one (``[noise] star_tracker_corr_arcsec = 1``, correlation length
24 rings), builds the posterior with the AR(1) star tracker in its noise
operator and the ring-error widths ``WIDTHS`` (comma-separated, default
``star_tracker``; ``star_tracker,nutation`` for both) as hyperparameters
(log-normal priors of log-sd 1, Gauss-Hermite quadrature on ``NODES``
nodes per width, default 3: planck_bayes/bayes/posterior/hyper.py), and samples it
in memory with the default ``[sampling]`` settings until the convergence
rule of planck_bayes/bayes/sampling/driver.py holds. Prints the wall and CPU
time (the machine is shared), the steps, the ESS and the widths found.
Target: under 2 minutes on this 2-core machine.
"""

import os
import sys
import time

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import numpy as np  # noqa: E402

from planck_bayes.bayes.posterior.hyper import WidthMarginal  # noqa: E402
from planck_bayes.bayes.sampling.inference import az  # noqa: E402
from planck_bayes.bayes.job import build_posterior  # noqa: E402
from planck_bayes.bayes.sampling.driver import sample  # noqa: E402
from planck_bayes.config import Config  # noqa: E402
from planck_bayes.simulation.simulator import simulate  # noqa: E402


def main():
    widths = tuple(sys.argv[1].split(",")) if len(sys.argv) > 1 else ("star_tracker",)
    nodes = int(sys.argv[2]) if len(sys.argv) > 2 else 3
    config = Config().override(noise__star_tracker_corr_arcsec=1.0, noise__star_tracker_corr_rings=24.0,
                               priors__hyper_widths=list(widths), priors__width_log_sd=1.0,
                               priors__width_nodes=nodes)
    sim = simulate(config)
    t0, c0 = time.perf_counter(), time.process_time()
    setup = build_posterior(sim)
    post = setup.posterior
    target = WidthMarginal(post, widths, log_sd=config.priors.width_log_sd, nodes=nodes)
    center, cov = target.laplace()
    t_build = time.perf_counter() - t0
    r = sample(target, center, cov, names=post.names, settings=config.sampling, seed=config.seed)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    x = r.chain[r.burn:]
    ess = np.array([float(az.ess(np.ascontiguousarray(x[:, :, k].T), method="bulk"))
                    for k in range(post.ndim)])
    found = ", ".join(f"{w} {m:.3f} arcsec (log sd {s:.3f})" for w, (m, s) in target.width_summary().items())
    print(f"hyperparameters {', '.join(widths)} ({len(target.nodes)} nodes), AR(1) star tracker: "
          f"converged {r.converged} after {r.steps} steps x {r.chain.shape[1]} walkers; "
          f"wall {wall:.1f} s (of which {t_build:.1f} s building), CPU {cpu:.1f} s; "
          f"min ESS {r.ess.min():.0f} (walkers x steps / tau), min arviz bulk ESS {ess.min():.0f} "
          f"(target: ESS >= 1000 in < 120 s)")
    print(f"widths: {found}; truth: star tracker 1.0 white + 1.0 correlated, nutation 1.0")
    print("ESS per parameter (criterion / arviz bulk): "
          + ", ".join(f"{n} {a:.0f}/{e:.0f}" for n, a, e in zip(post.names, r.ess, ess)))


if __name__ == "__main__":
    main()
