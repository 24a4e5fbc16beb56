"""The continuous-scan judge, run: R realisations of generate (litebird_sim,
LiteBIRD's scan) -> ``planck-bayes detect`` -> the crossing posterior, and
the z of every parameter against its truth.

    python benchmarks/litebird_spin_judge_run.py --work-dir DIR [--realisations 50]
        [--seed 23] [--days 7] [--emcee-every 0] [--max-steps 3000] [--keep]
        [--summary-only]

needs litebird_sim (``pip install ".[interop]"``). Realisation k:

1. **Its truth**, drawn with ``numpy.random.default_rng(SeedSequence([seed,
   k]))``: the three constant globals (``psi_ref0``, ``alpha_frp0``,
   ``rho0``) uniform within +- ``CONSTANT_HALFWIDTH_ARCSEC`` (60) of zero,
   the three linear drifts (``psi_ref1``, ``alpha_frp1``, ``rho1``, the
   change over the mission's clock, docs/drift.md) uniform within +-
   ``DRIFT_HALFWIDTH_ARCSEC`` (30); every detector's (dx, dy) normal with
   ``OFFSET_SD_ARCSEC`` (60) sd, the posterior's own offset prior, so that
   the truth's prior is the posterior's wherever it counts (a week measures
   the offsets to 0.9-5.2 arcsec, where it hardly does; docs/litebird.md,
   "Validation and forecast").
   The mission's seed (the star tracker's rotations, the noise) is the
   same SeedSequence's first word. The mission (:func:`mission_toml`):
   LiteBIRD's scan from 2025-02-10 (TDB time stamps), ``--days`` of it,
   Jupiter only, six LFT detectors of six bands (40, 68, 78, 89, 100, 140
   GHz; FWHM 70.5 to 23.7 arcmin) at the corners of the generated
   LiteBIRD-like focal plane, so that the roll is measured; each pass's
   attitude off by ``noise.star_tracker_arcsec`` (1) about each ecliptic
   axis, in the data and in the posterior; ``noise.sigma_nu_arcsec = 0``
   (not in the data).
2. **generate**: ``benchmarks/litebird_spin_judge.py -o DIR/rK --config
   DIR/rK/judge.toml`` in this process (litebird_sim's
   ``SpinningScanningStrategy``, ``InstrumentInfo`` and ``get_pointings``
   of the true instrument at 31 Hz, Jupiter in circular Gaussian beams,
   litebird_sim's white and 1/f noise, ``write_list_of_observations``, one
   file per pass of a detector).
3. **detect**: ``planck-bayes detect DIR/rK/tod/*.h5 --config
   DIR/rK/judge.toml -o DIR/rK/crossings.ecsv --no-progress`` in a child
   process, as a user runs it.
4. **the posterior**: the crossing table read back
   (``simulation.crossing_mission.read_crossings``), each crossing's
   attitude the files' own stream (``StreamAttitude`` of the files'
   quaternions, slerped, as tests/test_detect_crossings_litebird.py builds
   it: no command reads an attitude stream into a crossing table,
   docs/crossings.md), ``CrossingPosterior`` of the six globals and every
   detector's offsets (the gauge prior on: every detector sampled), its
   mode by Gauss-Newton from nominal, recentred there, found again, and its
   Laplace covariance. Beside it, the same table on the scanning law's
   attitude (what ``planck-bayes sample`` of the table fits), recorded as
   ``z_law``. ``--emcee-every N``: every N-th realisation also runs emcee
   through the package's driver from the Laplace Gaussian (the stream's
   posterior) until converged or ``--max-steps``.
5. **z** = (posterior mean - truth) / posterior sd, the truth carried into
   the posterior's gauge (``bayes.model.gauge.to_posterior_gauge`` with
   the posterior's own gauge matrix: the offsets' mean and rotation move
   into the globals).

One JSON line per realisation is appended to ``DIR/records.jsonl``
(flushed and synced: an interruption loses at most the realisation under
way; a rerun skips the realisations recorded, failures included, and a
damaged last line is dropped with a warning; records of another
``--days``, ``--fknee-mhz`` or ``--star-tracker-arcsec`` are refused, exit
status 2); each realisation's files
are removed once recorded (``--keep`` keeps them). The summary, per
parameter (the six globals, then the offsets pooled): mean z, rms z, the
coverage of mean +- 1 and 1.96 sd (68 % and 95 %), against the criterion
rms z within 1 +- 0.15 and |mean z| < 0.3 for every global. Exit status 0
when every global passes, 1 when one fails, 2 on bad input.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _judge_records as _records  # noqa: E402  (benchmarks/_judge_records.py)

#: One thread for BLAS and numba (litebird_sim's pointing) in the run and its children
#: (``main`` sets each unless it is set).
THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS",
                    "NUMBA_NUM_THREADS")

GLOBALS = ("psi_ref0", "psi_ref1", "alpha_frp0", "alpha_frp1", "rho0", "rho1")
CONSTANT_HALFWIDTH_ARCSEC = 60.0
DRIFT_HALFWIDTH_ARCSEC = 30.0
OFFSET_SD_ARCSEC = 60.0
#: Six LFT detectors of six bands near the corners of the LiteBIRD-like focal plane.
DETECTORS = ("L00_000_Q_040_T", "L07_005_U_068_T", "L04_002_Q_078_T", "L03_003_U_089_T",
             "L05_005_Q_100_T", "L02_030_U_140_T")
START = "2025-02-10"
RMS_BAND = 0.15
MEAN_MAX = 0.3
PRIOR = (f"constants U(+-{CONSTANT_HALFWIDTH_ARCSEC:g}), drifts U(+-{DRIFT_HALFWIDTH_ARCSEC:g}), "
         f"offsets N(0, {OFFSET_SD_ARCSEC:g}) arcsec")


def _parse(argv):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--work-dir", required=True, type=Path)
    p.add_argument("--realisations", type=int, default=50)
    p.add_argument("--seed", type=int, default=23, help="base seed (default 23)")
    p.add_argument("--days", type=float, default=7.0, help="the mission's span [days] (default 7)")
    p.add_argument("--fknee-mhz", type=float, default=20.0,
                   help="the 1/f noise's knee [mHz] (default the IMo's 20; 0: white noise only)")
    p.add_argument("--star-tracker-arcsec", type=float, default=1.0,
                   help="each pass's attitude error about each ecliptic axis [arcsec], in the "
                        "data and the posterior (default 1)")
    p.add_argument("--records", type=Path, help="records file (default WORK_DIR/records.jsonl)")
    p.add_argument("--emcee-every", type=int, default=0,
                   help="also run emcee on every N-th realisation (default 0: none)")
    p.add_argument("--max-steps", type=int, default=3000, help="emcee's step cap (default 3000)")
    p.add_argument("--keep", action="store_true", help="keep each realisation's files")
    p.add_argument("--summary-only", action="store_true", help="summarise the records, run nothing")
    try:
        args = p.parse_args(argv)
    except SystemExit as exc:
        raise SystemExit(2 if exc.code else 0)
    if args.realisations < 1:
        print(f"litebird_spin_judge_run: --realisations {args.realisations}: must be >= 1",
              file=sys.stderr)
        raise SystemExit(2)
    if not args.fknee_mhz >= 0 or not args.star_tracker_arcsec >= 0:
        print("litebird_spin_judge_run: --fknee-mhz and --star-tracker-arcsec must be >= 0",
              file=sys.stderr)
        raise SystemExit(2)
    if not args.days > 0:
        print(f"litebird_spin_judge_run: --days {args.days}: must be > 0", file=sys.stderr)
        raise SystemExit(2)
    return args


def draw_truth(seed: int, k: int) -> dict:
    """Realisation ``k``'s truth [arcsec] and mission seed, from
    ``SeedSequence([seed, k])`` (module notes)."""
    ss = np.random.SeedSequence([seed, k])
    rng = np.random.default_rng(ss)
    globals_ = {}
    for n in GLOBALS:
        half = DRIFT_HALFWIDTH_ARCSEC if n.endswith("1") else CONSTANT_HALFWIDTH_ARCSEC
        globals_[n] = float(rng.uniform(-half, half))
    d = rng.standard_normal((len(DETECTORS), 2)) * OFFSET_SD_ARCSEC
    offsets = {n: [float(a), float(b)] for n, (a, b) in zip(DETECTORS, d)}
    return {"globals": globals_, "offsets": offsets,
            "mission_seed": int(ss.generate_state(1)[0])}


def mission_toml(truth: dict, days: float, star_tracker_arcsec: float = 1.0) -> str:
    """The realisation's mission configuration (module notes)."""
    g = truth["globals"]
    names = ", ".join(f'"{n}"' for n in DETECTORS)
    lines = [f"seed = {truth['mission_seed']}", "", "[mission]", f'start = "{START}"',
             f"n_rings = {int(round(days * 24))}", "ring_hours = 1.0", 'planets = ["jupiter"]',
             "boresight_deg = 50.0", f"detectors = [{names}]", "", "[scanning]",
             'law = "spinning"', "", "[focal_plane]", 'preset = "litebird-like"', "", "[noise]",
             "spin_rpm = 0.05", "snr_min = 5.0", f"star_tracker_arcsec = {star_tracker_arcsec!r}",
             "sigma_nu_arcsec = 0.0", "", "[tod]", 'time_scale = "tdb"', "", "[truth]"]
    lines += [f"{n}_arcsec = {g[n]!r}" for n in GLOBALS]
    lines += ['detector_offsets = "none"', "", "[truth.offsets]"]
    lines += [f'"{n}" = [{a!r}, {b!r}]' for n, (a, b) in truth["offsets"].items()]
    return "\n".join(lines) + "\n"


