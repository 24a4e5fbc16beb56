"""Where the star tracker's width, marginalised as a hyperparameter, lands
against its truth (docs/validation.md, "The star tracker's width unknown").

    python benchmarks/width_interval.py --realisations 40 [--full] [--no-jupiter] [--no-nutation]
                                        [--circles N] [--reported-only] [--widths W1,W2]
                                        [--first K]

Each realisation is the validation's own (planck_bayes/studies/validate.py:
the truth, the true width from its log-normal prior, the noise, the
posterior with the offsets of the four default detectors), on the short
mission (1500 rings from 2008-09-15, Jupiter-dominated) or with --full the
default mission. It prints, over the realisations, mean and rms of

* z = (log true width - h) / sd, for the width's posterior as
  `WidthMarginal` reports it (``h_reported``, ``h_cov_reported``: the
  curvature-adjusted likelihood, the calibration integrated out, times
  the prior; planck_bayes/bayes/posterior/hyper.py);
* z = (log true width - h_hat) / sd with the Laplace sd, the mode and
  curvature of the widths' evidence with the calibration held at its mode
  (``cond``);
* the same with the calibration marginalised in the Laplace approximation
  at each width (its mode found again, plus half the log-determinant of its
  covariance; ``marg``), fitted by a parabola through 5 widths 1 sd apart;

* the same with the posterior built anew at each width (the groups' peak
  amplitudes refitted with that width's ring errors, which `WidthMarginal`
  shares across its nodes; ``rebuilt``);

and the median ratio of the rebuilt and the held sds. ``--no-jupiter`` leaves Jupiter out of
the planets (with --full: the short mission then has one transit only),
``--no-nutation`` switches the nutation off, ``--circles N`` bins N
circles a ring instead of 60 (each detection's noise up by sqrt(60 / N)).
``--reported-only`` skips the last two (a third of the time).
``--widths star_tracker,nutation`` frees both widths (each drawn from its
prior) and prints per width the reported z, the Laplace z at the mode
and the sandwich ``H^-1 J H^-1`` at the mode's. A
realisation whose fit is refused (its mode lost: ``FitError``, where
validate stops) is left out and named. ``--first K`` starts at
realisation K (default 0, as validate).
"""

from __future__ import annotations

import argparse
import os
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from planck_bayes.bayes.posterior.hyper import WidthMarginal  # noqa: E402
from planck_bayes.bayes.job import build_posterior  # noqa: E402
from planck_bayes.studies.validate import (DEFAULT_DETECTORS, _geometry, _known_positions,  # noqa: E402
                                         simulate_realisation)
from planck_bayes.config import Config  # noqa: E402
from planck_bayes.errors import FitError  # noqa: E402
from planck_bayes.units import ARCSEC  # noqa: E402


def configuration(full: bool, no_jupiter: bool, no_nutation: bool, circles=None,
                  widths=("star_tracker",)) -> Config:
    over = dict(priors__hyper_widths=list(widths), priors__width_log_sd=0.5, priors__width_nodes=2)
    if not full:
        over.update(mission__start="2008-09-15", mission__n_rings=1500)
    if no_jupiter:
        over["mission__planets"] = ["mars", "saturn", "uranus", "neptune"]
    if no_nutation:
        over["noise__nutation_arcsec"] = 0.0
    if circles is not None:  # fewer circles a ring: every detection's noise up by sqrt(60 / circles)
        over["noise__n_circles"] = circles
    return Config().override(**over)


