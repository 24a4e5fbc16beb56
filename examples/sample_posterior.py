"""Sample the posterior of a simulated mission with emcee.

    python examples/sample_posterior.py [--max-steps N] [--out DIR]

Simulates the default mission (sinusoidal scanning from July 2008), solves
it by the paper's least squares, samples the posterior of the six global
parameters and of the offsets of one 217 GHz and one 30 GHz detector, and
prints the summary beside the truth. Writes DIR/example.h5 (the chain) and
DIR/example.nc (arviz); DIR defaults to chains/. About two minutes here.
"""

import argparse

from planck_bayes.bayes.job import sample_posterior
from planck_bayes.config import Config
from planck_bayes.simulation.simulator import simulate


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--max-steps", type=int, default=4000)
    ap.add_argument("--out", default="chains")
    args = ap.parse_args(argv)
    config = Config()
    sim = simulate(config)
    run = sample_posterior(sim, run="example", chains_dir=args.out, detectors=("217-1", "LFI-27M"),
                           max_steps=args.max_steps, progress=False)
    print(f"{len(run.result.chain)} steps, converged: {run.result.converged}")
    print(f"{'parameter':14s} {'mean':>10s} {'sd':>8s} {'truth':>10s} {'ess_bulk':>9s}   [arcsec]")
    for row in run.summary():
        print(f"{row['parameter']:14s} {row['mean']:10.4f} {row['sd']:8.4f} "
              f"{row.get('truth', float('nan')):10.4f} {row['ess_bulk']:9.0f}")
    print(f"wrote {run.h5_path} and {run.nc_path}")
    return run


if __name__ == "__main__":
    main()
