"""The cost of one realisation of the realistic validation:

    planck-bayes validate --config examples/realistic_beams.toml --start 2008-09-15 \\
        --rings 1500 --method laplace --realisations 100 --workers 2

does, per realisation, :func:`planck_bayes.studies.validate.realisation`:
draw the truth and the true beams, simulate the mission, the least
squares, the extended posterior (beam nuisances) rebuilt at its mode, and
the Laplace record. This benchmark runs that function for a few
realisations in one process, one BLAS thread, and prints:

* seconds per realisation, wall and CPU (``time.process_time``: the
  machine is shared, so the wall time is an upper bound and the CPU time
  is the figure), after one warm-up realisation that builds the mission's
  geometry (which a validation worker builds once for all its
  realisations; its cost is printed apart);
* with ``--profile``, one more realisation under cProfile: the time in
  each stage (the simulation, the least squares, the posterior's builds,
  the mode searches, the Laplace record) and the top entries by
  cumulative time;
* with ``--against COMMIT``, the same realisations by that commit's
  package (``git archive`` into a temporary directory, its own worker
  process; the two workers run the realisations by turns, never at the
  same time, so that a change of the machine's load falls on both), its
  seconds per realisation, the ratio, and the largest relative
  difference between the two commits' records (every number of every
  record but ``seconds``), with how far the posterior's means, sd and z
  moved.

    python benchmarks/bench_realistic_fit.py                      # 5 realisations
    python benchmarks/bench_realistic_fit.py --realisations 10 --profile
    python benchmarks/bench_realistic_fit.py --against fe1a1c4    # against the older fits
    python benchmarks/bench_realistic_fit.py --full --realisations 2  # the whole mission

Target: at most 1 s of CPU a realisation on this
machine. Measured (``--realisations 8 --against fe1a1c4``, the machine
shared at a load of 1-3, so the CPU seconds of one code vary by 20 % from
run to run and the ratio by turns is the steadier figure): this tree
0.94-0.96 s against fe1a1c4's 1.76-1.92 s, 1.9-2.0 times faster; the
records within 1.6e-6 of their sd in the means, 4e-7 in the sd, the
ranks the same. The whole mission (``--full --realisations 3``): 2.56 s
against 4.59 s. Before any of it, the machine nearly idle: fe1a1c4 took
1.86 s of CPU a realisation over realisations 0-24.
"""

import argparse
import cProfile
import io
import json
import os
import pstats
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")
ROOT = Path(__file__).resolve().parents[1]

CONFIG = ROOT / "examples" / "realistic_beams.toml"
MISSION = {"mission__start": "2008-09-15", "mission__n_rings": 1500}
TARGET_CPU_S = 1.0

#: The stages of a realisation, by the function that does each (cumulative
#: time under cProfile; the posterior's builds include the width refits
#: and the noise operators, the mode searches their rebuilds).
STAGES = (
    ("simulate (truth, true beams, detections)", "validate.py", ("simulate_realisation",)),
    ("least squares", "method.py", ("solve",)),
    ("posterior builds (Posterior.__init__)", "posterior.py", ("__init__",)),
    ("  of which the stand-in (its build, its widths' refits)", "surrogate.py",
     ("__init__", "with_width_scale")),
    ("  of which the noise operator (RingNoise)", os.path.join("noise", "operator.py"),
     ("__init__",)),
    ("  of which the beam nuisances' columns", "beam_nuisances.py", ("beam_nuisances",)),
    ("Gauss-Newton steps (Posterior.mode)", "posterior.py", ("mode",)),
    ("find_mode (rebuilds and steps)", "job.py", ("find_mode",)),
    ("Laplace record", "validate.py", ("_laplace",)),
    ("disc-in-beam integrals, anywhere (disc_beam_response)", "photometry.py",
     ("disc_beam_response",)),
    ("time constants' peaks, anywhere (time_constant_peak)", "beams.py", ("time_constant_peak",)),
)

#: A worker process: builds the mission, runs the warm-up realisation, then
#: one realisation per index read from its standard input, one JSON line
#: each. Only the public realisation API, which both commits have.
WORKER = r"""
import json, sys, time
import planck_bayes
from planck_bayes.config import load_config
from planck_bayes.studies.validate import ValidationOptions, realisation
spec = json.loads(sys.argv[1])
config = load_config(spec["config"]).override(**spec["mission"])
options = ValidationOptions(method="laplace")
def timed(i):
    t0, c0 = time.perf_counter(), time.process_time()
    record = realisation(config, i, options)
    return (time.perf_counter() - t0, time.process_time() - c0), record
warm, _ = timed(spec["warmup"])
print(json.dumps({"warm": warm, "package": planck_bayes.__file__}), flush=True)
for line in sys.stdin:
    t, record = timed(int(line))
    print(json.dumps({"time": t, "record": record}), flush=True)
"""


