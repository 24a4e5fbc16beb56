"""How far validate's records move when BLAS and numpy pick other kernels.

``python benchmarks/records_across_kernels.py [--realisations 4]``

The same Laplace validation (the short mission of the tests, 2008-09-15,
1500 rings) in fresh interpreters, each with other kernels: OpenBLAS's
Haswell (AVX2), Zen and Sandybridge (AVX), and the last with numpy's own
SIMD held to its SSE4 baseline (``NPY_DISABLE_CPU_FEATURES``). A kernel this
CPU lacks (SkylakeX without AVX-512) cannot run and is skipped. Prints, per
pair against the first, whether the records are the same bytes, and else
the largest difference of the posterior means in their sd, of the sd
(relative), and whether every rank is the same.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

SCRIPT = """
import json, sys
from concurrent.futures import ThreadPoolExecutor
from planck_bayes.studies.validate import ValidationOptions
from planck_bayes.studies.validation_run import run_validation
from planck_bayes.config import Config
cfg = Config().override(mission__start="2008-09-15", mission__n_rings=1500)
_, records = run_validation(cfg, ValidationOptions(method="laplace"), int(sys.argv[1]),
                            executor=ThreadPoolExecutor(1))
print(json.dumps([{k: v for k, v in r.items() if k != "seconds"} for r in records]))
"""

KERNELS = {
    "Haswell": {"OPENBLAS_CORETYPE": "Haswell"},
    "Zen": {"OPENBLAS_CORETYPE": "Zen"},
    "SkylakeX": {"OPENBLAS_CORETYPE": "SkylakeX"},
    "Sandybridge": {"OPENBLAS_CORETYPE": "Sandybridge"},
    "Sandybridge + numpy SSE4": {"OPENBLAS_CORETYPE": "Sandybridge",
                                 "NPY_DISABLE_CPU_FEATURES": "X86_V3 X86_V4"},
}


def records(env: dict, n: int):
    res = subprocess.run([sys.executable, "-c", SCRIPT, str(n)], env=dict(os.environ, **env),
                         capture_output=True, text=True, cwd=ROOT)
    if res.returncode != 0:
        return None, (res.stderr.strip().splitlines() or [f"exit {res.returncode}"])[-1]
    return json.loads(res.stdout.strip().splitlines()[-1]), ""


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--realisations", type=int, default=4)
    a = ap.parse_args(argv)
    first = None
    print("| kernels | same bytes | max abs(d mean) / sd | max d sd / sd | ranks equal |")
    print("|---|---|---:|---:|---|")
    for name, env in KERNELS.items():
        recs, why = records(env, a.realisations)
        if recs is None:
            print(f"| {name} | not run ({why[:60]}) | | | |")
            continue
        if first is None:
            first = recs
            print(f"| {name} | (reference) | | | |")
            continue
        dm = max(abs(x - y) / s for r, q in zip(first, recs)
                 for x, y, s in zip(r["mean"], q["mean"], r["sd"]))
        ds = max(abs(x - y) / x for r, q in zip(first, recs) for x, y in zip(r["sd"], q["sd"]))
        ranks = all(r["rank"] == q["rank"] for r, q in zip(first, recs))
        print(f"| {name} | {'yes' if recs == first else 'no'} | {dm:.2g} | {ds:.2g} | "
              f"{'yes' if ranks else 'no'} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
