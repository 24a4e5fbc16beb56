"""Bring your own data: a mission's files in, transits, least squares and posterior out.

    python examples/bring_your_own_data/byod.py [--out DIR] [--rings N] [--max-steps N]

Writes, in DIR (default chains/byod), the files a mission would hand over,
in formats that are not the package's own ECSV:

* ``attitude.fits``: the pointing periods as a FITS binary table (start,
  end as ISO UTC strings, spin axis in ecliptic degrees), with irregular
  dwell times of 2360-3904 s and 5-minute manoeuvres between them, the
  axis on Planck's cycloid (7.5 deg, six months; examples/planck_2009.toml),
  rewritten after the simulation with the axes as the star tracker reports
  them;
* ``orbit.csv``: the satellite's orbit as a Horizons-like vector table
  (JDTDB, X, Y, Z [km], VX, VY, VZ [km/s], J2000 ecliptic, about the
  Sun), daily, from the package's Lissajous preset;
* ``focal_plane.fits``: the focal plane as a RIMO-style FITS table
  (DETECTOR, CHANNEL, PHI_UV, THETA_UV, PSI_UV, FWHM, ...; Level-S angles;
  planck_bayes/mission/focalplane_io.py), read through ``[focal_plane]
  format = "rimo"``;
* ``mission.toml``: the configuration naming these files (relative paths);
* ``detections.csv``: the detection list, a plain CSV with the columns of
  docs/data.md (planck_bayes/detections/csv.py), here simulated from those
  files (standing in for a pipeline's output; the truth is kept apart in
  ``truth.json``).

Then, from the files alone, through the command line:

    planck-bayes transits --config DIR/mission.toml
    planck-bayes sample DIR/detections.csv --config DIR/mission.toml \
        --chains-dir DIR --run byod --json DIR/byod.json

(``sample`` starts from the paper's least squares, kept in DIR/byod.nc's
``lsq_estimate_arcsec``; the script also solves them through the API for
their formal errors), printed beside the truth.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from astropy.time import Time

from planck_bayes.cli import main as cli
from planck_bayes.detections.csv import read_detections_csv, write_detections_csv
from planck_bayes.detections.observations import Observations
from planck_bayes.lsq.method import solve
from planck_bayes.mission import ephemeris as eph
from planck_bayes.mission.attitude import AttitudeTable, read_attitude, write_attitude
from planck_bayes.config import load_config
from planck_bayes.mission.focalplane import load_focal_plane
from planck_bayes.mission.focalplane_io import focal_plane_of
from planck_bayes.mission.focalplane_io import write_rimo
from planck_bayes.mission.orbit import LissajousObserver, write_orbit_table
from planck_bayes.mission.scanning import PrecessionalLaw
from planck_bayes.simulation.simulator import simulate
from planck_bayes.units import ARCMIN, ARCSEC, DEG

SURVEY_START = "2009-08-12"  # the cycloid's phase is that of examples/planck_2009.toml
START = "2009-10-31"  # a few days before the November 2009 transits of Mars and Jupiter
MEAN_STEP_HOURS = 0.81168  # one 2' step of the reference per 2922 s (planck_2009.toml)


def write_inputs(out: Path, *, n_rings: int = 400, seed: int = 2009) -> Path:
    """Write attitude.fits, orbit.csv, focal_plane.fits and mission.toml in ``out``.

    Returns the TOML's path.
    """
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    t0 = float(Time(START, scale="utc").tdb.jd)
    interval_d = rng.uniform(2360.0, 3904.0, n_rings) / 86400.0  # manoeuvre to manoeuvre
    start = t0 + np.concatenate([[0.0], np.cumsum(interval_d[:-1])])
    end = start + interval_d - 300.0 / 86400.0  # 5-minute manoeuvres
    # the axis on the cycloid, its reference point advancing steadily since the survey start
    t_survey = Time(SURVEY_START, scale="utc")
    lambda0 = (float(eph.sun_longitude(t_survey)) + 180.0) * DEG
    steps = (0.5 * (start + end) - float(t_survey.tdb.jd)) * 24.0 / MEAN_STEP_HOURS
    lon, lat = PrecessionalLaw(theta=2.0 * ARCMIN, amplitude=7.5 * DEG, n_p=2.0).spin_axis(
        steps, lambda0)
    write_attitude(AttitudeTable(start, end, lon, lat), out / "attitude.fits")

    days = np.arange(np.floor(start[0]) - 1.0, np.ceil(end[-1]) + 2.0)
    orbit = LissajousObserver(epoch_jd_tdb=float(t_survey.tdb.jd))
    write_orbit_table(out / "orbit.csv", days, orbit, frame="ecliptic", center="sun")

    write_rimo(load_focal_plane(), out / "focal_plane.fits")
    toml = out / "mission.toml"
    toml.write_text(
        "# written by examples/bring_your_own_data/byod.py\n"
        f"seed = {seed}\n\n"
        "[mission]\n"
        "boresight_deg = 85.0\n\n"
        "[focal_plane]\n"
        'file = "focal_plane.fits"\n'
        'format = "rimo"\n\n'
        "[attitude]\n"
        'file = "attitude.fits"\n'
        'time_scale = "utc"\n\n'
        "[orbit]\n"
        'kind = "table"\n'
        'file = "orbit.csv"\n'
        'frame = "ecliptic"\n'
        'center = "sun"\n\n'
        "[noise]\n"
        "n_circles = 48.7\n")
    return toml


def write_detections(toml: Path) -> Path:
    """The detection list of the mission in ``toml``, simulated, as plain
    CSV (detections.csv, :func:`write_detections_csv`); its truth apart
    (truth.json).

    The simulation takes the attitude file's axes as the true ones; the
    file is then rewritten with the axes as the star tracker reports them
    (the simulator's ring table: the true axes plus the ``[noise]``
    star-tracker errors), as a mission's attitude history holds them.
    """
    config = load_config(toml)
    sim = simulate(config)
    planned = read_attitude(config.attitude.file, time_scale=config.attitude.time_scale)
    reported = AttitudeTable(planned.start_jd_tdb, planned.end_jd_tdb,
                             np.asarray(sim.rings["spin_lon_deg"]) * DEG,
                             np.asarray(sim.rings["spin_lat_deg"]) * DEG)
    write_attitude(reported, config.attitude.file)
    path = toml.parent / "detections.csv"
    write_detections_csv(sim.detections, path)
    truth = {k.removesuffix("_arcsec"): v for k, v in sim.truth.calibration.as_arcsec().items()}
    (toml.parent / "truth.json").write_text(json.dumps(truth, indent=1) + "\n")
    return path


def least_squares(toml: Path, detections: Path):
    """The paper's least squares from the files, through the API:
    :func:`read_detections_csv` with the ring table of the attitude file."""
    config = load_config(toml)
    rings = read_attitude(config.attitude.file,
                          time_scale=config.attitude.time_scale).ring_table().to_table()
    det = read_detections_csv(detections, focal_plane=focal_plane_of(config), rings=rings)
    return solve(Observations.from_tables(det, rings, config))


def fit(toml: Path, detections: Path, *, max_steps: int = 600, progress: bool = False,
        run: str = "byod") -> dict:
    """Transits, least squares and posterior from the files alone, each
    through the command line (the least squares through the API too).

    Returns
    -------
    dict
        ``transits`` (the rows of ``transits --json``), ``lsq`` (the
        :class:`~planck_bayes.lsq.method.LSQResult` of the API),
        ``summary`` (the rows of ``sample --json``), ``nc`` (RUN.nc).
    """
    out = toml.parent
    status = cli(["transits", "--config", str(toml), "--json", str(out / "transits.json")])
    if status != 0:
        raise SystemExit(f"planck-bayes transits failed ({status})")
    lsq = least_squares(toml, detections)
    status = cli(["lsq", str(detections), "--config", str(toml), "--json", str(out / "lsq.json")])
    if status != 0:  # the same least squares through the command line
        raise SystemExit(f"planck-bayes lsq failed ({status})")
    argv = ["sample", str(detections), "--config", str(toml), "--chains-dir", str(out),
            "--run", run, "--json", str(out / f"{run}.json"), "--max-steps", str(max_steps)]
    status = cli(argv + ([] if progress else ["--no-progress"]))
    if status != 0:
        raise SystemExit(f"planck-bayes sample failed ({status})")
    return {"transits": json.loads((out / "transits.json").read_text()), "lsq": lsq,
            "summary": json.loads((out / f"{run}.json").read_text()), "nc": out / f"{run}.nc"}


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="chains/byod", help="where to write (default chains/byod)")
    ap.add_argument("--rings", type=int, default=400, help="pointing periods (default 400)")
    ap.add_argument("--max-steps", type=int, default=600, help="emcee steps (default 600)")
    args = ap.parse_args(argv)
    out = Path(args.out)
    toml = write_inputs(out, n_rings=args.rings)
    result = fit(toml, write_detections(toml), max_steps=args.max_steps)
    truth = json.loads((out / "truth.json").read_text())
    print("transits (planck-bayes transits --config):")
    for t in result["transits"]:
        print(f"  {t['planet']:8s} {t['start']} .. {t['end']}  {t['n_detections']} detections")
    lsq = result["lsq"]
    post = {r["parameter"]: r for r in result["summary"]}
    print(f"{'parameter':11s} {'truth':>8s} {'lsq':>9s} {'+-':>6s} {'posterior':>9s} {'sd':>6s}"
          "   [arcsec]")
    for name in lsq.names:
        p = post[name]
        print(f"{name:11s} {truth[name]:8.2f} {lsq.estimate(name) / ARCSEC:9.2f} "
              f"{lsq.errors[name] / ARCSEC:6.2f} {p['mean']:9.2f} {p['sd']:6.2f}")
    print(f"wrote {result['nc']} and {result['nc'].with_suffix('.h5')}")
    result["truth"] = truth
    return result


if __name__ == "__main__":
    main()
