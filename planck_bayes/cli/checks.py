"""Every argument and output checked before any work."""

from __future__ import annotations

import re
from pathlib import Path

from planck_bayes._io import check_writable, companion
from planck_bayes.cli._common import (_FORECAST_OUTPUTS, _VALIDATION_OUTPUTS, _check_realisations,
                                      _corner_paths)
from planck_bayes.cli.simulate import _simulate_output
from planck_bayes.errors import InputError

__all__ = []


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
        from planck_bayes.bayes.sampling.backend import check_chain_file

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
