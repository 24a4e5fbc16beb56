"""Print the machine a CI run ran on, so that a failure can be placed: the
CPU (model, cores, the vector extensions that pick BLAS's and numpy's
kernels), the memory, the BLAS libraries (build, kernel, threads, and the
count planck_bayes runs them with), the environment variables that steer
them, and the versions of the packages the results depend on."""

from __future__ import annotations

import os
import platform
import sys
from importlib import metadata

VECTOR_FLAGS = ("sse4_2", "avx", "fma", "avx2", "avx512f", "avx512dq", "avx512vl", "avx512bw",
                "avx512_vnni", "avx512_bf16", "amx_tile", "asimd", "sve")
PACKAGES = ("numpy", "scipy", "astropy", "emcee", "arviz", "h5py", "h5netcdf", "xarray",
            "matplotlib", "corner", "threadpoolctl", "dask", "distributed", "pytest", "hypothesis")
ENVIRONMENT = ("OPENBLAS_NUM_THREADS", "OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE", "OMP_NUM_THREADS",
               "MKL_NUM_THREADS", "NPY_DISABLE_CPU_FEATURES", "PLANCK_BAYES_BLAS_THREADS")


def cpu() -> list[str]:
    model, flags = platform.processor() or platform.machine(), set()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                key, _, value = line.partition(":")
                key = key.strip()
                if key in ("model name", "Hardware", "cpu model") and model in ("", platform.machine()):
                    model = value.strip()
                elif key in ("flags", "Features") and not flags:
                    flags = set(value.split())
    except OSError:
        pass
    have = [f for f in VECTOR_FLAGS if f in flags]
    lacks = [f for f in VECTOR_FLAGS if f not in flags and f.startswith(("avx", "fma", "sse"))]
    return [f"cpu: {model}; {os.cpu_count()} logical cores; {platform.machine()}",
            f"vector extensions: {' '.join(have) or 'unknown'}"
            + (f" (lacks {' '.join(lacks)})" if lacks else "")]


def memory() -> str:
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemTotal:"):
                    return f"memory: {int(line.split()[1]) / 2**20:.1f} GiB"
    except OSError:
        pass
    return "memory: unknown"


def blas() -> list[str]:
    import numpy  # noqa: F401
    import scipy.linalg  # noqa: F401  (its own BLAS loaded)
    from threadpoolctl import threadpool_info

    lines = []
    for lib in threadpool_info():
        lines.append(f"{lib.get('user_api')}: {lib.get('internal_api')} {lib.get('version')}, "
                     f"kernel {lib.get('architecture')}, {lib.get('num_threads')} threads "
                     f"({lib.get('threading_layer')}), {os.path.basename(lib.get('filepath', ''))}")
    try:
        from numpy.lib._utils_impl import _opt_info  # numpy 2: the SIMD its kernels dispatch to
        lines.append(f"numpy SIMD: {_opt_info()}")
    except Exception:
        pass
    try:
        from planck_bayes._threads import blas_threads

        lines.append(f"planck_bayes runs BLAS with {blas_threads()} thread(s) (planck_bayes/_threads.py)")
    except Exception as exc:  # the package not importable: say so, the tests will too
        lines.append(f"planck_bayes not importable: {exc}")
    return lines


def main() -> int:
    print("== machine ==")
    for line in cpu():
        print(line)
    print(memory())
    print(f"python: {sys.version.split()[0]} ({platform.python_implementation()}), "
          f"{platform.platform()}")
    for line in blas():
        print(line)
    env = [f"{k}={os.environ[k]}" for k in ENVIRONMENT if k in os.environ]
    print(f"environment: {' '.join(env) or 'none of ' + ', '.join(ENVIRONMENT[:4]) + ' ... set'}")
    versions = []
    for name in PACKAGES:
        try:
            versions.append(f"{name} {metadata.version(name)}")
        except metadata.PackageNotFoundError:
            versions.append(f"{name} absent")
    print("packages: " + ", ".join(versions))
    print("== end of machine ==", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
