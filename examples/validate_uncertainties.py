"""Are the credible intervals honest? Coverage over simulated realisations.

    python examples/validate_uncertainties.py [--realisations R] [--control R2] [--steps N]
                                              [--seed S] [--laplace] [--no-nutation]

For R realisations of the default mission (default 50), the fraction of
the posterior's 68 % and 95 % central intervals that contain the truth,
for the six global parameters and the offsets of one 217 GHz and one
30 GHz detector, beside the binomial 2-sigma band; then the negative
control (ring errors ignored, detections treated as independent) on R2
realisations (default 20), whose intervals must fail. About three minutes
here.

``--laplace`` replaces each emcee run by the Gaussian about the posterior's
mode (a hundred times faster: ``--laplace --realisations 400`` takes about
two minutes on two cores and measures each fraction to 2-3 %).
``--no-nutation`` switches the nutation off in the simulation (the roll
is then measured to milliarcseconds: the hardest test of the ring errors'
treatment).
"""

import argparse

import numpy as np

from planck_bayes.mission.config import Config
from planck_bayes.bayes.validate import binomial_band, coverage


def report(cv):
    n = cv.realisations
    lo68, hi68 = binomial_band(0.68, n)
    lo95, hi95 = binomial_band(0.95, n)
    print(f"{n} realisations; 2-sigma bands: 68 % [{lo68:.2f}, {hi68:.2f}], "
          f"95 % [{lo95:.2f}, {min(hi95, 1):.2f}]")
    print(f"{'parameter':14s} {'in 68%':>7s} {'in 95%':>7s} {'mean sd':>9s} {'rms error':>10s} "
          f"{'rms z':>6s}  [arcsec]")
    for k, r in enumerate(cv.rows()):
        flag = "" if r["within_2sigma_68"] and r["within_2sigma_95"] else "  <- outside the band"
        z = np.sqrt(np.mean((cv.error[:, k] / cv.sd[:, k]) ** 2))
        print(f"{r['parameter']:14s} {r['coverage_68']:7.3f} {r['coverage_95']:7.3f} "
              f"{r['mean_posterior_sd']:9.4f} {r['rms_error']:10.4f} {z:6.3f}{flag}")
    print("(rms z: rms of (posterior mean - truth) / posterior sd; 1 if honest, "
          f"+- {1 / np.sqrt(2 * n):.3f})")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--realisations", type=int, default=50)
    ap.add_argument("--control", type=int, default=20)
    ap.add_argument("--steps", type=int, default=600)
    ap.add_argument("--seed", type=int, default=None, help="seed of the realisations")
    ap.add_argument("--laplace", action="store_true",
                    help="Gaussian about the posterior's mode instead of emcee")
    ap.add_argument("--no-nutation", action="store_true", help="simulate without nutation")
    args = ap.parse_args(argv)
    config = Config() if args.seed is None else Config().override(seed=args.seed)
    if args.no_nutation:
        config = config.override(noise__nutation_arcsec=0.0)
    method = "laplace" if args.laplace else "mcmc"
    print(f"Full model (ring errors and amplitudes marginalised), {method}:")
    full = coverage(config, realisations=args.realisations, steps=args.steps,
                    burn=args.steps // 3, progress=False, method=method)
    report(full)
    print("\nNegative control: detections treated as independent:")
    control = coverage(config, realisations=args.control, steps=args.steps, burn=args.steps // 3,
                       ring_errors=False, progress=False, method=method)
    report(control)
    return full, control


if __name__ == "__main__":
    main()
