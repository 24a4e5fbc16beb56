"""The robustness row of the drift models (docs/robustness.md, "Drifts that
are not straight lines"): data simulated with a drift that is not linear
(and, as the control, with a linear one), fitted with the paper's linear
model and with the piecewise and B-spline models, by the Laplace
approximation (Posterior.mode).

    python benchmarks/drift_robustness.py --realisations 100 --workers 2 --json chains/drift_robustness.json

Per row and fitted model, over R noise realisations of the short mission
(1500 rings from 2008-09-15: Jupiter on days 12-21, Neptune on days 52-55,
the offsets of 217-1 and LFI-27M sampled as in benchmarks/robustness.py):

* z = (posterior mean - truth) / posterior sd of the six globals; in every
  model gamma0 is the drift's mean over the mission and gamma1 its
  least-squares slope (planck_bayes/model/drift.py), so the truth is the
  same whatever the model fitted;
* z of the drift's value ``gamma(ring) = B(ring) @ c`` of each of psi_ref,
  alpha_frp and rho at three epochs within the transits (days 14 and 19,
  either side of the jump, and day 53.5), sd ``sqrt(b^T Sigma b)``;
* the evidence ranking (planck_bayes/bayes/posterior/evidence.py): how often each
  model ranks first, and its mean log evidence against the best.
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

from planck_bayes.bayes.posterior.evidence import laplace_evidence  # noqa: E402
from planck_bayes.bayes.job import build_posterior  # noqa: E402
from planck_bayes.errors import FitError  # noqa: E402
from planck_bayes.studies.montecarlo import _prepared, map_realisations  # noqa: E402
from planck_bayes.config import Config  # noqa: E402
from planck_bayes.model.drift import DriftModel, calibration_at  # noqa: E402
from planck_bayes.simulation.simulator import simulate  # noqa: E402
from planck_bayes.units import ARCSEC  # noqa: E402

# the rows fit models that do not describe their data, on purpose: the
# fits' goodness-of-fit and settling warnings are expected there
warnings.filterwarnings("ignore", message="the fit does not describe the detections")
warnings.filterwarnings("ignore", message="the posterior's mode had not settled")

DETECTORS = ("217-1", "LFI-27M")
EPOCH_DAYS = (14.0, 19.0, 53.5)
FITS = ("linear", "piecewise", "bspline")
# the [drift] every row shares (the fits' breakpoints and knots) ...
DRIFT = {"breakpoints_days": [30.0], "jumps_days": [16.5], "knots_days": [16.5, 30.0], "degree": 3}
# ... and each row's true model and coefficients [arcsec]
ROWS = {
    "piecewise: a jump on day 16.5, a change of slope on day 30 (examples/drift.toml)": (
        "piecewise", {"psi_ref": [20.0, 3.0], "alpha_frp": [-10.0, 2.0], "rho": [40.0, 5.0]}),
    "cubic B-spline, knots on days 16.5 and 30": (
        "bspline", {"psi_ref": [4.0, -6.0, 5.0, -3.0], "alpha_frp": [-3.0, 4.0, -2.0, 2.0],
                    "rho": [10.0, -15.0, 12.0, -8.0]}),
    "linear (the paper's drift: the control)": ("linear", {}),
}


def row_config(base: Config, model: str, coefficients: dict, drift_sd=None) -> Config:
    data = base.to_dict()
    if drift_sd is not None:
        data["priors"]["drift_sd_arcsec"] = drift_sd
    data["drift"] = dict(DRIFT, model=model)
    data["truth"]["drift_arcsec"] = coefficients
    return Config.from_dict(data, source="drift row")


def _epoch_days(drift: DriftModel):
    """EPOCH_DAYS at the mid-epochs of their rings [days from the start]."""
    ring = np.rint(np.array([d * 24.0 / drift.ring_hours - 0.5 for d in EPOCH_DAYS]))
    return (ring + 0.5) * drift.ring_hours / 24.0


def one(config, seed):
    """z of each fitted model and its evidence, for one realisation."""
    sim = simulate(config, prepared=_prepared(config), noise_seed=seed)
    truth_model = DriftModel.from_config(config.drift, config.mission)
    day = _epoch_days(truth_model)
    tr = sim.truth
    true_values = np.concatenate(calibration_at(tr.calibration, tr.drift, truth_model, day,
                                                truth_model.clock)) / ARCSEC
    true_globals = tr.calibration.as_vector() / ARCSEC
    out = {}
    for kind in FITS:
        drift = DriftModel.from_config(config.drift.__class__(model=kind, **DRIFT), config.mission)
        try:
            post = build_posterior(sim, detectors=DETECTORS, drift=drift, misfit="warn").posterior
            mode, cov = post.mode()
            ev = laplace_evidence(post, mode, cov)["log_evidence"]
        except (FitError, np.linalg.LinAlgError):
            out[kind] = None
            continue
        sd = np.sqrt(np.diag(cov))
        z_globals = (mode[:6] - true_globals) / sd[:6]
        # the drift's values at the epochs: rows psi_ref, alpha_frp, rho
        b = drift.basis(day)  # (3 epochs, 2 + m)
        m = drift.n_extra
        z_values = []
        for k in range(3):
            idx = np.r_[2 * k, 2 * k + 1, 6 + k * m + np.arange(m)].astype(int)
            v = b @ mode[idx]
            var = np.einsum("ei,ij,ej->e", b, cov[np.ix_(idx, idx)], b)
            z_values.append((v - true_values[3 * k:3 * k + 3]) / np.sqrt(var))
        out[kind] = {"z_globals": z_globals.tolist(), "z_values": np.concatenate(z_values).tolist(),
                     "log_evidence": ev}
    return out


VALUE_NAMES = [f"{p}(day {d:g})" for p in ("psi_ref", "alpha_frp", "rho") for d in EPOCH_DAYS]
GLOBALS = ["psi_ref0", "psi_ref1", "alpha_frp0", "alpha_frp1", "rho0", "rho1"]


def summarise(recs) -> dict:
    ok = [r for r in recs if all(r[k] is not None for k in FITS)]
    ev = np.array([[r[k]["log_evidence"] for k in FITS] for r in ok])
    first = np.argmax(ev, axis=1)
    cell = {"realisations": len(recs), "failed": len(recs) - len(ok)}
    for j, kind in enumerate(FITS):
        zg = np.array([r[kind]["z_globals"] for r in ok])
        zv = np.array([r[kind]["z_values"] for r in ok])
        cell[kind] = {"mean_z_globals": zg.mean(0).tolist(),
                      "rms_z_globals": np.sqrt((zg**2).mean(0)).tolist(),
                      "mean_z_values": zv.mean(0).tolist(), "rms_z_values": np.sqrt((zv**2).mean(0)).tolist(),
                      "ranked_first": float(np.mean(first == j)),
                      "mean_delta": float(np.mean(ev[:, j] - ev.max(axis=1))),
                      "min_delta": float(np.min(ev[:, j] - ev.max(axis=1)))}
    return cell


def markdown(results) -> str:
    lines = ["| truth | fitted | globals: max abs mean z | globals: rms z | values: max abs mean z "
             "| values: rms z | ranked first | mean delta log Z |",
             "|---|---|---:|---:|---:|---:|---:|---:|"]
    for row, cell in results.items():
        for kind in FITS:
            c = cell[kind]
            lines.append(
                f"| {row} | {kind} | {np.max(np.abs(c['mean_z_globals'])):.2f} "
                f"| {np.min(c['rms_z_globals']):.2f}-{np.max(c['rms_z_globals']):.2f} "
                f"| {np.max(np.abs(c['mean_z_values'])):.2f} "
                f"| {np.min(c['rms_z_values']):.2f}-{np.max(c['rms_z_values']):.2f} "
                f"| {100 * c['ranked_first']:.0f} % | {c['mean_delta']:.1f} |")
    lines.append("")
    for row, cell in results.items():
        lines += ["", f"{row} ({cell['realisations']} realisations, {cell['failed']} without a mode): "
                  "mean z / rms z", "",
                  "| fitted | " + " | ".join(GLOBALS + VALUE_NAMES) + " |",
                  "|---|" + "---:|" * (len(GLOBALS) + len(VALUE_NAMES))]
        for kind in FITS:
            c = cell[kind]
            m = c["mean_z_globals"] + c["mean_z_values"]
            r = c["rms_z_globals"] + c["rms_z_values"]
            lines.append(f"| {kind} | " + " | ".join(
                f"{a:+.2f} / {b:.2f}" if b < 100 else f"{a:+.1e} / {b:.1e}" for a, b in zip(m, r)) + " |")
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--realisations", type=int, default=100)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--rows", default=None, help="comma-separated row numbers (default all)")
    ap.add_argument("--json", default=None)
    ap.add_argument("--drift-sd", type=float, default=None, metavar="ARCSEC",
                    help="[priors] drift_sd_arcsec of the fits (default 600)")
    args = ap.parse_args(argv)
    base = Config().override(mission__start="2008-09-15", mission__n_rings=1500)
    names = list(ROWS)
    pick = range(len(names)) if args.rows is None else [int(k) for k in args.rows.split(",")]
    results = {}
    for k in pick:
        t0 = time.time()
        config = row_config(base, *ROWS[names[k]], drift_sd=args.drift_sd)
        recs = map_realisations(one, config, args.realisations, {}, max_workers=args.workers,
                                progress=False)
        results[names[k]] = dict(summarise(recs), seconds=time.time() - t0)
        print(f"{names[k]}: {time.time() - t0:.0f} s", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps({"realisations": args.realisations,
                                               "drift_sd_arcsec": args.drift_sd or 600.0,
                                               "rows": results}, indent=1))
    print(markdown(results))
    return results


if __name__ == "__main__":
    main()
