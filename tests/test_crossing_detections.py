"""planck_bayes/detections/crossings.py: a crossing table written and read
back is the crossing list the simulator made, for the posterior."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from astropy.table import Table

from _crossing_cases import (DAYS, PLANETS, SAMPLED, START, focal_plane, random_truth, simulate,
                             truth_params)
from planck_bayes.bayes.posterior.crossing_density import CrossingPosterior
from planck_bayes.detections.crossings import CrossingList
from planck_bayes.errors import InputError
from planck_bayes.mission.scanning import SpinningScan


def _read(table):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # ERFA's "dubious year" after 2030
        return CrossingList.from_table(table, scan=SpinningScan(), focal_plane=focal_plane(),
                                       planets=PLANETS, start=START, duration_days=DAYS,
                                       sigma_attitude_arcsec=5.0)


#: module fixtures built once under -n: their tests on one worker (tests/conftest.py)
XDIST_SHARED = ("case",)


@pytest.fixture(scope="module")
def case(tmp_path_factory):
    truth = random_truth(np.random.default_rng(3))
    sim = simulate(4, truth, sigma_attitude_arcsec=5.0)
    path = tmp_path_factory.mktemp("crossings") / "crossings.ecsv"
    sim.crossings.to_table().write(path)
    return sim, truth, Table.read(path)


def test_a_crossing_table_read_back_gives_the_same_posterior(case):
    """Written to ECSV and read back (the epoch now the observed time, the
    attitude and the planet rebuilt from the scan law and the ephemeris):
    the same passes, the same log posterior to 1e-3 nat at points about
    the truth (measured 4e-5 nat: the drift is evaluated at each
    crossing's epoch, the simulator's nominal crossing and the reader's
    observed one, up to 0.3 s apart, 2e-5 arcsec of phase). A negative
    control: the times read 5 ms late (5.4 arcsec of spin phase at
    0.05 rpm, about the phases' errors) move it by more than 1 nat."""
    sim, truth, table = case
    read = _read(table)
    assert len(read) == len(sim.crossings)
    assert np.array_equal(read.ring, sim.crossings.ring)
    assert np.array_equal(read.det, sim.crossings.det)
    a = CrossingPosterior(sim.crossings, detectors=SAMPLED)
    b = CrossingPosterior(read, detectors=SAMPLED)
    p = truth_params(truth) + np.random.default_rng(0).normal(0, 1.0, (5, a.ndim))
    assert np.max(np.abs(a(p) - b(p))) < 1e-3
    late = table.copy()
    late["time"] = late["time"] + 0.005 * late["time_err_s"].unit
    c = CrossingPosterior(_read(late), detectors=SAMPLED)
    assert np.min(np.abs(c(p) - a(p))) > 1.0


def test_a_bad_crossing_table_is_refused(case):
    _, _, table = case
    with pytest.raises(InputError, match="amplitude_k"):
        _read(table[[c for c in table.colnames if c != "amplitude_k"]])
    flat = table.copy()
    flat["time"] = flat["time"].jd
    with pytest.raises(InputError, match="astropy Time"):
        _read(flat)
    other = table.copy()
    other["detector"] = other["detector"].astype("U8")
    other["detector"][0] = "nope"
    with pytest.raises(InputError, match="nope"):
        _read(other)
    # a ring's detections as crossings have no epochs: no time to write
    ring = CrossingList.from_observations(case[0].crossings.observations())
    with pytest.raises(ValueError, match="no epochs"):
        ring.to_table()
