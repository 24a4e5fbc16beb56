"""The drift's time (planck_bayes/model/clock.py): the ring's epoch scaled
to the mission's first and last, the paper's eq. (1) its special case of
equal rings, and what it changes where rings are not equal: months
between two blocks of rings, periods of 35-75 minutes."""

import dataclasses

import numpy as np
import pytest
from astropy.time import Time
from test_attitude import _law_attitude  # the scanning law's hourly periods as an attitude table

from planck_bayes.bayes.posterior.density import GLOBAL_NAMES, Posterior
from planck_bayes.bayes.model.priors import Priors
from planck_bayes.detections.observations import Observations
from planck_bayes.errors import InputError
from planck_bayes.lsq.method import solve
from planck_bayes.mission.attitude import AttitudeTable, write_attitude
from planck_bayes.config import Config, load_config
from planck_bayes.mission.rings import MJD_TO_JD, mission_days
from planck_bayes.model.clock import MissionClock
from planck_bayes.model.drift import DriftModel
from planck_bayes.model.geometry import vector_to_lonlat
from planck_bayes.simulation.simulator import mission_geometry, prepare, simulate
from planck_bayes.units import ARCSEC

NAMES = GLOBAL_NAMES


def paper_t(ring, ring_max):
    """The paper's eq. (1), written out: ``(ring - ring_max / 2) / ring_max``."""
    return (np.asarray(ring, dtype=float) - 0.5 * ring_max) / ring_max


def with_paper_t(obs):
    """The same observations with the ring-number time of before."""
    return dataclasses.replace(obs, t=paper_t(obs.ring, obs.ring_max))


# -- the clock -------------------------------------------------------------------
def test_clock_scales_epochs_to_first_and_last():
    clock = MissionClock(2.0, 12.0)
    assert np.array_equal(clock.t([2.0, 7.0, 12.0]), [-0.5, 0.0, 0.5])
    assert clock.span_days == 10.0 and clock.end_day == 14.0
    assert np.allclose(clock.day(clock.t([3.3, 11.0])), [3.3, 11.0], rtol=0, atol=1e-14)
    with pytest.raises(ValueError, match="after"):
        MissionClock(3.0, 3.0)
    # equal rings: the paper's t exactly (one ring of 1.5 h: days (k + 1/2) 1.5 / 24)
    ring = np.arange(0, 1000)
    t = MissionClock.regular(1000, 1.5).t((ring + 0.5) * 1.5 / 24.0)
    assert np.max(np.abs(t - paper_t(ring, 999))) < 1e-14


# -- the default mission: the paper's eq. (1) is the special case --------------------
#: module fixtures built once under -n: their tests on one worker (tests/conftest.py)
XDIST_SHARED = ("default_mission",)


@pytest.fixture(scope="module")
def default_mission():
    config = Config()
    sim = simulate(config)
    return config, sim, Observations.from_simulation(sim)


def test_default_ring_table_gives_the_papers_t(default_mission):
    """Equal hourly rings: the epoch-scaled t is eq. (1)'s ring-number t to
    the rounding of a float JD (40 microseconds in 456 days: 1e-12), on
    every ring of the default ring table."""
    config, sim, obs = default_mission
    mjd = np.asarray(sim.rings["mjd_tdb"], dtype=float)
    ring = np.asarray(sim.rings["ring"])
    assert ring[0] == 0 and ring[-1] == config.mission.n_rings - 1 == 10949
    clock = obs.clock
    t = clock.t(mission_days(mjd + MJD_TO_JD, config.start_time))
    assert np.max(np.abs(t - paper_t(ring, ring[-1]))) < 1e-11
    assert np.max(np.abs(obs.t - paper_t(obs.ring, obs.ring_max))) < 1e-11
    # in TDB days, the periodic TDB - TT (1.7 ms) shows: 7e-11 here
    tdb = MissionClock(*(mjd[[0, -1]] - mjd[0])).t(mjd - mjd[0])
    assert np.max(np.abs(tdb - paper_t(ring, ring[-1]))) > 2e-11
    # the regular clock the drift models default to is the ring table's
    regular = DriftModel.from_config(config.drift, config.mission).clock
    assert abs(regular.first_day - clock.first_day) < 1e-8  # days: 1 ms
    assert abs(regular.last_day - clock.last_day) < 1e-8


