"""The posterior predictive checks of docs/bayes.md, on the tests' short mission.

    python benchmarks/predictive_checks.py [--max-steps 800] [--seed 0]

Samples the short mission (tests/conftest.py SHORT: data the model made),
then prints the leave-one-ring-out PIT of the phases and of the amplitudes
in five bins (``inference.loo_pit``; uniform for a model that describes the
data), how many rings have a Pareto k above 0.7, and PSIS-LOO by transit
(``az.loo(idata, var_name="transits")``: each transit's Pareto k).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from conftest import SHORT  # noqa: E402

from planck_bayes.bayes.sampling.inference import LOG_LIKELIHOOD_TRANSIT, az, loo_pit  # noqa: E402
from planck_bayes.bayes.job import sample_posterior  # noqa: E402
from planck_bayes.simulation.simulator import simulate  # noqa: E402


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--max-steps", type=int, default=800)
    p.add_argument("--seed", type=int, default=0, help="the simulation's noise seed")
    args = p.parse_args(argv)
    sim = simulate(SHORT, noise_seed=args.seed)
    with tempfile.TemporaryDirectory() as d, warnings.catch_warnings():
        warnings.simplefilter("ignore")
        run = sample_posterior(sim, run="short", chains_dir=d, progress=False,
                               max_steps=args.max_steps)
        idata = run.idata
        for var in ("phase", "amplitude"):
            pit, k = loo_pit(idata, var)
            hist = np.histogram(pit, bins=5, range=(0, 1))[0]
            print(f"LOO-PIT {var}: {' '.join(map(str, hist))} over {len(pit)} detections; "
                  f"rings with Pareto k > 0.7: {int(np.sum(k > 0.7))} of {len(k)}")
        loo = az.loo(idata, var_name=LOG_LIKELIHOOD_TRANSIT, pointwise=True)
        labels = list(np.asarray(idata.log_likelihood["transit"]))
        ks = ", ".join(f"{t}: {v:.2f}" for t, v in zip(labels, np.asarray(loo["pareto_k"])))
        print(f"PSIS-LOO by transit, Pareto k: {ks}")


if __name__ == "__main__":
    main()