def gauged_truth(truth: dict, post) -> dict:
    """The truth in ``post``'s gauge [arcsec], by its parameter names."""
    from planck_bayes.bayes.model.gauge import to_posterior_gauge
    from planck_bayes.model.geometry import CalibrationParameters
    from planck_bayes.units import ARCSEC

    fp = post.crossings.focal_plane
    names = [str(fp.names[i]) for i in post.sampled]
    dx = np.array([truth["offsets"][n][0] for n in names]) * ARCSEC
    dy = np.array([truth["offsets"][n][1] for n in names]) * ARCSEC
    cal = CalibrationParameters.from_arcsec(**truth["globals"])
    g = to_posterior_gauge(cal, dx, dy, x=fp.x[post.sampled], y=fp.y[post.sampled],
                           gauge=post.gauge, boresight=post.crossings.boresight)
    out = dict(zip(GLOBALS, (float(v) for v in g.calibration.as_vector() / ARCSEC)))
    for n, a, b in zip(names, g.dx / ARCSEC, g.dy / ARCSEC):
        out[f"dx[{n}]"], out[f"dy[{n}]"] = float(a), float(b)
    out["gauge_residual_arcsec"] = g.residual / ARCSEC
    return out


def on_the_stream(crossings, paths, start, scan):
    """``crossings`` with each crossing's attitude the files' stream
    (litebird_sim's quaternions, slerped), not the scanning law's: the
    package's :func:`~planck_bayes.tod.crossing_attitude.on_attitude_stream`,
    as ``planck-bayes sample --attitude`` takes it."""
    from contextlib import ExitStack

    from planck_bayes.tod.crossing_attitude import on_attitude_stream
    from planck_bayes.tod.litebird import open_litebird
    from planck_bayes.tod.sources import managed

    with ExitStack() as stack:
        sources = [stack.enter_context(managed(open_litebird(
            path, time_scale="tdb", focal_plane=crossings.focal_plane))) for path in paths]
        return on_attitude_stream(crossings, sources, start=start, scan=scan)


