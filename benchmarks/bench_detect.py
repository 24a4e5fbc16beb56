"""Throughput and memory of `planck-bayes detect` on one core.

    python benchmarks/bench_detect.py                 # Jupiter and Neptune: 3100 rings
    python benchmarks/bench_detect.py --rings 10950   # the default mission's year (every transit)
    python benchmarks/bench_detect.py --dir DIR       # keep (or reuse) the streams in DIR

Writes the time streams of the default mission's first RINGS rings with
`simulate --tod`'s code (planck_bayes/tod/simulate.py: windows of
+- [tod] window_fwhm beam FWHM about every candidate crossing, white
noise, one file per transit), then runs the detection step on them twice:
once timed (CPU time of this process, one BLAS thread: per core), once
under tracemalloc (the peak it allocates). Prints the samples in the
windows, samples per second per core, the peak memory, the process's
maximum resident set size, and the detections. Goal (issue 19 item 7):
>= 2e7 samples/s/core.
"""

import argparse
import os
import resource
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from planck_bayes.config import Config  # noqa: E402
from planck_bayes.tod.detect import detect  # noqa: E402
from planck_bayes.tod.hdf5 import open_tod  # noqa: E402


def streams(config, directory: Path):
    from planck_bayes.tod.simulate import simulate_tod

    files = sorted(directory.glob("tod_*.h5"))
    if files:
        return files, 0.0
    t0 = time.perf_counter()
    files = simulate_tod(config, directory)
    return files, time.perf_counter() - t0


def run(config, files):
    sources = [open_tod(f) for f in files]
    try:
        return detect(sources, config)
    finally:
        for s in sources:
            s.close()


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rings", type=int, default=3100)
    parser.add_argument("--dir", help="directory of the streams (made if empty)")
    args = parser.parse_args()
    config = Config().override(mission__n_rings=args.rings)
    with tempfile.TemporaryDirectory() as tmp:
        directory = Path(args.dir or tmp)
        directory.mkdir(parents=True, exist_ok=True)
        files, t_sim = streams(config, directory)
        size = sum(f.stat().st_size for f in files)
        run(config, files[:1])  # warm-up: ephemeris, focal plane
        c0, w0 = time.process_time(), time.perf_counter()
        result = run(config, files)
        cpu, wall = time.process_time() - c0, time.perf_counter() - w0
        tracemalloc.start()
        run(config, files)
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
    n = result.counts["samples"]
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    made = f"simulated in {t_sim:.1f} s" if t_sim else f"reused from {directory}"
    print(f"default mission, first {args.rings} rings: {len(files)} files, {size / 2**20:.0f} MiB ({made})")
    print(f"candidates {result.counts['candidates']}, detections {len(result.detections)}, "
          f"samples in the windows {n}")
    print(f"detect: {cpu:.2f} s CPU, {wall:.2f} s wall -> {n / cpu:.3g} samples/s/core "
          f"(goal 2e7), {len(result.detections) / cpu:.0f} detections/s")
    print(f"peak memory allocated by detect (tracemalloc): {peak / 2**20:.1f} MiB; "
          f"max RSS of the process {rss:.0f} MiB")


if __name__ == "__main__":
    main()
