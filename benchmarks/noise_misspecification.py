"""The noise model's effects, each injected into the simulation
alone, fitted by today's model and by the extended one: mean z and rms z,
z = (posterior mean - truth) / posterior sd, of the six globals and the
offsets of --detectors (default 217-1 and LFI-27M) over R
noise realisations, by the Laplace approximation.

    python benchmarks/noise_misspecification.py --realisations 40 [--rows 0,1] [--workers 1]

Rows (the data's [noise]; today's model -> the extended model):

0. star tracker 1.5 arcsec: the width fixed at the nominal 1.0 arcsec ->
   the width a hyperparameter, log-normal prior of median 1.0 arcsec and
   log-sd 1 (a factor e: broad), marginalised (planck_bayes/bayes/posterior/hyper.py);
1. a correlated star tracker, 1 arcsec AR(1), 24 rings, on top of the
   white 1 arcsec: white ring errors only -> the AR(1) in the noise operator;
2. gain drift 1 % per ring: none -> a per-ring gain nuisance of 1 %;
3. gain drift 1 % per detection: none -> a 1 % amplitude floor;
4. the planet at each detection's crossing time: at mid-ring -> at the
   crossing time;
5. none: the baseline, today's model twice (the same realisations as
   every row: the rows' rms z share their sampling noise).

The mission is the autumn-2008 transits (1500 rings from 2008-09-15:
Jupiter and Neptune), as in benchmarks/robustness.py; ``--full``: the
default 10950-ring mission. The sd of an rms z
over R realisations is about 1 / sqrt(2 R) (0.11 for R = 40).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from planck_bayes.bayes.job import build_posterior, truth_arcsec  # noqa: E402
from planck_bayes.errors import FitError  # noqa: E402
from planck_bayes.studies.montecarlo import _prepared, map_realisations  # noqa: E402
from planck_bayes.config import Config  # noqa: E402
from planck_bayes.simulation.simulator import simulate  # noqa: E402

# the rows fit models that do not describe their data, on purpose: the
# fits' goodness-of-fit and settling warnings are expected there
warnings.filterwarnings("ignore", message="the fit does not describe the detections")
warnings.filterwarnings("ignore", message="the posterior's mode had not settled")

# each row: (the data's overrides, today's model's, the extended model's)
ROWS = {
    "star tracker 1.5 arcsec, width fixed -> hyperparameter": (
        {"noise__star_tracker_arcsec": 1.5},
        {"noise__star_tracker_arcsec": 1.0},
        {"noise__star_tracker_arcsec": 1.0, "priors__hyper_widths": ["star_tracker"],
         "priors__width_log_sd": 1.0}),
    "correlated star tracker 1 arcsec, 24 rings -> AR(1) model": (
        {"noise__star_tracker_corr_arcsec": 1.0, "noise__star_tracker_corr_rings": 24.0},
        {"noise__star_tracker_corr_arcsec": 0.0}, {}),
    "gain drift 1 % per ring -> ring gain nuisance": (
        {"noise__gain_drift_percent": 1.0, "noise__gain_drift_per": "ring"},
        {}, {"priors__ring_gain_percent": 1.0}),
    "gain drift 1 % per detection -> amplitude floor": (
        {"noise__gain_drift_percent": 1.0, "noise__gain_drift_per": "detection"},
        {}, {"priors__amplitude_floor_percent": 1.0}),
    "planet at the crossing time -> the same in the model": (
        {"noise__planet_at_crossing": True},
        {"noise__planet_at_crossing": False}, {}),
    "none (the paper's noise; both models today's)": ({}, {}, {}),
}
BASE = dict(mission__start="2008-09-15", mission__n_rings=1500)


def fit(sim, model: Config, detectors=()):
    """(mean, sd, names) of the six globals and the offsets of ``detectors``
    by Laplace for the model ``model``."""
    sim = dataclasses.replace(sim, config=model)  # the detection file's noise model
    post = build_posterior(sim, detectors=detectors, misfit="warn").posterior
    if model.priors.hyper_widths:
        from planck_bayes.bayes.posterior.hyper import WidthMarginal

        p = model.priors
        mean, cov = WidthMarginal(post, p.hyper_widths, log_sd=p.width_log_sd,
                                  nodes=p.width_nodes).laplace()
    else:
        mean, cov = post.mode()
    return mean, np.sqrt(np.diag(cov)), post.names


def one(config, seed, *, row, detectors=()):
    data, today, extended = ROWS[row]
    sim = simulate(config, prepared=_prepared(config), noise_seed=seed)
    out = {}
    for label, over in (("today", today), ("extended", extended)):
        try:
            mean, sd, names = fit(sim, config.override(**over), detectors)
        except FitError:
            out[label] = [np.inf] * (6 + 2 * len(detectors))
            continue
        out["names"] = names
        truth = truth_arcsec(sim, names)
        out[label] = ((mean - np.array([truth[n] for n in names])) / sd).tolist()
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--realisations", type=int, default=40)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--rows", default=None, help="comma-separated row numbers (default all)")
    ap.add_argument("--full", action="store_true", help="the default 10950-ring mission")
    ap.add_argument("--detectors", default="217-1,LFI-27M",
                    help="detectors whose offsets are fitted and checked, as in "
                         "benchmarks/robustness.py (default 217-1,LFI-27M; '' for none)")
    args = ap.parse_args(argv)
    detectors = tuple(d for d in args.detectors.split(",") if d)
    base = {} if args.full else BASE
    names = list(ROWS)
    pick = range(len(names)) if args.rows is None else [int(k) for k in args.rows.split(",")]
    print(f"{'default mission' if args.full else 'autumn 2008 (1500 rings)'}, "
          f"R = {args.realisations} realisations per row; z of the six globals (psi_ref0, psi_ref1, "
          f"alpha_frp0, alpha_frp1, rho0, rho1)"
          + "".join(f", dx and dy of {d}" for d in detectors) + "\n")
    print("| effect in the data -> model | today: max abs mean z | today: rms z | "
          "extended: max abs mean z | extended: rms z | time |")
    print("|---|---:|---|---:|---|---:|")
    for k in pick:
        row = names[k]
        config = Config().override(**base, **ROWS[row][0])
        t0, c0 = time.time(), time.process_time()
        recs = map_realisations(one, config, args.realisations, {"row": row, "detectors": detectors},
                                max_workers=args.workers, progress=False)
        cells = []
        for label in ("today", "extended"):
            z = np.array([r[label] for r in recs])
            ok = np.all(np.isfinite(z), axis=1)
            rms = np.sqrt((z[ok]**2).mean(0))
            fails = f" ({(~ok).sum()} failed)" if (~ok).any() else ""
            cells += [f"{np.abs(z[ok].mean(0)).max():.2f}{fails}", " ".join(f"{v:.2f}" for v in rms)]
        print(f"| {row} | {' | '.join(cells)} | {time.time() - t0:.0f} s |", flush=True)


if __name__ == "__main__":
    main()
