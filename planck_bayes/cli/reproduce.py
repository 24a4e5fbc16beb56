"""``reproduce``: the main job on the built-in default."""

from __future__ import annotations

import time
from collections import Counter
from pathlib import Path

from planck_bayes import __version__
from planck_bayes.cli._common import _config_from, _executor, _sample, _say, _write_corner_and_trace
from planck_bayes.studies.comparison import posterior_against_lsq
from planck_bayes.cli.render import (_bias_markdown, _compare_markdown, _markdown_transits,
                                     _summary_markdown, _tables_text)

__all__ = []


def _cmd_reproduce(args) -> int:
    if not args.report:
        return _reproduce(args)
    from planck_bayes.report import ReproduceReport

    with ReproduceReport(args.report) as report:  # checks DIR first; copies standard output
        _reproduce(args, report)
    for p in report.write():
        _say(f"wrote {p}")
    return 0


def _reproduce(args, report=None) -> int:
    from planck_bayes.detections.transits import find_transits
    from planck_bayes.simulation.simulator import simulate

    config = _config_from(args)
    m = config.mission
    print(f"# planck-bayes {__version__}: reproduce\n")
    print(f"Mission: {m.strategy} scanning from {m.start}, {m.n_rings} rings "
          f"({m.n_rings * m.ring_hours / 24:.0f} days), seed {config.seed}.\n")
    t0 = time.perf_counter()
    sim = simulate(config)
    out = Path(args.output_dir) / "reproduce.ecsv"
    paths = sim.write(out)
    det = sim.detections
    print(f"Simulated {len(det)} detections in {time.perf_counter() - t0:.2f} s; "
          f"wrote {', '.join(str(p) for p in paths)}.\n")
    print("## Transits of the focal plane\n")
    print(_markdown_transits(find_transits(det)))
    print("## Detections per channel and planet\n")
    planets = [p for p in m.planets]
    counts = Counter(zip(det["channel_ghz"].tolist(), det["planet"].tolist()))
    channels = sorted({c for c, _ in counts})
    print("| channel (GHz) | " + " | ".join(planets) + " | total |")
    print("|---:|" + "---:|" * (len(planets) + 1))
    for c in channels:
        row = [counts.get((c, p), 0) for p in planets]
        print(f"| {c} | " + " | ".join(str(v) for v in row) + f" | {sum(row)} |")
    print()
    run = _reproduce_lsq(config, sim, args)
    if report is not None:
        from planck_bayes.studies.figures import bias_by_channel

        print("\n## Cross-scan bias against beam size (least squares)\n")
        with _executor(args) as ex:  # the paper's method is Tables 3-5's Monte Carlo
            rows = bias_by_channel(config, realisations=args.realisations,
                                   paper_method=run.pop("mcs")[m.strategy], executor=ex,
                                   max_workers=args.workers, progress=not args.no_progress)
        print(_bias_markdown(rows))
        report.add_run(sim=sim, bias_rows=rows, tau_factor=config.sampling.tau_factor, **run)
    return 0


def _reproduce_lsq(config, sim, args) -> dict:
    from planck_bayes.lsq.method import solve
    from planck_bayes.detections.observations import Observations
    from planck_bayes.units import ARCSEC

    print("## Least-squares solution of this mission (the paper's method)\n")
    res = solve(Observations.from_simulation(sim))
    truth = sim.truth.calibration
    print(f"Converged: {res.converged} after {res.n_iterations} iterations.\n")
    print("| parameter | truth (arcsec) | estimate (arcsec) | formal error (arcsec) |")
    print("|---|---:|---:|---:|")
    for n in res.names:
        print(f"| {n} | {getattr(truth, n) / ARCSEC:.3f} | {res.estimate(n) / ARCSEC:.3f} "
              f"| {res.errors[n] / ARCSEC:.3f} |")
    print("\n## The paper's Tables 2-5 beside ours\n")
    _, text, mcs = _tables_text(config, args)
    print(text)
    return dict(lsq=res, mcs=mcs, **_reproduce_bayes(sim, args))


def _reproduce_bayes(sim, args) -> dict:
    print("## Posterior of this mission (emcee)\n")
    args.detectors = getattr(args, "detectors", "")
    args.independent = False
    args.fixed_diameter = False
    args.chains_dir = args.output_dir
    args.sampler_seed = None
    t0 = time.perf_counter()
    out = _sample(sim, args, "reproduce")
    print(f"{len(out.result.chain)} steps x {out.result.chain.shape[1]} walkers in "
          f"{time.perf_counter() - t0:.0f} s, converged: {out.result.converged}, "
          f"min ESS {out.result.ess.min():.0f}; wrote "
          f"{out.h5_path} and {out.nc_path}.\n")
    print(_summary_markdown(out.summary()))
    print("## Posterior against least squares and the paper\n")
    with _executor(args) as ex:
        rows = posterior_against_lsq(out.nc_path, realisations=args.realisations,
                                     workers=args.workers, progress=not args.no_progress,
                                     executor=ex)
    print(_compare_markdown(rows))
    corner_png, trace_png = _write_corner_and_trace(out.nc_path)
    print(f"Corner plot: {corner_png}; traces: {trace_png}.")
    return dict(posterior=out, corner_png=corner_png, trace_png=trace_png)
