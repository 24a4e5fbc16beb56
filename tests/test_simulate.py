"""The simulator: reproducibility, storage, truth apart, and the noise it
claims to add (checked against the forward model it shares with the
likelihood)."""

import numpy as np
import pytest

from planck_bayes.config import Config
from planck_bayes.errors import InputError
from planck_bayes.model.geometry import lonlat_to_vector, transit
from planck_bayes.model.photometry import brightness_temperature, disc_beam_response
from planck_bayes.detections.transits import find_transits
from planck_bayes.simulation.simulator import mission_geometry, simulate
from planck_bayes.simulation.storage import DETECTION_COLUMNS, read_simulation
from planck_bayes.units import ARCSEC, DEG

# a short mission over the autumn 2008 transit of Jupiter keeps tests fast
SHORT = dict(mission__start="2008-09-20", mission__n_rings=400)


@pytest.fixture(scope="module")
def short_config():
    return Config().override(**SHORT)


@pytest.fixture(scope="module")
def short_sim(short_config):
    return simulate(short_config)


def test_columns_and_selection(short_sim):
    det = short_sim.detections
    assert tuple(det.colnames) == DETECTION_COLUMNS
    assert len(det) > 300
    assert np.all(det["snr"] >= 30)
    assert set(det["planet"]) == {"jupiter"}
    # no truth in the observations
    for col in det.colnames:
        assert "true" not in col
    assert np.all(det["phase_err_arcsec"] >= 1.0 - 1e-9)  # sigma_nu / sin(alpha_d)


def test_same_seed_same_bytes(tmp_path, short_config, short_sim):
    a = short_sim.write(tmp_path / "a.ecsv")
    b = simulate(short_config).write(tmp_path / "b.ecsv")
    for pa, pb in zip(a, b):
        ta, tb = pa.read_text(), pb.read_text()
        assert ta.replace("a.rings", "b.rings").replace("a.truth", "b.truth") == tb
    c = simulate(short_config.override(seed=short_config.seed + 1))
    assert not np.array_equal(c.detections["phase_deg"][:10], short_sim.detections["phase_deg"][:10])


def test_ecsv_round_trip(tmp_path, short_sim):
    paths = short_sim.write(tmp_path / "run.ecsv")
    assert [p.name for p in paths] == ["run.ecsv", "run.rings.ecsv", "run.truth.ecsv"]
    back = read_simulation(paths[0])
    for col in DETECTION_COLUMNS:
        assert np.array_equal(back.detections[col], short_sim.detections[col]), col
    for col in short_sim.rings.colnames:
        assert np.array_equal(back.rings[col], short_sim.rings[col]), col
    assert back.config == short_sim.config
    meta = back.detections.meta
    assert meta["seed"] == short_sim.config.seed and meta["version"] and meta["package"] == "planck_bayes"
    assert back.truth.calibration == short_sim.truth.calibration
    assert np.allclose(back.truth.star_tracker, short_sim.truth.star_tracker, rtol=1e-12, atol=0)
    assert np.allclose(back.truth.dx, short_sim.truth.dx)
    # no temporary files left behind
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.ecsv", "run.rings.ecsv", "run.truth.ecsv"]


def _model(sim, geometry, spin_axis):
    """Noise-free phase, ordinate and amplitude of each detection from the
    forward model, for a given spin axis per detection."""
    det = sim.detections
    fp = geometry.focal_plane
    idx = np.array([fp.index(n) for n in det["detector"]])
    ring = np.asarray(det["ring"])
    ip = np.array([geometry.planets.index(p) for p in det["planet"]])
    q = geometry.planet_vectors[ip, ring]
    truth = sim.truth
    psi_ref, d_alpha, rho = truth.calibration.at(geometry.clock.t(geometry.days[ring]))
    x = fp.x[idx] + truth.dx[idx]
    y = fp.y[idx] + truth.dy[idx]
    phase, eta = transit(spin_axis, q, x, y, boresight=geometry.boresight + d_alpha,
                         psi_ref=psi_ref, roll=rho)
    t_b = brightness_temperature("jupiter", fp.channel_ghz[idx])
    amp = disc_beam_response(eta, geometry.planet_radius[ip, ring], fp.sigma_beam[idx], t_b)
    return phase, eta, amp