class Worker:
    """A worker process of the package in ``pythonpath``, started at once
    (it builds the geometry and runs the warm-up realisation)."""

    def __init__(self, pythonpath: str, warmup: int, mission: dict):
        spec = {"config": str(CONFIG), "mission": mission, "warmup": warmup}
        env = dict(os.environ, PYTHONPATH=pythonpath)
        # run from that directory: ``python -c`` puts the working directory first on the path
        self.proc = subprocess.Popen([sys.executable, "-c", WORKER, json.dumps(spec)], env=env,
                                     cwd=pythonpath, stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, text=True)
        head = self._read()
        if not Path(head["package"]).resolve().is_relative_to(Path(pythonpath).resolve()):
            raise RuntimeError(f"the worker imported {head['package']}, not the package of "
                               f"{pythonpath}")
        self.warm, self.times, self.records = head["warm"], [], []

    def _read(self) -> dict:
        line = self.proc.stdout.readline()
        if not line:
            raise RuntimeError(f"the worker ended (status {self.proc.wait()})")
        return json.loads(line)

    def run(self, index: int) -> None:
        self.proc.stdin.write(f"{index}\n")
        self.proc.stdin.flush()
        out = self._read()
        self.times.append(out["time"])
        self.records.append(out["record"])

    def close(self) -> None:
        self.proc.stdin.close()
        self.proc.wait()


def commit_tree(commit: str, into: Path) -> str:
    """``commit``'s package extracted into ``into``; returns its full hash."""
    full = subprocess.run(["git", "-C", str(ROOT), "rev-parse", commit], check=True,
                          capture_output=True, text=True).stdout.strip()
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", full, "planck_bayes"],
                             check=True, capture_output=True).stdout
    with tarfile.open(fileobj=io.BytesIO(archive)) as tar:
        tar.extractall(into, filter="data")
    return full


def numbers(value):
    """Every number of a record's value, flattened (bools as 0/1)."""
    if isinstance(value, dict):
        for v in value.values():
            yield from numbers(v)
    elif isinstance(value, (list, tuple)):
        for v in value:
            yield from numbers(v)
    elif isinstance(value, (int, float)):
        yield float(value)


def max_relative_difference(a: list, b: list) -> tuple[float, str]:
    """The largest ``|x - y| / max(|x|, |y|)`` over every number of every
    record but ``seconds`` (0 where both are 0), and the key where it is."""
    worst, where = 0.0, ""
    for ra, rb in zip(a, b):
        if set(ra) != set(rb):
            return float("inf"), "the keys"
        for key in ra:
            if key == "seconds":
                continue
            xa, xb = list(numbers(ra[key])), list(numbers(rb[key]))
            if len(xa) != len(xb):
                return float("inf"), key
            for x, y in zip(xa, xb):
                scale = max(abs(x), abs(y))
                if scale > 0 and abs(x - y) / scale > worst:
                    worst, where = abs(x - y) / scale, f"{key} {x:.3g} -> {y:.3g}"
    return worst, where


def moved(a: list, b: list) -> str:
    """How far the posterior's summaries moved between two commits'
    records: means in their sd, sd relative, z, and whether the ranks and
    coverage flags are equal."""
    import numpy as np

    pairs = list(zip(a, b))
    dm = max(np.max(np.abs(np.subtract(y["mean"], x["mean"])) / np.array(x["sd"])) for x, y in pairs)
    ds = max(np.max(np.abs(np.subtract(y["sd"], x["sd"])) / np.array(x["sd"])) for x, y in pairs)
    dz = max(np.max(np.abs(np.subtract(y["z"], x["z"]))) for x, y in zip(a, b))
    same = all(x[k] == y[k] for x, y in zip(a, b) for k in ("rank", "in68", "in95"))
    return (f"means within {dm:.2g} of their sd, sd within {ds:.2g} relative, z within {dz:.2g}; "
            f"ranks and coverage flags {'the same' if same else 'NOT the same'}")


def per_realisation(times) -> tuple[float, float]:
    n = len(times)
    return sum(t[0] for t in times) / n, sum(t[1] for t in times) / n


