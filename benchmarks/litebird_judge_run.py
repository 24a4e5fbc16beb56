"""The judge by an outside simulator, run: R realisations
of generate (litebird_sim) -> ``planck-bayes detect`` -> ``planck-bayes
sample``, and the z of the six globals against their truths.

    python benchmarks/litebird_judge_run.py --work-dir DIR [--realisations 50]
        [--seed 19] [--minutes 10] [--max-steps 4000] [--keep]

needs litebird_sim (``pip install ".[interop]"``). Realisation k:

1. **Its truth**, drawn from :data:`PRIOR` with ``numpy.random.default_rng(
   SeedSequence([seed, k]))``: each of the six globals uniform within +-
   ``GLOBAL_HALFWIDTH_ARCSEC`` (40) of the built-in truth (10, 5, 20, -10,
   60, 30 arcsec), and every detector's (dx, dy) normal with
   ``OFFSET_SD_ARCSEC`` (3) arcsec sd. The mission's seed (the star
   tracker's errors, the on-board phases, the noise, emcee's walkers) is
   the same SeedSequence's first word. The mission (:data:`MISSION`): the
   built-in 10950 hourly rings from 2008-07-01, Jupiter only, six
   detectors across the focal plane (two LFI 70 GHz horns at the edge, 4.4
   deg apart; 143, 217, 353 and 857 GHz), so that the roll is measured, and
   Jupiter's two transits of them (2008-09-25 to 30 and 2009-05-15 to 20,
   7.7 months apart), so that the drifts are; ``noise.nutation_arcsec = 0``
   and ``noise.sigma_nu_arcsec = 0``, which the generator does not make;
   the star tracker's 1 arcsec per coordinate and ring is in the data and in
   the posterior.
2. **generate**: ``benchmarks/litebird_judge.py -o DIR/k --config
   DIR/k/judge.toml --minutes M`` (litebird_sim's pointing of the true
   instrument, Jupiter in circular Gaussian beams at the focal plane's
   rates, litebird_sim's white and 1/f noise, ``write_list_of_observations``;
   only the rings where a detector sees Jupiter, M minutes about each ring's
   middle), run in this process.
3. **detect**: ``planck-bayes detect DIR/k/tod/*.h5 --config
   DIR/k/judge.toml --time-scale tdb -o DIR/k/detections.ecsv`` (the
   generator's time stamps are TDB).
4. **sample**: ``planck-bayes sample DIR/k/detections.ecsv --detectors all
   --marginalise-offsets --max-steps N --json ...`` (emcee until converged
   by docs/bayes.md's rule, or N steps): the six globals with every
   detector's offsets marginalised under the gauge prior, the globals then
   describe the mean focal plane.
5. **z** = (posterior mean - truth) / posterior sd of each global, the truth
   carried into the posterior's gauge exactly as ``sample``'s truth column
   carries it (``bayes.job.truth_arcsec`` with a posterior whose
   ``gauge`` is set): ``bayes.gauge.to_posterior_gauge`` with the gauge
   matrix of the six sampled detectors' nominal positions
   (``bayes.priors.gauge_matrix``, what ``Posterior.gauge`` is with every
   detector sampled). The true offsets' mean and rotation move into the
   globals; the z of each gauged offset is recorded too.

One JSON line per realisation is appended to ``DIR/records.jsonl`` (flushed
and synced: an interruption loses at most the realisation under way; a
rerun skips the realisations recorded, failures included, and a damaged
last line is dropped with a warning); each realisation's files are removed
once recorded (``--keep`` keeps them). The summary, per global: mean z, rms
z, the coverage of mean +- 1 and 1.96 sd (68 % and 95 %) and of the 68 %
HDI, against the issue's criterion: rms z within 1 +- 0.15 and |mean z| <
0.3. Exit status 0 when every global passes, 1 when one fails, 2 on bad
input. ``--summary-only`` prints the summary of the records as they are.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _judge_records as _records  # noqa: E402  (benchmarks/_judge_records.py)

GLOBALS = ("psi_ref0", "psi_ref1", "alpha_frp0", "alpha_frp1", "rho0", "rho1")
#: the built-in truth the globals are drawn about [arcsec]
CENTRE_ARCSEC = {"psi_ref0": 10.0, "psi_ref1": 5.0, "alpha_frp0": 20.0, "alpha_frp1": -10.0,
                 "rho0": 60.0, "rho1": 30.0}
GLOBAL_HALFWIDTH_ARCSEC = 40.0
OFFSET_SD_ARCSEC = 3.0
PRIOR = (f"each global uniform within +-{GLOBAL_HALFWIDTH_ARCSEC:g} arcsec of "
         f"{CENTRE_ARCSEC}; every detector's dx, dy normal, sd {OFFSET_SD_ARCSEC:g} arcsec")
DETECTORS = ("LFI-18M", "LFI-23M", "217-1", "857-4", "143-5", "353-8")
#: the judge's mission: the built-in one, Jupiter, six detectors, no nutation
MISSION = f"""
[mission]
detectors = {json.dumps(list(DETECTORS))}
planets = ["jupiter"]

