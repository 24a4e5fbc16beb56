"""The crossing model's cost against the number of detectors and crossings.

    python benchmarks/bench_scale.py [--detectors 74 500 4500] [--days 2 [14 ...]]
                                     [--fit-steps 4000] [--emcee-steps 0] [--moves de] [--year]

For each span (``--days``) and number of detectors (evenly spaced subsets
of the LiteBIRD-like focal plane, ``litebird_like_focal_plane()``, all of
them sampled), Jupiter from 2030-03-15 on LiteBIRD's scan, with each
pass's attitude off by 5 arcsec (marginalised), prints the CPU time (one
thread) and the peak of the Python heap (tracemalloc) of each stage: the
crossing search (``find_crossings``), the simulation, the series (exact:
33 Newton solves on the attitude a crossing, timed on at most 2000
crossings and scaled; track: ``method="track"``), the posterior's build
(its attitude errors' responses and noise operator), its log posterior per
walker (64 walkers, every offset moved), the block-sparse mode and Laplace
covariance with every offset free (``SparseLaplace``: two Gauss-Newton
steps from the nominal, the posterior recentred there, one more step, the
globals' and every detector's 2 x 2 covariance; the log posterior is then
timed at 64 points 1 sd about the mode), the globals' posterior with the
offsets marginalised (``MarginalCrossings``, 32 walkers a call; its
default, one refinement, against two, at 32 draws 1 sd about the mode),
and its polynomial stand-in (``PolynomialMarginal``: the build, its 630
evaluations of ``MarginalCrossings`` included; its largest difference from
it at 16 directions at 1, 2 and 3 sd; its cost a walker). Then emcee on
the stand-in (32 walkers, ``--fit-steps``) and, with ``--emcee-steps``, on
``MarginalCrossings`` itself (``--moves de``: emcee's DEMove, the
package's driver's default, instead of the stretch move): the autocorrelation time and the CPU time
to an effective sample size of 1000 (``steps to ESS 1000 = 1000 tau / 32``,
with the burn-in of 5 tau; the stand-in's build added), measured where
the run reached it, estimated from tau and the cost of a step otherwise
(said which), and the stand-in's sample sd over the Laplace sd. Last the
slopes of log CPU time against log crossings, across the detector counts
at each span and across the spans at each count.

``--year``: the passes of one detector at the boresight over 365 days,
to scale the span's crossings to a year's.
"""

import argparse
import os
import sys
import time
import tracemalloc
import warnings
from pathlib import Path

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402
from astropy.time import Time  # noqa: E402

from planck_bayes.bayes.model.crossing_surrogate import crossing_series  # noqa: E402
from planck_bayes.bayes.posterior.crossing_density import CrossingPosterior  # noqa: E402
from planck_bayes.bayes.posterior.crossing_laplace import (MarginalCrossings,  # noqa: E402
                                                           PolynomialMarginal, SparseLaplace)
from planck_bayes.mission.litebird_focalplane import litebird_like_focal_plane  # noqa: E402
from planck_bayes.mission.scanning import SpinningScan  # noqa: E402
from planck_bayes.model.geometry import CalibrationParameters  # noqa: E402
from planck_bayes.model.photometry import BRIGHTNESS_TEMPERATURE_K  # noqa: E402
from planck_bayes.simulation.crossings import (CrossingTruth, find_crossings,  # noqa: E402
                                               simulate_crossings)
from planck_bayes.units import ARCSEC  # noqa: E402

START = Time("2030-03-15", scale="tt")
PLANETS = ("jupiter",)


def jupiter_table(fp):
    """Jupiter's brightness at the plane's channels: the paper's Table 1
    interpolated linearly in frequency (a benchmark's stand-in; Table 1
    holds Planck's channels only)."""
    row = BRIGHTNESS_TEMPERATURE_K["jupiter"]
    ghz = np.array(sorted(row))
    temps = np.array([row[g] for g in ghz])
    return {"jupiter": {int(c): float(np.interp(c, ghz, temps)) for c in np.unique(fp.channel_ghz)}}


def stage(f):
    """``(result, CPU s, heap peak [bytes])`` of ``f()``."""
    tracemalloc.reset_peak()
    base = tracemalloc.get_traced_memory()[0]
    t0 = time.process_time()
    out = f()
    return out, time.process_time() - t0, tracemalloc.get_traced_memory()[1] - base


