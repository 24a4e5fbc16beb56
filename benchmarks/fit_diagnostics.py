"""What the fit's own diagnostics say on missions where the answer is known.

    python benchmarks/fit_diagnostics.py [--realisations 30]

1. The log-likelihood by the sampler's hot path against the one-by-one
   values and against the general operations (the linear nuisances' fit,
   then a sum of positive terms), at 64 draws from the Laplace posterior:
   today's model and the extended one (examples/realistic_beams.toml's
   beams), with and without the offsets of 217-1 and LFI-27M.
2. `Posterior.mode`'s step halving: how many steps it halves while
   `build_posterior` fits the default mission and the real-beam one.
3. Over ``--realisations`` validation realisations each of the short
   mission, examples/drift_validation.toml and the real beams on the short
   mission: how many of `build_posterior`'s rebuilds had not settled
   (`mode_shift` >= 0.5 sd), the largest shift, and the range of the fit's
   chi-square per degree of freedom (`chi2_per_dof`).
"""

import argparse
import os
import sys
import warnings
from pathlib import Path

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from planck_bayes.bayes import job  # noqa: E402
from planck_bayes.bayes.posterior.density import Posterior  # noqa: E402
from planck_bayes.studies.validate import (DEFAULT_DETECTORS, _geometry, _known_positions,  # noqa: E402
                                         simulate_realisation)
from planck_bayes.config import Config, load_config  # noqa: E402
from planck_bayes.simulation.simulator import prepare, simulate  # noqa: E402

from _realistic import realistic_beams  # noqa: E402  (benchmarks/_realistic.py)

SHORT = dict(mission__start="2008-09-15", mission__n_rings=1500)


def agreement():
    rng = np.random.default_rng(0)
    for label, config, beams in (("today's model", Config(), "circular"),
                                 ("extended model", realistic_beams(), "extended")):
        sim = simulate(config, prepared=prepare(config))
        for detectors in ((), ("217-1", "LFI-27M")):
            post = job.build_posterior(sim, detectors=detectors, beams=beams).posterior
            x0, cov = post.mode()
            p = rng.multivariate_normal(x0, cov, size=64)
            hot = post.log_likelihood(p)
            one = np.array([post.log_likelihood(q[None])[0] for q in p])
            general = -0.5 * post.noise._quad_general(*post.residuals(p))
            print(f"{label}, {len(detectors)} detectors: hot - one by one {np.abs(hot - one).max():.1e}, "
                  f"hot - general {np.abs(hot - general).max():.1e} (log-likelihood; its spread over "
                  f"the draws {np.ptp(hot):.1f})", flush=True)


def halvings():
    original = Posterior.__call__
    count = {"single": 0}

    def counted(self, params):
        count["single"] += np.ndim(params) == 1
        return original(self, params)

    mode = Posterior.mode
    calls = {"n": 0}

    def counted_mode(self, start=None, *, iterations=4, step=0.01):
        calls["n"] += 1
        before = count["single"]
        out = mode(self, start, iterations=iterations, step=step)
        calls["halved"] = calls.get("halved", 0) + count["single"] - before - (iterations + 1)
        return out

    Posterior.__call__, Posterior.mode = counted, counted_mode
    try:
        for label, config, beams in (("default mission", Config(), "circular"),
                                     ("real beams", realistic_beams(), "extended")):
            calls.update(n=0, halved=0)
            job.build_posterior(simulate(config), beams=beams)
            print(f"{label}: {calls['n']} mode searches, {calls['halved']} steps halved", flush=True)
    finally:
        Posterior.__call__, Posterior.mode = original, mode


def settling(realisations):
    cases = (("short mission", Config().override(**SHORT)),
             ("examples/drift_validation.toml", load_config(ROOT / "examples" / "drift_validation.toml")),
             ("real beams, short mission", realistic_beams().override(**SHORT)))
    for label, config in cases:
        shifts, chi2 = [], []
        for k in range(realisations):
            sim, truth, _, _ = simulate_realisation(config, k)
            fp = _known_positions(_geometry(config).focal_plane, truth, DEFAULT_DETECTORS)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                s = job.build_posterior(sim, detectors=DEFAULT_DETECTORS, focal_plane=fp, misfit="warn")
            shifts.append(s.mode_shift)
            chi2.append(s.chi2_per_dof)
        shifts = np.array(shifts)
        print(f"{label}: {np.sum(shifts >= 0.5)} of {realisations} builds not settled, largest last "
              f"shift {shifts.max():.2f} sd; chi-square per degree of freedom {min(chi2):.3f}-"
              f"{max(chi2):.3f}", flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--realisations", type=int, default=30)
    args = ap.parse_args(argv)
    agreement()
    halvings()
    settling(args.realisations)


if __name__ == "__main__":
    main()
