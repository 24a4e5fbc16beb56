"""The ``planck-bayes`` command line: a thin layer over the package.

Bad input -- a bad option, file or value -- gives one line on standard
error naming the field and the value, and exit status 2; no traceback,
and no half-written output file.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

from . import __version__
from .config import Config, load_config
from .errors import InputError, PlanckBayesError

__all__ = ["main"]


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


def _write_text_atomic(path: str, text: str) -> None:
    if path == "-":
        sys.stdout.write(text)
        return
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent)
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.replace(tmp, p)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _markdown_transits(transits) -> str:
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


def _cmd_simulate(args) -> int:
    from .simulate import simulate

    config = _config_from(args)
    t0 = time.perf_counter()
    sim = simulate(config)
    paths = sim.write(args.output)
    print(
        f"simulated {len(sim.detections)} detections on {len(set(sim.detections['ring']))} rings "
        f"in {time.perf_counter() - t0:.2f} s (seed {config.seed})",
        file=sys.stderr,
    )
    for p in paths:
        print(f"wrote {p}", file=sys.stderr)
    return 0


def _cmd_transits(args) -> int:
    from .simulate import find_transits, simulate

    config = _config_from(args)
    transits = find_transits(simulate(config).detections)
    if args.json:
        _write_text_atomic(args.json, json.dumps(transits, indent=2) + "\n")
        if args.json != "-":
            print(f"wrote {args.json}", file=sys.stderr)
    else:
        sys.stdout.write(_markdown_transits(transits))
    return 0


def _cmd_reproduce(args) -> int:
    from .simulate import find_transits, simulate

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
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="planck-bayes",
        description="Geometric calibration of a spinning CMB satellite from planet transits.",
    )
    parser.add_argument("--version", action="version", version=f"planck-bayes {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("simulate", help="simulate a detection list (ECSV)")
    _add_mission_options(p)
    p.add_argument("-o", "--output", default="chains/simulation.ecsv", metavar="FILE",
                   help="detection list to write (default chains/simulation.ecsv); the ring "
                        "table and the truth go beside it as FILE.rings.ecsv and FILE.truth.ecsv")
    p.set_defaults(func=_cmd_simulate)

    p = sub.add_parser("transits", help="list the planetary transits of the focal plane")
    _add_mission_options(p)
    p.add_argument("--json", metavar="FILE", help="write a JSON array to FILE (- for standard output)")
    p.set_defaults(func=_cmd_transits)

    p = sub.add_parser("reproduce", help="run the main job on the configuration (default: built in)")
    _add_mission_options(p)
    p.add_argument("--output-dir", default="chains", metavar="DIR",
                   help="where to write the simulated mission (default chains/)")
    p.set_defaults(func=_cmd_reproduce)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except InputError as exc:
        print(f"planck-bayes: error: {exc}", file=sys.stderr)
        return 2
    except PlanckBayesError as exc:
        print(f"planck-bayes: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("planck-bayes: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
