"""How often the mode search reaches the right mode from a start far off.

``python benchmarks/far_starts.py [--realisations 20,35,3] [--offsets-arcmin -60,-30,0,30,60]``
``python benchmarks/far_starts.py --lsq-starts 100``

For each realisation of examples/drift_validation.toml under a 120-arcsec
drift prior, the mode search of ``build_posterior`` starts at the least
squares' estimate moved in the roll (rho0) by each offset, and in every
global by a relative 1e-9 (a floating-point-sized change of the start:
another CPU's kernels, another thread count). A start is *rescued* when
the fit settles within 4 sd of the truth in every checked parameter with a
chi-square per degree of freedom within ``chi2_limit``; *refused* when
``build_posterior`` raises FitError; *wrong* when a posterior far from the
truth is returned (which must never happen). Prints one row per start and
the fraction rescued.
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

import numpy as np

from planck_bayes.bayes.job import build_posterior
from planck_bayes.bayes.posterior.density import GLOBAL_NAMES
from planck_bayes.detections.observations import Observations
from planck_bayes.lsq.method import solve
from planck_bayes.studies.validate import (DEFAULT_DETECTORS, _geometry, _known_positions,
                                         simulate_realisation)
from planck_bayes.errors import FitError
from planck_bayes.config import load_config
from planck_bayes.units import ARCSEC

ROOT = Path(__file__).resolve().parents[1]


def config():
    return load_config(ROOT / "examples" / "drift_validation.toml").override(
        priors__drift_sd_arcsec=120.0)


def outcome(cfg, index, roll_arcmin, jitter, detectors=tuple(DEFAULT_DETECTORS)):
    """'rescued', 'refused' or 'wrong', the largest |z| and the chi-square per dof."""
    sim, truth, _, _ = simulate_realisation(cfg, index)
    fp = _geometry(cfg).focal_plane
    kw = dict(detectors=detectors, focal_plane=_known_positions(fp, truth, detectors))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            lsq_start = build_posterior(sim, misfit="warn", **kw).start
        except FitError:  # both routes lost from the least squares' own start
            obs = Observations.from_tables(sim.detections, sim.rings, sim.config,
                                           focal_plane=kw["focal_plane"])
            lsq = solve(obs, focal_plane=True)
            return "refused", np.nan, np.nan, np.array([lsq.estimate(n) / ARCSEC
                                                         for n in GLOBAL_NAMES])
        start = lsq_start.copy()
        start[4] += roll_arcmin * 60.0
        start *= 1.0 + jitter
        try:
            s = build_posterior(sim, start=start, **kw)
        except FitError:
            return "refused", np.nan, np.nan, lsq_start
    post = s.posterior
    mode, cov = post.mode(post.reference_params)
    names = post.names
    tv = np.concatenate([truth.calibration.as_vector() / ARCSEC, truth.drift.ravel() / ARCSEC])
    k = list(range(len(tv)))
    z = (mode[k] - tv) / np.sqrt(np.diag(cov))[k]
    zmax = float(np.max(np.abs(z)))
    return ("rescued" if zmax < 4 else "wrong"), zmax, s.chi2_per_dof, lsq_start


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--realisations", default="20,35,3")
    ap.add_argument("--offsets-arcmin", default="-60,-30,0,30,60")
    ap.add_argument("--jitters", default="0,1e-9,-1e-9")
    ap.add_argument("--lsq-starts", type=int, default=0, metavar="N")
    a = ap.parse_args(argv)
    cfg = config()
    rows = []
    if a.lsq_starts:
        print("| realisation | LSQ roll off the truth [arcmin] | outcome | max abs z | chi2/dof | s |")
        print("|---:|---:|---|---:|---:|---:|")
        for i in range(a.lsq_starts):
            t0 = time.perf_counter()
            what, zmax, chi2, lsq_start = outcome(cfg, i, 0.0, 0.0)
            rows.append(what)
            off = (lsq_start[4] - simulate_realisation(cfg, i)[1].calibration.as_vector()[4]
                   / ARCSEC) / 60
            if abs(off) > 5 or what != "rescued":
                print(f"| {i} | {off:+.1f} | {what} | {zmax:.3g} | {chi2:.4g} | "
                      f"{time.perf_counter() - t0:.1f} |", flush=True)
        n = len(rows)
        print(f"\nrescued {rows.count('rescued')}/{n} = {rows.count('rescued') / n:.2f}; "
              f"refused {rows.count('refused')}/{n}; wrong posteriors returned {rows.count('wrong')}/{n}")
        return 1 if "wrong" in rows else 0
    print("| realisation | roll start off the LSQ [arcmin] | LSQ roll off the truth [arcmin] | "
          "relative jitter | outcome | max abs z | chi2/dof | s |")
    print("|---:|---:|---:|---:|---|---:|---:|---:|")
    for i in (int(v) for v in a.realisations.split(",")):
        truth_rho = simulate_realisation(cfg, i)[1].calibration.as_vector()[4] / ARCSEC
        for off in (float(v) for v in a.offsets_arcmin.split(",")):
            for jit in (float(v) for v in a.jitters.split(",")):
                t0 = time.perf_counter()
                what, zmax, chi2, lsq_start = outcome(cfg, i, off, jit)
                rows.append(what)
                print(f"| {i} | {off:+.0f} | {(lsq_start[4] - truth_rho) / 60:+.1f} | {jit:.0e} | "
                      f"{what} | {zmax:.3g} | {chi2:.4g} | {time.perf_counter() - t0:.1f} |",
                      flush=True)
    n = len(rows)
    print(f"\nrescued {rows.count('rescued')}/{n} = {rows.count('rescued') / n:.2f}; "
          f"refused {rows.count('refused')}/{n}; wrong posteriors returned {rows.count('wrong')}/{n}")
    return 1 if "wrong" in rows else 0


if __name__ == "__main__":
    sys.exit(main())