def profile(index: int, top: int, mission: dict) -> None:
    sys.path.insert(0, str(ROOT))
    from planck_bayes.studies.validate import ValidationOptions, realisation
    from planck_bayes.config import load_config

    config = load_config(CONFIG).override(**mission)
    options = ValidationOptions(method="laplace")
    realisation(config, index, options)  # the geometry, outside the profile
    prof = cProfile.Profile()
    c0 = time.process_time()
    prof.enable()
    realisation(config, index + 1, options)
    prof.disable()
    cpu = time.process_time() - c0
    stats = pstats.Stats(prof)
    print(f"\nrealisation {index + 1} under cProfile: {cpu:.2f} s CPU (the profiler's overhead "
          "included); stages by cumulative time:")
    for label, file, funcs in STAGES:
        hits = [(v[3], v[1]) for (f, _, name), v in stats.stats.items()
                if name in funcs and f.endswith(os.sep + file)]
        if hits:
            cum, calls = sum(h[0] for h in hits), sum(h[1] for h in hits)
            print(f"  {label:<56} {cum:7.3f} s  {calls:5d} calls")
    buf = io.StringIO()
    pstats.Stats(prof, stream=buf).sort_stats("cumulative").print_stats(top)
    print(f"\ntop {top} by cumulative time:")
    print("\n".join(line for line in buf.getvalue().splitlines() if line.strip()
                    and not line.startswith(("   Ordered", "   List"))))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--realisations", type=int, default=5, help="realisations timed (default 5)")
    ap.add_argument("--first", type=int, default=1, help="index of the first (default 1; the "
                                                         "warm-up is the one before)")
    ap.add_argument("--profile", action="store_true", help="one realisation under cProfile")
    ap.add_argument("--top", type=int, default=25, help="cProfile entries printed")
    ap.add_argument("--against", metavar="COMMIT", help="the same realisations by COMMIT's package")
    ap.add_argument("--full", action="store_true",
                    help="the file's whole mission (10950 rings) instead of 1500 from 2008-09-15")
    args = ap.parse_args(argv)
    mission = {} if args.full else MISSION
    indices = range(args.first, args.first + args.realisations)
    head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
                          capture_output=True, text=True).stdout.strip()
    print(f"realistic validation fit: {CONFIG.relative_to(ROOT)}, "
          f"{'the whole mission' if args.full else '1500 rings from 2008-09-15'}, "
          f"laplace; realisations {indices.start}-{indices.stop - 1} after warm-up "
          f"{args.first - 1}; one process, one BLAS thread; HEAD {head}"
          f"{' (with uncommitted changes)' if _dirty() else ''}")
    load0 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        workers = [Worker(str(ROOT), args.first - 1, mission)]
        if args.against:
            full = commit_tree(args.against, Path(tmp))
            workers.append(Worker(tmp, args.first - 1, mission))
        for i in indices:  # the two commits by turns: a change of the load falls on both
            for w in workers:
                w.run(i)
        for w in workers:
            w.close()
    new = workers[0]
    wall, cpu = per_realisation(new.times)
    print(f"this tree: {wall:.3f} s wall, {cpu:.3f} s CPU a realisation "
          f"(warm-up with the geometry {new.warm[0]:.2f} s wall); target <= {TARGET_CPU_S:g} s "
          f"CPU: {'met' if cpu <= TARGET_CPU_S else 'NOT met'}")
    print("  per realisation (wall, CPU): "
          + ", ".join(f"{w:.2f}/{c:.2f}" for w, c in new.times))
    if args.against:
        old = workers[1]
        owall, ocpu = per_realisation(old.times)
        diff, where = max_relative_difference(old.records, new.records)
        print(f"commit {full[:10]}: {owall:.3f} s wall, {ocpu:.3f} s CPU a realisation "
              f"(run by turns with this tree's); this tree is {ocpu / cpu:.2f} times faster (CPU)")
        print("  per realisation (wall, CPU): "
              + ", ".join(f"{w:.2f}/{c:.2f}" for w, c in old.times))
        print(f"records of the two: largest relative difference {diff:.3g} "
              f"(every number but 'seconds')" + ("" if diff == 0 else
                                                  f", at {where}; {moved(old.records, new.records)}"))
    print(f"load average {load0:.2f} before, {os.getloadavg()[0]:.2f} after "
          f"({os.cpu_count()} cores: above that, the machine was shared)")
    if args.profile:
        profile(indices.stop, args.top, mission)
    return 0


def _dirty() -> bool:
    out = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain", "planck_bayes"],
                         capture_output=True, text=True).stdout
    return bool(out.strip())


if __name__ == "__main__":
    sys.exit(main())
