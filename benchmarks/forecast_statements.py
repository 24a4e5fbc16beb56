"""The paper's planning statements checked by the forecast (docs/forecast.md):
Mars (January against July 2008 starts), sinusoidal against precessional
scanning, the longest transit-free gap over start dates in 2008-2009, and
what a linear drift then needs. Writes docs/figures/forecast_*.png and
prints the figures the doc quotes.

    PYTHONPATH=$PWD python benchmarks/forecast_statements.py
"""

from __future__ import annotations

import time
from pathlib import Path

import astropy.units as u
import numpy as np
from astropy.time import Time

from planck_bayes._io import atomic_path
from planck_bayes.studies.forecast import Grid, end_anchor, forecast
from planck_bayes.studies.forecast_plots import plot_drift_anchor, plot_gaps, plot_sd_vs_start
from planck_bayes.config import Config
from planck_bayes.mission.ephemeris import PLANETS

OUT = Path(__file__).resolve().parents[1] / "docs" / "figures"
NO_MARS = [p for p in PLANETS if p != "mars"]


def weekly(first, last):
    t0, t1 = Time(first), Time(last)
    n = int((t1 - t0).to_value(u.day) // 7) + 1
    return [(t0 + 7 * k * u.day).iso[:10] for k in range(n)]


def save(fig, name):
    with atomic_path(OUT / name, ".png") as tmp:
        fig.savefig(tmp, dpi=100, format="png")
    print(f"wrote docs/figures/{name}")


def table(points, names=("psi_ref0", "psi_ref1", "alpha_frp0", "alpha_frp1", "rho0", "rho1")):
    for p in points:
        cells = ", ".join(f"{k.split('__')[1]}={'+'.join(v) if isinstance(v, list) else v}"
                          for k, v in p.overrides.items())
        print(f"  {cells}: " + " ".join(f"{n}={p.sd[p.names.index(n)]:.4f}" for n in names)
              + f"  gap {p.longest_gap_days:.0f} d ({p.longest_gap_at})")


def main() -> None:
    base = Config()
    t0 = time.perf_counter()
    # 1. Mars: starts from January to July 2008, with and without Mars
    mars = forecast(Grid(base, {"mission__start": weekly("2008-01-01", "2008-07-01"),
                                "mission__planets": [list(PLANETS), NO_MARS]}), lsq=False)
    save(plot_sd_vs_start(mars), "forecast_mars.png")
    print("Mars:")
    table([p for p in mars if p.config.mission.start in ("2008-01-01", "2008-07-01")])
    jan = [p for p in mars if p.config.mission.start == "2008-01-01"]
    print("  January, without / with Mars:", np.round(jan[1].sd / jan[0].sd, 3))
    # 2. the scanning law over a year of start dates
    scan = forecast(Grid(base, {"mission__start": weekly("2008-01-01", "2008-12-30"),
                                "mission__strategy": ["sinusoidal", "precessional"]}), lsq=False)
    save(plot_sd_vs_start(scan), "forecast_scanning.png")
    july = [p for p in scan if p.config.mission.start == "2008-07-01"]
    print("  2008-07-01, precessional / sinusoidal:", np.round(july[1].sd / july[0].sd, 3))
    sin = np.array([p.sd for p in scan if p.config.mission.strategy == "sinusoidal"])
    pre = np.array([p.sd for p in scan if p.config.mission.strategy == "precessional"])
    ratio = pre / sin
    print("Scanning: precessional / sinusoidal sd over 52 starts: median",
          np.round(np.median(ratio, 0), 3), "range", np.round(ratio.min(0), 3),
          np.round(ratio.max(0), 3))
    print("  starts with every ratio within 20 %:",
          int(np.sum(np.all(np.abs(ratio - 1) < 0.2, axis=1))), "of", len(ratio))
    # 3. the longest gap over start dates in 2008-2009
    gaps = forecast(Grid(base, {"mission__start": weekly("2008-01-01", "2009-12-31")}), lsq=False)
    save(plot_gaps(gaps), "forecast_gaps.png")
    save(plot_sd_vs_start(gaps), "forecast_sd_2008_2009.png")
    longest = max(gaps, key=lambda p: p.longest_gap_days)
    print(f"Gaps: longest {longest.longest_gap_days:.0f} d for a start on "
          f"{longest.config.mission.start} (at the {longest.longest_gap_at}); "
          f"{sum(p.longest_gap_days > 140 for p in gaps)} of {len(gaps)} starts have a gap "
          f"over 140 d, {sum(p.longest_gap_days > 140 and p.longest_gap_at == 'end' for p in gaps)}"
          " of them at the end")
    short = min(gaps, key=lambda p: p.longest_gap_days)
    print(f"  shortest longest gap {short.longest_gap_days:.0f} d ({short.config.mission.start})")
    # 4. the drift: the worst end gap against the best start of the grid
    ends = [p for p in gaps if p.longest_gap_at == "end"]
    worst = max(ends, key=lambda p: p.longest_gap_days) if ends else longest
    best = min(gaps, key=lambda p: p.sd[1])
    print(f"Drift: start {worst.config.mission.start} (gap {worst.longest_gap_days:.0f} d at the "
          f"{worst.longest_gap_at}):")
    table([worst, best])
    for sigma in (0.1, 0.3, 1.0, 3.0):
        print(f"  with an end check of {sigma} arcsec: "
              + " ".join(f"{n}={v:.4f}" for n, v in zip(worst.names, end_anchor(worst, sigma))))
    sigmas = np.logspace(-3, 1, 401)
    for k in (1, 3, 5):
        sd = np.array([end_anchor(worst, v)[k] for v in sigmas])
        ok = sigmas[sd <= best.sd[k]]
        need = f"{ok.max():.3f} arcsec" if len(ok) else "not reachable"
        print(f"  {worst.names[k]}: an end check as good as the best start needs an error of {need}")
    save(plot_drift_anchor([worst, best], np.logspace(-2, 1, 31)), "forecast_drift.png")
    print(f"total {time.perf_counter() - t0:.0f} s for {len(mars) + len(scan) + len(gaps)} missions")


if __name__ == "__main__":
    main()
