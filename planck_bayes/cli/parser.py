"""The argument parser: every command's options and help."""

from __future__ import annotations

import argparse

from planck_bayes import __version__
from planck_bayes.cli._common import (EXIT_NOT_CONVERGED, _add_mission_options, _mc_options,
                                      _sampler_options)
from planck_bayes.cli.compare import _cmd_compare
from planck_bayes.cli.detect import _cmd_detect
from planck_bayes.cli.forecast import _cmd_forecast
from planck_bayes.cli.paper import _cmd_bias, _cmd_figures, _cmd_tables
from planck_bayes.cli.reproduce import _cmd_reproduce
from planck_bayes.cli.sample import _cmd_corner, _cmd_lsq, _cmd_sample
from planck_bayes.cli.simulate import _cmd_simulate, _cmd_transits
from planck_bayes.cli.validate import _cmd_validate

__all__ = ["build_parser"]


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
  TOD files (the package's HDF5 layout, each stating its time scale;
  litebird_sim's, whose time scale comes from --time-scale or [tod]
  time_scale; or TOAST 3's observations, UTC, their boresight frame given
  by --toast-coord); the mission of --config (focal plane, boresight, planets,
  noise.snr_min, [tod] window_fwhm, [attitude] when the files hold no
  pointing periods), then --start, --rings, --strategy and --seed over it.
writes:
  -o FILE (default chains/detections.ecsv; CSV when FILE ends .csv) and
  beside it FILE's stem + .rings.ecsv, which `lsq` and `sample` read; a
  summary line on standard error. With [scanning] law = "spinning" (a
  continuous scan): one detection per crossing, -o FILE the crossing table
  (ECSV, docs/detect.md), no ring table.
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
  Or a crossing table of a continuous scan (`simulate`'s or `detect`'s),
  each crossing's attitude the scanning law's, or with --attitude TOD...
  the attitude streams of those files.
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

    p = sub.add_parser("simulate", help="simulate a detection list (ECSV; a continuous scan: "
                                        "its crossing table)")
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
    p.add_argument("--toast-coord", choices=("C", "E"), default="C",
                   help="frame of TOAST files' boresight quaternions, which the files do not "
                        "state: C equatorial (TOAST's default), E TOAST's ecliptic (default C)")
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
    p.add_argument("--attitude", nargs="+", metavar="TOD",
                   help="with a crossing table: each crossing's attitude from these time-ordered "
                        "data files' attitude (the files detect read), not the scanning law's")
    p.add_argument("--time-scale", choices=("tdb", "tt", "utc", "tai"),
                   help="time scale of --attitude files that do not state theirs (default the "
                        "crossing table's [tod] time_scale)")
    p.add_argument("--toast-coord", choices=("C", "E"), default="C",
                   help="frame of TOAST files' boresight quaternions (with --attitude; default C)")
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
                        "(default 217-1,LFI-27M,LFI-18M,857-1; on a continuous scan the focal "
                        "plane's first and last)")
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