def laplace(crossings, detectors):
    """``CrossingPosterior``'s mode and Laplace covariance [arcsec],
    Gauss-Newton from nominal, recentred there, found again."""
    from planck_bayes.bayes.posterior.crossing_density import CrossingPosterior

    post = CrossingPosterior(crossings, detectors=detectors)
    x, _ = post.mode(iterations=3)
    post = post.recentred(x)
    x, cov = post.mode(iterations=2)
    return post, x, cov


def residual_chi2(post, x):
    """The mode's phase and amplitude residuals over their stated errors,
    each's sum of squares over the crossings (white errors; the passes'
    attitude errors and the groups' peaks not counted)."""
    r_psi, r_amp = post.residuals(np.asarray(x)[None])
    n = len(post.obs.phase_err)
    chi_psi = float(np.sum((r_psi[0] / post.obs.phase_err) ** 2)) / n
    chi_amp = None if r_amp is None else float(np.sum((r_amp[0] / post.obs.amp_err) ** 2)) / n
    return chi_psi, chi_amp


def z_scores(post, x, cov, gauged):
    sd = np.sqrt(np.diag(cov))
    z = {n: float((m - gauged[n]) / s) for n, m, s in zip(post.names, x, sd)}
    r = np.array([x[i] - gauged[n] for i, n in enumerate(post.names)])
    d2 = float(r @ np.linalg.solve(cov, r))
    return z, sd, d2


