"""examples/bring_your_own_data/byod.py: a mission's own files (FITS
attitude, Horizons-like orbit CSV, RIMO FITS focal plane, CSV detections)
in, transits, least squares and posterior out, through the command line."""

import json
import runpy
from pathlib import Path

import numpy as np
import pytest

from planck_bayes.cli import main as cli_main
from planck_bayes.config import load_config

SCRIPT = Path(__file__).resolve().parents[1] / "examples" / "bring_your_own_data" / "byod.py"


@pytest.fixture(scope="module")
def byod():
    return runpy.run_path(str(SCRIPT), run_name="example")


@pytest.fixture(scope="module")
def files(byod, tmp_path_factory):
    out = tmp_path_factory.mktemp("byod")
    toml = byod["write_inputs"](out, n_rings=250)
    return toml, byod["write_detections"](toml)


def test_files_are_in_external_formats(files):
    toml, det = files
    out = toml.parent
    from astropy.io import fits

    from planck_bayes.detections.csv import CSV_REQUIRED
    from planck_bayes.mission.focalplane import load_focal_plane
    from planck_bayes.mission.focalplane_io import focal_plane_of

    assert (out / "attitude.fits").read_bytes()[:6] == b"SIMPLE"
    assert (out / "orbit.csv").read_text().splitlines()[0] == "JDTDB,X,Y,Z,VX,VY,VZ"
    with fits.open(out / "focal_plane.fits") as hdus:  # RIMO columns, Level-S angles
        assert {"DETECTOR", "PHI_UV", "THETA_UV", "PSI_UV", "FWHM"} <= set(hdus[1].columns.names)
    header = det.read_text().splitlines()[0].split(",")
    assert "%ECSV" not in det.read_text()[:200] and set(CSV_REQUIRED) <= set(header)
    config = load_config(toml)  # relative names resolved against the TOML's folder
    assert config.attitude.file == str((out / "attitude.fits").resolve())
    assert config.orbit.kind == "table" and config.mission.n_rings == 250
    assert config.focal_plane.format == "rimo" and not config.mission.focal_plane
    fp, shipped = focal_plane_of(config), load_focal_plane()
    assert list(fp.names) == list(shipped.names)
    assert np.max(np.abs(fp.x - shipped.x)) < 1e-11 and np.max(np.abs(fp.y - shipped.y)) < 1e-11


def test_transits_and_least_squares_from_the_files(byod, files, capsys):
    toml, det = files
    # the command line reads the same configuration (attitude and orbit files)
    assert cli_main(["transits", "--config", str(toml)]) == 0
    listed = capsys.readouterr().out
    assert "| jupiter | 2009-11-0" in listed and "| mars |" in listed
    from planck_bayes.detections.csv import read_detections_csv
    from planck_bayes.detections.transits import find_transits
    from planck_bayes.mission.attitude import read_attitude
    from planck_bayes.units import ARCSEC

    config = load_config(toml)
    rings = read_attitude(config.attitude.file).ring_table().to_table()
    table = read_detections_csv(det, rings=rings)
    assert {t["planet"] for t in find_transits(table)} >= {"jupiter", "mars"}
    # irregular pointing periods: mid-epochs 2360-3904 s apart
    step_s = np.diff(np.asarray(rings["mjd_tdb"])) * 86400
    assert 2360 <= step_s.min() and step_s.max() <= 3904 and step_s.std() > 300
    res = byod["least_squares"](toml, det)
    truth = json.loads((toml.parent / "truth.json").read_text())
    for name in ("psi_ref0", "alpha_frp0"):
        err = res.errors[name] / ARCSEC
        assert abs(res.estimate(name) / ARCSEC - truth[name]) < 5 * err, name


def test_lsq_command_on_the_csv_is_the_apis(byod, files, tmp_path, capsys):
    """`planck-bayes lsq detections.csv --config mission.toml`: the paper's
    least squares from the files through the command line, equal to the API's."""
    from planck_bayes.units import ARCSEC

    toml, det = files
    out = tmp_path / "lsq.json"
    assert cli_main(["lsq", str(det), "--config", str(toml), "--json", str(out)]) == 0
    assert "| psi_ref0 |" in capsys.readouterr().out
    rows = {r["parameter"]: r for r in json.loads(out.read_text())}
    res = byod["least_squares"](toml, det)
    for name in res.names:
        assert rows[name]["estimate_arcsec"] == pytest.approx(res.estimate(name) / ARCSEC, abs=1e-9)
        assert rows[name]["formal_error_arcsec"] == pytest.approx(res.errors[name] / ARCSEC, rel=1e-9)
        assert rows[name]["truth_arcsec"] is None  # a CSV carries no truth
    assert cli_main(["lsq", str(det)]) == 2  # a CSV needs its mission
    assert "--config" in capsys.readouterr().err


