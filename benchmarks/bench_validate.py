"""Time ``planck-bayes validate`` at its target sizes, on a
process pool of ``--workers`` workers.

    python benchmarks/bench_validate.py                       # both targets
    python benchmarks/bench_validate.py --laplace 100 --emcee 0
    python benchmarks/bench_validate.py --config examples/realistic_beams.toml \
        --start 2008-09-15 --rings 1500 --laplace 100 --emcee 0   # the real beams' figure

``--config FILE``, ``--start DATE``, ``--rings N``: the mission validated
(default the built-in configuration), as ``planck-bayes validate`` takes
them; ``--hyper-widths star_tracker,nutation`` (with ``--width-log-sd``,
``--width-nodes``): those widths marginalised, as tests/test_validate.py's
width-interval tests have them:

    python benchmarks/bench_validate.py --start 2008-09-15 --rings 1500 --laplace 20 \
        --emcee 0 --hyper-widths star_tracker,nutation --width-log-sd 0.5 --width-nodes 2

Runs the default configuration's validation (the six globals and the four
default detectors' offsets, focal plane fixed) with ``--method laplace``
for ``--laplace`` realisations, then with ``--method emcee`` for
``--emcee`` realisations, each into a fresh temporary directory (so
nothing is resumed). Prints per method: the wall time, the CPU seconds per
realisation (all workers' CPU time over the realisations: what an idle
core would take), the wall time the target count would take on
``--workers`` idle cores at that CPU cost, the peak resident memory of the
largest worker and of the parent, and the load average before and after
(a load above the number of cores means the machine was shared and the
wall time is an upper bound). Whether the validation passed is printed
too: a fast wrong answer is no answer.

Targets: 1000 Laplace realisations in under 5 minutes and 200
emcee realisations in under 15 minutes on this 2-core machine, memory
under 2 GB.
"""

import argparse
import os
import resource
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from planck_bayes.studies.validate import ValidationOptions  # noqa: E402
from planck_bayes.studies.validation_run import run_validation  # noqa: E402
from planck_bayes.config import load_config  # noqa: E402

TARGETS = {"laplace": (1000, 5 * 60.0), "emcee": (200, 15 * 60.0)}


def children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def run(method: str, n: int, workers: int, config) -> dict:
    options = ValidationOptions(method=method)
    load0 = os.getloadavg()[0]
    cpu0 = children_cpu()
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as out:
        pool = ProcessPoolExecutor(max_workers=workers)
        try:
            summary, records = run_validation(config, options, n, output_dir=out, executor=pool)
        finally:
            pool.shutdown()
    wall = time.perf_counter() - t0
    cpu = children_cpu() - cpu0
    target_n, target_s = TARGETS[method]
    return {"method": method, "n": n, "wall": wall, "cpu_per": cpu / n,
            "idle_estimate": cpu / n * target_n / workers, "target_n": target_n,
            "target_s": target_s, "load0": load0, "load1": os.getloadavg()[0],
            "passed": summary["passed"],
            "rms_z": [row["rms_z"] for row in summary["rows"]]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--laplace", type=int, default=1000, help="Laplace realisations (0: skip)")
    ap.add_argument("--emcee", type=int, default=200, help="emcee realisations (0: skip)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--config", default=None, help="mission TOML (default: the built-in one)")
    ap.add_argument("--start", default=None, help="mission start date")
    ap.add_argument("--rings", type=int, default=None, help="number of rings")
    ap.add_argument("--hyper-widths", default=None,
                    help="widths marginalised, comma-separated (priors.hyper_widths)")
    ap.add_argument("--width-log-sd", type=float, default=None, help="priors.width_log_sd")
    ap.add_argument("--width-nodes", type=int, default=None, help="priors.width_nodes")
    args = ap.parse_args(argv)
    config = load_config(args.config)
    over = {k: v for k, v in (("mission__start", args.start), ("mission__n_rings", args.rings),
                              ("priors__hyper_widths", args.hyper_widths and
                               args.hyper_widths.split(",")),
                              ("priors__width_log_sd", args.width_log_sd),
                              ("priors__width_nodes", args.width_nodes)) if v is not None}
    config = config.override(**over) if over else config
    print(f"validate benchmark: {args.workers} workers, {os.cpu_count()} cores; "
          f"config {args.config or 'built-in'}, start {config.mission.start}, "
          f"{config.mission.n_rings} rings, widths marginalised "
          f"{list(config.priors.hyper_widths) or 'none'}")
    for method, n in (("laplace", args.laplace), ("emcee", args.emcee)):
        if n <= 0:
            continue
        r = run(method, n, args.workers, config)
        print(f"\n{method}: {n} realisations in {r['wall']:.1f} s wall "
              f"(load average {r['load0']:.2f} before, {r['load1']:.2f} after)")
        print(f"  CPU per realisation: {r['cpu_per']:.2f} s")
        print(f"  {r['target_n']} realisations on {args.workers} idle cores at that cost: "
              f"{r['idle_estimate'] / 60:.1f} min (target {r['target_s'] / 60:.0f} min); "
              f"measured x {r['target_n'] / n:.1f}: {r['wall'] * r['target_n'] / n / 60:.1f} min")
        print(f"  validation passed: {r['passed']}; rms z {min(r['rms_z']):.2f}-{max(r['rms_z']):.2f}")
    child = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024**2
    own = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024**2
    print(f"\npeak resident memory: largest worker {child:.2f} GB, parent {own:.2f} GB "
          f"(at most {args.workers} workers + parent: {args.workers * child + own:.2f} GB; "
          "target 2 GB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
