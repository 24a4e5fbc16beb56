"""``sample``, ``lsq`` and ``corner``: a detection list's posterior, least squares and plots."""

from __future__ import annotations

import json
from pathlib import Path

from planck_bayes.cli._common import (_convergence_status, _read_detections, _sample, _say,
                                      _write_corner_and_trace, _write_text_atomic)
from planck_bayes.cli.render import _summary_markdown
from planck_bayes.errors import InputError

__all__ = []


def _is_crossing_table(path) -> bool:
    """Whether DETECTIONS is a crossing table (``simulate`` of a continuous
    scan: metadata ``kind = crossings``)."""
    if Path(path).suffix.lower() != ".ecsv" or not Path(path).is_file():
        return False
    with open(path, encoding="utf-8", errors="replace") as f:
        for line in f:  # the header, to its first row
            if not line.startswith("#"):
                return False
            if line.strip() == "# - {kind: crossings}":
                return True
    return False


def _cmd_sample(args) -> int:
    if _is_crossing_table(args.detections):
        return _sample_crossings(args)
    if getattr(args, "attitude", None):
        raise InputError("--attitude", " ".join(args.attitude), "for a crossing table only (a "
                         "ring detection list has its ring table)")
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


#: the ring sample's options a crossing table's does not take
_RING_ONLY = (("marginalise_offsets", "--marginalise-offsets"),
              ("fixed_diameter", "--fixed-diameter"), ("accept_misfit", "--accept-misfit"))


def _sample_crossings(args) -> int:
    """``sample`` of a crossing table (a continuous scan's ``simulate``):
    :func:`~planck_bayes.bayes.crossing_job.sample_crossing_posterior` with
    the offsets of ``--detectors`` (the file's mission; ``--config``'s
    ``[priors]`` and ``[sampling]``): the mode and Laplace covariance, then
    emcee until converged, its chain in CHAINS_DIR/RUN.h5 (a rerun of the
    same inputs resumes it) and CHAINS_DIR/RUN.nc; the summary as the ring
    sample's, and the Laplace approximation beside it."""
    import numpy as np

    from planck_bayes.bayes.crossing_job import file_sha256, sample_crossing_posterior
    from planck_bayes.cli._common import _detector_list, _run_lock, _sampler_warnings
    from planck_bayes.config import load_config
    from planck_bayes.simulation.crossing_mission import read_crossings

    for attr, option in _RING_ONLY:
        if getattr(args, attr, False):
            raise InputError(option, True, "not taken by a crossing table's posterior")
    if getattr(args, "beams", "auto") == "extended":
        raise InputError("--beams", "extended", "a crossing table's posterior has circular "
                         "beams only")
    crossings, mission_config, truth = read_crossings(args.detections)
    given = load_config(args.config) if args.config else mission_config
    names = list(np.asarray(crossings.focal_plane.names).astype(str))
    detectors = _detector_list(args.detectors)
    for d in detectors:
        if d not in names:
            raise InputError("--detectors", d, "not a detector of the crossing table's focal plane")
    if getattr(args, "attitude", None):
        crossings = _on_the_files_attitude(args, crossings, mission_config)
    run = args.run or Path(args.detections).stem
    with _run_lock(args.chains_dir, run), _sampler_warnings():
        out = sample_crossing_posterior(
            crossings, given, table_sha256=file_sha256(args.detections), truth=truth, run=run,
            chains_dir=args.chains_dir, detectors=detectors, ring_errors=not args.independent,
            seed=args.sampler_seed, progress=not args.no_progress, max_steps=args.max_steps)
    rows, result = out.summary(), out.result
    print(f"# Posterior of {args.detections} (crossings)\n")
    print(f"{len(crossings)} crossings; {len(result.chain)} steps x {result.chain.shape[1]} "
          f"walkers, converged: {result.converged}, min ESS {result.ess.min():.0f}, "
          f"burn-in {result.burn}, thin {result.thin}; wrote {out.h5_path} and {out.nc_path}.\n")
    print(_summary_markdown(rows))
    print("The Laplace approximation at the mode (arcsec):\n\n| parameter | mode | sd |\n"
          "|---|---:|---:|")
    for r in rows:
        print(f"| {r['parameter']} | {r['laplace_mode']:.4f} | {r['laplace_sd']:.4f} |")
    if args.json:
        _write_text_atomic(args.json, json.dumps(rows, indent=2) + "\n")
    _say(f"wrote {out.nc_path}")
    return _convergence_status(args, {run: result})


def _on_the_files_attitude(args, crossings, config):
    """``crossings`` with each crossing's attitude the streams of the files
    of ``--attitude`` (:func:`~planck_bayes.tod.crossing_attitude.on_attitude_stream`)."""
    from contextlib import ExitStack
    from types import SimpleNamespace

    from planck_bayes.cli.detect import _open_sources
    from planck_bayes.mission.scanning import spinning_scan_of
    from planck_bayes.tod.crossing_attitude import on_attitude_stream

    scale = args.time_scale or config.tod.time_scale
    files = SimpleNamespace(tod=args.attitude, time_scale=args.time_scale,
                            toast_coord=args.toast_coord)
    with ExitStack() as stack:
        sources = _open_sources(files, scale, crossings.focal_plane, stack)
        return on_attitude_stream(crossings, sources, start=config.start_time,
                                  scan=spinning_scan_of(config))
