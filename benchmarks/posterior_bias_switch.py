"""The cross-scan bias in the posterior, with and without the planet's
changing diameter in the model.

    python benchmarks/posterior_bias_switch.py [R] [--laplace]

For R realisations (default 12) of the default mission, the posterior mean
minus truth of the cross-scan offsets of 217-1 and LFI-27M (30 GHz), with
the full model and with each planet's disc held at its transit mean (the
assumption behind the least squares' bias, docs/lsq.md). Prints the mean
and its error [arcsec]. ``--laplace``: the posterior's mode instead of the
emcee mean (coverage.coverage(method="laplace")), fast enough for hundreds
of realisations.
"""

import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import numpy as np  # noqa: E402

from planck_bayes.config import Config  # noqa: E402
from planck_bayes.studies.coverage import coverage  # noqa: E402


def main():
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    r = int(args[0]) if args else 12
    method = "laplace" if "--laplace" in sys.argv[1:] else "mcmc"
    for model_diameter in (True, False):
        cv = coverage(Config(), realisations=r, model_diameter=model_diameter, progress=False,
                      method=method)
        label = "full model" if model_diameter else "disc held at its transit mean"
        parts = []
        for name in ("dy[217-1]", "dy[LFI-27M]"):
            k = cv.names.index(name)
            e = cv.error[:, k]
            parts.append(f"{name}: {e.mean():+.3f} +- {e.std(ddof=1) / np.sqrt(len(e)):.3f}")
        print(f"{label:32s} posterior mean - truth, {r} realisations: " + "; ".join(parts))


if __name__ == "__main__":
    main()