def one(args):
    cfg, index, variants = args
    sim, truth, widths, _ = simulate_realisation(cfg, index)
    fp = _geometry(cfg).focal_plane
    try:
        post = build_posterior(sim, detectors=DEFAULT_DETECTORS,
                               focal_plane=_known_positions(fp, truth, DEFAULT_DETECTORS)).posterior
    except FitError:  # the mode lost (validate stops there): left out, and counted
        return None
    free = list(cfg.priors.hyper_widths)
    wm = WidthMarginal(post, free, log_sd=0.5, nodes=2)
    if len(free) > 1:  # per width: the reported z, the Laplace z, the sandwich-at-the-mode z
        h_true = np.log(np.array([widths[w] for w in free]) * ARCSEC / wm.sigma0)
        return np.array([(h_true - wm.h_reported) / np.sqrt(np.diag(wm.h_cov_reported)),
                         (h_true - wm.h_hat) / np.sqrt(np.diag(wm.h_cov)),
                         (h_true - wm.h_hat) / np.sqrt(np.diag(wm.h_cov_sandwich))])
    h_true = np.log(widths["star_tracker"] * ARCSEC / wm.sigma0[0])
    hc, sdc = wm.h_hat[0], float(np.sqrt(wm.h_cov[0, 0]))
    z_sandwich = (h_true - wm.h_reported[0]) / float(np.sqrt(wm.h_cov_reported[0, 0]))

    def marginal(h):
        node = wm._at(wm.sigma0 * np.exp([h]))
        x, cov = node.mode(wm.theta_hat)
        return (wm._log_hprior(np.array([h])) + node.log_likelihood(x[None])[0]
                + node.log_prior(x[None])[0] - 0.5 * node.noise.logdet()
                + 0.5 * np.linalg.slogdet(cov)[1])

    def rebuilt(h):  # the posterior built anew at that width: its peak amplitudes refitted
        from planck_bayes.bayes.posterior.density import Posterior

        width = float(wm.sigma0[0] * np.exp(h)) / ARCSEC
        node = Posterior(post._obs_input, post.options.replace(sigma_star_tracker_arcsec=width),
                         reference=post.reference,
                         reference_offsets_arcsec=post.reference_offsets / ARCSEC)
        return (wm._log_hprior(np.array([h])) + node.log_likelihood(wm.theta_hat[None])[0]
                - 0.5 * node.noise.logdet())

    if not variants:  # the reported interval and the Laplace one only
        return z_sandwich, (h_true - hc) / sdc, np.nan, np.nan, np.nan
    hs = hc + sdc * np.arange(-2.0, 3.0)
    out = [(h_true - hc) / sdc]
    for f in (marginal, rebuilt):
        a, b, _ = np.polyfit(hs - hc, [f(h) for h in hs], 2)
        hm, sdm = hc - b / (2 * a), float(np.sqrt(-1 / (2 * a)))
        out.append((h_true - hm) / sdm)
    return z_sandwich, out[0], out[1], out[2], sdm / sdc


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--realisations", type=int, default=40)
    ap.add_argument("--first", type=int, default=0, help="the first realisation's index")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--full", action="store_true", help="the default mission, not the short one")
    ap.add_argument("--no-jupiter", action="store_true")
    ap.add_argument("--no-nutation", action="store_true")
    ap.add_argument("--circles", type=float, help="circles a ring (default 60)")
    ap.add_argument("--reported-only", action="store_true",
                    help="the sandwich and the Laplace z only (not the marginalised and rebuilt ones)")
    ap.add_argument("--widths", default="star_tracker",
                    help="the free widths, comma-separated (more than one: the reported, Laplace and "
                         "sandwich-at-the-mode z per width only)")
    args = ap.parse_args(argv)
    free = args.widths.split(",")
    cfg = configuration(args.full, args.no_jupiter, args.no_nutation, args.circles, free)
    with ProcessPoolExecutor(args.workers) as ex:
        out = list(ex.map(one, [(cfg, k, not args.reported_only) for k in range(args.first, args.first + args.realisations)]))
    refused = [args.first + k for k, o in enumerate(out) if o is None]
    out = np.array([o for o in out if o is not None])
    if len(free) > 1:
        print(f"{len(out)} realisations, widths {', '.join(free)} free (statistical error of an rms "
              f"about {1 / np.sqrt(2 * len(out)):.2f}, of a mean {1 / np.sqrt(len(out)):.2f})"
              f"{f'; refused (the mode lost), left out: realisations {refused}' if refused else ''}")
        for i, w in enumerate(free):
            print(f"  {w}: " + "; ".join(
                f"{label} mean {z.mean():+.2f}, rms {np.sqrt(np.mean(z**2)):.2f}, in 68 % "
                f"{np.mean(np.abs(z) < 1):.2f}" for label, z in zip(
                    ("reported", "Laplace at the mode", "sandwich at the mode"), out[:, :, i].T)),
                  flush=True)
        return
    zs, zc, zm, zr, ratio = out.T
    err = 1 / np.sqrt(2 * len(out))
    print(f"{len(out)} realisations ({'default' if args.full else 'short'} mission"
          f"{', no Jupiter' if args.no_jupiter else ''}{', no nutation' if args.no_nutation else ''}"
          f"{f', {args.circles:g} circles a ring' if args.circles else ''}): "
          f"width z as reported (the adjusted posterior, planck_bayes/bayes/posterior/hyper.py): mean {zs.mean():+.2f}, rms "
          f"{np.sqrt(np.mean(zs**2)):.2f}; with the Laplace sd, the calibration held at its mode: "
          f"mean {zc.mean():+.2f}, rms "
          f"{np.sqrt(np.mean(zc**2)):.2f}; with it marginalised: mean {zm.mean():+.2f}, rms "
          f"{np.sqrt(np.mean(zm**2)):.2f}; with the posterior rebuilt at each width (its peak "
          f"amplitudes refitted): mean {zr.mean():+.2f}, rms {np.sqrt(np.mean(zr**2)):.2f} "
          f"(statistical error of an rms about {err:.2f}); median sd ratio rebuilt / held "
          f"{np.median(ratio):.3f}"
          f"{f'; refused (the mode lost), left out: realisations {refused}' if refused else ''}",
          flush=True)


if __name__ == "__main__":
    main()