def _generator():
    return _records.load_script("litebird_spin_judge")


def _cli(*argv, log):
    """``planck-bayes ARGV`` in a child process; its output to ``log``."""
    return _records.cli(*argv, log=log)


def run_one(k: int, args, generator) -> dict:
    """Realisation ``k``: its record (module notes)."""
    import warnings

    from planck_bayes.simulation.crossing_mission import read_crossings

    t0, c0 = time.perf_counter(), time.process_time()
    truth = draw_truth(args.seed, k)
    out = args.work_dir / f"r{k:04d}"
    if out.exists():
        shutil.rmtree(out)  # a realisation cut short: start it again
    out.mkdir(parents=True)
    config_path = out / "judge.toml"
    config_path.write_text(mission_toml(truth, args.days, args.star_tracker_arcsec),
                           encoding="utf-8")
    record = {"k": k, "seed": args.seed, "mission_seed": truth["mission_seed"], "days": args.days,
              "fknee_mhz": args.fknee_mhz, "star_tracker_arcsec": args.star_tracker_arcsec,
              "truth_arcsec": truth["globals"], "offsets_arcsec": truth["offsets"]}
    log = out / "log.txt"
    timing = {}
    t, c = time.perf_counter(), time.process_time()
    noise = ["--fknee-mhz", str(args.fknee_mhz)] if args.fknee_mhz > 0 else ["--white-only"]
    status = generator.main(["-o", str(out), "--config", str(config_path), *noise])
    timing["generate_s"], timing["generate_cpu_s"] = time.perf_counter() - t, time.process_time() - c
    if status != 0:
        return {**record, "status": "failed", "stage": "generate", "exit": status, **timing}
    t = time.perf_counter()
    detections = out / "crossings.ecsv"
    files = sorted((out / "tod").glob("*.h5"))
    status = _cli("detect", *files, "--config", config_path, "-o", detections, "--no-progress",
                  log=log)
    timing["detect_s"] = time.perf_counter() - t
    if status != 0:
        return {**record, "status": "failed", "stage": "detect", "exit": status, **timing,
                "log": log.read_text(encoding="utf-8")[-2000:]}
    t, c = time.perf_counter(), time.process_time()
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*dubious year.*")
        crossings, config, _ = read_crossings(detections)
        stream = on_the_stream(crossings, files, config.start_time, _scan(config))
        post, x, cov = laplace(stream, DETECTORS)
        gauged = gauged_truth(truth, post)
        z, sd, d2 = z_scores(post, x, cov, gauged)
        post_law, x_law, cov_law = laplace(crossings, DETECTORS)
        z_law, sd_law, d2_law = z_scores(post_law, x_law, cov_law, gauged_truth(truth, post_law))
    timing["posterior_s"], timing["posterior_cpu_s"] = (time.perf_counter() - t,
                                                        time.process_time() - c)
    from astropy.table import Table

    table = Table.read(detections, format="ascii.ecsv")
    record.update({
        "status": "ok", "n_crossings": len(crossings), "counts": table.meta["detect"]["counts"],
        "names": list(post.names), "gauged_truth_arcsec": gauged,
        "mode_arcsec": [float(v) for v in x], "sd_arcsec": [float(v) for v in sd],
        "z": z, "d2": d2, "dof": len(post.names),
        # the gauge prior fixes three combinations of the offsets, at zero in the
        # mode and in the gauged truth alike: d2 has dof - 3 degrees of freedom
        "gauge_constraints": 0 if post.gauge is None else int(post.gauge.shape[0]),
        "chi2_per_crossing": dict(zip(("phase", "amplitude"), residual_chi2(post, x))),
        "z_law": z_law, "d2_law": d2_law, "sd_law_arcsec": [float(v) for v in sd_law],
        "time_z_chi2_red_median": float(np.median(np.asarray(table["chi2_red"], float)))})
    if args.emcee_every and k % args.emcee_every == 0:
        t = time.perf_counter()
        record["emcee"] = _emcee(post, x, cov, gauged, config, args.max_steps)
        timing["emcee_s"] = time.perf_counter() - t
    record.update(timing)
    record["total_s"] = time.perf_counter() - t0
    record["total_cpu_s"] = time.process_time() - c0  # this process only (not detect's child)
    if not args.keep:
        shutil.rmtree(out)
    return record


