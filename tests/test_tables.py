"""Tables 2-5: LOS error propagation by hand, the cells, and the target
(every cell of Tables 2 and 3 within a factor 1.5 of the paper)."""

import json

import numpy as np
import pytest

from planck_bayes.cli import main
from planck_bayes.model.geometry import NOMINAL_BORESIGHT
from planck_bayes.studies.tables import los_errors
from planck_bayes.units import ARCSEC, DEG


def test_los_errors_by_hand():
    t = np.array([-0.5, 0.0, 0.5])
    x = np.array([0.0, 0.0, 2 * DEG])
    y = np.array([0.0, 3 * DEG, 0.0])
    s = ARCSEC
    # reference phase offset alone: a scan error sin(alpha_d) sigma
    cov = np.diag([1.0, 0, 0, 0, 0, 0]) * s**2
    scan, cross = los_errors(cov, x, y, boresight=NOMINAL_BORESIGHT, t=t)
    assert np.allclose(scan[0], np.sin(NOMINAL_BORESIGHT) * s, rtol=1e-6)
    assert np.allclose(cross, 0)
    # drift alone: grows to |t| = 1/2 at the ends of the mission
    cov = np.diag([0, 1.0, 0, 0, 0, 0]) * s**2
    scan, _ = los_errors(cov, x, y, boresight=NOMINAL_BORESIGHT, t=t)
    assert np.allclose(scan[0], np.sin(NOMINAL_BORESIGHT) * s * np.abs(t), rtol=1e-6)
    # boresight alone: a cross-scan error, the same for every detector
    cov = np.diag([0, 0, 1.0, 0, 0, 0]) * s**2
    scan, cross = los_errors(cov, x, y, boresight=NOMINAL_BORESIGHT, t=t)
    assert np.allclose(cross, s, rtol=1e-4)
    # roll alone: scan error |y| sigma for a detector across the scan,
    # cross-scan error |x| sigma for one along it
    cov = np.diag([0, 0, 0, 0, 1.0, 0]) * (60 * s) ** 2
    scan, cross = los_errors(cov, x, y, boresight=NOMINAL_BORESIGHT, t=t)
    assert np.allclose(scan[1], 3 * DEG * 60 * s, rtol=0.02)
    assert np.allclose(cross[2], 2 * DEG * 60 * s, rtol=0.02)
    assert np.allclose(scan[0], 0, atol=1e-12) and np.allclose(cross[0], 0, atol=1e-12)


#: module fixtures built once under -n: their tests on one worker (tests/conftest.py)
XDIST_SHARED = ("cells",)


@pytest.fixture(scope="module")
def cells(tmp_path_factory):
    out = tmp_path_factory.mktemp("tables") / "tables.json"
    assert main(["tables", "--realisations", "100", "--json", str(out), "--no-progress"]) == 0
    return json.loads(out.read_text())


@pytest.mark.slow
def test_every_cell_is_written(cells):
    keys = {"table", "row", "column", "paper", "mc_dispersion", "formal_error", "ratio"}
    assert all(set(c) == keys for c in cells)
    count = {t: sum(c["table"] == t for c in cells) for t in (2, 3, 4, 5)}
    assert count == {2: 15, 3: 12, 4: 4, 5: 8}
    for c in cells:
        assert c["mc_dispersion"] > 0 and c["formal_error"] > 0
        assert np.isclose(c["ratio"], c["mc_dispersion"] / c["paper"])


@pytest.mark.slow
def test_tables_2_and_3_within_a_factor_1_5(cells):
    """The issue's target; the cells off by more than 1.25 are explained
    in docs/lsq.md."""
    for c in cells:
        if c["table"] in (2, 3):
            assert 1 / 1.5 < c["ratio"] < 1.5, c
