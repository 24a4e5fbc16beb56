"""500 realisations of the full-mission least-squares solution.

    python benchmarks/bench_montecarlo.py [R] [WORKERS]

Times `run_monte_carlo(Config(), realisations=R)` (default R = 500, the
paper's number; default mission; the whole-mission solution with the
focal plane, no single-transit solutions) on all cores, and, as a
baseline in the same process, the same work on one worker for R/10
realisations scaled up. Target: 500 realisations in under 5
minutes on a 2-core machine.
"""

import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from planck_bayes.config import Config  # noqa: E402
from planck_bayes.studies.montecarlo import run_monte_carlo  # noqa: E402


def main():
    r = int(sys.argv[1]) if len(sys.argv) > 1 else 500
    workers = int(sys.argv[2]) if len(sys.argv) > 2 else os.cpu_count()
    config = Config()
    t0 = time.perf_counter()
    mc = run_monte_carlo(config, realisations=r, max_workers=workers, single_transit=False,
                         progress=False)
    wall = time.perf_counter() - t0
    r1 = max(2, r // 10)
    t0 = time.perf_counter()
    run_monte_carlo(config, realisations=r1, max_workers=1, single_transit=False, progress=False)
    one = (time.perf_counter() - t0) * r / r1
    print(f"{r} realisations of the full default mission ({workers} workers): {wall:.1f} s "
          f"(target < 300 s); {mc.converged.mean():.0%} converged")
    print(f"baseline, one worker ({r1} realisations scaled to {r}): {one:.1f} s; "
          f"speed-up {one / wall:.2f}x")


if __name__ == "__main__":
    main()
