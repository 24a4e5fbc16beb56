"""Configuration: defaults, TOML files, overrides and bad values."""

from pathlib import Path

import numpy as np
import pytest

from planck_bayes.config import Config, load_config
from planck_bayes.errors import InputError

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def test_defaults_are_the_papers():
    c = Config()
    assert c.mission.start == "2008-07-01" and c.mission.strategy == "sinusoidal"
    assert c.scanning.theta_arcmin == 2.5 and c.scanning.n_p == 2.05
    assert c.noise.snr_min == 30 and c.noise.sigma_nu_arcsec == 1.0
    assert c.noise.star_tracker_arcsec == 1.0 and c.noise.nutation_arcsec == 1.0


@pytest.mark.parametrize("name", ["sinusoidal.toml", "precessional.toml", "early_start.toml",
                                  "realistic.toml", "realistic_beams.toml"])
def test_example_configs_load(name):
    c = load_config(EXAMPLES / name)
    assert c.mission.strategy in ("sinusoidal", "precessional")
    assert Config.from_dict(c.to_dict()) == c


def test_override_and_round_trip():
    c = Config().override(mission__start="2008-01-01", mission__n_rings=6000, seed=3, mission__strategy=None)
    assert c.mission.start == "2008-01-01" and c.mission.n_rings == 6000 and c.seed == 3
    assert c.mission.strategy == "sinusoidal"


@pytest.mark.parametrize("text, field", [
    ("[mission]\nn_rings = 0\n", "mission.n_rings"),
    ("[mission]\nn_rings = -5\n", "mission.n_rings"),
    ("[mission]\nn_rings = 1.5\n", "mission.n_rings"),
    ("[mission]\nstart = \"1850-01-01\"\n", "mission.start"),
    ("[mission]\nstart = \"2053-10-01\"\n", "mission.start"),
    ("[mission]\nstart = \"not a date\"\n", "mission.start"),
    ("[mission]\nstrategy = \"cycloid\"\n", "mission.strategy"),
    ("[mission]\nplanets = [\"pluto\"]\n", "mission.planets"),
    ("[mission]\nbogus = 1\n", "mission.bogus"),
    ("[noise]\nsnr_min = \"high\"\n", "noise.snr_min"),
    ("[noise]\nstar_tracker_arcsec = -1\n", "noise.star_tracker_arcsec"),
    ("[nonsense]\na = 1\n", "nonsense"),
    ("[truth]\ndetector_offsets = \"lots\"\n", "truth.detector_offsets"),
    ("[mission\n", "malformed TOML"),
    ("[priors.beams]\nfwhm_frac_sd = -0.01\n", "priors.beams.fwhm_frac_sd"),
    ("[priors.beams]\nangle_sd_deg = \"wide\"\n", "priors.beams.angle_sd_deg"),
    ("[priors.beams]\nexclude_planets = [\"pluto\"]\n", "priors.beams.exclude_planets"),
    ("[priors.beams]\nwidth = 1\n", "priors.beams.width"),
    ("[priors]\nbeams = 3\n", "priors.beams"),
    ("[beams]\ntau_scatter_percent = -5\n", "beams.tau_scatter_percent"),
])
def test_bad_values_name_the_field(tmp_path, text, field):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(InputError) as info:
        load_config(path)
    assert field in str(info.value)


def test_missing_file(tmp_path):
    with pytest.raises(InputError, match="cannot read"):
        load_config(tmp_path / "absent.toml")


def test_brightness_overrides(tmp_path):
    path = tmp_path / "b.toml"
    path.write_text('[brightness]\njupiter = {"217" = 150.0}\n')
    c = load_config(path)
    table = c.brightness_table()
    assert table["jupiter"][217] == 150.0 and table["jupiter"][30] == 172.4
    assert Config.from_dict(c.to_dict()) == c
    path.write_text('[brightness]\njupiter = {"218" = 150.0}\n')
    with pytest.raises(InputError, match="218"):
        load_config(path)
    path.write_text('[brightness]\nsaturn = {"30" = -1}\n')
    with pytest.raises(InputError, match="positive"):
        load_config(path)


def test_brightness_scales_the_simulated_amplitudes():
    from planck_bayes.simulation.simulator import simulate

    base = Config().override(mission__start="2008-09-24", mission__n_rings=200, mission__channels=[217])
    a = simulate(base).detections
    b = simulate(base.override(brightness__jupiter={"217": 86.0})).detections
    common = min(len(a), len(b))
    assert len(b) <= len(a)
    # the brightest detections: half the temperature, half the amplitude
    i = int(np.argmax(a["amplitude_k"]))
    j = int(np.argmax(b["amplitude_k"]))
    assert abs(b["amplitude_k"][j] / a["amplitude_k"][i] - 0.5) < 0.01
    assert common > 0


def test_beams_section():
    from planck_bayes.config import BeamsConfig

    c = Config()
    assert c.beams == BeamsConfig() and c.beams.is_default and "beams" not in c.to_dict()
    b = Config.from_dict({"beams": {"model": "elliptical", "saturation_k": 80.0,
                                    "tau_bol_s": {"100": 0.01}, "ellipticity": {"30": 1.4}}})
    assert b.beams.saturation_k == ((0, 80.0),)  # one number: every channel
    assert b.beams.tau_bol_s == ((100, 0.01),) and b.beams.ellipticity == ((30, 1.4),)
    assert Config.from_dict(b.to_dict()) == b  # round trip, "all" included
    assert b.override(beams__fwhm_scatter_percent=2.0).beams.fwhm_scatter_percent == 2.0
    assert Config().override(beams__time_constants=True).beams.time_constants
    with pytest.raises(InputError, match="beams.unknown"):
        Config.from_dict({"beams": {"unknown": 1}})
    with pytest.raises(InputError, match="beams.time_constants"):
        Config.from_dict({"beams": {"time_constants": "yes"}})


def test_a_toml_file_with_a_byte_order_mark_loads(tmp_path):
    from planck_bayes.config import load_config

    path = tmp_path / "bom.toml"
    path.write_bytes(b"\xef\xbb\xbf[mission]\nn_rings = 1234\n")
    assert load_config(path).mission.n_rings == 1234


def test_observer_at_the_barycentre_is_taken():
    """observer_distance_km = 0 is the observer at the Earth-Moon barycentre,
    a choice (the parallax of L2 switched off), not an error: the planets
    then move by L2's parallax (59-78 arcsec on Jupiter on 2008-07-01 to 03); -1
    is refused."""
    from planck_bayes.mission.ephemeris import to_jd_tdb
    from planck_bayes.mission.orbit import observer_of
    from planck_bayes.mission.rings import planet_geometry

    at_emb = Config().override(mission__observer_distance_km=0.0)
    at_emb.validate()
    jd = to_jd_tdb(at_emb.start_time) + np.arange(3.0)
    seen = {d: planet_geometry(["jupiter"], jd, observer=observer_of(c))
            for d, c in ((0.0, at_emb), (1.5e6, Config()))}
    cos = np.sum(seen[0.0].vectors[0] * seen[1.5e6].vectors[0], axis=-1)
    parallax_arcsec = np.degrees(np.arccos(np.clip(cos, -1, 1))) * 3600
    assert np.all(parallax_arcsec > 10) and np.all(parallax_arcsec < 120), parallax_arcsec
    with pytest.raises(InputError, match="observer_distance_km"):
        Config().override(mission__observer_distance_km=-1.0).validate()
