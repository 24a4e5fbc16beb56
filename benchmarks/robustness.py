"""The robustness table: each real-beam effect injected into the simulation
alone, then all at once, fitted by today's model (circular Gaussian beams
of the table's FWHM, exactly known) and by the extended model (the
instrument's nominal beams, the [priors.beams] nuisances, the exclusion
rule). Each cell: mean z and rms z, z = (posterior mean - truth) /
posterior sd, of the six globals and of the offsets of 217-1 and LFI-27M,
over R noise realisations (each with its own draw of the true beams), by
the Laplace approximation (Posterior.mode).

    python benchmarks/robustness.py --realisations 200 --workers 2 --json chains/robustness.json

Goal (docs/robustness.md): with the extended model every rms z within
1 +- 0.1 and every |mean z| below 0.3, in every row.

The mission is the autumn-2008 transits (1500 rings from 2008-09-15:
Jupiter and Neptune, 958 detections), not the whole mission: one extended
fit takes 0.9 s here against 6.4 s on the 10950-ring default mission
(``--full`` runs that).
"""

from __future__ import annotations

import argparse
import json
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

DETECTORS = ("217-1", "LFI-27M")
# each row: the [beams] of the truth and the [priors.beams] the extended
# model is given (the same uncertainties the truth is drawn with)
ROWS = {
    "none (the paper's simulator)": ({}, {}),
    "elliptical beams (table)": ({"model": "elliptical"}, {}),
    "FWHM scatter 3 %": ({"fwhm_scatter_percent": 3.0}, {"fwhm_frac_sd": 0.03}),
    "ellipticity 0.03 + orientation 5 deg scatter": (
        {"model": "elliptical", "ellipticity_scatter": 0.03, "angle_scatter_deg": 5.0},
        {"ellipticity_sd": 0.03, "angle_sd_deg": 5.0}),
    "time constants (table, 5 % scatter)": ({"time_constants": True, "tau_scatter_percent": 5.0},
                                            {"tau_frac_sd": 0.05}),
    "nonlinearity, A_sat 100 K at 545 and 857 GHz": (
        {"saturation_k": {"545": 100.0, "857": 100.0}},
        {"exclude_planets": ["jupiter", "saturn"], "exclude_above_ghz": 217}),
}
# the last row: every beam effect above at once, i.e. examples/realistic.toml's
# [beams] and [priors.beams] (not its pointing noise and drift)
ROWS["all at once (examples/realistic.toml)"] = (
    {k: v for beams, _ in ROWS.values() for k, v in beams.items()},
    {k: v for _, pri in ROWS.values() for k, v in pri.items()})


def row_config(base: Config, beams: dict, priors: dict) -> Config:
    data = base.to_dict()
    data["beams"] = dict(data.get("beams", {}), **beams)
    data["priors"]["beams"] = dict(data["priors"].get("beams", {}), **priors)
    return Config.from_dict(data, source="robustness row")


def one(config, seed):
    """z of both models for one realisation."""
    sim = simulate(config, prepared=_prepared(config), noise_seed=seed)
    out = {}
    for beams in ("circular", "extended"):
        try:
            s = build_posterior(sim, detectors=DETECTORS, beams=beams, misfit="warn")
        except FitError:  # counted as a failure of that model
            out[beams] = [np.inf] * (6 + 2 * len(DETECTORS))
            out[beams + "_sd"] = [np.nan] * (6 + 2 * len(DETECTORS))
            continue
        mode, cov = s.posterior.mode(s.start)
        truth = truth_arcsec(sim, s.posterior.names)
        out[beams] = ((mode - np.array([truth[n] for n in s.posterior.names]))
                      / np.sqrt(np.diag(cov))).tolist()
        out[beams + "_sd"] = np.sqrt(np.diag(cov)).tolist()
        out["names"] = s.posterior.names
    return out