def _scan(config):
    from planck_bayes.mission.scanning import spinning_scan_of

    return spinning_scan_of(config)


def _emcee(post, x, cov, gauged, config, max_steps):
    """emcee through the package's driver from the Laplace Gaussian: the
    posterior mean, sd and z of each parameter."""
    from planck_bayes.bayes.sampling.driver import sample

    result = sample(post, x, cov, names=post.names, settings=config.sampling, seed=config.seed,
                    progress=False, max_steps=max_steps)
    flat = result.chain[result.burn::max(result.thin, 1)].reshape(-1, len(post.names))
    mean, sd = flat.mean(axis=0), flat.std(axis=0, ddof=1)
    return {"converged": bool(result.converged), "steps": int(len(result.chain)),
            "min_ess": float(np.min(result.ess)),
            "z": {n: float((m - gauged[n]) / s) for n, m, s in zip(post.names, mean, sd)},
            "sd_over_laplace": {n: float(s / np.sqrt(cov[i, i]))
                                for i, (n, s) in enumerate(zip(post.names, sd))}}


def read_records(path: Path) -> list[dict]:
    return _records.read_records(path, "litebird_spin_judge_run")


_append = _records.append


def _row(name, z):
    mean, rms = float(np.mean(z)), float(np.sqrt(np.mean(z**2)))
    return mean, rms, (f"| {name} | {mean:+.3f} | {rms:.3f} | {np.mean(np.abs(z) < 1):.2f} | "
                       f"{np.mean(np.abs(z) < 1.96):.2f} |")


def summarise(records: list[dict], key: str = "z") -> tuple[str, bool]:
    """The table (Markdown) of ``key`` (``z``: the files' attitude;
    ``z_law``: the scanning law's) and whether every global passes."""
    ok = [r for r in records if r.get("status") == "ok"]
    failed = [r for r in records if r.get("status") != "ok"]
    lines = [f"{len(ok)} realisations ({len(failed)} failed"
             + (": " + ", ".join(f"k={r['k']} at {r['stage']}" for r in failed) if failed else "")
             + f"); {key} = (Laplace mode - truth in the posterior's gauge) / Laplace sd"
             + (" (the crossings on the scanning law's attitude)" if key == "z_law" else ""), "",
             "| parameter | mean z | rms z | 68 % (abs z < 1) | 95 % (abs z < 1.96) | pass |",
             "|---|---:|---:|---:|---:|---|"]
    passed = bool(ok)
    for name in GLOBALS:
        z = np.array([r[key][name] for r in ok])
        if not z.size:
            continue
        mean, rms, row = _row(name, z)
        good = abs(rms - 1.0) <= RMS_BAND and abs(mean) < MEAN_MAX
        passed &= good
        lines.append(row + (" yes |" if good else " NO |"))
    for det in DETECTORS:
        for c in ("dx", "dy"):
            n = f"{c}[{det}]"
            z = np.array([r[key][n] for r in ok if n in r[key]])
            if z.size:
                lines.append(_row(n, z)[2] + " |")
    if ok:
        d2 = np.array([r["d2" if key == "z" else "d2_law"] for r in ok])
        dof = ok[0]["dof"] - ok[0].get("gauge_constraints", 3)
        lines += ["", f"squared Mahalanobis distance of the truth: mean {np.mean(d2):.2f} for "
                  f"{dof} degrees of freedom ({ok[0]['dof']} parameters less the gauge's "
                  f"{ok[0]['dof'] - dof}), median {np.median(d2):.2f}, largest {np.max(d2):.1f}"]
        if key == "z":
            cost = np.array([[r["generate_s"], r["detect_s"], r["posterior_s"], r["total_s"],
                              r["total_cpu_s"]] for r in ok])
            g, d, p, t, c = np.median(cost, axis=0)
            lines += [f"median cost of a realisation: {t:.0f} s of wall time (generate {g:.0f} s, "
                      f"detect {d:.0f} s, posterior {p:.1f} s; {c:.0f} s of this process's CPU, "
                      f"detect's child not counted); median "
                      f"{int(np.median([r['n_crossings'] for r in ok]))} crossings"]
    lines += ["", f"criterion: rms z within 1 +- {RMS_BAND:g} and |mean z| < {MEAN_MAX:g} for every "
              f"global; verdict: {'PASS' if passed else 'FAIL'}"]
    return "\n".join(lines), passed