def test_default_mission_estimates_unchanged(default_mission):
    """The least squares' estimates and formal errors, and the posterior's
    mode, with the epoch-scaled t and with eq. (1)'s ring-number t (the
    definition before, written out above).

    The least squares are compared at their fixed point (``tol=1e-9``):
    at the default ``tol=1e-3`` the iteration stops within 1e-3 sigma of
    it, where a change of t by 1e-13 moves rho1 by 6e-10 relative
    (measured), so the two stops differ by up to 1e-9 (rho1; the others
    5e-11). There the estimates agree within 1e-10 and the formal errors
    within 3e-10 (measured 1.1e-10); the posterior's modes from one start
    within 1e-10 (measured 5e-11)."""
    config, sim, obs = default_mission
    old = with_paper_t(obs)
    new_lsq, old_lsq = (solve(o, tol=1e-9, max_iter=500) for o in (obs, old))
    assert new_lsq.converged and old_lsq.converged
    a, b = new_lsq.calibration.as_vector(), old_lsq.calibration.as_vector()
    assert np.max(np.abs(a - b) / np.abs(b)) < 1e-10
    for n in NAMES:
        assert abs(new_lsq.errors[n] - old_lsq.errors[n]) < 3e-10 * old_lsq.errors[n], n
    p = config.priors
    priors = Priors(p.global_sd_arcsec, p.offset_sd_arcsec, p.gauge_sd_arcsec)
    start = solve(old).calibration
    modes = [Posterior(o, reference=start, priors=priors).mode(start.as_vector() / ARCSEC)[0]
             for o in (obs, old)]
    assert np.max(np.abs(modes[0] - modes[1]) / np.abs(modes[1])) < 1e-10


# -- rings that are not equal --------------------------------------------------------
#: Two blocks of 300 hourly rings of the default scanning law, 7.6 months
#: apart: Jupiter's transits of 2008-09-24 and 2009-05-13 (and Neptune's),
#: numbered 0-599, the gap between rings 299 and 300.
BLOCKS = np.r_[2000:2300, 7550:7850]
REALISATIONS = 20


def _attitude_config(tmp_path, att, name="attitude.ecsv"):
    write_attitude(att, tmp_path / name)
    (tmp_path / "mission.toml").write_text(f'[attitude]\nfile = "{name}"\n')
    return load_config(tmp_path / "mission.toml")


@pytest.fixture(scope="module")
def months_gap(tmp_path_factory):
    law = _law_attitude(Config().override(mission__n_rings=int(BLOCKS[-1]) + 1))
    att = AttitudeTable(law.start_jd_tdb[BLOCKS], law.end_jd_tdb[BLOCKS],
                        law.spin_lon[BLOCKS], law.spin_lat[BLOCKS])
    return _attitude_config(tmp_path_factory.mktemp("gap"), att)


def _lsq_realisations(config, *, old_too=True):
    """The least squares over REALISATIONS noise draws: estimates (R, 6)
    [arcsec] with the epoch-scaled t and, if ``old_too``, with eq. (1)'s
    ring-number t; the truth (6,) [arcsec]; the first realisation's
    observations."""
    prep = prepare(config)
    new, old, first = [], [], None
    for seed in range(REALISATIONS):
        sim = simulate(config, prepared=prep, noise_seed=seed)
        obs = Observations.from_tables(sim.detections, sim.rings, config)
        first = obs if first is None else first
        new.append(solve(obs).calibration.as_vector() / ARCSEC)
        if old_too:
            old.append(solve(with_paper_t(obs)).calibration.as_vector() / ARCSEC)
    truth = sim.truth.calibration.as_vector() / ARCSEC
    return np.array(new), (np.array(old) if old_too else None), truth, first


def _z_of_mean(est, truth):
    """(mean - truth) / (Monte Carlo sd / sqrt(R)), per parameter: the least
    squares' formal errors of the boresight are about three times too
    small under ring-common errors (docs/lsq.md), so the dispersion is the
    sigma here."""
    return (est.mean(0) - truth) / (est.std(0, ddof=1) / np.sqrt(len(est)))


