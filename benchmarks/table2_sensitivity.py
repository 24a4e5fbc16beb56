"""What sets the Table 2 errors: the single-transit Monte Carlo under
variants of the noise model, with the detection counts.

    python benchmarks/table2_sensitivity.py [R]

Prints, per variant, the Monte Carlo dispersion [arcsec] of the
instantaneous psi_ref, alpha_FRP and rho at each planet's first transit
(start 2008-01-01), and the number of detections of each transit. The
variants are evidence for docs/lsq.md, not settings: the package's
defaults are the paper's values.
"""

import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))


from planck_bayes.config import Config  # noqa: E402
from planck_bayes.studies.montecarlo import run_monte_carlo  # noqa: E402
from planck_bayes.detections.transits import find_transits  # noqa: E402
from planck_bayes.simulation.simulator import simulate  # noqa: E402
from planck_bayes.studies.tables import PAPER_TABLE2, PLANET_ORDER  # noqa: E402
from planck_bayes.units import ARCSEC  # noqa: E402

VARIANTS = {
    "default (paper's values)": {},
    "no nutation": {"noise__nutation_arcsec": 0.0},
    "no star-tracker error": {"noise__star_tracker_arcsec": 0.0},
    "no nutation, no star tracker": {"noise__nutation_arcsec": 0.0, "noise__star_tracker_arcsec": 0.0},
    "ring noise x sqrt(2) (30 circles a ring)": {"noise__n_circles": 30.0},
}


def main():
    r = int(sys.argv[1]) if len(sys.argv) > 1 else 100
    base = Config().override(mission__start="2008-01-01", mission__n_rings=6000)
    print(f"{r} realisations per variant; paper's Table 2 for reference (arcsec):")
    for row, vals in PAPER_TABLE2.items():
        print(f"  {row:16s} " + " ".join(f"{p}={vals[p]:.2f}" for p in PLANET_ORDER))
    for name, ov in VARIANTS.items():
        cfg = base.override(**ov)
        counts = {}
        for t in find_transits(simulate(cfg).detections):
            counts.setdefault(t["planet"], t["n_detections"])
        mc = run_monte_carlo(cfg, realisations=r, progress=False)
        print(f"\n{name}")
        print("  planet    detections  sigma_psi_ref  sigma_alpha_frp  sigma_rho   [arcsec]")
        for p in PLANET_ORDER:
            est, _ = mc.single[f"{p}#1"]
            d = est.std(axis=0, ddof=1) / ARCSEC
            print(f"  {p:9s} {counts[p]:10d} {d[0]:14.3f} {d[1]:16.3f} {d[2]:10.2f}")


if __name__ == "__main__":
    main()
