"""The ``planck-bayes`` command line: a thin layer over the package.

Bad input -- a bad option, file or value -- gives one line on standard
error naming the field and the value, and exit status 2; no traceback,
and no half-written output file.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import re
import signal
import sys
import threading
import time
import warnings
from collections import Counter
from contextlib import contextmanager, redirect_stdout
from pathlib import Path

import numpy as np

from planck_bayes import __version__
from planck_bayes._io import atomic_path, check_writable, companion
from planck_bayes._threads import fixed_blas_threads
from planck_bayes.mission.config import Config, load_config
from planck_bayes.errors import InputError, PlanckBayesError

__all__ = ["main", "build_parser"]


def _add_mission_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("mission (override the configuration file)")
    g.add_argument("--config", metavar="FILE", help="TOML configuration (default: built in)")
    g.add_argument("--start", metavar="DATE", help="UTC date of ring 0, e.g. 2008-07-01")
    g.add_argument("--rings", type=int, metavar="N", help="number of rings (one per hour)")
    g.add_argument("--strategy", choices=("sinusoidal", "precessional"), help="scanning law")
    g.add_argument("--seed", type=int, metavar="N", help="random seed")


def _config_from(args) -> Config:
    config = load_config(args.config)
    return config.override(
        mission__start=args.start, mission__n_rings=args.rings,
        mission__strategy=args.strategy, seed=args.seed,
    )


#: The package's logger: ``-q`` keeps its warnings, the default adds its
#: information ("wrote FILE"), ``-v`` its steps (debug).
log = logging.getLogger("planck_bayes")


def _say(text: str) -> None:
    """A line of information on standard error (silenced by ``-q``)."""
    logging.getLogger("planck_bayes.cli").info(text)


class _StderrHandler(logging.Handler):
    """Log records as lines on the standard error of the moment (so that a
    test's capture, or a redirected stream, gets them): information as it
    is, steps behind ``planck-bayes: debug:``."""

    def emit(self, record):
        try:
            text = record.getMessage()
            if record.levelno < logging.INFO:
                text = f"planck-bayes: debug: {text}"
            elif record.levelno >= logging.WARNING:
                text = f"planck-bayes: warning: {text}"
            print(text, file=sys.stderr)
        except Exception:  # a logging failure must not end the command
            self.handleError(record)


@contextmanager
def _loudness(args):
    """The package's log level from ``-v`` / ``-q`` for one command; ``-q``
    also turns the progress bars off."""
    level = (logging.WARNING if args.quiet else logging.DEBUG if args.verbose
             else logging.INFO)
    if args.quiet and hasattr(args, "no_progress"):
        args.no_progress = True
    handler = _StderrHandler()
    before = log.level, log.propagate
    log.addHandler(handler)
    log.setLevel(level)
    log.propagate = False
    try:
        yield
    finally:
        log.removeHandler(handler)
        log.setLevel(before[0])
        log.propagate = before[1]


#: Exit status of ``sample --strict`` / ``compare --loo --strict`` when a chain
#: has not converged by ``--max-steps`` (1 is validate's "calibration failed",
#: 2 bad input, 130 and 143 interrupted).
EXIT_NOT_CONVERGED = 3

#: Where ``--json -`` writes: standard output as it was when the command
#: started (its Markdown then goes to standard error, :func:`main`).
_json_stdout = None


def _write_text_atomic(path: str, text: str) -> None:
    if path == "-":
        (_json_stdout or sys.stdout).write(text)
        return
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def _write_png(fig, path, *, dpi) -> Path:
    with atomic_path(path, ".png") as tmp:
        fig.savefig(tmp, dpi=dpi, format="png")
    return Path(path)


def _corner_paths(nc_path, corner_png=None):
    """RUN_corner.png and RUN_trace.png beside RUN.nc; or ``corner_png``
    and its companion (:func:`planck_bayes._io.companion`): ``-o c.png``
    gives c.png and c.trace.png."""
    nc = Path(nc_path)
    if corner_png:
        return Path(corner_png), companion(corner_png, "trace", ".png")
    return nc.with_name(nc.stem + "_corner.png"), nc.with_name(nc.stem + "_trace.png")


def _write_corner_and_trace(nc_path, corner_png=None):
    """The corner and trace plots of RUN.nc (names: :func:`_corner_paths`)."""
    from planck_bayes.bayes.inference import load_netcdf
    from planck_bayes.bayes.plots import corner_plot, trace_plot

    idata = load_netcdf(nc_path)
    corner_path, trace_path = _corner_paths(nc_path, corner_png)
    c = _write_png(corner_plot(idata), corner_path, dpi=110)
    t = _write_png(trace_plot(idata), trace_path, dpi=110)
    return c, t


def _markdown_transits(transits) -> str:
    if not transits:
        return ("No planet crosses the focal plane during this mission: there is nothing to "
                "calibrate from (a longer mission, or another start, has transits).\n")
    lines = [
        "| planet | start | end | first ring | last ring | rings | detections |",
        "|---|---|---|---:|---:|---:|---:|",
    ]
    for t in transits:
        lines.append(
            f"| {t['planet']} | {t['start']} | {t['end']} | {t['first_ring']} | "
            f"{t['last_ring']} | {t['n_rings']} | {t['n_detections']} |"
        )
    return "\n".join(lines) + "\n"


def _simulate_output(args) -> str:
    """``-o``, or with ``--tod DIR`` and no ``-o``, ``DIR/simulation.ecsv``."""
    if args.output is not None:
        return args.output
    if getattr(args, "tod", None):
        return str(Path(args.tod) / "simulation.ecsv")
    return "chains/simulation.ecsv"


def _check_tod_directory(directory) -> None:
    """``--tod DIR`` must not hold the files of an earlier run: detect would read them too."""
    old = sorted(Path(directory).glob("tod_*.h5")) if Path(directory).is_dir() else []
    if old:
        raise InputError("--tod", str(directory),
                         f"already holds {len(old)} TOD file(s) ({old[0].name} ...) of an earlier run: "
                         f"remove them or give another directory")


def _cmd_simulate(args) -> int:
    from planck_bayes.simulation.simulator import prepare, simulate

    config = _config_from(args)
    if args.tod:
        from planck_bayes.tod.simulate import check_tod_config

        check_tod_config(config)  # before any work or file
        _check_tod_directory(args.tod)
    t0 = time.perf_counter()
    prepared = prepare(config)
    sim = simulate(config, prepared=prepared)
    paths = sim.write(_simulate_output(args))
    _say(f"simulated {len(sim.detections)} detections on {len(set(sim.detections['ring']))} rings "
         f"in {time.perf_counter() - t0:.2f} s (seed {config.seed})")
    if args.tod:
        paths += _simulate_tod(config, prepared, sim, args)
    for p in paths:
        _say(f"wrote {p}")
    return 0


def _simulate_tod(config, prepared, sim, args) -> list:
    """``simulate --tod DIR``: the time streams of the mission, one file per transit."""
    from planck_bayes.tod.simulate import plan_tod, stretches, write_stretch

    t0 = time.perf_counter()
    plan = plan_tod(config, prepared=prepared, simulation=sim)
    groups = stretches(plan)
    bar = None
    if not args.no_progress and groups:
        from tqdm.auto import tqdm

        bar = tqdm(total=sum(len(g) for g in groups), desc="simulate --tod", unit="ring", leave=False)
    try:
        paths = [write_stretch(plan, rings, Path(args.tod) / f"tod_{k:04d}.h5",
                               progress=None if bar is None else bar.update)
                 for k, rings in enumerate(groups)]
    finally:
        if bar is not None:
            bar.close()
    _say(f"simulated the time streams of {sum(len(g) for g in groups)} rings in {len(paths)} "
         f"file(s) in {time.perf_counter() - t0:.2f} s")
    if not paths:
        _say("no planet crosses the focal plane during this mission: no TOD file written")
    return paths


def _stated_time_scale(args):
    """The time scale for files that do not state theirs: --time-scale, else
    [tod] time_scale when the configuration file sets it; None when neither
    does (the default is never taken as stated)."""
    if args.time_scale:
        return args.time_scale
    if args.config:
        import tomllib

        try:
            with open(args.config, "rb") as fh:
                data = tomllib.load(fh)
        except (OSError, tomllib.TOMLDecodeError, UnicodeDecodeError):
            return None  # load_config has already read it, or will say what is wrong
        tod = data.get("tod")
        if isinstance(tod, dict) and "time_scale" in tod:
            return str(tod["time_scale"])
    return None


def _cmd_detect(args) -> int:
    from contextlib import ExitStack

    from planck_bayes.tod.detect import detect, write_detections
    from planck_bayes.tod.sources import kind_of, open_source

    config = _config_from(args)
    scale = _stated_time_scale(args)
    t0 = time.perf_counter()
    with ExitStack() as stack:
        sources = []
        for path in args.tod:
            given = args.time_scale if kind_of(path) == "planck_bayes" else scale
            sources.append(stack.enter_context(open_source(path, time_scale=given)))
        progress = None
        if not args.no_progress and sys.stderr.isatty():
            from tqdm.auto import tqdm

            def progress(iterable, total, desc):
                return tqdm(iterable, total=total, desc=desc, unit="ring", leave=False)

        result = detect(sources, config, progress=progress, mission_clock=not args.data_clock)
        paths = write_detections(result, args.output,
                                 meta={"sources": [Path(p).name for p in args.tod],
                                       "time_scale": [s.epoch.scale for s in sources]})
    c = result.counts
    print(f"detected {len(result.detections)} crossings of {c['candidates']} predicted on "
          f"{len(set(result.detections['ring']))} rings in {time.perf_counter() - t0:.2f} s "
          f"(dropped: {c['confused']} confused with a brighter planet, "
          f"{c['empty']} with no samples, {c['no_baseline']} without a baseline, "
          f"{c['not_converged']} not converged, {c['below_snr']} below SNR "
          f"{config.noise.snr_min:g})", file=sys.stderr)
    for p in paths:
        print(f"wrote {p}", file=sys.stderr)
    return 0


def _cmd_transits(args) -> int:
    from planck_bayes.detections.transits import find_transits
    from planck_bayes.simulation.simulator import simulate

    config = _config_from(args)
    transits = find_transits(simulate(config).detections)
    if args.json:
        _write_text_atomic(args.json, json.dumps(transits, indent=2) + "\n")
        if args.json != "-":
            _say(f"wrote {args.json}")
    else:
        sys.stdout.write(_markdown_transits(transits))
    return 0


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
        from planck_bayes.lsq.figures import bias_by_channel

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
        rows = _compare_rows(out.nc_path, args.realisations, args.workers, not args.no_progress,
                             executor=ex)
    print(_compare_markdown(rows))
    corner_png, trace_png = _write_corner_and_trace(out.nc_path)
    print(f"Corner plot: {corner_png}; traces: {trace_png}.")
    return dict(posterior=out, corner_png=corner_png, trace_png=trace_png)


def _mc_options(p: argparse.ArgumentParser, default_r: int) -> None:
    p.add_argument("--realisations", type=int, default=default_r, metavar="R",
                   help=f"Monte Carlo noise realisations (default {default_r})")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="worker processes, at least 1 (default: all cores)")
    p.add_argument("--scheduler", metavar="ADDRESS", default=None,
                   help="run the realisations on a dask.distributed scheduler, e.g. "
                        "tcp://host:8786 (instead of local worker processes)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _executor(args):
    """The dask.distributed executor of ``--scheduler``, or None (a local
    process pool of ``--workers``); a context manager."""
    from contextlib import nullcontext

    from planck_bayes._executors import open_executor

    if getattr(args, "scheduler", None):
        return open_executor(scheduler=args.scheduler)
    return nullcontext(None)


def _check_realisations(r: int) -> None:
    if r < 2:
        raise InputError("--realisations", r, "must be at least 2")


def _tables_text(config, args):
    from planck_bayes.lsq.tables import run_tables, table_missions, to_markdown

    _check_realisations(args.realisations)
    t0 = time.perf_counter()
    with _executor(args) as ex:
        cells, mcs = run_tables(config, realisations=args.realisations, max_workers=args.workers,
                                executor=ex, progress=not args.no_progress)
    note = (f"{args.realisations} realisations per Monte Carlo, seed {config.seed}; "
            f"{time.perf_counter() - t0:.0f} s.")
    return cells, to_markdown(cells, realisations={k: note for k in (2, 3, 4, 5)},
                              missions=table_missions(config)), mcs


def _cmd_tables(args) -> int:
    config = _config_from(args)
    cells, text, _ = _tables_text(config, args)
    sys.stdout.write(text)
    if args.json:
        _write_text_atomic(args.json, json.dumps(cells, indent=2) + "\n")
        if args.json != "-":
            _say(f"wrote {args.json}")
    return 0


def _bias_markdown(rows) -> str:
    lines = ["| channel (GHz) | mean FWHM (arcmin) | cross-scan bias, paper's method (arcsec) "
             "| with diameter correction (arcsec) | scan bias, paper's method (arcsec) "
             "| paper (arcsec, magnitude) |", "|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        paper = "" if r["paper_arcsec"] is None else f"{r['paper_arcsec']:.2f}"
        lines.append(
            f"| {r['channel_ghz']} | {r['fwhm_arcmin']:.2f} | {r['dy_bias_paper_method']:+.3f} "
            f"+- {r['dy_bias_paper_method_err']:.3f} | {r['dy_bias_diameter_corrected']:+.3f} "
            f"+- {r['dy_bias_diameter_corrected_err']:.3f} | {r['dx_bias_paper_method']:+.3f} "
            f"+- {r['dx_bias_paper_method_err']:.3f} | {paper} |")
    return "\n".join(lines) + "\n"


def _cmd_bias(args) -> int:
    from planck_bayes.lsq.figures import bias_by_channel, plot_bias

    config = _config_from(args)
    _check_realisations(args.realisations)
    with _executor(args) as ex:
        rows = bias_by_channel(config, realisations=args.realisations, max_workers=args.workers,
                               executor=ex, progress=not args.no_progress)
    sys.stdout.write(_bias_markdown(rows))
    png = _write_png(plot_bias(rows), Path(args.output_dir) / "cross_scan_bias.png", dpi=120)
    _say(f"wrote {png}")
    if args.json:
        _write_text_atomic(args.json, json.dumps(rows, indent=2) + "\n")
    return 0


def _cmd_figures(args) -> int:
    from planck_bayes.lsq.figures import figure2_data, figure3_data, plot_figure2, plot_figure3

    config = _config_from(args)
    _check_realisations(args.realisations)
    out = Path(args.output_dir)
    with _executor(args) as ex:
        kw = dict(realisations=args.realisations, max_workers=args.workers, executor=ex,
                  progress=not args.no_progress)
        data2, data3 = figure2_data(config, **kw), figure3_data(config, **kw)
    p2 = _write_png(plot_figure2(data2), out / "figure2.png", dpi=120)
    _say(f"wrote {p2}")
    p3 = _write_png(plot_figure3(data3), out / "figure3.png", dpi=120)
    _say(f"wrote {p3}")
    return 0


def _cmd_validate(args) -> int:
    from planck_bayes._executors import open_executor
    from planck_bayes.bayes import sbc
    from planck_bayes.bayes.sbc_plots import ecdf_plot, rank_histogram_plot
    from planck_bayes.bayes.validate import DEFAULT_DETECTORS, ValidationOptions
    from planck_bayes.bayes.validation_run import (RecordFileWarning, run_validation,
                                                   summary_markdown)

    config = _config_from(args).override(validation__n_draws=args.draws)
    detectors = _detector_list(args.detectors) if args.detectors is not None else DEFAULT_DETECTORS
    options = ValidationOptions(method=args.method, detectors=detectors,
                                focal_plane=args.focal_plane, inflate=args.inflate,
                                ring_errors=not args.independent)
    options.check(config)
    _check_realisations(args.realisations)
    out = Path(args.output_dir)
    t0 = time.perf_counter()
    # the executor first: an unreachable scheduler is refused before the directory is made
    with (open_executor(workers=args.workers, scheduler=args.scheduler) as ex,
          _validation_lock(out), _warnings_in_one_line(RecordFileWarning)):
        summary, records = run_validation(config, options, args.realisations, output_dir=out,
                                          executor=ex, progress=not args.no_progress)
        elapsed = time.perf_counter() - t0
        title = (f"{options.method}, focal plane {options.focal_plane}"
                 + (f", sd inflated by {options.inflate:g}" if options.inflate != 1 else "")
                 + (", detections independent" if not options.ring_errors else ""))
        text = summary_markdown(summary, title=title)
        _write_text_atomic(str(out / "summary.md"), text)
        _write_text_atomic(str(out / "summary.json"), json.dumps(summary, indent=2) + "\n")
        names = [r["parameter"] for r in summary["rows"]]
        counts, probs = np.array(summary["counts"]), np.array(summary["probs"])
        band = sbc.binomial_band(summary["realisations"], probs, 0.99)
        _write_png(rank_histogram_plot(counts, probs, names, band=band,
                                       title=f"rank histograms, {title}: {len(records)} "
                                             "realisations, binomial 99 % band"),
                   out / "rank_histograms.png", dpi=90)
        ranks = np.array([r["rank"] for r in records])
        grid, diff = sbc.ecdf_difference(ranks, summary["n_draws"])
        eband = sbc.ecdf_band(len(records), summary["n_draws"], level=0.99)
        _write_png(ecdf_plot(grid, diff, names, band=eband,
                             title=f"ECDF difference, {title}: simultaneous 99 % band"),
                   out / "ecdf.png", dpi=90)
        sys.stdout.write(text)
        _say(f"{len(records)} realisations in {out}/ ({elapsed:.0f} s for this run); wrote "
             "summary.md, summary.json, rank_histograms.png, ecdf.png")
    return 0 if summary["passed"] else 1


#: what ``forecast`` writes in its output directory (the JSON unless --json)
_FORECAST_OUTPUTS = ("forecast_sd.png", "forecast_gaps.png", "forecast.json")

#: what ``validate`` writes in its output directory
_VALIDATION_OUTPUTS = ("realisations.jsonl", "summary.md", "summary.json", "rank_histograms.png",
                       "ecdf.png")


@contextmanager
def _validation_lock(out):
    """One validation per output directory: the lock ``OUT/.validate.lock``
    (refused while another live process holds it, taken over from a dead
    one), and the temporaries a killed run left removed."""
    from planck_bayes._io import remove_stale_temporaries, run_lock

    with run_lock(out, "validate", "--output-dir", value=str(out),
                  instead="choose another --output-dir"):
        for name in _VALIDATION_OUTPUTS:
            remove_stale_temporaries(Path(out) / name)
        yield


@contextmanager
def _warnings_in_one_line(category):
    """Warnings of ``category`` printed, as they are issued, as one line
    ``planck-bayes: warning: ...`` on standard error; others as before."""
    with warnings.catch_warnings():
        warnings.simplefilter("always", category)
        shown = warnings.showwarning

        def show(message, cat, filename, lineno, file=None, line=None):
            if issubclass(cat, category):
                print(f"planck-bayes: warning: {message}", file=sys.stderr)
            else:
                shown(message, cat, filename, lineno, file, line)

        warnings.showwarning = show
        yield


def _summary_markdown(rows) -> str:
    has_truth = any("truth" in r for r in rows)
    head = ("| parameter | mean | sd | 68% HDI | ESS bulk | ESS tail | R-hat | tau (steps) |"
            + (" truth |" if has_truth else ""))
    lines = [head, "|---|" + "---:|" * (7 + has_truth)]
    for r in rows:
        tau = "" if r["tau"] is None else f"{r['tau']:.0f}"
        line = (f"| {r['parameter']} | {r['mean']:.4f} | {r['sd']:.4f} | "
                f"[{r['hdi_low']:.4f}, {r['hdi_high']:.4f}] | {r['ess_bulk']:.0f} | "
                f"{r['ess_tail']:.0f} | {r['r_hat']:.3f} | {tau} |")
        if has_truth:
            line += f" {r['truth']:.4f} |" if "truth" in r else " |"
        lines.append(line)
    return "All in arcsec.\n\n" + "\n".join(lines) + "\n"


def _detector_list(text):
    if not text:
        return ()
    return tuple(d.strip() for d in text.split(",") if d.strip())


def _sample(sim, args, run, config=None):
    import warnings as _w

    from planck_bayes.bayes.job import sample_posterior
    from planck_bayes.bayes.sampling import ConvergenceWarning

    with _run_lock(args.chains_dir, run), _w.catch_warnings(record=True) as caught:
        _w.simplefilter("always", ConvergenceWarning)
        _w.simplefilter("always", UserWarning)
        out = sample_posterior(sim, run=run, chains_dir=args.chains_dir,
                               detectors=_detector_list(args.detectors),
                               ring_errors=not args.independent,
                               model_diameter=not args.fixed_diameter, config=config,
                               seed=args.sampler_seed, progress=not args.no_progress,
                               max_steps=args.max_steps,
                               marginalise_offsets=getattr(args, "marginalise_offsets", False),
                               beams=getattr(args, "beams", "auto"),
                               misfit="warn" if getattr(args, "accept_misfit", False) else "refuse")
    said = set()
    for w in caught:  # each once; arviz's own notices of a short chain left to the summary
        text = str(w.message)
        from_arviz = "arviz" in text.lower() or f"{os.sep}arviz{os.sep}" in str(w.filename)
        if issubclass(w.category, UserWarning) and not from_arviz and text not in said:
            said.add(text)
            print(f"planck-bayes: warning: {text}", file=sys.stderr)
    return out


def _run_lock(chains_dir, run):
    """One run name, one run: the lock of ``chains_dir/RUN`` (refused while
    another live process holds it), and the temporaries a killed run left
    removed; the directory, when this run made it and leaves it empty
    (it failed before writing), removed too."""
    from planck_bayes._io import remove_stale_temporaries, run_lock

    @contextmanager
    def held():
        made = not Path(chains_dir).exists()
        try:
            with run_lock(chains_dir, run):
                for suffix in (".nc", ".h5"):
                    remove_stale_temporaries(Path(chains_dir) / f"{run}{suffix}")
                yield
        finally:  # a run that failed before writing leaves no empty directory it made
            if made and Path(chains_dir).is_dir() and not any(Path(chains_dir).iterdir()):
                Path(chains_dir).rmdir()

    return held()


def _read_detections(args):
    """``sample``'s DETECTIONS by suffix: the simulator's ECSV (with its ring
    table and truth beside it; --config's [priors] and [sampling] over
    them), or a CSV detection list (planck_bayes/detections/csv.py) of the
    mission in --config, its ring table from the config's [attitude] table
    and no truth. Returns ``(Simulation, config or None)``."""
    from planck_bayes.simulation.storage import Simulation, read_simulation

    if Path(args.detections).suffix.lower() != ".csv":
        return read_simulation(args.detections), (load_config(args.config) if args.config else None)
    if not args.config:
        raise InputError("--config", None, f"required with a CSV detection list "
                         f"({args.detections}): the TOML of its mission, with an [attitude] file")
    from planck_bayes.detections.csv import read_detections_csv
    from planck_bayes.mission.attitude import read_attitude
    from planck_bayes.mission.focalplane_io import focal_plane_of

    config = load_config(args.config)
    if not config.attitude.file:
        raise InputError(f"{args.config}: attitude.file", "", "required with a CSV detection "
                         "list: its ring epochs and spin axes come from the attitude table")
    rings = read_attitude(config.attitude.file,
                          time_scale=config.attitude.time_scale).ring_table().to_table()
    det = read_detections_csv(args.detections, focal_plane=focal_plane_of(config), rings=rings)
    return Simulation(detections=det, rings=rings, truth=None, config=config), config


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


def _convergence_status(args, results) -> int:
    """0, or with ``--strict`` :data:`EXIT_NOT_CONVERGED` and one line naming
    the runs whose chains did not converge."""
    late = [f"{run} ({len(res.chain)} steps)" for run, res in results.items() if not res.converged]
    if not late or not getattr(args, "strict", False):
        return 0
    print(f"planck-bayes: not converged (--strict): {', '.join(late)}; the chains are kept, "
          "a rerun with a larger --max-steps extends them", file=sys.stderr)
    return EXIT_NOT_CONVERGED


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


def _compare_rows(nc_path, realisations, workers, progress, executor=None):
    from planck_bayes.bayes.inference import load_netcdf
    from planck_bayes.lsq.montecarlo import NAMES, run_monte_carlo
    from planck_bayes.lsq.tables import PAPER_TABLE3

    idata = load_netcdf(nc_path, require=("config", "lsq_covariance_arcsec2"))
    rows_post = {r["parameter"]: r for r in __import__("planck_bayes.bayes.inference", fromlist=["summary"]).summary(idata)}
    attrs = idata.posterior.attrs
    config = Config.from_dict(json.loads(attrs["config"]))
    cov = np.array(json.loads(attrs["lsq_covariance_arcsec2"]))
    mc = run_monte_carlo(config, realisations=realisations, max_workers=workers,
                         executor=executor, single_transit=False, progress=progress,
                         description="least-squares Monte Carlo")
    from planck_bayes.units import ARCSEC

    strategy = config.mission.strategy
    rows = []
    for k, name in enumerate(NAMES):
        rows.append({
            "parameter": name,
            "posterior_sd": rows_post[name]["sd"],
            "lsq_formal_error": float(np.sqrt(cov[k, k])),
            "lsq_mc_dispersion": float(mc.theta[:, k].std(ddof=1) / ARCSEC),
            "paper": PAPER_TABLE3[name][strategy],
        })
    return rows


def _compare_markdown(rows) -> str:
    lines = ["| parameter | posterior sd | LSQ formal error | LSQ MC dispersion | paper (Table 3) |",
             "|---|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['parameter']} | {r['posterior_sd']:.3f} | {r['lsq_formal_error']:.3f} "
                     f"| {r['lsq_mc_dispersion']:.3f} | {r['paper']:.2f} |")
    return "All in arcsec.\n\n" + "\n".join(lines) + "\n"


_LOO_MODELS = (("full", "", False, False), ("independent", "_independent", True, False),
               ("fixed_diameter", "_fixed_diameter", False, True))
"""``compare --loo``'s models: name, run-name suffix, --independent, --fixed-diameter."""


def _compare_loo(args):
    """The full model against ``--independent`` and ``--fixed-diameter`` by
    PSIS-LOO over rings: each sampled (or resumed from its chain file), then
    ``az.compare``; returns its table as rows, and each run's sampling
    result by run name."""
    from planck_bayes.bayes.inference import compare_loo
    from planck_bayes.simulation.storage import read_simulation

    if not Path(args.run_nc).exists():
        raise InputError("DETECTIONS", args.run_nc, "file not found")
    if args.run_nc.endswith(".nc"):
        raise InputError("DETECTIONS", args.run_nc,
                         "with --loo give the detection list (ECSV), not a RUN.nc")
    sim = read_simulation(args.run_nc)
    config = load_config(args.config) if args.config else None
    run = args.run or Path(args.run_nc).stem
    models = {}
    results = {}
    for name, suffix, independent, fixed in _LOO_MODELS:
        opts = argparse.Namespace(**vars(args))
        opts.independent, opts.fixed_diameter = independent, fixed
        out = _sample(sim, opts, run + suffix, config)
        _say(f"{name}: {len(out.result.chain)} steps, converged: {out.result.converged}; "
             f"wrote {out.nc_path}")
        models[name] = out.idata
        results[run + suffix] = out.result
    table = compare_loo(models, leave_out=args.leave_out)
    rows = []
    for model, rec in table.iterrows():
        row = {"model": str(model)}
        for k, v in rec.items():
            row[str(k)] = bool(v) if isinstance(v, (bool, np.bool_)) else (
                int(v) if k == "rank" else str(v) if isinstance(v, str) else float(v))
        rows.append(row)
    return rows, results


def _loo_markdown(rows, leave_out="ring") -> str:
    lines = ["| model | rank | elpd_loo | p_loo | elpd_diff | weight | se | dse | warning |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---|"]
    for r in rows:
        lines.append(f"| {r['model']} | {r['rank']} | {r['elpd_loo']:.1f} | {r['p_loo']:.1f} | "
                     f"{r['elpd_diff']:.1f} | {r['weight']:.3f} | {r['se']:.1f} | {r['dse']:.1f} "
                     f"| {r['warning']} |")
    return (f"az.compare, PSIS-LOO over {leave_out}s (elpd in nat; docs/bayes.md: the pointwise "
            "log-likelihood).\n\n" + "\n".join(lines) + "\n")


def _cmd_compare_drift(args) -> int:
    """``compare DETECTIONS --drift MODELS``: the drift models ranked by evidence."""
    import dataclasses

    from planck_bayes.bayes.evidence import compare_drift_models
    from planck_bayes.model.drift import DRIFT_MODELS, DriftModel
    from planck_bayes.simulation.storage import read_simulation

    kinds = [v.strip() for v in args.drift.split(",") if v.strip()]
    for kind in kinds:
        if kind not in DRIFT_MODELS:
            raise InputError("--drift", kind, f"unknown drift model; known: {', '.join(DRIFT_MODELS)}")
    if not kinds:
        raise InputError("--drift", args.drift, "no drift model")
    sim = read_simulation(args.run_nc)
    config = load_config(args.config) if args.config else sim.config
    models = {}
    for kind in kinds:
        try:
            models[kind] = DriftModel.from_config(dataclasses.replace(config.drift, model=kind),
                                                  sim.config.mission,
                                                  mission_days=dataclasses.replace(
                                                      sim.config, drift=dataclasses.replace(
                                                          config.drift, model=kind)).drift_span_days)
        except InputError as exc:  # the field of the TOML whose [drift] lacks what the model needs
            where = args.config or f"{args.run_nc}: config"
            raise InputError(f"{where}: {exc.field.split(': ')[-1]}", exc.value,
                             f"{exc.reason} (--drift {kind})") from None
    rows = compare_drift_models(sim, models, detectors=_detector_list(args.detectors),
                                config=config, beams=args.beams)
    print(f"# Drift models of {args.run_nc}, ranked by the Laplace evidence\n")
    print("log p(D|M) = log L(mode) + log prior(mode) + (k/2) log 2 pi + log det(Sigma) / 2, "
          "with the ring errors, the groups' amplitudes (flat prior, constant left out) and "
          "any beam nuisances marginalised (planck_bayes/bayes/evidence.py).\n")
    print("| rank | model | k | log evidence | delta | log L(mode) | log prior(mode) | Occam |")
    print("|---:|---|---:|---:|---:|---:|---:|---:|")
    for i, r in enumerate(rows, 1):
        if not np.isfinite(r["log_evidence"]):
            print(f"| {i} | {r['model']} | - | no mode: {r.get('error', '')} | | | | |")
            continue
        print(f"| {i} | {r['model']} | {r['k']} | {r['log_evidence']:.2f} | {r['delta']:.2f} "
              f"| {r['log_likelihood']:.2f} | {r['log_prior']:.2f} | {r['occam']:.2f} |")
    if args.json:
        _write_text_atomic(args.json, json.dumps(rows, indent=2) + "\n")
    return 0


def _cmd_compare(args) -> int:
    if args.drift is not None:
        return _cmd_compare_drift(args)
    if args.loo:
        rows, results = _compare_loo(args)
        sys.stdout.write(_loo_markdown(rows, args.leave_out))
        if args.json:
            _write_text_atomic(args.json, json.dumps(rows, indent=2) + "\n")
        return _convergence_status(args, results)
    if not Path(args.run_nc).exists():
        raise InputError("RUN.nc", args.run_nc, "file not found; run `planck-bayes sample` first")
    _check_realisations(args.realisations)
    with _executor(args) as ex:  # --scheduler: the Monte Carlo on dask
        rows = _compare_rows(args.run_nc, args.realisations, args.workers, not args.no_progress,
                             executor=ex)
    sys.stdout.write(_compare_markdown(rows))
    if args.json:
        _write_text_atomic(args.json, json.dumps(rows, indent=2) + "\n")
    return 0


def _forecast_axes(args, base: Config) -> dict:
    """The grid's axes from the forecast options (see ``planck-bayes forecast -h``)."""
    from planck_bayes.mission.ephemeris import PLANETS

    axes = {}
    if args.start_dates:
        axes["mission__start"] = _start_dates(args.start_dates)
    if args.lengths:
        axes["mission__n_rings"] = [_number("--lengths", v, int) for v in args.lengths.split(",")]
    if args.strategies:
        axes["mission__strategy"] = [v.strip() for v in args.strategies.split(",") if v.strip()]
    if args.planet_sets:
        sets = []
        for part in args.planet_sets.split(";"):
            names = [v.strip().lower() for v in part.split(",") if v.strip()]
            sets.append(list(PLANETS) if names == ["all"] else names)
        axes["mission__planets"] = sets
    for spec in args.vary or ():
        field, sep, values = spec.partition("=")
        section, dot, key = field.strip().partition(".")
        if not sep or not dot or not values.strip():
            raise InputError("--vary", spec, "must be SECTION.KEY=V1,V2,... e.g. "
                             "noise.star_tracker_arcsec=0.5,1,2")
        current = base.to_dict().get(section)
        if not isinstance(current, dict) or key not in current:
            raise InputError("--vary", field, "not a configuration field")
        kind = type(current[key])
        if kind not in (int, float, str, bool):
            raise InputError("--vary", field, "only a number or string field can be varied")
        axes[f"{section}__{key}"] = [v.strip() if kind is str else _number(f"--vary {field}", v, kind)
                                     for v in values.split(",")]
    for key, values in axes.items():
        if not values:
            raise InputError(f"--{key.split('__')[1]}", values, "no values")
    return axes


def _number(field, text, kind):
    try:
        value = float(str(text).strip())
    except ValueError:
        raise InputError(field, text, "not a number") from None
    if kind is int:
        if value != int(value):
            raise InputError(field, text, "must be an integer")
        return int(value)
    if kind is bool:
        raise InputError(field, text, "a true/false field cannot be varied")
    return value


def _start_dates(spec: str) -> list:
    """``FROM:TO:STEP_DAYS`` (inclusive) or a comma-separated list of dates."""
    import astropy.units as u

    from planck_bayes.mission.config import _parse_date

    if ":" not in spec:
        dates = [v.strip() for v in spec.split(",") if v.strip()]
        for d in dates:
            _parse_date("--start-dates", d)
        return dates
    parts = spec.split(":")
    if len(parts) != 3:
        raise InputError("--start-dates", spec, "must be FROM:TO:STEP_DAYS or DATE,DATE,...")
    first, last = (_parse_date("--start-dates", v) for v in parts[:2])
    step = _number("--start-dates", parts[2], float)
    if not step > 0:
        raise InputError("--start-dates", spec, "the step (days) must be positive")
    if last < first:
        raise InputError("--start-dates", spec, "TO is before FROM")
    n = int(np.floor((last - first).to_value(u.day) / step + 1e-9)) + 1
    if n > 2000:
        raise InputError("--start-dates", spec, f"{n} start dates; at most 2000")
    return [(first + k * step * u.day).iso[:10] if step == int(step) else
            (first + k * step * u.day).isot[:19] for k in range(n)]


def _forecast_markdown(points, *, lsq, detectors) -> str:
    from planck_bayes.bayes.posterior import GLOBAL_NAMES

    varied = [k for k in points[0].overrides]
    cols = [k.split("__")[1] for k in varied]
    lines = ["## Expected posterior sd (arcsec), Fisher information at the truth\n",
             "| " + " | ".join(cols + ["detections", "longest gap (d, where)"] + list(points[0].names))
             + " |", "|" + "---|" * len(cols) + "---:|---|" + "---:|" * len(points[0].names)]

    def cells(p):
        return [(",".join(map(str, v)) if isinstance(v, (tuple, list)) else str(v))
                for v in p.overrides.values()]

    for p in points:
        lines.append("| " + " | ".join(cells(p) + [str(p.n_detections),
                     f"{p.longest_gap_days:.0f} ({p.longest_gap_at})"]
                     + [f"{v:.4f}" for v in p.sd]) + " |")
    if lsq:
        lines += ["", "## Least squares' formal errors (arcsec), same detections\n",
                  "| " + " | ".join(cols + list(GLOBAL_NAMES)) + " |",
                  "|" + "---|" * len(cols) + "---:|" * 6]
        for p in points:
            lines.append("| " + " | ".join(cells(p) + [f"{v:.4f}" for v in p.lsq_sd]) + " |")
    if detectors:
        lines += ["", "## Detector offsets: expected sd (arcsec)\n",
                  "| " + " | ".join(cols + ["focal plane", "detector", "dx", "dy"]) + " |",
                  "|" + "---|" * (len(cols) + 2) + "---:|---:|"]
        for p in points:
            for mode, v in p.offsets.items():
                for d in detectors:
                    lines.append("| " + " | ".join(cells(p) + [mode, d, f"{v['dx_sd'][d]:.4f}",
                                                               f"{v['dy_sd'][d]:.4f}"]) + " |")
    lines += ["", "## Transit calendar\n"]
    for p in points:
        head = ", ".join(cells(p)) or p.config.mission.start
        cal = "; ".join(f"{t['planet']} {t['start']}..{t['end']}" for t in p.transits)
        lines.append(f"- {head}: {cal}")
    return "\n".join(lines) + "\n"


def _cmd_forecast(args) -> int:
    from planck_bayes.bayes.forecast import Grid, forecast
    from planck_bayes.bayes.forecast_plots import plot_gaps, plot_sd_vs_start

    base = _config_from(args)
    detectors = _detector_list(args.detectors)
    modes = ("fixed", "free") if args.focal_plane == "both" else (args.focal_plane,)
    grid = Grid(base, _forecast_axes(args, base))
    t0 = time.perf_counter()
    points = forecast(grid, detectors=detectors, focal_plane_modes=modes, lsq=not args.no_lsq,
                      ring_errors=not args.independent, model_diameter=not args.fixed_diameter)
    elapsed = time.perf_counter() - t0
    m = base.mission
    print(f"# planck-bayes {__version__}: forecast\n")
    print(f"{len(points)} missions ({m.strategy} scanning, {m.n_rings} rings from {m.start} "
          f"unless varied), the posterior of `planck-bayes sample`"
          f"{' with independent detections' if args.independent else ''}; {elapsed:.1f} s.\n")
    sys.stdout.write(_forecast_markdown(points, lsq=not args.no_lsq, detectors=detectors))
    out = Path(args.output_dir)
    for name, fig in ((_FORECAST_OUTPUTS[0], plot_sd_vs_start(points)),
                      (_FORECAST_OUTPUTS[1], plot_gaps(points))):
        _say(f"wrote {_write_png(fig, out / name, dpi=110)}")
    rows = [p.to_dict() for p in points]
    json_path = args.json or str(out / _FORECAST_OUTPUTS[2])
    _write_text_atomic(json_path, json.dumps(rows, indent=2) + "\n")
    if json_path != "-":
        _say(f"wrote {json_path}")
    return 0


def _sampler_options(p):
    p.add_argument("--detectors", metavar="LIST", default="",
                   help="comma-separated detectors whose offsets are sampled, or 'all' "
                        "(default none)")
    p.add_argument("--marginalise-offsets", action="store_true",
                   help="sample the globals with the offsets marginalised analytically, then "
                        "draw the offsets from their conditional (for many detectors)")
    p.add_argument("--independent", action="store_true",
                   help="treat detections as independent (no ring errors): for the honesty test")
    p.add_argument("--fixed-diameter", action="store_true",
                   help="hold each planet's disc at its transit mean (reproduces the LSQ bias)")
    p.add_argument("--beams", choices=("auto", "circular", "extended"), default="auto",
                   help="circular: beams exactly the table's circular Gaussians (the paper's "
                        "assumption); extended: the mission's [beams] with [priors.beams] as "
                        "nuisances; auto (default): extended when the mission's [beams] or "
                        "[priors.beams] is set")
    p.add_argument("--accept-misfit", action="store_true",
                   help="sample a fit whose chi-square per degree of freedom at the mode says it "
                        "does not describe the detections (a wrong mode or a wrong model), with a "
                        "warning, instead of refusing it")
    p.add_argument("--chains-dir", default="chains", metavar="DIR", help="default chains/")
    p.add_argument("--sampler-seed", type=int, default=None, metavar="N",
                   help="emcee seed (default: the configuration's seed)")
    p.add_argument("--max-steps", type=int, default=None, metavar="N",
                   help="hard cap of the chain (default: sampling.max_steps)")
    p.add_argument("--strict", action="store_true",
                   help=f"exit status {EXIT_NOT_CONVERGED} when the chain has not converged by "
                        "--max-steps (the chain and RUN.nc are kept: a rerun extends them)")


_MISSION_READS = ("  the TOML of --config (default: the built-in mission), then --start, --rings,\n"
                  "  --strategy and --seed over it")

_EPILOGS = {  # every command's help: what it reads, what it writes, an example
    "simulate": f"""\
reads:
{_MISSION_READS}.
writes:
  -o FILE (default chains/simulation.ecsv; .ecsv added if FILE has no suffix)
  and beside it its companions FILE's stem + .rings.ecsv and .truth.ecsv
  (-o out.txt: out.txt, out.rings.ecsv, out.truth.ecsv).
  With --tod DIR also the time streams DIR/tod_0000.h5, tod_0001.h5 ... (one
  file per transit of the focal plane; the layout and model: docs/tod.md),
  and, without -o, the detection list DIR/simulation.ecsv beside them.
example:
  planck-bayes simulate --start 2008-09-15 --rings 1500 -o chains/autumn.ecsv
  planck-bayes simulate --start 2008-09-20 --rings 300 --tod chains/tod""",
    "detect": f"""\
reads:
  TOD files (the package's HDF5 layout, each stating its time scale; or
  litebird_sim's, whose time scale comes from --time-scale or [tod]
  time_scale); the mission of --config (focal plane, boresight, planets,
  noise.snr_min, [tod] window_fwhm, [attitude] when the files hold no
  pointing periods), then --start, --rings, --strategy and --seed over it.
writes:
  -o FILE (default chains/detections.ecsv; CSV when FILE ends .csv) and
  beside it FILE's stem + .rings.ecsv, which `lsq` and `sample` read; a
  summary line on standard error.
example:
  planck-bayes detect chains/tod/tod_*.h5 --config mission.toml -o detections.ecsv""",
    "transits": f"""\
reads:
{_MISSION_READS}.
writes:
  a Markdown table on standard output; with --json FILE, a JSON array to FILE.
example:
  planck-bayes transits --start 2008-01-01 --rings 6000 --json transits.json""",
    "reproduce": f"""\
reads:
{_MISSION_READS}.
writes:
  a Markdown report on standard output; in --output-dir (default chains/):
  reproduce.ecsv, reproduce.rings.ecsv, reproduce.truth.ecsv, reproduce.h5,
  reproduce.nc, reproduce_corner.png, reproduce_trace.png; with --report DIR
  also DIR/report.html (self-contained), DIR/report.md and DIR/report_*.png.
  Every argument and output is checked before anything is written.
example:
  planck-bayes reproduce --rings 4000 --realisations 20 --output-dir chains/rep
  planck-bayes reproduce --report chains/report""",
    "tables": f"""\
reads:
{_MISSION_READS}. Tables 3-5 use that mission (--start, --rings) with
  both scanning laws; Table 2 always uses 6000 rings from 2008-01-01 (every
  planet's first transit) with --strategy's law. Each heading names its
  mission.
writes:
  the Markdown tables on standard output; with --json FILE, the cells as JSON.
example:
  planck-bayes tables --realisations 100 --json tables.json""",
    "figures": f"""\
reads:
{_MISSION_READS}.
writes:
  figure2.png and figure3.png in --output-dir (default chains/).
example:
  planck-bayes figures --realisations 50 --output-dir chains/figs""",
    "sample": """\
reads:
  DETECTIONS (ECSV from `simulate`, the mission's configuration in its
  metadata), the ring table and truth beside it (DETECTIONS' stem +
  .rings.ecsv, .truth.ecsv; the truth is optional); --config's [priors]
  and [sampling]; an existing CHAINS_DIR/RUN.h5 is resumed.
  Or a CSV detection list with --config (DETECTIONS ending in .csv; columns
  in docs/data.md): the mission is --config's, its ring table from the
  config's [attitude] file; the truth is unknown.
writes:
  in --chains-dir (default chains/): RUN.h5 (the emcee chain, resumable)
  and RUN.nc (arviz); the summary on standard output, and with --json FILE
  as JSON. RUN (--run, default DETECTIONS' stem) is a plain name; while a
  run holds it (lock file CHAINS_DIR/.RUN.lock) a second one is refused.
example:
  planck-bayes sample chains/autumn.ecsv --detectors 217-1 --max-steps 4000
  planck-bayes sample detections.csv --config mission.toml""",
    "lsq": """\
reads:
  DETECTIONS as `sample` reads it: the simulator's ECSV with its ring table
  (and truth) beside it, or a CSV detection list with --config (its
  mission, the ring table from its [attitude] file).
writes:
  the paper's least-squares solution (estimate and formal error of the six
  globals, beside the truth when known) on standard output; with --json
  FILE, the rows as JSON.
example:
  planck-bayes lsq chains/simulation.ecsv
  planck-bayes lsq detections.csv --config mission.toml --json lsq.json""",
    "corner": """\
reads:
  RUN.nc written by `sample`.
writes:
  RUN_corner.png and RUN_trace.png beside RUN.nc; with -o FILE, FILE and
  its companion FILE's stem + .trace.png (-o c.png: c.png, c.trace.png).
example:
  planck-bayes corner chains/autumn.nc -o autumn.png""",
    "compare": """\
reads:
  RUN.nc written by `sample` (its mission's configuration and least-squares
  covariance in its attributes); runs a least-squares Monte Carlo of that
  mission. With --loo DETECTIONS: that detection list (and its rings beside
  it), sampled (or resumed) three times: the full model, --independent and
  --fixed-diameter, as runs NAME, NAME_independent, NAME_fixed_diameter.
  With --drift MODELS: a detection list, each drift model fitted to it
  (breakpoints and knots from --config's [drift], default the file's).
writes:
  a Markdown table on standard output; with --json FILE, the rows as JSON.
  With --loo: chains/NAME*.h5 and .nc (--chains-dir), and az.compare's
  table (elpd_loo per ring, docs/bayes.md) on standard output. With --drift:
  the models' Laplace evidence, ranked, on standard output (--json FILE).
example:
  planck-bayes compare chains/autumn.nc --realisations 100 --json compare.json
  planck-bayes compare --loo chains/simulation.ecsv
  planck-bayes compare chains/simulation.ecsv --drift linear,piecewise --config examples/drift.toml""",
    "forecast": f"""\
reads:
{_MISSION_READS}; the grid options vary it.
writes:
  a Markdown report on standard output; forecast_sd.png, forecast_gaps.png
  and forecast.json (or --json FILE) in --output-dir (default chains/).
example:
  planck-bayes forecast --start-dates 2008-01-01:2008-12-31:30 --rings 4000""",
    "bias": f"""\
reads:
{_MISSION_READS}.
writes:
  a Markdown table on standard output; cross_scan_bias.png in --output-dir
  (default chains/); with --json FILE, the rows as JSON.
example:
  planck-bayes bias --realisations 100 --output-dir chains/bias""",
    "validate": f"""\
reads:
{_MISSION_READS}; the records already in --output-dir (a rerun resumes;
  a damaged line is refused, naming its number; a last line cut short by a
  kill is dropped, with a warning).
writes:
  in --output-dir (default chains/validate): realisations.jsonl (appended),
  summary.md, summary.json, rank_histograms.png, ecdf.png; the summary on
  standard output. Exit status 1 if the calibration fails. While a run
  holds the directory (lock file DIR/.validate.lock) a second one is refused.
example:
  planck-bayes validate --rings 1500 --method laplace --realisations 200""",
}


def _add_epilogs(sub) -> None:
    """Each subcommand's help ends with its :data:`_EPILOGS` entry."""
    for name, p in sub.choices.items():
        if name in _EPILOGS:
            p.epilog = _EPILOGS[name]
            p.formatter_class = argparse.RawDescriptionHelpFormatter


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="planck-bayes",
        description="Geometric calibration of a spinning CMB satellite from planet transits.",
    )
    parser.add_argument("--version", action="version", version=f"planck-bayes {__version__}")
    loud = parser.add_mutually_exclusive_group()
    loud.add_argument("-v", "--verbose", action="count", default=0,
                      help="also say each step (the mode search's routes, every checkpoint's tau)")
    loud.add_argument("-q", "--quiet", action="store_true",
                      help="errors and warnings only: no progress bars, no 'wrote FILE' lines")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("simulate", help="simulate a detection list (ECSV)")
    _add_mission_options(p)
    p.add_argument("-o", "--output", default=None, metavar="FILE",
                   help="detection list to write (default chains/simulation.ecsv, or "
                        "DIR/simulation.ecsv with --tod DIR); the ring "
                        "table and the truth go beside it as FILE.rings.ecsv and FILE.truth.ecsv")
    p.add_argument("--tod", metavar="DIR",
                   help="also write the mission's time streams, DIR/tod_NNNN.h5, one file per "
                        "transit of the focal plane (docs/tod.md; the [tod] section of --config)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar (with --tod)")
    p.set_defaults(func=_cmd_simulate)

    p = sub.add_parser("detect", help="the detection list of time-ordered data (HDF5)")
    p.add_argument("tod", nargs="+", metavar="TOD", help="time-ordered data files: the package's "
                   "HDF5 layout (docs/tod.md) or litebird_sim's")
    _add_mission_options(p)
    p.add_argument("-o", "--output", default="chains/detections.ecsv", metavar="FILE",
                   help="detection list to write: ECSV, or CSV when FILE ends .csv (default "
                        "chains/detections.ecsv); the ring table goes beside it as FILE's stem "
                        "+ .rings.ecsv")
    p.add_argument("--time-scale", choices=("tdb", "tt", "utc", "tai"),
                   help="time scale of files that do not state theirs (litebird_sim's); "
                        "default [tod] time_scale of --config, which must then set it")
    p.add_argument("--data-clock", action="store_true",
                   help="the ring table holds the data's pointing periods only (default: also the "
                        "configured mission's first and last rings, so that the drifts' mission "
                        "time is the mission's)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_detect)

    p = sub.add_parser("transits", help="list the planetary transits of the focal plane")
    _add_mission_options(p)
    p.add_argument("--json", metavar="FILE", help="write a JSON array to FILE (- for standard output)")
    p.set_defaults(func=_cmd_transits)

    p = sub.add_parser("reproduce", help="run the main job on the configuration (default: built in)")
    _add_mission_options(p)
    _mc_options(p, 50)
    p.add_argument("--output-dir", default="chains", metavar="DIR",
                   help="where to write the simulated mission, chains and plots (default chains/)")
    p.add_argument("--max-steps", type=int, default=4000, metavar="N",
                   help="cap of the posterior chain (default 4000)")
    p.add_argument("--report", metavar="DIR",
                   help="also write DIR/report.html (every table and figure of the run, "
                        "self-contained) and DIR/report.md with its PNGs")
    p.set_defaults(func=_cmd_reproduce)

    p = sub.add_parser("tables", help="the paper's Tables 2-5 beside ours (Monte Carlo)")
    _add_mission_options(p)
    _mc_options(p, 500)
    p.add_argument("--json", metavar="FILE", help="also write the cells as JSON (- for standard output)")
    p.set_defaults(func=_cmd_tables)

    p = sub.add_parser("figures", help="the paper's Figures 2 and 3 (PNG)")
    _add_mission_options(p)
    _mc_options(p, 50)
    p.add_argument("--output-dir", default="chains", metavar="DIR",
                   help="where to write figure2.png and figure3.png (default chains/)")
    p.set_defaults(func=_cmd_figures)

    p = sub.add_parser("sample", help="sample the posterior of a detection list with emcee")
    p.add_argument("detections", metavar="DETECTIONS", help="detection list: ECSV from simulate, or CSV with --config")
    p.add_argument("--config", metavar="FILE", help="TOML whose [priors] and [sampling] to use (with a CSV DETECTIONS: its mission)")
    p.add_argument("--run", metavar="NAME", help="run name (default: the file's stem)")
    p.add_argument("--json", metavar="FILE", help="also write the summary as JSON")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    _sampler_options(p)
    p.set_defaults(func=_cmd_sample)

    p = sub.add_parser("lsq", help="the paper's least squares of a detection list")
    p.add_argument("detections", metavar="DETECTIONS", help="detection list: ECSV from simulate, or CSV with --config")
    p.add_argument("--config", metavar="FILE", help="with a CSV DETECTIONS: the TOML of its mission")
    p.add_argument("--json", metavar="FILE", help="also write the rows as JSON")
    p.set_defaults(func=_cmd_lsq)

    p = sub.add_parser("corner", help="corner and trace plots of a run (PNG)")
    p.add_argument("run_nc", metavar="RUN.nc")
    p.add_argument("-o", "--output", metavar="PNG", help="default RUN_corner.png beside RUN.nc")
    p.set_defaults(func=_cmd_corner)

    p = sub.add_parser("compare", help="posterior sd beside least-squares errors and the paper; "
                                       "with --loo, the models ranked by PSIS-LOO; with --drift, "
                                       "drift models ranked by their evidence",
                       description="Reads RUN.nc (from sample) and prints the posterior sd beside "
                                   "the least-squares errors and the paper's Table 3. With --loo, "
                                   "reads a detection list instead, samples (or resumes) the full "
                                   "model and its --independent and --fixed-diameter variants as "
                                   "runs NAME, NAME_independent, NAME_fixed_diameter in "
                                   "--chains-dir, and prints arviz's az.compare table. With "
                                   "--drift MODELS, reads a detection list and ranks the drift "
                                   "models by their Laplace evidence. Example: "
                                   "planck-bayes compare --loo chains/simulation.ecsv")
    p.add_argument("run_nc", metavar="RUN.nc | DETECTIONS",
                   help="the run's arviz file; with --loo or --drift the detection list (ECSV)")
    _mc_options(p, 100)
    p.add_argument("--json", metavar="FILE", help="also write the rows as JSON")
    g = p.add_argument_group("--loo and --drift: model comparison (--realisations, --workers unused)")
    g.add_argument("--loo", action="store_true",
                   help="rank the full model, --independent and --fixed-diameter by PSIS-LOO "
                        "over rings (az.compare)")
    g.add_argument("--leave-out", choices=("ring", "transit"), default="ring",
                   help="with --loo: the unit PSIS-LOO leaves out (default ring; transit: one "
                        "planet's passage of the focal plane at a time)")
    g.add_argument("--drift", metavar="MODELS", default=None,
                   help="rank these drift models (e.g. linear,piecewise,bspline) for the "
                        "detection list by their Laplace evidence; breakpoints and knots "
                        "from the [drift] of --config (default: the file's)")
    g.add_argument("--config", metavar="FILE",
                   help="TOML whose [priors] and [sampling] to use (--drift: also its [drift])")
    g.add_argument("--detectors", metavar="LIST", default="",
                   help="comma-separated detectors whose offsets are sampled (default none)")
    g.add_argument("--beams", choices=("auto", "circular", "extended"), default="auto",
                   help="the beam model, as sample's (default auto)")
    g = p.add_argument_group("--loo only")
    g.add_argument("--run", metavar="NAME", help="run name of the full model (default: the "
                                                 "file's stem, as sample's)")
    g.add_argument("--chains-dir", default="chains", metavar="DIR", help="default chains/")
    g.add_argument("--sampler-seed", type=int, default=None, metavar="N",
                   help="emcee seed (default: the configuration's seed)")
    g.add_argument("--max-steps", type=int, default=None, metavar="N",
                   help="hard cap of each chain (default: sampling.max_steps)")
    g.add_argument("--strict", action="store_true",
                   help=f"exit status {EXIT_NOT_CONVERGED} when a model's chain has not converged")
    p.set_defaults(func=_cmd_compare)

    p = sub.add_parser("forecast", help="expected posterior sd over a grid of missions (Fisher, "
                                        "no noise draws), transit calendars and gaps")
    _add_mission_options(p)
    g = p.add_argument_group("grid (the product of the options given; each defaults to the "
                             "mission's own value)")
    g.add_argument("--start-dates", metavar="SPEC",
                   help="FROM:TO:STEP_DAYS, e.g. 2008-01-01:2008-12-31:7, or DATE,DATE,...")
    g.add_argument("--lengths", metavar="N,N", help="mission lengths in rings")
    g.add_argument("--strategies", metavar="LIST", help="e.g. sinusoidal,precessional")
    g.add_argument("--planet-sets", metavar="SETS",
                   help="semicolon-separated sets, e.g. 'all;jupiter,saturn,uranus,neptune'")
    g.add_argument("--vary", action="append", metavar="SECTION.KEY=V1,V2",
                   help="any number field, e.g. noise.star_tracker_arcsec=0.5,1,2 "
                        "(repeatable)")
    p.add_argument("--detectors", metavar="LIST", default="",
                   help="comma-separated detectors whose offsets' sd to forecast")
    p.add_argument("--focal-plane", choices=("fixed", "free", "both"), default="fixed",
                   help="with --detectors: the other detectors at nominal (fixed), every "
                        "detector free under the gauge prior (free), or both")
    p.add_argument("--no-lsq", action="store_true", help="skip the least squares' formal errors")
    p.add_argument("--independent", action="store_true",
                   help="forecast the posterior with independent detections (no ring errors)")
    p.add_argument("--fixed-diameter", action="store_true",
                   help="forecast the posterior with each disc at its transit mean")
    p.add_argument("--output-dir", default="chains", metavar="DIR",
                   help="where to write forecast_sd.png, forecast_gaps.png and forecast.json "
                        "(default chains/)")
    p.add_argument("--json", metavar="FILE", help="JSON path (default OUTPUT_DIR/forecast.json; "
                                                  "- for standard output)")
    p.set_defaults(func=_cmd_forecast)

    p = sub.add_parser("bias", help="the cross-scan bias per channel against beam size")
    _add_mission_options(p)
    _mc_options(p, 100)
    p.add_argument("--output-dir", default="chains", metavar="DIR",
                   help="where to write cross_scan_bias.png (default chains/)")
    p.add_argument("--json", metavar="FILE", help="also write the rows as JSON")
    p.set_defaults(func=_cmd_bias)

    p = sub.add_parser("validate", help="simulation-based calibration of the posterior "
                                        "(exit status 1 if it fails)")
    _add_mission_options(p)
    _mc_options(p, 200)
    p.add_argument("--method", choices=("emcee", "laplace"), default="emcee",
                   help="emcee chains (default) or the Gaussian about each mode")
    p.add_argument("--detectors", metavar="LIST", default=None,
                   help="comma-separated detectors whose offsets are checked "
                        "(default 217-1,LFI-27M,LFI-18M,857-1)")
    p.add_argument("--focal-plane", choices=("fixed", "free"), default="fixed",
                   help="fixed: only the checked detectors' offsets are parameters; free: every "
                        "detector's, marginalised, and checked together by their chi-square")
    p.add_argument("--inflate", type=float, default=1.0, metavar="K",
                   help="scale the posterior sd by K (a negative control for K != 1)")
    p.add_argument("--independent", action="store_true",
                   help="the independent-detections posterior (a negative control)")
    p.add_argument("--draws", type=int, default=None, metavar="L",
                   help="posterior draws the truth is ranked among (default validation.n_draws)")
    p.add_argument("--output-dir", default="chains/validate", metavar="DIR",
                   help="records (appended; a rerun resumes or extends), tables and plots "
                        "(default chains/validate)")
    p.set_defaults(func=_cmd_validate)
    _add_epilogs(sub)
    for command in sub.choices.values():  # also after the command: `sample X -v`
        loud = command.add_mutually_exclusive_group()
        loud.add_argument("-v", "--verbose", action="count", default=argparse.SUPPRESS,
                          help="also say each step (as before the command)")
        loud.add_argument("-q", "--quiet", action="store_true", default=argparse.SUPPRESS,
                          help="errors and warnings only (as before the command)")
    return parser


# ---------------------------------------------------------------------------
# Checks of the arguments, all before any work (and before anything is
# written): one helper per check, run by main for every command that has
# the option.

_RUN_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")


def _check_int_at_least(args, attr, option, low, why=""):
    value = getattr(args, attr, None)
    if value is not None and value < low:
        raise InputError(option, value, f"must be at least {low}{why}")


def _check_max_steps(args) -> None:
    _check_int_at_least(args, "max_steps", "--max-steps", 1)


def _check_workers(args) -> None:
    _check_int_at_least(args, "workers", "--workers", 1, " (omit it for all cores)")


def _check_realisations_arg(args) -> None:
    if getattr(args, "realisations", None) is not None:
        _check_realisations(args.realisations)


def _check_sampler_seed(args) -> None:
    seed = getattr(args, "sampler_seed", None)
    if seed is not None and not 0 <= seed < 2**63:
        raise InputError("--sampler-seed", seed, "must be between 0 and 2^63 - 1")


def _check_run_name(args) -> None:
    run = getattr(args, "run", None)
    if run is not None and (not _RUN_NAME.fullmatch(run) or ".." in run):
        raise InputError("--run", run, "must be a plain name (letters, digits, '.', '_', '-'; "
                         "no '/' or '..'): the run's files go in --chains-dir")


def _check_detectors_all(args) -> None:
    if (args.command == "sample" and getattr(args, "detectors", "") == "all"
            and not getattr(args, "marginalise_offsets", False)):
        raise InputError("--detectors", "all", "needs --marginalise-offsets (every detector's "
                         "offsets sampled directly is hundreds of dimensions for emcee)")


_OUTPUT_OPTIONS = (  # (attribute, option, a directory?)
    ("output", "-o", False),
    ("json", "--json", False),
    ("output_dir", "--output-dir", True),
    ("chains_dir", "--chains-dir", True),
    ("report", "--report", True),
)


def _check_outputs(args) -> None:
    """Every output the options name can be written: checked before the
    computation (a parent that is a file, a directory given for a file, a
    read-only place), and nothing is left behind by the check."""
    for attr, option, directory in _OUTPUT_OPTIONS:
        path = getattr(args, attr, None)
        if path:
            check_writable(path, option, directory=directory)
    if args.command == "detect":
        out = Path(args.output)
        out = out if out.suffix else out.with_name(out.name + ".ecsv")
        for path in (out, companion(out, "rings", ".ecsv")):
            check_writable(path, "-o")
    if args.command == "simulate":
        from planck_bayes.simulation.storage import simulation_paths

        if args.tod:
            check_writable(args.tod, "--tod", directory=True)
        for path in simulation_paths(_simulate_output(args)):
            check_writable(path, "-o")
    if args.command == "sample":
        run = args.run or Path(args.detections).stem
        for suffix in (".h5", ".nc"):
            check_writable(Path(args.chains_dir) / f"{run}{suffix}", "--run")
        from planck_bayes.bayes.backend import check_chain_file

        check_chain_file(Path(args.chains_dir) / f"{run}.h5")
    if args.command == "corner":
        for path in _corner_paths(args.run_nc, args.output):
            check_writable(path, "-o")
    in_dir = ()
    if args.command == "validate":
        in_dir = _VALIDATION_OUTPUTS
    elif args.command == "forecast":
        in_dir = _FORECAST_OUTPUTS[:2] + (() if args.json else _FORECAST_OUTPUTS[2:])
    for name in in_dir:  # the files the command writes in its --output-dir
        check_writable(Path(args.output_dir) / name, "--output-dir")


_ARGUMENT_CHECKS = (_check_max_steps, _check_workers, _check_realisations_arg,
                    _check_sampler_seed, _check_run_name, _check_detectors_all, _check_outputs)


def _check_arguments(args) -> None:
    for check in _ARGUMENT_CHECKS:
        check(args)


def _os_error_line(exc: OSError) -> str:
    """The error's file and cause; a temporary of :func:`planck_bayes._io.atomic_path`
    (``.NAME.XXXXXXXX.tmp``) is named as the output it stands for, NAME."""
    name = exc.filename
    if name:
        path = Path(str(name))
        hidden = re.fullmatch(r"\.(.+)\.[A-Za-z0-9_]+\.tmp", path.name)
        if hidden:
            name = str(path.with_name(hidden.group(1)))
    where = f"{name}: " if name else ""
    return f"{where}{exc.strerror or exc}"


@contextmanager
def _json_alone(args):
    """With ``--json -`` the JSON alone on standard output: the command's
    Markdown goes to standard error."""
    global _json_stdout
    if getattr(args, "json", None) != "-":
        yield
        return
    _json_stdout = sys.stdout
    try:
        with redirect_stdout(sys.stderr):
            yield
    finally:
        _json_stdout = None


@contextmanager
def _leap_second_note():
    """ERFA's "dubious year" warnings (UTC epochs beyond its leap-second
    table, or near the ephemeris's edges; ten of them on a mission there)
    as one line at the end; every other warning shown as it comes."""
    dubious = []
    shown = warnings.showwarning

    def show(message, category, filename, lineno, file=None, line=None):
        if category.__name__ == "ErfaWarning" and "dubious year" in str(message):
            dubious.append(message)
        else:
            shown(message, category, filename, lineno, file, line)

    with warnings.catch_warnings():
        warnings.filterwarnings("always", message=r'ERFA function .*dubious year')
        warnings.showwarning = show
        try:
            yield
        finally:
            if dubious:
                print("planck-bayes: warning: some epochs lie beyond the leap-second table that "
                      "converts UTC to TDB (ERFA's \"dubious year\"): they are converted without "
                      "the leap seconds still to come, so may be a few seconds off", file=sys.stderr)


_terminated = False
_sigterm_before = None


def _on_sigterm(signum, frame):
    """SIGTERM taken as Ctrl-C (a run stops at its next saved checkpoint),
    then reported as terminated, status 143."""
    global _terminated
    _terminated = True
    handler = signal.getsignal(signal.SIGINT)
    if callable(handler):
        handler(signal.SIGINT, frame)
    else:
        raise KeyboardInterrupt


def _catch_sigterm() -> None:
    global _terminated, _sigterm_before
    _terminated = False
    if threading.current_thread() is threading.main_thread():
        _sigterm_before = signal.signal(signal.SIGTERM, _on_sigterm)


def _restore_sigterm() -> None:
    global _sigterm_before
    if _sigterm_before is not None and threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _sigterm_before)
    _sigterm_before = None


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    _catch_sigterm()
    try:
        _check_arguments(args)
        with _loudness(args), fixed_blas_threads(), _leap_second_note(), _json_alone(args):
            return args.func(args)  # the BLAS count is the workers' too (planck_bayes/_threads.py)
    except InputError as exc:
        print(f"planck-bayes: error: {exc}", file=sys.stderr)
        return 2
    except PlanckBayesError as exc:
        print(f"planck-bayes: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # a file that could not be read or written
        print(f"planck-bayes: error: {_os_error_line(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        if _terminated:
            print("planck-bayes: terminated", file=sys.stderr)
            return 143
        print("planck-bayes: interrupted", file=sys.stderr)
        return 130
    finally:
        _restore_sigterm()


if __name__ == "__main__":
    sys.exit(main())
