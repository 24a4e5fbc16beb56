"""What ignoring the orbit costs: a mission flown on the Lissajous preset,
fitted by the paper's least squares with that orbit and with the exact L2 point.

    python examples/bring_your_own_data/orbit_matters.py [--rings N] [--start DATE]

Prints, per global parameter, the truth, the estimate with the right
orbit and its formal error, the estimate with the L2 point, and their
difference in formal errors. Default: the built-in mission (10950 rings
from 2008-07-01), a few seconds.
"""

from __future__ import annotations

import argparse

from planck_bayes.detections.observations import Observations
from planck_bayes.lsq.method import solve
from planck_bayes.config import Config
from planck_bayes.simulation.simulator import simulate
from planck_bayes.units import ARCSEC


def compare(config: Config) -> list[dict]:
    """Per global: truth, estimates with the right orbit and with L2 [arcsec]."""
    lissajous = config.override(orbit__kind="lissajous")
    sim = simulate(lissajous)
    right = solve(Observations.from_simulation(sim))
    wrong = solve(Observations.from_tables(sim.detections, sim.rings,
                                           lissajous.override(orbit__kind="l2")))
    truth = sim.truth.calibration
    return [{"parameter": n, "truth": getattr(truth, n) / ARCSEC,
             "right": right.estimate(n) / ARCSEC, "error": right.errors[n] / ARCSEC,
             "l2": wrong.estimate(n) / ARCSEC} for n in right.names]


def main(argv=None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rings", type=int, default=None, help="rings (default: the built-in 10950)")
    ap.add_argument("--start", default=None, help="UTC start (default: the built-in 2008-07-01)")
    args = ap.parse_args(argv)
    rows = compare(Config().override(mission__n_rings=args.rings, mission__start=args.start))
    print("| parameter | truth | Lissajous orbit | formal error | L2 point | difference / error |")
    print("|---|---:|---:|---:|---:|---:|")
    for r in rows:
        print(f"| {r['parameter']} | {r['truth']:.2f} | {r['right']:.3f} | {r['error']:.3f} | "
              f"{r['l2']:.3f} | {(r['l2'] - r['right']) / r['error']:+.0f} |")
    print("All in arcsec.")
    return rows


if __name__ == "__main__":
    main()