def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def test_phase_noise_is_eq9_when_pointing_errors_are_off(short_config):
    """With no star-tracker error and no nutation the only phase noise is
    eq. (9): the normalised residuals are standard normal."""
    cfg = short_config.override(noise__star_tracker_arcsec=0.0, noise__nutation_arcsec=0.0)
    sim = simulate(cfg)
    geo = mission_geometry(cfg)
    phase, _, amp = _model(sim, geo, geo.spin_axis[np.asarray(sim.detections["ring"])])
    z = _wrap(np.asarray(sim.detections["phase_deg"]) * DEG - phase) / (
        np.asarray(sim.detections["phase_err_arcsec"]) * ARCSEC)
    n = len(z)
    assert abs(z.mean()) < 4 / np.sqrt(n)
    assert abs(z.std() - 1) < 4 / np.sqrt(2 * n)
    # amplitudes: well above threshold (no selection) the residuals are N(0, 1)
    det = sim.detections
    strong = np.asarray(det["snr"]) > 100
    za = (np.asarray(det["amplitude_k"]) - amp)[strong] / np.asarray(det["amplitude_err_k"])[strong]
    m = strong.sum()
    assert m > 100
    assert abs(za.mean()) < 4 / np.sqrt(m) and abs(za.std() - 1) < 4 / np.sqrt(2 * m)


def test_star_tracker_errors_in_ring_table(short_sim):
    """The ring table reports the spin axis with 1 arcsec errors per coordinate."""
    geo = mission_geometry(short_sim.config)
    rep = lonlat_to_vector(np.asarray(short_sim.rings["spin_lon_deg"]) * DEG,
                           np.asarray(short_sim.rings["spin_lat_deg"]) * DEG)
    sep = np.arccos(np.clip(np.sum(rep * geo.spin_axis, axis=1), -1, 1)) / ARCSEC
    # |error| of a 2-D Gaussian with sigma 1 arcsec: Rayleigh, mean sqrt(pi/2)
    n = len(sep)
    assert abs(sep.mean() - np.sqrt(np.pi / 2)) < 4 * np.sqrt((4 - np.pi) / 2 / n)
    st = short_sim.truth.star_tracker / ARCSEC
    assert abs(st.std() - 1) < 4 / np.sqrt(2 * st.size)


def test_pointing_errors_move_phases_beyond_eq9(short_sim):
    """Star tracker and nutation add ring-common errors: residuals against
    the reported axis are wider than eq. (9) alone, and correlated within a
    ring."""
    geo = mission_geometry(short_sim.config)
    det = short_sim.detections
    ring = np.asarray(det["ring"])
    rep = lonlat_to_vector(np.asarray(short_sim.rings["spin_lon_deg"])[ring] * DEG,
                           np.asarray(short_sim.rings["spin_lat_deg"])[ring] * DEG)
    _, eta_rep, _ = _model(short_sim, geo, rep)
    _, eta_true, _ = _model(short_sim, geo, geo.spin_axis[ring])
    d = (eta_rep - eta_true) / ARCSEC
    assert 0.3 < d.std() < 3.0  # arcsec-level, from 1 arcsec per coordinate
    # common to a ring: the spread within a ring is much smaller than between rings
    per_ring = [d[ring == r] for r in np.unique(ring) if (ring == r).sum() > 5]
    within = np.mean([x.std() for x in per_ring])
    assert within < 0.2 * d.std()


def test_detector_offsets_focal_length_mode(short_config):
    cfg = short_config.override(truth__detector_offsets="focal-length", truth__focal_length_fraction=1e-4)
    sim = simulate(cfg)
    geo = mission_geometry(cfg)
    assert np.allclose(sim.truth.dx, 1e-4 * geo.focal_plane.x)
    assert np.allclose(sim.truth.dy, 1e-4 * geo.focal_plane.y)


def test_paper_transit_dates():
    """Table 2's epochs from an early start; no Mars from July 2008."""
    early = simulate(Config().override(mission__start="2008-01-01", mission__n_rings=6000))
    first = {}
    for t in find_transits(early.detections):
        first.setdefault(t["planet"], t["start"][:7])
    assert first == {"mars": "2008-03", "jupiter": "2008-04", "saturn": "2008-05",
                     "uranus": "2008-06", "neptune": "2008-05"}
    default = simulate(Config())
    transits = find_transits(default.detections)
    assert "mars" not in {t["planet"] for t in transits}
    assert {t["planet"] for t in transits} == {"jupiter", "saturn", "uranus", "neptune"}
    # every planet at least twice in 15 months, each transit a week or so
    for t in transits:
        assert t["last_ring"] - t["first_ring"] < 24 * 20


def test_unknown_detector_and_planet():
    with pytest.raises(InputError, match="LFI-99"):
        simulate(Config().override(mission__detectors=["LFI-99"], mission__n_rings=10))
    with pytest.raises(InputError, match="pluto"):
        Config().override(mission__planets=["pluto"])


def test_detector_and_channel_selection(short_config):
    sim = simulate(short_config.override(mission__channels=[217, 30]))
    assert set(np.unique(sim.detections["channel_ghz"])) == {30, 217}