[noise]
nutation_arcsec = 0.0
sigma_nu_arcsec = 0.0

[tod]
time_scale = "tdb"
"""
#: the issue's criterion
RMS_BAND = 0.15
MEAN_MAX = 0.3


def _parse(argv):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--work-dir", required=True, type=Path,
                   help="scratch directory: each realisation's files and records.jsonl")
    p.add_argument("--records", type=Path, help="default WORK_DIR/records.jsonl")
    p.add_argument("--realisations", type=int, default=50)
    p.add_argument("--seed", type=int, default=19, help="base seed (default 19)")
    p.add_argument("--minutes", type=float, default=10.0, help="data per ring [min] (default 10)")
    p.add_argument("--max-steps", type=int, default=4000, help="emcee's cap (default 4000)")
    p.add_argument("--keep", action="store_true", help="keep each realisation's files")
    p.add_argument("--summary-only", action="store_true", help="summarise the records, run nothing")
    args = p.parse_args(argv)
    if args.realisations < 1:
        p.error(f"--realisations {args.realisations}: must be >= 1")
    return args


def draw_truth(seed: int, k: int) -> dict:
    """Realisation ``k``'s truth [arcsec] and mission seed, from
    ``SeedSequence([seed, k])``."""
    ss = np.random.SeedSequence([seed, k])
    rng = np.random.default_rng(ss)
    globals_ = {n: CENTRE_ARCSEC[n] + float(rng.uniform(-GLOBAL_HALFWIDTH_ARCSEC,
                                                         GLOBAL_HALFWIDTH_ARCSEC))
                for n in GLOBALS}
    d = rng.standard_normal((len(DETECTORS), 2)) * OFFSET_SD_ARCSEC
    offsets = {n: [float(a), float(b)] for n, (a, b) in zip(DETECTORS, d)}
    mission_seed = int(ss.generate_state(1)[0])
    return {"globals": globals_, "offsets": offsets, "mission_seed": mission_seed}


def mission_toml(truth: dict) -> str:
    g = truth["globals"]
    lines = [f"seed = {truth['mission_seed']}", MISSION, "[truth]"]
    lines += [f"{n}_arcsec = {g[n]!r}" for n in GLOBALS]
    lines += ['detector_offsets = "none"', "", "[truth.offsets]"]
    lines += [f'"{n}" = [{a!r}, {b!r}]' for n, (a, b) in truth["offsets"].items()]
    return "\n".join(lines) + "\n"


def gauged_truth(config, truth: dict) -> dict:
    """The truth in the posterior's gauge [arcsec]: its globals and
    offsets as ``sample --detectors all`` compares them (module notes)."""
    from planck_bayes.bayes.model.gauge import to_posterior_gauge
    from planck_bayes.bayes.model.priors import gauge_matrix
    from planck_bayes.mission.focalplane_io import focal_plane_of
    from planck_bayes.model.geometry import CalibrationParameters
    from planck_bayes.units import ARCSEC, DEG

    fp = focal_plane_of(config)
    names = [str(n) for n in fp.names]
    dx = np.array([truth["offsets"][n][0] for n in names]) * ARCSEC
    dy = np.array([truth["offsets"][n][1] for n in names]) * ARCSEC
    cal = CalibrationParameters.from_arcsec(**truth["globals"])
    g = to_posterior_gauge(cal, dx, dy, x=fp.x, y=fp.y, gauge=gauge_matrix(fp.x, fp.y),
                           boresight=config.mission.boresight_deg * DEG)
    out = dict(zip(GLOBALS, (float(v) for v in g.calibration.as_vector() / ARCSEC)))
    for n, a, b in zip(names, g.dx / ARCSEC, g.dy / ARCSEC):
        out[f"dx[{n}]"], out[f"dy[{n}]"] = float(a), float(b)
    out["gauge_residual_arcsec"] = g.residual / ARCSEC
    return out


def _generator():
    return _records.load_script("litebird_judge")


def _cli(*argv, log):
    """``planck-bayes ARGV`` in a child process; its output to ``log``."""
    return _records.cli(*argv, log=log)


def run_one(k: int, args, generator) -> dict:
    """Realisation ``k``: its record (module notes)."""
    from planck_bayes.config import load_config

    t0 = time.perf_counter()
    truth = draw_truth(args.seed, k)
    out = args.work_dir / f"r{k:04d}"
    if out.exists():
        shutil.rmtree(out)  # a realisation cut short: start it again
    out.mkdir(parents=True)
    config_path = out / "judge.toml"  # the generator copies it to mission.toml
    config_path.write_text(mission_toml(truth), encoding="utf-8")
    config = load_config(config_path)
    record = {"k": k, "seed": args.seed, "mission_seed": truth["mission_seed"],
              "truth_arcsec": truth["globals"], "offsets_arcsec": truth["offsets"],
              "minutes": args.minutes, "max_steps": args.max_steps}
    log = out / "log.txt"
    timing = {}
    t = time.perf_counter()
    status = generator.main(["-o", str(out), "--config", str(config_path),
                             "--minutes", str(args.minutes)])
    timing["generate_s"] = time.perf_counter() - t
    if status != 0:
        return {**record, "status": "failed", "stage": "generate", "exit": status, **timing}
    t = time.perf_counter()
    detections = out / "detections.ecsv"
    status = _cli("detect", *sorted((out / "tod").glob("*.h5")), "--config", config_path,
                  "--time-scale", "tdb", "-o", detections, "--no-progress", log=log)
    timing["detect_s"] = time.perf_counter() - t
    if status != 0:
        return {**record, "status": "failed", "stage": "detect", "exit": status, **timing,
                "log": log.read_text(encoding="utf-8")[-2000:]}
    t = time.perf_counter()
    summary = out / "summary.json"
    status = _cli("sample", detections, "--detectors", "all", "--marginalise-offsets",
                  "--max-steps", args.max_steps, "--strict", "--chains-dir", out / "chains",
                  "--run", "judge", "--json", summary, "--no-progress", log=log)
    timing["sample_s"] = time.perf_counter() - t
    if status not in (0, 3) or not summary.is_file():
        return {**record, "status": "failed", "stage": "sample", "exit": status, **timing,
                "log": log.read_text(encoding="utf-8")[-2000:]}
    rows = {r["parameter"]: r for r in json.loads(summary.read_text(encoding="utf-8"))}
    gauged = gauged_truth(config, truth)
    z, inside_hdi = {}, {}
    for name, row in rows.items():
        if name in gauged:
            z[name] = (row["mean"] - gauged[name]) / row["sd"]
            inside_hdi[name] = bool(row["hdi_low"] <= gauged[name] <= row["hdi_high"])
    n_det = sum(1 for line in detections.read_text(encoding="utf-8").splitlines()
                if line and not line.startswith("#")) - 1
    record.update({
        "status": "ok", "converged": status == 0, "n_detections": n_det,
        "gauged_truth_arcsec": gauged,
        "posterior": {n: {"mean": r["mean"], "sd": r["sd"], "hdi_low": r["hdi_low"],
                          "hdi_high": r["hdi_high"], "r_hat": r["r_hat"]} for n, r in rows.items()},
        "z": z, "in_hdi68": inside_hdi, **timing, "total_s": time.perf_counter() - t0})
    if not args.keep:
        shutil.rmtree(out)
    return record


def read_records(path: Path) -> list[dict]:
    return _records.read_records(path, "litebird_judge_run")


_append = _records.append


def summarise(records: list[dict]) -> tuple[str, bool]:
    """The table (Markdown) and whether every global passes."""
    ok = [r for r in records if r.get("status") == "ok"]
    failed = [r for r in records if r.get("status") != "ok"]
    lines = [f"{len(ok)} realisations ({sum(r['converged'] for r in ok)} converged by the rule, "
             f"{len(failed)} failed"
             + (": " + ", ".join(f"k={r['k']} at {r['stage']}" for r in failed) if failed else "")
             + "); z = (posterior mean - truth in the posterior's gauge) / posterior sd.", "",
             "| parameter | mean z | rms z | 68 % (|z| < 1) | 95 % (|z| < 1.96) | 68 % HDI | pass |",
             "|---|---:|---:|---:|---:|---:|---|"]
    passed = bool(ok)
    for name in GLOBALS:
        z = np.array([r["z"][name] for r in ok])
        if not z.size:
            continue
        mean, rms = float(np.mean(z)), float(np.sqrt(np.mean(z**2)))
        good = abs(rms - 1.0) <= RMS_BAND and abs(mean) < MEAN_MAX
        passed &= good
        hdi = np.mean([r["in_hdi68"][name] for r in ok])
        lines.append(f"| {name} | {mean:+.3f} | {rms:.3f} | {np.mean(np.abs(z) < 1):.2f} | "
                     f"{np.mean(np.abs(z) < 1.96):.2f} | {hdi:.2f} | {'yes' if good else 'NO'} |")
    offsets = [v for r in ok for n, v in r["z"].items() if n.startswith(("dx[", "dy["))]
    if offsets:
        o = np.array(offsets)
        lines += ["", f"the {len(DETECTORS)} detectors' gauged offsets, {o.size} z together: "
                  f"mean {np.mean(o):+.3f}, rms {np.sqrt(np.mean(o**2)):.3f}, "
                  f"68 % {np.mean(np.abs(o) < 1):.2f}, 95 % {np.mean(np.abs(o) < 1.96):.2f}"]
    if ok:
        cost = np.array([[r["generate_s"], r["detect_s"], r["sample_s"], r["total_s"]] for r in ok])
        g, d, s, t = np.median(cost, axis=0)
        lines += ["", f"median cost of a realisation: {t:.0f} s (generate {g:.0f} s, detect {d:.0f} s, "
                  f"sample {s:.0f} s); median {int(np.median([r['n_detections'] for r in ok]))} detections"]
    lines += ["", f"criterion: rms z within 1 +- {RMS_BAND:g} and |mean z| < {MEAN_MAX:g} for every "
              f"global; verdict: {'PASS' if passed else 'FAIL'}"]
    return "\n".join(lines), passed


def main(argv=None) -> int:
    args = _parse(argv)
    args.work_dir.mkdir(parents=True, exist_ok=True)
    records_path = args.records or args.work_dir / "records.jsonl"
    records = read_records(records_path)
    if not args.summary_only:
        seen = {(r["seed"], r["k"]) for r in records}
        todo = [k for k in range(args.realisations) if (args.seed, k) not in seen]
        print(f"litebird_judge_run: {len(todo)} of {args.realisations} realisations to run "
              f"(prior: {PRIOR}); records in {records_path}", flush=True)
        generator = _generator() if todo else None
        for i, k in enumerate(todo):
            record = run_one(k, args, generator)
            _append(records_path, record)
            records.append(record)
            if record["status"] == "ok":
                zs = " ".join(f"{n}={record['z'][n]:+.2f}" for n in GLOBALS)
                print(f"[{i + 1}/{len(todo)}] k={k}: {record['n_detections']} detections, "
                      f"{record['total_s']:.0f} s, converged {record['converged']}; z {zs}", flush=True)
            else:
                print(f"[{i + 1}/{len(todo)}] k={k}: FAILED at {record['stage']} "
                      f"(exit {record['exit']})", flush=True)
    records = [r for r in records if r["seed"] == args.seed and r["k"] < args.realisations]
    table, passed = summarise(records)
    print(table, flush=True)
    return 0 if passed else 1


if __name__ == "__main__":
    sys.exit(main())