def test_a_wrong_orbit_is_seen(files):
    """Fitting the Lissajous data with the exact-L2 observer moves the
    planets by tens of arcsec: the orbit file is what the fit uses."""
    from planck_bayes.detections.csv import read_detections_csv
    from planck_bayes.detections.observations import Observations
    from planck_bayes.mission.attitude import read_attitude

    toml, det = files
    config = load_config(toml)
    rings = read_attitude(config.attitude.file).ring_table().to_table()
    table = read_detections_csv(det, rings=rings)
    a = Observations.from_tables(table, rings, config)
    b = Observations.from_tables(table, rings, config.override(orbit__kind="l2"))
    shift = np.degrees(np.arccos(np.clip(np.sum(a.planet_vec * b.planet_vec, -1), -1, 1))) * 3600
    assert shift.max() > 20.0


def test_sample_a_csv_needs_the_mission(files, tmp_path, capsys):
    """A CSV detection list has no configuration of its own: --config is
    required, and its [attitude] table (the ring epochs and axes)."""
    toml, det = files
    chains = ["--chains-dir", str(tmp_path)]
    assert cli_main(["sample", str(det), *chains]) == 2
    err = capsys.readouterr().err
    assert "--config" in err and "Traceback" not in err and len(err.splitlines()) == 1
    no_attitude = tmp_path / "no_attitude.toml"
    no_attitude.write_text("\n".join(line for line in toml.read_text().splitlines()
                                     if not line.startswith(("[attitude]", "time_scale"))
                                     and "attitude.fits" not in line))
    assert cli_main(["sample", str(det), "--config", str(no_attitude), *chains]) == 2
    assert "attitude.file" in capsys.readouterr().err
    assert not list(tmp_path.glob("*.nc")) and not list(tmp_path.glob("*.h5"))


def test_sample_a_csv_through_the_command_line(byod, files, tmp_path):
    """``planck-bayes sample detections.csv --config mission.toml`` with a
    very short chain (exercising the path, not the sampler): its start is the
    API's least squares on the same files, and there is no truth."""
    import arviz as az

    from planck_bayes.units import ARCSEC

    toml, det = files
    out = tmp_path / "quick.json"
    assert cli_main(["sample", str(det), "--config", str(toml), "--chains-dir", str(tmp_path),
                     "--run", "quick", "--json", str(out), "--max-steps", "10",
                     "--no-progress"]) == 0
    rows = {r["parameter"]: r for r in json.loads(out.read_text())}
    assert set(rows) == {"psi_ref0", "psi_ref1", "alpha_frp0", "alpha_frp1", "rho0", "rho1"}
    assert all(np.isfinite(r["mean"]) and r["sd"] > 0 and "truth" not in r
               for r in rows.values())
    attrs = az.from_netcdf(tmp_path / "quick.nc").posterior.attrs
    assert "truth_arcsec" not in attrs
    lsq = byod["least_squares"](toml, det)
    start = json.loads(attrs["lsq_estimate_arcsec"])
    assert np.allclose(start, [lsq.estimate(n) / ARCSEC for n in lsq.names], rtol=0, atol=1e-6)


def test_sample_help_names_the_csv_path(capsys):
    with pytest.raises(SystemExit):
        cli_main(["sample", "--help"])
    assert "CSV detection list with --config" in capsys.readouterr().out


@pytest.mark.slow
def test_whole_example_with_posterior(byod, tmp_path, capsys):
    """The script as a user runs it: files, then transits and sample
    through the command line; the posterior finds the truth."""
    result = byod["main"](["--out", str(tmp_path), "--rings", "400", "--max-steps", "300"])
    assert (tmp_path / "byod.nc").exists() and (tmp_path / "byod.h5").exists()
    assert {t["planet"] for t in result["transits"]} >= {"jupiter", "mars"}
    rows = {r["parameter"]: r for r in result["summary"]}
    for name in ("psi_ref0", "alpha_frp0", "rho0"):
        assert abs(rows[name]["mean"] - result["truth"][name]) < 5 * rows[name]["sd"], name
    assert "posterior" in capsys.readouterr().out


def test_ignoring_the_lissajous_orbit_biases_the_fit():
    """examples/bring_your_own_data/orbit_matters.py on a short mission
    (Jupiter and Neptune, autumn 2008): with the right orbit the least
    squares find the truth; with the L2 point psi_ref0 and alpha_frp0 move
    by many formal errors."""
    from planck_bayes.config import Config

    compare = runpy.run_path(str(SCRIPT.with_name("orbit_matters.py")), run_name="example")["compare"]
    rows = {r["parameter"]: r for r in compare(
        Config().override(mission__start="2008-09-15", mission__n_rings=1500))}
    for name in ("psi_ref0", "alpha_frp0"):
        r = rows[name]
        assert abs(r["right"] - r["truth"]) < 5 * r["error"], name
        assert abs(r["l2"] - r["right"]) > 20 * r["error"], name
