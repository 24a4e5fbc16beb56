"""The mission layer: the ring table, the planets at each ring's own epoch,
and estimators fitted on a mission with irregular pointing periods."""

import astropy.units as u
import numpy as np
import pytest
from astropy.table import Table
from astropy.time import Time

from planck_bayes.bayes.posterior.density import GLOBAL_NAMES, Posterior
from planck_bayes.bayes.model.priors import Priors
from planck_bayes.detections.observations import Observations
from planck_bayes.errors import InputError
from planck_bayes.lsq.method import solve
from planck_bayes.mission import ephemeris as eph
from planck_bayes.config import Config
from planck_bayes.mission.rings import MJD_TO_JD, RingTable
from planck_bayes.simulation.simulator import prepare, simulate, uniform_ring_epochs
from planck_bayes.units import ARCSEC, DEG


def _table(n=5, **changes):
    t = Table()
    t["ring"] = np.arange(n)
    t["mjd_tdb"] = 54740.0 + np.arange(n) / 24.0
    t["spin_lon_deg"] = np.linspace(10.0, 11.0, n)
    t["spin_lat_deg"] = np.linspace(-2.0, 2.0, n)
    for col, (row, value) in changes.items():
        t[col][row] = value
    return t


def test_ring_table_round_trip():
    rings = RingTable.from_table(_table())
    assert rings.ring_max == 4 and len(rings) == 5
    back = rings.to_table()
    assert back.colnames == ["ring", "mjd_tdb", "spin_lon_deg", "spin_lat_deg"]
    # held as JD floats: 40 microseconds of resolution
    assert np.allclose(back["mjd_tdb"], _table()["mjd_tdb"], rtol=0, atol=1e-9)
    assert np.allclose(back["spin_lat_deg"], _table()["spin_lat_deg"], rtol=0, atol=1e-13)
    assert np.allclose(np.linalg.norm(rings.spin_axis, axis=1), 1.0)


@pytest.mark.parametrize("changes, field, reason", [
    (dict(ring=(3, 1)), "column ring, row 4", "not sorted"),
    (dict(ring=(3, 2)), "column ring, rows 3 and 4", "repeated ring"),
    (dict(ring=(0, -1)), "column ring, rows 1", ">= 0"),
    (dict(mjd_tdb=(2, np.nan)), "column mjd_tdb, rows 3", "finite"),
    (dict(spin_lon_deg=(1, np.nan)), "column spin_lon_deg, rows 2", "finite"),
    (dict(spin_lat_deg=(4, np.inf)), "column spin_lat_deg, rows 5", "finite"),
    (dict(spin_lat_deg=(0, 91.0)), "column spin_lat_deg, rows 1", "[-90, 90]"),
    (dict(mjd_tdb=(3, 54740.0)), "column mjd_tdb, row 4", "increase with the ring number"),
])
def test_ring_table_validation_names_the_problem(changes, field, reason):
    with pytest.raises(InputError) as err:
        RingTable.from_table(_table(**changes), source="x.rings.ecsv")
    assert err.value.field == f"x.rings.ecsv: {field}"
    assert reason in err.value.reason


def test_ring_table_missing_column_and_ring():
    t = _table()
    del t["mjd_tdb"]
    with pytest.raises(InputError, match="mjd_tdb.*missing"):
        RingTable.from_table(t)
    with pytest.raises(InputError, match="7.*not in the ring table"):
        RingTable.from_table(_table()).index([1, 7])


def test_planets_at_each_rings_own_epoch():
    """Irregular epochs: each (planet, ring) pair is the ephemeris at that
    ring's epoch, not at a grid's."""
    t = _table(6)
    t["ring"] = [0, 1, 2, 5, 6, 9]  # gaps in the numbering
    t["mjd_tdb"] = 54740.0 + np.array([0.0, 0.03, 0.07, 3.2, 3.24, 3.31])
    rings = RingTable.from_table(t)
    planets = ("jupiter", "saturn")
    which = np.array([0, 1, 0, 0, 1])
    ring = np.array([9, 9, 2, 0, 5])
    vec, dist, radius = rings.planets_at(planets, which, ring)
    for k in range(len(ring)):
        mjd = float(t["mjd_tdb"][list(t["ring"]).index(ring[k])])
        lon, lat, d = eph.apparent_position(planets[which[k]], Time(mjd, format="mjd", scale="tdb"))
        direct = np.array([np.cos(lat * DEG) * np.cos(lon * DEG), np.cos(lat * DEG) * np.sin(lon * DEG),
                           np.sin(lat * DEG)])
        assert np.linalg.norm(vec[k] - direct) < 1e-6 * ARCSEC
        assert dist[k] == pytest.approx(d, rel=1e-12)
        assert radius[k] == pytest.approx(0.5 * eph.angular_diameter(planets[which[k]], d), rel=1e-12)
    # the planet moves: ring 9 (3.31 d) is not ring 0's direction
    assert np.linalg.norm(vec[0] - vec[3]) > 100 * ARCSEC
    # the grid form agrees with the pairs
    grid = rings.planet_geometry(planets)
    assert np.array_equal(grid.vectors[which, rings.index(ring)], vec)
    assert grid.jd_tdb[0] == t["mjd_tdb"][0] + MJD_TO_JD


