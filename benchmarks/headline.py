"""The headline comparison under a realistic instrument: the posterior's sd
of the six globals beside the least squares' (formal error and Monte Carlo
dispersion) and the paper's Table 3, with the real beams of
examples/realistic.toml, and where the boresight's gain comes from.

    python benchmarks/headline.py [--realisations 50] [--config FILE]

Without ``--config``: examples/realistic.toml's real beams alone (its
``[beams]`` and ``[priors.beams]``, the pointing noise and the drift at their
defaults: benchmarks/_realistic.py), the instrument of docs/robustness.md's
headline; with ``--config FILE`` the whole of that file.

Columns (arcsec):

* posterior, focal plane fixed: the extended model (the instrument's
  nominal beams, the [priors.beams] nuisances, the exclusion rule), the
  six globals with every detector at its nominal position (the Laplace
  sd at the mode of one realisation);
* posterior, focal plane free: the same with all 148 detector offsets
  free (marginalised), which is what a mission that does not know its
  focal plane gets;
* posterior, top four channels: focal plane fixed, only the 217-857 GHz
  detections the paper's method uses (after the exclusion rule);
* LSQ formal, LSQ MC: the paper's method on the same realisation, and
  the dispersion of its estimates over R realisations (with its bias:
  mean minus truth);
* paper: Table 3, sinusoidal.

The boresight's gain over least squares splits into the joint treatment
(LSQ MC / posterior on the top four channels) and the use of every
channel (posterior on the top four / posterior on all).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from planck_bayes.bayes.job import build_posterior, extended_model  # noqa: E402
from planck_bayes.bayes.posterior.density import GLOBAL_NAMES, Posterior  # noqa: E402
from planck_bayes.studies.montecarlo import run_monte_carlo  # noqa: E402
from planck_bayes.studies.tables import PAPER_TABLE3  # noqa: E402
from planck_bayes.config import load_config  # noqa: E402
from planck_bayes.mission.focalplane import TOP_FOUR_CHANNELS  # noqa: E402
from planck_bayes.simulation.simulator import prepare, simulate  # noqa: E402
from planck_bayes.units import ARCSEC  # noqa: E402

from _realistic import realistic_beams  # noqa: E402  (benchmarks/_realistic.py)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", default=None,
                    help="TOML (default: examples/realistic.toml's beams alone)")
    ap.add_argument("--realisations", type=int, default=50)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args(argv)
    config = realistic_beams() if args.config is None else load_config(args.config)
    t0 = time.time()
    sim = simulate(config, prepared=prepare(config))
    fixed = build_posterior(sim, beams="extended")
    sd_fixed = np.sqrt(np.diag(fixed.posterior.mode(fixed.start)[1]))
    obs = fixed.posterior.obs
    top = obs.subset(np.isin(obs.focal_plane.channel_ghz[obs.det], TOP_FOUR_CHANNELS))
    _, kw = extended_model(obs, config)  # obs has been through the exclusion rule already
    kw["priors"] = config.priors
    post_top = Posterior(top, reference=fixed.posterior.reference, **kw)
    sd_top = np.sqrt(np.diag(post_top.mode()[1]))
    every = tuple(np.asarray(obs.focal_plane.names).astype(str))
    seen = tuple(d for d in every if d in set(np.asarray(obs.focal_plane.names)[obs.det]))
    free = Posterior(obs, detectors=seen, reference=fixed.posterior.reference, gauge="on", **kw)
    sd_free = np.sqrt(np.diag(free.mode()[1]))[:6]
    print(f"posterior fits: {time.time() - t0:.0f} s; {len(obs)} detections after the exclusion "
          f"rule ({len(sim.detections)} before), {len(top)} in the top four channels, "
          f"{len(seen)} detectors free", flush=True)
    mc = run_monte_carlo(config, realisations=args.realisations, max_workers=args.workers,
                         single_transit=False, progress=False)
    lsq_mc = np.std(mc.theta, axis=0) / ARCSEC
    lsq_bias = (np.mean(mc.theta, axis=0) - mc.truth) / ARCSEC
    lsq_formal = np.mean(mc.err, axis=0) / ARCSEC
    print(f"\n{args.realisations} least-squares realisations; {time.time() - t0:.0f} s in all\n")
    print("| parameter | posterior, focal plane fixed | posterior, free | posterior, top four "
          "channels | LSQ formal | LSQ MC | LSQ bias | paper |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    for k, name in enumerate(GLOBAL_NAMES):
        print(f"| {name} | {sd_fixed[k]:.3f} | {sd_free[k]:.3f} | {sd_top[k]:.3f} | "
              f"{lsq_formal[k]:.3f} | {lsq_mc[k]:.3f} | {lsq_bias[k]:+.3f} | "
              f"{PAPER_TABLE3[name]['sinusoidal']:.2f} |")
    for k in (2, 3):
        print(f"\n{GLOBAL_NAMES[k]}: gain over LSQ MC {lsq_mc[k] / sd_fixed[k]:.2f} = joint treatment "
              f"{lsq_mc[k] / sd_top[k]:.2f} x every channel {sd_top[k] / sd_fixed[k]:.2f}")


if __name__ == "__main__":
    main()