@pytest.mark.slow
def test_months_gap_drift_linear_in_time_is_recovered(months_gap):
    """A drift linear in time, two blocks of rings 7.6 months apart: with
    the epoch-scaled t every global's mean over 20 noise draws is within
    3 standard errors of the truth; with eq. (1)'s ring-number t (the block
    boundary at t = 0 instead of two ends of the mission) the slopes
    psi_ref1 and alpha_frp1 are many standard errors off (measured: 117
    and 43)."""
    config = months_gap
    new, old, truth, obs = _lsq_realisations(config)
    assert obs.transit_planet == ("jupiter", "jupiter", "neptune")
    # the two blocks sit at the two ends of the mission time
    assert np.all(obs.t[obs.ring < 300] < -0.44) and np.all(obs.t[obs.ring >= 300] > 0.44)
    z_new = _z_of_mean(new, truth)
    assert np.all(np.abs(z_new) < 3), dict(zip(NAMES, z_new))
    z_old = dict(zip(NAMES, _z_of_mean(old, truth)))
    assert abs(z_old["psi_ref1"]) > 20 and abs(z_old["alpha_frp1"]) > 20, z_old


def _random_period_attitude(rng, *, first_ring=1950, last_ring=7900):
    """Periods of 35-75 minutes drawn at random, 5-minute manoeuvres between
    them, from the default mission's ring ``first_ring`` to ``last_ring``
    (2008-09-21 to 2009-05-28); the spin axis the default scanning law's,
    interpolated to each period's mid-epoch."""
    geo = mission_geometry(Config().override(mission__n_rings=last_ring + 1))
    lon, lat = vector_to_lonlat(geo.spin_axis)
    minutes = rng.uniform(35.0, 75.0, last_ring - first_ring)
    begin = geo.jd_tdb[first_ring] + np.concatenate([[0.0], np.cumsum(minutes + 5.0)[:-1]]) / 1440.0
    end = begin + minutes / 1440.0
    keep = end < geo.jd_tdb[last_ring]
    begin, end = begin[keep], end[keep]
    mid = 0.5 * (begin + end)
    return AttitudeTable(begin, end, np.mod(np.interp(mid, geo.jd_tdb, np.unwrap(lon)), 2 * np.pi),
                         np.interp(mid, geo.jd_tdb, lat))


@pytest.mark.slow
def test_random_periods_drift_linear_in_time_is_recovered(tmp_path):
    """Pointing periods of 35-75 minutes drawn at random over eight months:
    every global's mean over 20 noise draws within 3 standard errors of
    the truth, and t is each ring's epoch scaled to the first and last.
    (Drawn independently, the periods leave the ring number within 0.2 %
    of the mission of a clock -- measured 0.11 %: the ring-number t would
    pass here too; it fails where the periods' length changes, or stops.)"""
    att = _random_period_attitude(np.random.default_rng(19))
    config = _attitude_config(tmp_path, att)
    new, _, truth, obs = _lsq_realisations(config, old_too=False)
    assert len(set(obs.transit_planet)) >= 3 and obs.transit_planet.count("jupiter") == 2
    mid = Time(att.mid_jd_tdb, format="jd", scale="tdb").tt.jd  # the drift's clock is TT
    # (the file's epochs are to the millisecond: 5e-11 of the mission)
    assert np.allclose(obs.t, (mid[obs.ring] - mid[0]) / (mid[-1] - mid[0]) - 0.5, rtol=0, atol=1e-10)
    assert np.max(np.abs(obs.t - paper_t(obs.ring, obs.ring_max))) < 2e-3
    z_new = _z_of_mean(new, truth)
    assert np.all(np.abs(z_new) < 3), dict(zip(NAMES, z_new))


def test_drift_days_lie_in_a_gapped_mission(months_gap, tmp_path):
    """With an attitude table the [drift] days are checked against the
    table's span (243.75 days here: rings 2000-7849 of an hour), not against
    n_rings ring_hours (600 h = 25 days): a breakpoint in the second block
    is taken and the simulator runs on it; one beyond the last ring is
    refused naming the field."""
    toml = months_gap.attitude.file
    span = (BLOCKS[-1] + 1 - BLOCKS[0]) / 24.0
    base = f'[attitude]\nfile = "{toml}"\n[drift]\nmodel = "piecewise"\n'
    (tmp_path / "in.toml").write_text(base + "breakpoints_days = [240.0]\n")
    config = load_config(tmp_path / "in.toml")
    assert abs(config.drift_span_days - span) < 1e-6
    sim = simulate(config, noise_seed=0)
    assert len(sim.detections) > 0
    (tmp_path / "out.toml").write_text(base + f"breakpoints_days = [{span + 1.0}]\n")
    with pytest.raises(InputError, match="drift.breakpoints_days.*outside the mission"):
        load_config(tmp_path / "out.toml")
    # a linear drift does not read the table for it
    assert months_gap.drift_span_days is None
