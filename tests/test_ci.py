""".ci/machine.py: what CI prints of the machine it ran on."""

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_machine_report_names_the_cpu_blas_threads_and_versions():
    env = dict(os.environ, PLANCK_BAYES_BLAS_THREADS="1", OPENBLAS_NUM_THREADS="2")
    res = subprocess.run([sys.executable, str(ROOT / ".ci" / "machine.py")], capture_output=True,
                         text=True, timeout=120, env=env)
    assert res.returncode == 0, res.stderr
    lines = res.stdout.splitlines()
    assert lines[0] == "== machine ==" and lines[-1] == "== end of machine =="
    text = res.stdout
    assert "cpu: " in text and "vector extensions: " in text and "memory: " in text
    blas = [line for line in lines if line.startswith("blas: ")]
    assert blas and all(" threads " in line and "kernel " in line for line in blas)
    assert "planck_bayes runs BLAS with 1 thread(s)" in text
    assert "OPENBLAS_NUM_THREADS=2" in text
    versions = next(line for line in lines if line.startswith("packages: "))
    assert "numpy " in versions and "scipy " in versions and "threadpoolctl " in versions
