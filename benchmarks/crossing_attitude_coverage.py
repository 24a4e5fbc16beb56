"""The correlated attitude error of a scan without rings: coverage over
random truths, with the correlation modelled, as white and left out, and
the posterior's cost with it.

    python benchmarks/crossing_attitude_coverage.py [--realisations 100] [--hours 6 72 336]
                                                    [--first-seed 1000]

The LiteBIRD-like case of the tests (tests/_crossing_cases.py: LiteBIRD's
scan, four detectors, Jupiter over two weeks, two detectors' offsets
sampled); each pass's attitude off by a white 1 arcsec and a correlated
5 arcsec about each ecliptic axis (``--white``, ``--corr``), for each
correlation time (``--hours``). Per model (the simulator's AR(1); white
of the same total variance; the correlated part left out), over the
realisations: the mean squared Mahalanobis distance of the truth (10
parameters; the chi-square's 10), the mission means' (psi_ref0,
alpha_frp0; 2) and each parameter's rms z. The fits are the slow test's
(tests/test_crossing_attitude_noise.py, ``_fit``), on other truths.

Then the CPU time (``time.process_time``, one thread) of the posterior's
build and of the log posterior of 64 walkers, with the AR(1) chain and
with the white model, on one realisation (72 h).
"""

import argparse
import os
import sys
import time
from pathlib import Path

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

import numpy as np  # noqa: E402

from _crossing_cases import SAMPLED, random_truth, simulate, truth_params  # noqa: E402
from test_crossing_attitude_noise import _fit  # noqa: E402  (the slow test's fit)

from planck_bayes.bayes.posterior.crossing_density import CrossingPosterior  # noqa: E402

MODELS = ("ar1", "white", "none")


def coverage(realisations, hours, white, corr, first_seed=1000):
    """Print the coverage of each model at correlation time ``hours``."""
    sd, sd_means = np.sqrt(2 * 10 / realisations), np.sqrt(2 * 2 / realisations)
    print(f"\ncorrelation time {hours:g} h, white {white:g} arcsec, correlated {corr:g} arcsec, "
          f"{realisations} truths (mean d2: 10 +- {sd:.2f}; the means' 2 +- {sd_means:.2f})")
    print("| model | mean d2 | the means' d2 | rms z (psi_ref0 psi_ref1 alpha_frp0 alpha_frp1 "
          "rho0 rho1 dx dy dx dy) |")
    print("|---|---:|---:|---|")
    for model in MODELS:
        t0 = time.process_time()
        fits = [_fit(first_seed + k, model, white=white, corr=corr, hours=hours)
                for k in range(realisations)]
        d2, d2m, z = (np.array(v) for v in zip(*fits))
        rms = " ".join(f"{v:.2f}" for v in np.sqrt(np.mean(z**2, axis=0)))
        print(f"| {model} | {d2.mean():.2f} | {d2m.mean():.2f} | {rms} |  "
              f"({time.process_time() - t0:.1f} s CPU)")


def costs(white, corr, hours=72.0, walkers=64, repeats=20):
    """CPU time of the build and of the log posterior, AR(1) against white."""
    rng = np.random.default_rng(7)
    truth = random_truth(rng)
    sim = simulate(8, truth, sigma_attitude_arcsec=white, sigma_attitude_corr_arcsec=corr,
                   attitude_corr_hours=hours)
    print(f"\n{len(sim.crossings)} crossings in {len(np.unique(sim.crossings.ring))} passes; "
          f"{walkers} walkers, min of {repeats} calls")
    for name, kw in (("AR(1)", {}), ("white", dict(star_tracker_corr=(0.0, 1.0),
                                                   sigma_star_tracker_arcsec=float(np.hypot(white, corr))))):
        post = CrossingPosterior(sim.crossings, detectors=SAMPLED, **kw)
        t0 = time.process_time()
        post = post.recentred(truth_params(truth))
        build = time.process_time() - t0
        p = truth_params(truth) + rng.normal(0, 1.0, (walkers, post.ndim))
        best = np.inf
        for _ in range(repeats):
            t0 = time.process_time()
            post(p)
            best = min(best, time.process_time() - t0)
        print(f"{name}: build (recentred, the series shared) {build * 1e3:.1f} ms, "
              f"log posterior of {walkers} walkers {best * 1e3:.2f} ms")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--realisations", type=int, default=100)
    ap.add_argument("--hours", type=float, nargs="+", default=[6.0, 72.0, 336.0])
    ap.add_argument("--white", type=float, default=1.0, help="arcsec")
    ap.add_argument("--corr", type=float, default=5.0, help="arcsec")
    ap.add_argument("--first-seed", type=int, default=1000,
                    help="realisation k's truth and noise from default_rng(first_seed + k)")
    args = ap.parse_args()
    for hours in args.hours:
        coverage(args.realisations, hours, args.white, args.corr, first_seed=args.first_seed)
    costs(args.white, args.corr)


if __name__ == "__main__":
    main()
