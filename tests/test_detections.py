"""Detection files: bad values are refused with their row numbers."""

import numpy as np
import pytest

from planck_bayes.config import Config
from planck_bayes.detections.files import read_detections
from planck_bayes.errors import InputError
from planck_bayes.simulation.simulator import simulate


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    sim = simulate(Config().override(mission__start="2008-09-24", mission__n_rings=100))
    path = tmp_path_factory.mktemp("det") / "d.ecsv"
    sim.write(path)
    return sim, path


def test_read_back(written):
    sim, path = written
    t = read_detections(path)
    assert len(t) == len(sim.detections)


@pytest.mark.parametrize("column, value, message", [
    ("phase_err_arcsec", np.nan, "finite"),
    ("phase_err_arcsec", 0.0, "positive"),
    ("amplitude_err_k", -1.0, "positive"),
    ("phase_deg", np.inf, "finite"),
])
def test_bad_values_refused_with_rows(tmp_path, written, column, value, message):
    sim, _ = written
    t = sim.detections.copy()
    t[column][[2, 5]] = value
    path = tmp_path / "bad.ecsv"
    t.write(path, format="ascii.ecsv")
    with pytest.raises(InputError) as info:
        read_detections(path)
    text = str(info.value)
    assert column in text and "rows 3, 6" in text and message in text


def test_missing_column_and_bad_file(tmp_path, written):
    sim, _ = written
    t = sim.detections.copy()
    t.remove_column("snr")
    path = tmp_path / "bad.ecsv"
    t.write(path, format="ascii.ecsv")
    with pytest.raises(InputError, match="snr"):
        read_detections(path)
    path.write_text("this is not ecsv\n")
    with pytest.raises(InputError, match="ECSV"):
        read_detections(path)
    with pytest.raises(InputError, match="not found"):
        read_detections(tmp_path / "absent.ecsv")
