"""What the commands share: the mission options, writing outputs, the sampler's
wrapper, progress and warnings.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
import warnings
from contextlib import contextmanager, redirect_stdout
from pathlib import Path

from planck_bayes._io import atomic_path, companion
from planck_bayes.errors import InputError
from planck_bayes.config import Config, load_config

__all__ = ["EXIT_NOT_CONVERGED"]


def _add_mission_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("mission (override the configuration file)")
    g.add_argument("--config", metavar="FILE", help="TOML configuration (default: built in)")
    g.add_argument("--start", metavar="DATE", help="UTC date of ring 0, e.g. 2008-07-01")
    g.add_argument("--rings", type=int, metavar="N", help="number of rings (one per hour)")
    g.add_argument("--strategy", choices=("sinusoidal", "precessional"), help="scanning law")
    g.add_argument("--seed", type=int, metavar="N", help="random seed")


#: The mission options of the command line and the fields they set.
_MISSION_OPTIONS = (("start", "--start", "mission.start"), ("rings", "--rings", "mission.n_rings"),
                    ("strategy", "--strategy", "mission.strategy"), ("seed", "--seed", "seed"))


def _needs_rings(config: Config, args) -> Config:
    """``config``, refused in one line when its scan has no rings
    (``[scanning] law = "spinning"``): every command of the package is
    built on rings (pointing periods with a spin axis held still)."""
    if config.scanning.law == "spinning":
        raise InputError(f"{args.config or 'configuration'}: scanning.law", "spinning",
                         f"'planck-bayes {args.command}' needs rings (pointing periods with the "
                         "spin axis held still: mission.strategy or an [attitude] table); this "
                         "scan is continuous")
    return config


def _config_from(args, *, spinning=False) -> Config:
    """The configuration of ``--config`` with ``--start``, ``--rings``,
    ``--strategy`` and ``--seed`` over it, refused when it has no rings
    (:func:`_needs_rings`) unless the command takes a continuous scan
    (``spinning``: the crossing model's commands). A value the options make
    wrong is named by the option the user typed (``--rings``), not the field."""
    config = load_config(args.config)
    if not spinning:
        config = _needs_rings(config, args)
    try:
        return config.override(**{name.replace(".", "__"): getattr(args, attr, None)
                                  for attr, _, name in _MISSION_OPTIONS})
    except InputError as exc:
        field = exc.field.removeprefix("override: ")
        for attr, option, name in _MISSION_OPTIONS:
            if field == name and getattr(args, attr, None) is not None:
                raise InputError(option, exc.value, exc.reason) from None
        given = [o for a, o, _ in _MISSION_OPTIONS if getattr(args, a, None) is not None]
        where = args.config or "the built-in configuration"
        raise InputError(f"{field} ({where} with {', '.join(given)})", exc.value,
                         exc.reason) from None


#: The package's logger: ``-q`` keeps its warnings, the default adds its
#: information ("wrote FILE"), ``-v`` its steps (debug).
log = logging.getLogger("planck_bayes")


def _say(text: str) -> None:
    """A line of information on standard error (silenced by ``-q``)."""
    logging.getLogger("planck_bayes.cli").info(text)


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
    from planck_bayes.bayes.sampling.inference import load_netcdf
    from planck_bayes.bayes.sampling.plots import corner_plot, trace_plot

    idata = load_netcdf(nc_path)
    corner_path, trace_path = _corner_paths(nc_path, corner_png)
    c = _write_png(corner_plot(idata), corner_path, dpi=110)
    t = _write_png(trace_plot(idata), trace_path, dpi=110)
    return c, t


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


#: what ``forecast`` writes in its output directory (the JSON unless --json)
_FORECAST_OUTPUTS = ("forecast_sd.png", "forecast_gaps.png", "forecast.json")


#: what ``validate`` writes in its output directory
_VALIDATION_OUTPUTS = ("realisations.jsonl", "summary.md", "summary.json", "rank_histograms.png",
                       "ecdf.png")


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


def _detector_list(text):
    if not text:
        return ()
    return tuple(d.strip() for d in text.split(",") if d.strip())


@contextmanager
def _sampler_warnings():
    """The sampler's warnings (not converged, a misfit accepted...) said once
    each, as ``planck-bayes: warning: ...`` lines on standard error when the
    block ends without an error (with one, its line alone); arviz's own
    notices of a short chain left to the summary."""
    import warnings as _w

    from planck_bayes.bayes.sampling.driver import ConvergenceWarning

    with _w.catch_warnings(record=True) as caught:
        _w.simplefilter("always", ConvergenceWarning)
        _w.simplefilter("always", UserWarning)
        yield  # an error in the block propagates alone: its one line is the command's
    said = set()
    for w in caught:
        text = str(w.message)
        from_arviz = "arviz" in text.lower() or f"{os.sep}arviz{os.sep}" in str(w.filename)
        if issubclass(w.category, UserWarning) and not from_arviz and text not in said:
            said.add(text)
            print(f"planck-bayes: warning: {text}", file=sys.stderr)


def _sample(sim, args, run, config=None):
    from planck_bayes.bayes.job import sample_posterior

    with _run_lock(args.chains_dir, run), _sampler_warnings():
        return sample_posterior(sim, run=run, chains_dir=args.chains_dir,
                                detectors=_detector_list(args.detectors),
                                ring_errors=not args.independent,
                                model_diameter=not args.fixed_diameter, config=config,
                                seed=args.sampler_seed, progress=not args.no_progress,
                                max_steps=args.max_steps,
                                marginalise_offsets=getattr(args, "marginalise_offsets", False),
                                beams=getattr(args, "beams", "auto"),
                                misfit="warn" if getattr(args, "accept_misfit", False) else "refuse")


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
    and no truth. Returns ``(Dataset, config or None)``."""
    from planck_bayes.detections.dataset import Dataset
    from planck_bayes.simulation.storage import read_simulation

    given = _needs_rings(load_config(args.config), args) if args.config else None
    if Path(args.detections).suffix.lower() != ".csv":
        return read_simulation(args.detections), given
    if not args.config:
        raise InputError("--config", None, f"required with a CSV detection list "
                         f"({args.detections}): the TOML of its mission, with an [attitude] file")
    from planck_bayes.detections.csv import read_detections_csv
    from planck_bayes.mission.attitude import read_attitude
    from planck_bayes.mission.focalplane_io import focal_plane_of

    config = given
    if not config.attitude.file:
        raise InputError(f"{args.config}: attitude.file", "", "required with a CSV detection "
                         "list: its ring epochs and spin axes come from the attitude table")
    rings = read_attitude(config.attitude.file,
                          time_scale=config.attitude.time_scale).ring_table().to_table()
    det = read_detections_csv(args.detections, focal_plane=focal_plane_of(config), rings=rings)
    return Dataset(detections=det, rings=rings, config=config), config


def _convergence_status(args, results) -> int:
    """0, or with ``--strict`` :data:`EXIT_NOT_CONVERGED` and one line naming
    the runs whose chains did not converge."""
    late = [f"{run} ({len(res.chain)} steps)" for run, res in results.items() if not res.converged]
    if not late or not getattr(args, "strict", False):
        return 0
    print(f"planck-bayes: not converged (--strict): {', '.join(late)}; the chains are kept, "
          "a rerun with a larger --max-steps extends them", file=sys.stderr)
    return EXIT_NOT_CONVERGED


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
