"""The examples run (with small arguments) and say what they claim."""

import runpy
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _load(name):
    sys.path.insert(0, str(EXAMPLES))
    try:
        return runpy.run_path(str(EXAMPLES / f"{name}.py"), run_name="example")
    finally:
        sys.path.remove(str(EXAMPLES))


@pytest.mark.slow
def test_sample_posterior_and_corner(tmp_path, capsys):
    run = _load("sample_posterior")["main"](["--max-steps", "500", "--out", str(tmp_path)])
    assert (tmp_path / "example.h5").exists() and (tmp_path / "example.nc").exists()
    rows = {r["parameter"]: r for r in run.summary()}
    assert set(rows) >= {"psi_ref0", "dy[217-1]", "dx[LFI-27M]"}
    # the truth within 5 posterior sd for the globals
    for name in ("psi_ref0", "psi_ref1", "alpha_frp0", "alpha_frp1", "rho0", "rho1"):
        r = rows[name]
        assert abs(r["mean"] - r["truth"]) < 5 * r["sd"], name
    _load("corner_diagnostics")["main"]([str(tmp_path / "example.nc")])
    assert (tmp_path / "example_corner.png").read_bytes()[:4] == b"\x89PNG"
    assert (tmp_path / "example_trace.png").exists()
    assert "r_hat" in capsys.readouterr().out


@pytest.mark.slow
def test_validate_uncertainties_passes_and_its_control_fails(capsys):
    """The example's small validation (Laplace, short mission) passes; the
    independent-detections posterior fails it."""
    ok = _load("validate_uncertainties")["main"](["--realisations", "20", "--workers", "1"])
    assert ok["passed"], ok["joint"]
    bad = _load("validate_uncertainties")["main"](
        ["--realisations", "8", "--independent", "--workers", "1"])
    assert not bad["passed"] and bad["joint"]["ratio"] > 5
    assert "Verdict" in capsys.readouterr().out


def test_planck_2009_preset_is_the_flown_cycloid():
    """examples/planck_2009.toml: the spin axis 7.5 deg from the steadily
    advancing anti-Sun reference, turning about it every six months, one
    2' step of the reference per 2922 s, 884 days to the HFI's end."""
    import numpy as np

    from planck_bayes.mission import ephemeris as eph
    from planck_bayes.config import load_config
    from planck_bayes.model.geometry import lonlat_to_vector, vector_to_lonlat
    from planck_bayes.simulation.simulator import mission_geometry

    config = load_config(EXAMPLES / "planck_2009.toml")
    m = config.mission
    assert m.start == "2009-08-12" and m.n_rings * m.ring_hours / 24 == pytest.approx(884, abs=0.1)
    assert config.scanning.theta_arcmin / (m.ring_hours * 60) * 1440 / 60 == pytest.approx(
        360 / 365.25636, rel=1e-4)  # the reference's steady advance: the Sun's mean motion
    n = 9000  # about 300 days
    geo = mission_geometry(config.override(mission__n_rings=n, mission__planets=["jupiter"]))
    lon0 = np.radians(float(eph.sun_longitude(config.start_time)) + 180.0)
    ref = lonlat_to_vector(lon0 + np.arange(n) * np.radians(config.scanning.theta_arcmin / 60),
                           np.zeros(n))
    dist = np.degrees(np.arccos(np.clip(np.sum(geo.spin_axis * ref, -1), -1, 1)))
    np.testing.assert_allclose(dist, 7.5, atol=1e-9)
    _, lat = vector_to_lonlat(geo.spin_axis)
    days = (geo.jd_tdb - geo.jd_tdb[0])
    zeros = days[1:][np.sign(lat[1:]) != np.sign(lat[:-1])]  # the latitude's zero crossings
    assert len(zeros) >= 3
    assert np.diff(zeros) == pytest.approx(365.25636 / 4, abs=1.0)  # a period of six months


