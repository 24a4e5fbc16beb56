"""Time and memory of simulating the full default mission on one core.

    python benchmarks/bench_simulate.py

Prints the wall time of `simulate(Config())` (all five planets, all 74
detectors, 10950 rings; best of 3, after one warm-up that opens the
ephemeris), the peak memory the simulation allocates (tracemalloc) and the
process's maximum resident set size. Target: < 2 s, < 1 GB.
"""

import os
import resource
import sys
import time
import tracemalloc

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from planck_bayes.config import Config  # noqa: E402
from planck_bayes.simulation.simulator import simulate  # noqa: E402


def main():
    config = Config()
    simulate(config.override(mission__n_rings=10))  # warm-up: ephemeris, focal plane
    times = []
    for _ in range(3):
        t0 = time.perf_counter()
        sim = simulate(config)
        times.append(time.perf_counter() - t0)
    tracemalloc.start()
    simulate(config)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"full default mission: {config.mission.n_rings} rings, {len(sim.detections)} detections")
    print(f"simulate time (best of 3): {min(times):.3f} s   (target < 2 s)")
    print(f"peak memory allocated by simulate (tracemalloc): {peak / 2**20:.1f} MiB   (target < 1024 MiB)")
    print(f"process max RSS (interpreter, astropy and all): {rss_mb:.1f} MiB")


if __name__ == "__main__":
    main()