# --- a mission with irregular pointing periods, simulated and fitted -------

# Autumn 2008, through a Jupiter transit (rings ~190-380). One transit
# cannot separate the drifts from the offsets in the least squares, so the
# truth has no drifts and the least squares fits instantaneous values
# (drifts=False); the posterior fits all six globals.
SHORT = dict(mission__start="2008-09-20", mission__n_rings=400, truth__psi_ref1_arcsec=0.0,
             truth__alpha_frp1_arcsec=0.0, truth__rho1_arcsec=0.0)
LSQ_NAMES = ("psi_ref0", "alpha_frp0", "rho0")
# docs/lsq.md: the boresight's formal errors of the paper's method are about
# three times too small under ring-common (star tracker, nutation) errors;
# its phase-fit errors are honest.
LSQ_ERROR_FACTOR = {"psi_ref0": 1.0, "alpha_frp0": 3.0, "rho0": 3.0}


def _irregular_epochs(config, rng, *, gap_ring=150, gap_days=3.0):
    """Pointing periods of 35-75 minutes and one 3-day gap before ``gap_ring``."""
    n = config.mission.n_rings
    minutes = rng.uniform(35.0, 75.0, n)
    begin = np.concatenate([[0.0], np.cumsum(minutes)[:-1]])
    days = (begin + 0.5 * minutes) / 1440.0 + gap_days * (np.arange(n) >= gap_ring)
    return config.start_time + days * u.day


@pytest.fixture(scope="module")
def irregular():
    config = Config().override(**SHORT)
    epochs = _irregular_epochs(config, np.random.default_rng(20080920))
    prep = prepare(config, ring_epochs=epochs)
    return config, epochs, prep, simulate(config, prepared=prep)


def test_simulator_writes_the_given_epochs(irregular):
    config, epochs, prep, sim = irregular
    mjd = eph.to_jd_tdb(epochs) - MJD_TO_JD
    assert np.array_equal(sim.rings["mjd_tdb"], mjd)
    det = sim.detections
    assert np.array_equal(det["mjd_tdb"], mjd[np.asarray(det["ring"])])
    assert len(det) > 300 and set(det["planet"]) == {"jupiter"}
    # the same epochs as JD TDB floats give the same simulation
    again = simulate(config, ring_epochs=eph.to_jd_tdb(epochs))
    assert np.array_equal(again.detections["phase_deg"], det["phase_deg"])
    with pytest.raises(InputError, match="ring_epochs"):
        prepare(config, ring_epochs=eph.to_jd_tdb(epochs)[:-1])
    with pytest.raises(InputError, match="increase"):
        prepare(config, ring_epochs=eph.to_jd_tdb(epochs)[::-1])


def test_observations_take_the_ring_tables_epochs(irregular):
    """The estimator's planets are the simulator's, from the ring table alone."""
    config, _, prep, sim = irregular
    obs = Observations.from_tables(sim.detections, sim.rings, config)
    geo = prep.geometry
    assert np.array_equal(obs.planet_vec, geo.planet_vectors[obs.planet, obs.ring])
    assert np.array_equal(obs.radius, geo.planet_radius[obs.planet, obs.ring])
    assert obs.ring_max == int(sim.rings["ring"][-1]) == config.mission.n_rings - 1


def _fit(config, sim, rings):
    detections = sim.detections
    if rings is not sim.rings:  # other epochs: the detections' own would contradict them
        detections = detections.copy()
        detections.remove_column("mjd_tdb")
    obs = Observations.from_tables(detections, rings, config)
    lsq = solve(obs, drifts=False, focal_plane=False)
    p = config.priors
    post = Posterior(obs, reference=lsq.calibration,
                     priors=Priors(p.global_sd_arcsec, p.offset_sd_arcsec, p.gauge_sd_arcsec))
    post = post.recentred(post.mode(lsq.calibration.as_vector() / ARCSEC)[0])
    mode, cov = post.mode()
    truth = sim.truth.calibration
    z_lsq = {n: (getattr(lsq.calibration, n) - getattr(truth, n))
             / (LSQ_ERROR_FACTOR[n] * lsq.errors[n]) for n in LSQ_NAMES}
    z_post = dict(zip(GLOBAL_NAMES, (mode - truth.as_vector() / ARCSEC) / np.sqrt(np.diag(cov))))
    return z_lsq, z_post


def test_irregular_periods_fitted_without_bias_and_a_uniform_grid_is_biased(irregular):
    """(a, b) With the ring table's epochs both estimators are within 4 sigma
    of the truth; (c) with the epochs replaced by a uniform grid (the old
    behaviour) Jupiter is put where it was some 37-53 hours earlier,
    and both are biased by many sigma."""
    config, _, _, sim = irregular
    z_lsq, z_post = _fit(config, sim, sim.rings)
    for n, z in {**z_lsq, **z_post}.items():
        assert abs(z) < 4, (n, z)
    uniform = sim.rings.copy()
    uniform["mjd_tdb"] = uniform_ring_epochs(config) - MJD_TO_JD
    z_lsq_u, z_post_u = _fit(config, sim, uniform)
    for z in (z_lsq_u, z_post_u):
        assert abs(z["psi_ref0"]) > 20 and abs(z["alpha_frp0"]) > 20, z
