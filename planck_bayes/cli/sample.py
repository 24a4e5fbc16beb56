"""``sample``, ``lsq`` and ``corner``: a detection list's posterior, least squares and plots."""

from __future__ import annotations

import json
from pathlib import Path

from planck_bayes.cli._common import (_convergence_status, _read_detections, _sample, _say,
                                      _write_corner_and_trace, _write_text_atomic)
from planck_bayes.cli.render import _summary_markdown
from planck_bayes.errors import InputError

__all__ = []


def _cmd_sample(args) -> int:
    sim, config = _read_detections(args)
    run = args.run or Path(args.detections).stem
    out = _sample(sim, args, run, config)
    rows = out.summary()
    print(f"# Posterior of {args.detections}\n")
    print(f"{len(out.result.chain)} steps x {out.result.chain.shape[1]} walkers, "
          f"converged: {out.result.converged}, min ESS {out.result.ess.min():.0f}, "
          f"burn-in {out.result.burn}, thin {out.result.thin}; "
          f"wrote {out.h5_path} and {out.nc_path}.\n")
    print(_summary_markdown(rows))
    if args.json:
        _write_text_atomic(args.json, json.dumps(rows, indent=2) + "\n")
    return _convergence_status(args, {run: out.result})


def _cmd_lsq(args) -> int:
    from planck_bayes.detections.observations import Observations
    from planck_bayes.lsq.method import solve
    from planck_bayes.units import ARCSEC

    sim, _ = _read_detections(args)
    res = solve(Observations.from_tables(sim.detections, sim.rings, sim.config))
    truth = None if sim.truth is None else sim.truth.calibration
    rows = [{"parameter": n, "estimate_arcsec": res.estimate(n) / ARCSEC,
             "formal_error_arcsec": res.errors[n] / ARCSEC,
             "truth_arcsec": None if truth is None else getattr(truth, n) / ARCSEC}
            for n in res.names]
    print(f"# Least squares (the paper's method) of {args.detections}\n")
    print(f"{len(sim.detections)} detections; converged: {res.converged} after "
          f"{res.n_iterations} iterations. All in arcsec.\n")
    print("| parameter | estimate | formal error | truth |\n|---|---:|---:|---:|")
    for r in rows:
        t = "" if r["truth_arcsec"] is None else f"{r['truth_arcsec']:.3f}"
        print(f"| {r['parameter']} | {r['estimate_arcsec']:.3f} | {r['formal_error_arcsec']:.3f} | {t} |")
    if args.json:
        _write_text_atomic(args.json, json.dumps(rows, indent=2) + "\n")
    return 0


def _cmd_corner(args) -> int:
    if not Path(args.run_nc).exists():
        raise InputError("RUN.nc", args.run_nc, "file not found")
    c, t = _write_corner_and_trace(args.run_nc, args.output)
    _say(f"wrote {c}")
    _say(f"wrote {t}")
    return 0
