"""From time streams to the posterior: time-ordered data in, calibration out.

    python examples/from_tod/from_tod.py --out chains/from_tod

The chain a mission runs, on the default mission's first 3100 rings (the
Jupiter and Neptune transits of autumn 2008):

1. ``planck-bayes simulate --tod DIR``: the detectors' time streams around
   every crossing, with the attitude as reconstructed (no calibration in
   it), and -- for the comparison only -- the detection list the simulator
   writes directly;
2. ``planck-bayes detect DIR/tod_*.h5``: the detection step, from the
   streams alone (docs/detect.md);
3. the two detection lists side by side: the phases agree within the
   stated errors;
4. ``planck-bayes lsq`` and ``planck-bayes sample`` on detect's list,
   against the truth.

Every step is the command line's, called in-process (``main([...])``), so
the same commands typed in a shell do the same.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from astropy.table import Table, join

from planck_bayes.cli import main as planck_bayes

MISSION = ["--rings", "3100"]


def compare(direct: Path, detected: Path) -> dict:
    """Detections of both lists matched by (ring, detector, planet): the
    phase difference over the two errors in quadrature [z], and how many.

    The direct list's phases carry the simulator's noise, eq. (9)'s
    velocity-phase term included; the streams carry detector noise alone,
    so detect's own share is its fit's error (``phase_fit_err_arcsec``; its
    ``phase_err_arcsec`` adds ``noise.sigma_nu_arcsec`` for the estimators,
    docs/detect.md)."""
    a = Table.read(direct, format="ascii.ecsv")
    b = Table.read(detected, format="ascii.ecsv")
    key = ["ring", "detector", "planet"]
    both = join(a[key + ["phase_deg", "phase_err_arcsec"]],
                b[key + ["phase_deg", "phase_fit_err_arcsec"]], keys=key,
                table_names=["direct", "detect"])
    diff = (both["phase_deg_detect"] - both["phase_deg_direct"] + 180.0) % 360.0 - 180.0
    z = diff * 3600.0 / np.hypot(both["phase_err_arcsec"], both["phase_fit_err_arcsec"])
    return {"matched": len(both), "direct": len(a), "detect": len(b),
            "phase_z_rms": float(np.sqrt(np.mean(z**2))), "phase_z_mean": float(np.mean(z))}


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default="chains/from_tod", help="where everything is written")
    p.add_argument("--max-steps", type=int, default=3000, help="cap of the posterior's chain")
    args = p.parse_args(argv)
    out = Path(args.out)
    tod = out / "tod"
    direct = out / "direct.ecsv"
    detected = out / "detected.ecsv"

    if not direct.exists():
        assert planck_bayes(["simulate", *MISSION, "--tod", str(tod), "-o", str(direct),
                             "--no-progress"]) == 0
    files = sorted(str(f) for f in tod.glob("tod_*.h5"))
    assert planck_bayes(["detect", *files, *MISSION, "-o", str(detected), "--no-progress"]) == 0
    # detect's list has no truth beside it (a mission's would not): the
    # simulator's, cut to detect's rings (the mission's ring numbers), lets
    # `sample` print the truth beside the posterior
    truth = Table.read(direct.with_name("direct.truth.ecsv"), format="ascii.ecsv")
    rings = Table.read(detected.with_name("detected.rings.ecsv"), format="ascii.ecsv")
    keep = np.isin(truth["ring"], rings["ring"])
    assert keep.sum() == len(rings), "detect's rings are the mission's"
    truth[keep].write(detected.with_name("detected.truth.ecsv"), format="ascii.ecsv",
                      overwrite=True)
    lists = compare(direct, detected)
    print(f"\n## detect against the simulator's own list\n\n{json.dumps(lists, indent=2)}\n")

    lsq_json = out / "lsq.json"
    assert planck_bayes(["lsq", str(detected), "--json", str(lsq_json)]) == 0
    summary = out / "summary.json"
    assert planck_bayes(["sample", str(detected), "--chains-dir", str(out), "--max-steps",
                         str(args.max_steps), "--no-progress", "--json", str(summary)]) == 0
    rows = json.loads(summary.read_text())
    print("\n| parameter | posterior mean | sd | truth | z |\n|---|---:|---:|---:|---:|")
    for r in rows:
        z = (r["mean"] - r["truth"]) / r["sd"]
        print(f"| {r['parameter']} | {r['mean']:.3f} | {r['sd']:.3f} | {r['truth']:.3f} | {z:+.2f} |")
    return {"lists": lists, "posterior": rows, "lsq": json.loads(lsq_json.read_text())}


if __name__ == "__main__":
    main()