def one_emcee(config, seed):
    """z of the extended model for one realisation, by emcee (in memory,
    the [sampling] defaults, started from the Laplace Gaussian)."""
    import warnings

    from planck_bayes.bayes.sampling.driver import sample

    sim = simulate(config, prepared=_prepared(config), noise_seed=seed)
    s = build_posterior(sim, detectors=DETECTORS, beams="extended")
    mode, cov = s.posterior.mode(s.start)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = sample(s.posterior, mode, cov, settings=config.sampling,
                     seed=int(np.random.SeedSequence(seed.entropy, spawn_key=seed.spawn_key)
                              .generate_state(1)[0]))
    x = res.samples().reshape(-1, s.posterior.ndim)
    truth = truth_arcsec(sim, s.posterior.names)
    t = np.array([truth[n] for n in s.posterior.names])
    return {"names": s.posterior.names, "z": ((x.mean(0) - t) / x.std(0)).tolist(),
            "converged": bool(res.converged), "steps": int(len(res.chain))}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--realisations", type=int, default=200)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--full", action="store_true", help="the default 10950-ring mission")
    ap.add_argument("--rows", default=None, help="comma-separated row numbers (default all)")
    ap.add_argument("--json", default=None)
    ap.add_argument("--emcee", type=int, default=0, metavar="R",
                    help="instead: R emcee realisations of the extended model for --rows")
    args = ap.parse_args(argv)
    base = Config() if args.full else Config().override(mission__start="2008-09-15",
                                                         mission__n_rings=1500)
    results = {}
    names = list(ROWS)
    pick = range(len(names)) if args.rows is None else [int(k) for k in args.rows.split(",")]
    if args.emcee:
        for k in pick:
            t0 = time.time()
            recs = map_realisations(one_emcee, row_config(base, *ROWS[names[k]]), args.emcee, {},
                                    max_workers=args.workers, progress=False)
            z = np.array([r["z"] for r in recs])
            print(f"{names[k]}: {args.emcee} emcee realisations of the extended model "
                  f"({sum(r['converged'] for r in recs)} converged, steps "
                  f"{min(r['steps'] for r in recs)}-{max(r['steps'] for r in recs)}; "
                  f"{time.time() - t0:.0f} s)\n")
            print("| parameter | mean z | rms z |\n|---|---:|---:|")
            for name, m, r in zip(recs[0]["names"], z.mean(0), np.sqrt((z**2).mean(0))):
                print(f"| {name} | {m:+.2f} | {r:.2f} |")
        return None
    for k in pick:
        row = names[k]
        config = row_config(base, *ROWS[row])
        t0 = time.time()
        recs = map_realisations(one, config, args.realisations, {}, max_workers=args.workers,
                                progress=False)
        cell = {"seconds": time.time() - t0, "names": next(r["names"] for r in recs if "names" in r)}
        for model in ("circular", "extended"):
            z = np.array([r[model] for r in recs])
            sd = np.array([r[model + "_sd"] for r in recs])
            ok = np.all(np.isfinite(z), axis=1)  # fits that reached a mode
            cell[model] = {"mean_z": z[ok].mean(0).tolist(),
                           "rms_z": np.sqrt((z[ok]**2).mean(0)).tolist(),
                           "mean_sd_arcsec": sd[ok].mean(0).tolist(),
                           "failed_fits": int((~ok).sum())}
        results[row] = cell
        ext, today = cell["extended"], cell["circular"]
        print(f"| {row} | {max(np.abs(today['mean_z'])):.3g} | {max(today['rms_z']):.3g} "
              f"| {max(np.abs(ext['mean_z'])):.2f} | {min(ext['rms_z']):.2f}-{max(ext['rms_z']):.2f} "
              f"| {cell['seconds']:.0f} s |", flush=True)
    if args.json:  # rows run before (``--rows``) are kept, in the table's order
        path = Path(args.json)
        old = json.loads(path.read_text())["rows"] if path.exists() else {}
        results = {row: results.get(row, old.get(row)) for row in names
                   if row in results or row in old}
        path.write_text(json.dumps({"realisations": args.realisations,
                                    "full_mission": args.full, "rows": results}, indent=1))
    print()
    print(markdown(results))
    return results


def markdown(results) -> str:
    """Per row and parameter: mean z / rms z of both models."""
    names = next(iter(results.values()))["names"]
    lines = []
    for model, title in (("circular", "today's model"), ("extended", "the extended model")):
        lines += [f"{title}: mean z / rms z", "",
                  "| row | " + " | ".join(names) + " |", "|---|" + "---:|" * len(names)]
        for row, cell in results.items():
            c = cell[model]
            failed = c.get("failed_fits", 0)
            label = f"{row} ({failed} fits without a mode)" if failed else row
            lines.append(f"| {label} | " + " | ".join(
                f"{m:+.2f} / {r:.2f}" if abs(r) < 100 else f"{m:+.1e} / {r:.1e}"
                for m, r in zip(c["mean_z"], c["rms_z"])) + " |")
        lines.append("")
    lines += ["mean posterior sd [arcsec], extended model", "",
              "| row | " + " | ".join(names) + " |", "|---|" + "---:|" * len(names)]
    for row, cell in results.items():
        lines.append(f"| {row} | " + " | ".join(f"{s:.3g}" for s in cell["extended"]["mean_sd_arcsec"]) + " |")
    return "\n".join(lines)


if __name__ == "__main__":
    print(f"R = {sys.argv[1:]}: rows, today's model (max |mean z|, max rms z), "
          "extended model (max |mean z|, rms z range), time")
    main()