def summarise_emcee(records: list[dict]) -> str:
    runs = [r["emcee"] for r in records if r.get("status") == "ok" and "emcee" in r]
    if not runs:
        return ""
    lines = [f"emcee on {len(runs)} realisations ({sum(e['converged'] for e in runs)} converged): "
             "z of the chain's mean and sd; sd over the Laplace sd", "",
             "| parameter | mean z | rms z | sd / Laplace sd (median) |", "|---|---:|---:|---:|"]
    for name in GLOBALS:
        z = np.array([e["z"][name] for e in runs])
        ratio = np.median([e["sd_over_laplace"][name] for e in runs])
        lines.append(f"| {name} | {np.mean(z):+.3f} | {np.sqrt(np.mean(z**2)):.3f} | {ratio:.3f} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    args = _parse(argv)
    for var in THREAD_VARIABLES:
        os.environ.setdefault(var, "1")
    args.work_dir.mkdir(parents=True, exist_ok=True)
    records_path = args.records or args.work_dir / "records.jsonl"
    records = read_records(records_path)
    settings = {"days": args.days, "fknee_mhz": args.fknee_mhz,
                "star_tracker_arcsec": args.star_tracker_arcsec}
    defaults = {"fknee_mhz": 20.0, "star_tracker_arcsec": 1.0}  # records that predate the keys
    for r in records:
        other = {key: r.get(key, defaults.get(key, value)) for key, value in settings.items()}
        if r.get("seed") == args.seed and other != settings:
            print(f"litebird_spin_judge_run: {records_path}: realisation {r.get('k')} was run with "
                  f"{other}, not {settings}: use another --work-dir or --records",
                  file=sys.stderr)
            return 2
    if not args.summary_only:
        seen = {(r["seed"], r["k"]) for r in records}
        todo = [k for k in range(args.realisations) if (args.seed, k) not in seen]
        print(f"litebird_spin_judge_run: {len(todo)} of {args.realisations} realisations to run "
              f"(prior: {PRIOR}); records in {records_path}", flush=True)
        generator = _generator() if todo else None
        for i, k in enumerate(todo):
            record = run_one(k, args, generator)
            _append(records_path, record)
            records.append(record)
            if record["status"] == "ok":
                zs = " ".join(f"{n}={record['z'][n]:+.2f}" for n in GLOBALS)
                print(f"[{i + 1}/{len(todo)}] k={k}: {record['n_crossings']} crossings, "
                      f"{record['total_s']:.0f} s, d2 {record['d2']:.1f}; z {zs}", flush=True)
            else:
                print(f"[{i + 1}/{len(todo)}] k={k}: FAILED at {record['stage']} "
                      f"(exit {record['exit']})", flush=True)
    records = [r for r in records if r["seed"] == args.seed and r["k"] < args.realisations]
    table, passed = summarise(records)
    print(table, flush=True)
    if any(r.get("status") == "ok" for r in records):
        print("\n" + summarise(records, "z_law")[0], flush=True)
    emcee = summarise_emcee(records)
    if emcee:
        print("\n" + emcee, flush=True)
    return 0 if passed else 1


if __name__ == "__main__":
    sys.exit(main())
