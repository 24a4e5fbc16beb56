"""The commands on a continuous scan (examples/litebird.toml, the crossing
model): simulate, sample, validate and forecast; the other commands keep
refusing it (tests/test_litebird_preset.py)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from planck_bayes.cli import main
from planck_bayes.config import load_config

ROOT = Path(__file__).resolve().parent.parent
EXAMPLE = str(ROOT / "examples" / "litebird.toml")
#: three days of the preset (about 50 crossings, all of Mars)
SHORT = ["--config", EXAMPLE, "--rings", "72"]


def _records(directory):
    lines = (Path(directory) / "realisations.jsonl").read_text().splitlines()[1:]
    return sorted(({k: v for k, v in json.loads(x).items() if k != "seconds"} for x in lines),
                  key=lambda r: r["index"])


@pytest.mark.slow  # two simulations: about 3 s
def test_simulate_writes_a_crossing_table_that_reads_back(tmp_path):
    from planck_bayes.simulation.crossing_mission import read_crossings

    out = tmp_path / "lb.ecsv"
    assert main(["-q", "simulate", *SHORT, "-o", str(out)]) == 0
    assert out.exists() and (tmp_path / "lb.truth.ecsv").exists()
    crossings, config, truth = read_crossings(out)
    assert config.scanning.law == "spinning" and config.mission.n_rings == 72
    assert 20 < len(crossings) < 200
    assert truth["calibration_arcsec"]["rho0_arcsec"] == 60.0
    # the same seed, the same bytes
    again = tmp_path / "again.ecsv"
    assert main(["-q", "simulate", *SHORT, "-o", str(again)]) == 0
    assert out.read_text().replace("lb.truth", "again.truth") == again.read_text()


def test_simulate_refuses_tod_on_a_continuous_scan(tmp_path, capsys):
    assert main(["simulate", *SHORT, "-o", str(tmp_path / "x.ecsv"),
                 "--tod", str(tmp_path / "tod")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--tod" in err[0]
    assert not any(tmp_path.iterdir())


@pytest.mark.slow  # a search and a series: about 3 s
def test_forecast_of_a_short_span_gives_the_day_and_names_its_planets(tmp_path, capsys):
    js = tmp_path / "f.json"
    assert main(["-q", "forecast", *SHORT, "--json", str(js)]) == 0
    text = capsys.readouterr().out
    assert "| mars | day |" in text and "week" not in text.split("Which planets")[0]
    (res,) = json.loads(js.read_text())
    by = {(r["set"], r["span"]): r for r in res["rows"]}
    assert by[("mars", "day")]["n_crossings"] == by[("all", "day")]["n_crossings"] > 0
    assert by[("jupiter", "day")]["sd_arcsec"] is None  # not crossed in those days


def test_forecast_refuses_the_ring_axes(tmp_path, capsys):
    assert main(["forecast", *SHORT, "--lengths", "10", "--output-dir", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--lengths" in err[0]


def test_validate_refuses_emcee_on_a_continuous_scan(tmp_path, capsys):
    assert main(["validate", *SHORT, "--method", "emcee", "--output-dir", str(tmp_path / "v")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--method" in err[0]
    assert not (tmp_path / "v").exists()


@pytest.mark.slow
def test_sample_of_a_crossing_table_agrees_with_its_laplace(tmp_path, capsys):
    out = tmp_path / "lb.ecsv"
    assert main(["-q", "simulate", *SHORT, "-o", str(out)]) == 0
    capsys.readouterr()
    js = tmp_path / "s.json"
    assert main(["-q", "sample", str(out), "--chains-dir", str(tmp_path / "c"), "--no-progress",
                 "--json", str(js)]) == 0
    assert (tmp_path / "c" / "lb.nc").exists()
    rows = json.loads(js.read_text())
    assert [r["parameter"] for r in rows][:6] == ["psi_ref0", "psi_ref1", "alpha_frp0",
                                                  "alpha_frp1", "rho0", "rho1"]
    for r in rows:  # emcee's mean and sd against the Laplace Gaussian's (the posterior is
        # nearly Gaussian: docs/crossings.md), at 4 of emcee's Monte Carlo errors
        mcse = r["sd"] / np.sqrt(r["ess_bulk"])
        assert abs(r["mean"] - r["laplace_mode"]) < 4 * mcse + 0.05 * r["sd"], r
        assert 0.9 < r["sd"] / r["laplace_sd"] < 1.1, r


@pytest.mark.slow
def test_validate_on_crossings_passes_and_its_negative_control_fails(tmp_path):
    args = ["validate", "-q", *SHORT, "--rings", "168", "--method", "laplace",
            "--realisations", "20", "--workers", "1", "--no-progress"]
    assert main([*args, "--output-dir", str(tmp_path / "ok")]) == 0
    summary = json.loads((tmp_path / "ok" / "summary.json").read_text())
    assert summary["passed"] and len(summary["rows"]) == 10
    assert main([*args, "--inflate", "1.4", "--output-dir", str(tmp_path / "wide")]) == 1


@pytest.mark.slow
def test_validate_on_a_local_cluster_gives_the_records_of_two_workers(tmp_path):
    distributed = pytest.importorskip("distributed")
    args = ["validate", "-q", *SHORT, "--method", "laplace", "--realisations", "4",
            "--no-progress"]
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        assert main([*args, "--scheduler", cluster.scheduler_address,
                     "--output-dir", str(tmp_path / "dask")]) == 0
    assert main([*args, "--workers", "2", "--output-dir", str(tmp_path / "pool")]) == 0
    dask, pool = _records(tmp_path / "dask"), _records(tmp_path / "pool")
    assert [r["index"] for r in dask] == [0, 1, 2, 3]
    assert dask == pool


@pytest.mark.parametrize("extra, key", [
    ("[noise]\nnutation_arcsec = 2.0\n", "noise.nutation_arcsec"),
    ("[noise]\ngain_drift_percent = 1.0\n", "noise.gain_drift_percent"),
    ("[noise]\nplanet_at_crossing = true\n", "noise.planet_at_crossing"),
    ("[beams]\nellipticity = 0.1\n", "beams"),
    ("[priors.beams]\nfwhm_frac_sd = 0.03\n", "priors.beams"),
])
def test_ring_only_options_refused_on_a_continuous_scan(tmp_path, capsys, extra, key):
    """Options the crossing model does not read are refused in one line,
    not ignored; a nutation of 0 (none, as the crossing model has by
    default) is taken."""
    text = Path(EXAMPLE).read_text()
    section, body = extra.split("\n", 1)
    cfg = tmp_path / "c.toml"
    cfg.write_text(text.replace(section + "\n", extra, 1) if section in text else text + "\n" + extra)
    assert main(["simulate", "--config", str(cfg), "--rings", "24", "-o", str(tmp_path / "x.ecsv")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and key in err[0], err
    zero = tmp_path / "z.toml"
    zero.write_text(text.replace("[noise]\n", "[noise]\nnutation_arcsec = 0.0\n", 1))
    load_config(zero)