def run(n_det, days, emcee_steps, seed=0, moves_name="stretch", fit_steps=4000):
    rng = np.random.default_rng(seed)
    full = litebird_like_focal_plane()
    names = np.asarray(full.names)[np.unique(np.linspace(0, len(full) - 1, n_det).astype(int))]
    fp = full.select(detectors=list(names))
    scan = SpinningScan()
    row = {"detectors": len(fp)}
    found, row["search"], row["search_mem"] = stage(lambda: find_crossings(
        scan, fp, PLANETS, start=START, duration_days=days))
    cal = CalibrationParameters.from_arcsec(**dict(zip(CalibrationParameters.NAMES,
                                                       rng.normal(0, 30, 6))))
    truth = CrossingTruth(cal, rng.normal(0, 10, len(fp)) * ARCSEC,
                          rng.normal(0, 10, len(fp)) * ARCSEC)
    sim, row["simulate"], row["simulate_mem"] = stage(lambda: simulate_crossings(
        scan, fp, truth, planets=PLANETS, start=START, duration_days=days, seed=seed,
        found=found, sigma_attitude_arcsec=5.0, brightness_table=jupiter_table(fp)))
    c = sim.crossings
    n = row["crossings"] = len(c)
    row["passes"] = len(np.unique(c.ring))
    sub = c.subset(np.arange(min(n, 2000)))
    _, t_exact, _ = stage(lambda: crossing_series(sub))
    row["series_exact"] = t_exact * n / len(sub)
    series, row["series_track"], row["series_track_mem"] = stage(
        lambda: crossing_series(c, method="track"))
    detectors = tuple(fp.names)
    truth_p = np.concatenate([cal.as_vector() / ARCSEC,
                              np.stack([truth.dx, truth.dy], 1).ravel() / ARCSEC])
    post0, row["posterior"], row["posterior_mem"] = stage(lambda: CrossingPosterior(
        c, detectors=detectors, series=series))

    def laplace():
        # from the nominal: two Gauss-Newton steps, the posterior recentred
        # there (its attitude responses and amplitudes rebuilt), one more
        x0, _ = SparseLaplace(post0).mode(iterations=2)
        post = post0.recentred(x0)
        lap = SparseLaplace(post)
        x, factors = lap.mode(iterations=1)
        return post, lap, x, factors.globals_covariance(), factors.offsets_covariance()

    (post, lap, x, cov_g, cov_d), row["laplace"], row["laplace_mem"] = stage(laplace)
    sd = np.concatenate([np.sqrt(np.diag(cov_g)),
                         np.sqrt(np.stack([cov_d[:, 0, 0], cov_d[:, 1, 1]], 1)).ravel()])
    p = x + sd * rng.standard_normal((64, post.ndim))
    _, t_lp, _ = stage(lambda: post(p))
    row["logp_per_walker"] = t_lp / 64
    row["border"] = lap.n_unknowns - lap.n_loc
    z = (x - truth_p)[:6] / np.sqrt(np.diag(cov_g))
    row["globals_z_max"] = float(np.max(np.abs(z)))
    off_sd = sd[6:]
    seen = np.repeat(np.isin(np.arange(len(fp)), c.det), 2)  # detectors with crossings
    row["seen"] = int(seen.sum() // 2)
    row["offsets_z_rms"] = float(np.sqrt(np.mean(((x - truth_p)[6:] / off_sd)[seen] ** 2)))
    marg, row["marginal_build"], _ = stage(lambda: MarginalCrossings(lap))
    start = x[:6] + rng.standard_normal((32, 6)) @ np.linalg.cholesky(cov_g).T
    lp0, row["marginal_call"], row["marginal_mem"] = stage(lambda: marg(start))
    lp2 = MarginalCrossings(lap, refine=2)(start)
    row["refine_err"] = float(np.max(np.abs((lp0 - lp0.mean()) - (lp2 - lp2.mean()))))
    fit, row["fit_build"], _ = stage(lambda: PolynomialMarginal(marg, x[:6], cov_g, seed=seed))
    row["fit_terms"], row["fit_design"] = fit.n_terms, fit.n_design
    row["fit_err"] = fit.error((1.0, 2.0, 3.0), n=16, seed=seed + 1)
    u = rng.standard_normal((64, 6))
    _, t_fit_call, _ = stage(lambda: fit(fit.theta(u)))
    row["fit_call"] = t_fit_call / 64
    if fit_steps:
        row.update(_emcee(fit, fit.theta(0.1 * rng.standard_normal((32, 6))), fit_steps,
                          moves_name, prefix="fit_"))
        row["fit_ess1000"] += row["fit_build"]
        draws = row.pop("fit_draws")
        row["fit_sd_ratio"] = np.std(draws, axis=0) / np.sqrt(np.diag(cov_g))
        row["fit_mean_z"] = (np.mean(draws, axis=0) - x[:6]) / np.sqrt(np.diag(cov_g))
    if emcee_steps:
        row.update(_emcee(marg, start, emcee_steps, moves_name))
        row.pop("draws")
    return row


def _emcee(logp, start, steps, moves_name, prefix=""):
    """emcee on ``logp`` (32 walkers from ``start``, ``steps`` steps):
    tau, CPU a step, the steps and CPU time to ESS 1000 (burn-in 5 tau),
    the ESS reached, and the draws after the burn-in."""
    import emcee

    # DEMove alone, as the package's driver: emcee's mixture with
    # DESnookerMove samples a 6-D Gaussian's sd 4-5 % low (docs/bayes.md)
    moves = None if moves_name == "stretch" else emcee.moves.DEMove()
    sampler = emcee.EnsembleSampler(32, 6, logp, vectorize=True, moves=moves)
    state = emcee.State(start, random_state=np.random.RandomState(0).get_state())
    _, t_run, _ = stage(lambda: sampler.run_mcmc(state, steps, progress=False))
    chain = sampler.get_chain()
    tau = float(np.max(emcee.autocorr.integrated_time(chain, quiet=True)))
    per_step = t_run / steps
    need = 5 * tau + 1000 * tau / 32
    burn = int(5 * tau)
    return {prefix + "tau": tau, prefix + "emcee_step": per_step, prefix + "ess_steps": need,
            prefix + "ess1000": need * per_step, prefix + "run": t_run,
            prefix + "ess_reached": (steps - burn) * 32 / tau if steps > burn else 0.0,
            prefix + "draws": chain[burn:].reshape(-1, 6)}


def year_passes():
    """Passes of a detector at the boresight within the band over 2030."""
    from planck_bayes.mission.focalplane import FocalPlane

    full = litebird_like_focal_plane()
    one = FocalPlane(names=["b"], instrument=["LFT"], channel_ghz=[100], x=np.zeros(1),
                     y=np.zeros(1), fwhm=np.array([np.max(full.fwhm)]),
                     net_k_sqrt_s=np.array([50e-6]))
    out = {}
    for span, start in ((365.0, Time("2030-01-01", scale="tt")),):
        f = find_crossings(SpinningScan(), one, PLANETS, start=start, duration_days=span)
        out[span] = f
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--detectors", type=int, nargs="+", default=[74, 500, 4500])
    ap.add_argument("--days", type=float, nargs="+", default=[2.0])
    ap.add_argument("--emcee-steps", type=int, default=0,
                    help="steps of emcee on MarginalCrossings itself (default none)")
    ap.add_argument("--fit-steps", type=int, default=4000,
                    help="steps of emcee on its PolynomialMarginal")
    ap.add_argument("--year", action="store_true")
    ap.add_argument("--moves", choices=("stretch", "de"), default="stretch",
                    help="emcee's moves: its default stretch, or DEMove (the package's driver's)")
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore")  # ERFA's "dubious year" after 2030
    tracemalloc.start()
    rows = []
    for days in args.days:
        for n_det in args.detectors:
            row = run(n_det, days, args.emcee_steps, moves_name=args.moves,
                      fit_steps=args.fit_steps)
            row["days"] = days
            rows.append(row)
            _report(row, args)
    _slopes(rows)
    if args.year:
        t0 = time.process_time()
        f = year_passes()[365.0]
        days = np.unique(np.floor(f["t_s"] / 86400.0))
        print(f"\na year (2030) at the boresight: {len(f['det'])} passes within the band on "
              f"{len(days)} days ({time.process_time() - t0:.0f} s CPU)")
    print(f"\nprocess peak resident memory {_maxrss_mib():.0f} MiB")


def _report(row, args):
    print(f"\n{row['detectors']} detectors, {row['days']:g} days of Jupiter: {row['crossings']} "
          f"crossings above SNR 5 in {row['passes']} passes; border of the sparse system "
          f"{row['border']} unknowns")
    for key, what in (("search", "search (find_crossings)"), ("simulate", "simulation"),
                      ("series_track", "series, track"), ("posterior", "posterior build"),
                      ("laplace", "mode + Laplace, all offsets free")):
        print(f"  {what:34s} {row[key]:9.2f} s CPU   heap peak "
              f"{row[key + '_mem'] / 2**20:8.0f} MiB")
    print(f"  {'series, exact (scaled)':34s} {row['series_exact']:9.2f} s CPU")
    print(f"  log posterior, every offset moved  {1e3 * row['logp_per_walker']:9.3f} ms "
          f"CPU per walker")
    print(f"  offsets-marginalised globals' log p (MarginalCrossings): build "
          f"{row['marginal_build']:.2f} s, {1e3 * row['marginal_call'] / 32:.2f} ms CPU per walker "
          f"(heap peak {row['marginal_mem'] / 2**20:.0f} MiB a call of 32); against two "
          f"refinements {row['refine_err']:.1e} nat at 1 sd")
    e = row["fit_err"]
    print(f"  its PolynomialMarginal ({row['fit_terms']} monomials, {row['fit_design']} design "
          f"points): build {row['fit_build']:.1f} s CPU, {1e6 * row['fit_call']:.1f} us CPU per "
          f"walker; against MarginalCrossings {e[0]:.1e}, {e[1]:.1e}, {e[2]:.1e} nat at 1, 2, 3 sd")
    print(f"  Laplace mode against the truth: globals' max |z| {row['globals_z_max']:.2f}, "
          f"offsets' rms z {row['offsets_z_rms']:.2f} over the {row['seen']} detectors "
          f"with crossings")
    for prefix, what, steps in (("", "MarginalCrossings", args.emcee_steps),
                                ("fit_", "PolynomialMarginal", args.fit_steps)):
        if prefix + "tau" not in row:
            continue
        how = "measured" if row[prefix + "ess_reached"] >= 1000 else "estimated from tau and the step"
        build = " with the fit's build" if prefix else ""
        print(f"  emcee ({args.moves}) on {what}, 32 walkers, {steps} steps: tau "
              f"{row[prefix + 'tau']:.1f} steps, {row[prefix + 'emcee_step']:.4f} s CPU a step; "
              f"ESS 1000 (burn-in 5 tau) in {row[prefix + 'ess_steps']:.0f} steps, "
              f"{row[prefix + 'ess1000']:.1f} s CPU{build} ({how}; ESS "
              f"{row[prefix + 'ess_reached']:.0f} reached)")
    if "fit_sd_ratio" in row:
        print("    its sd over the Laplace sd: " + " ".join(f"{v:.3f}" for v in row["fit_sd_ratio"])
              + "; mean from the mode [sd]: " + " ".join(f"{v:+.3f}" for v in row["fit_mean_z"]))


COSTS = ("search", "simulate", "series_exact", "series_track", "posterior", "logp_per_walker",
         "laplace", "marginal_call", "fit_build", "fit_call")


def _slopes(rows):
    """The slopes of log CPU time against log crossings: across the
    detector counts at each span, and across the spans at each count."""
    for label, key, other in (("detectors", "days", "detectors"), ("span", "detectors", "days")):
        for value in sorted({r[key] for r in rows}):
            group = [r for r in rows if r[key] == value]
            if len(group) < 2:
                continue
            n = np.log([r["crossings"] for r in group])
            where = f"{value:g} days" if key == "days" else f"{value} detectors"
            print(f"\nslope of log CPU time against log crossings across the {label} ({where}; "
                  + ", ".join(f"{r[other]:g}" for r in group) + f" {other}; "
                  + ", ".join(str(r["crossings"]) for r in group) + " crossings):")
            for c in COSTS:
                print(f"  {c:16s} {np.polyfit(n, np.log([r[c] for r in group]), 1)[0]:5.2f}")
            if label == "detectors":
                print("slope of log heap peak against log crossings:")
                for c in ("series_track_mem", "posterior_mem", "laplace_mem", "marginal_mem"):
                    print(f"  {c:16s} {np.polyfit(n, np.log([r[c] for r in group]), 1)[0]:5.2f}")


def _maxrss_mib():
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


if __name__ == "__main__":
    main()