def test_realistic_toml_switches_on_every_effect():
    """examples/realistic.toml: every effect of issues 9 (the real beams)
    and 10 (pointing noise, drift) on, each key away from its default, the
    model's knowledge matching the simulation's, and the drift inside the
    default mission it is written for."""
    from planck_bayes.errors import InputError
    from planck_bayes.config import Config, load_config

    cfg, default = load_config(EXAMPLES / "realistic.toml"), Config()
    # the mission is the built-in one
    assert cfg.mission == default.mission
    # the beams and what the posterior knows of them
    beams = ("model", "fwhm_scatter_percent", "ellipticity_scatter", "angle_scatter_deg",
             "time_constants", "tau_scatter_percent", "saturation_k")
    priors_beams = ("fwhm_frac_sd", "ellipticity_sd", "angle_sd_deg", "tau_frac_sd",
                    "exclude_planets", "exclude_above_ghz")
    # the pointing noise, the drift, and the model's side of both
    noise = ("star_tracker_corr_arcsec", "gain_drift_percent", "planet_at_crossing")
    drift = ("model", "breakpoints_days", "jumps_days", "knots_days")
    priors = ("drift_sd_arcsec", "hyper_widths", "width_log_sd", "ring_gain_percent")
    for section, keys in (("beams", beams), ("noise", noise), ("drift", drift),
                          ("priors", priors)):
        for key in keys:
            assert getattr(getattr(cfg, section), key) != getattr(getattr(default, section), key), \
                f"{section}.{key}"
    for key in priors_beams:
        assert getattr(cfg.priors.beams, key) != getattr(default.priors.beams, key), key
    assert cfg.truth.drift_arcsec != default.truth.drift_arcsec
    # the model matches the simulation: the beam priors are the truth's scatter,
    # the ring gain the per-ring gain drift, the star tracker's width free
    assert cfg.priors.beams.fwhm_frac_sd == cfg.beams.fwhm_scatter_percent / 100
    assert cfg.priors.beams.tau_frac_sd == cfg.beams.tau_scatter_percent / 100
    assert cfg.priors.beams.ellipticity_sd == cfg.beams.ellipticity_scatter
    assert cfg.priors.beams.angle_sd_deg == cfg.beams.angle_scatter_deg
    assert cfg.noise.gain_drift_per == "ring"
    assert cfg.priors.ring_gain_percent == cfg.noise.gain_drift_percent
    assert cfg.priors.hyper_widths == ("star_tracker",) and cfg.noise.star_tracker_arcsec > 0
    # every calibration parameter drifts, with a change of slope and a jump
    assert {p for p, _ in cfg.truth.drift_arcsec} == {"psi_ref", "alpha_frp", "rho"}
    assert all(len(c) == 2 and all(c) for _, c in cfg.truth.drift_arcsec)
    # its days inside the 456-day default mission: a 62.5-day one refuses them
    with pytest.raises(InputError, match="drift.breakpoints_days"):
        cfg.override(mission__start="2008-09-15", mission__n_rings=1500)
    # the beams alone (conftest.realistic_beams) reset exactly the rest
    from conftest import realistic_beams
    only = realistic_beams()
    assert only.beams == cfg.beams and only.priors.beams == cfg.priors.beams
    assert only.noise == default.noise and only.drift == default.drift
    assert only.priors == type(default.priors)(beams=cfg.priors.beams)
    assert only.truth.drift_arcsec == () and Config.from_dict(only.to_dict()) == only
    # and examples/realistic_beams.toml, the same beams as a file, agrees
    assert load_config(EXAMPLES / "realistic_beams.toml") == only


@pytest.mark.slow
def test_from_tod_time_streams_to_the_posterior(tmp_path, capsys):
    """examples/from_tod/from_tod.py: detect's list agrees with the
    simulator's direct one (phase z rms within 0.15 of 1 over ~900 matched
    detections, whose sampling error is 0.02; mean within 0.1, 3 standard
    errors), keeps >= 90 % of its detections, and the posterior of detect's
    list holds every global's truth within 4 sd."""
    out = _load("from_tod/from_tod")["main"](["--out", str(tmp_path), "--max-steps", "1500"])
    lists = out["lists"]
    assert lists["matched"] >= 0.9 * lists["direct"]
    assert abs(lists["phase_z_rms"] - 1.0) < 0.15, lists
    assert abs(lists["phase_z_mean"]) < 0.1, lists
    for r in out["posterior"]:
        assert abs(r["mean"] - r["truth"]) < 4 * r["sd"], r
