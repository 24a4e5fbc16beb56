"""Detection lists as CSV: the documented columns, a round trip, and every
bad input an InputError naming the column and the value."""

import numpy as np
import pytest
from astropy.table import Table

from planck_bayes.detections.csv import read_detections_csv, write_detections_csv
from planck_bayes.errors import InputError
from planck_bayes.simulation.storage import DETECTION_COLUMNS

HEADER = "ring,detector,planet,phase_deg,phase_err_arcsec,amplitude_k,amplitude_err_k"
ROWS = ["10,LFI-27M,jupiter,123.25,2.5,0.8,0.01",
        "10,LFI-28S,jupiter,123.5,2.5,0.7,0.01",
        "11,217-1,Jupiter,124.0,0.5,40.0,0.1"]
RINGS = Table({"ring": [9, 10, 11], "mjd_tdb": [54700.0, 54700.04, 54700.08]})


def _write(tmp_path, header=HEADER, rows=ROWS, name="d.csv"):
    path = tmp_path / name
    path.write_text("# a comment\n" + "\n".join([header] + rows) + "\n")
    return path


def test_minimal_columns_are_completed(tmp_path):
    table = read_detections_csv(_write(tmp_path), rings=RINGS)
    assert table.colnames[:len(DETECTION_COLUMNS)] == list(DETECTION_COLUMNS)
    assert list(table["channel_ghz"]) == [30, 30, 217]
    assert list(table["planet"]) == ["jupiter"] * 3
    assert np.allclose(table["mjd_tdb"], [54700.04, 54700.04, 54700.08])
    assert np.allclose(table["snr"], [80.0, 70.0, 400.0])


def test_round_trip(tmp_path):
    table = read_detections_csv(_write(tmp_path), rings=RINGS)
    table["extra"] = ["a", "b", "c"]
    table["phase_deg"] = table["phase_deg"] + 1e-13
    path = write_detections_csv(table, tmp_path / "out.csv")
    back = read_detections_csv(path)
    for name in DETECTION_COLUMNS:
        assert np.array_equal(np.asarray(back[name]), np.asarray(table[name])), name
    assert list(back["extra"]) == ["a", "b", "c"]


@pytest.mark.parametrize("header, rows, match", [
    (HEADER.replace(",amplitude_err_k", ""), [r.rsplit(",", 1)[0] for r in ROWS],
     "column = 'amplitude_err_k': missing"),
    (HEADER, [ROWS[0].replace("LFI-27M", "LFI-99X")] + ROWS[1:], "column detector, rows 1 = 'LFI-99X'"),
    (HEADER, ROWS[:2] + [ROWS[2].replace("Jupiter", "pluto")], "column planet, rows 3 = 'pluto'"),
    (HEADER, [ROWS[0].replace("123.25", "nan")] + ROWS[1:], "column phase_deg, row 1 = 'nan'"),
    (HEADER, [ROWS[0].replace("123.25", "")] + ROWS[1:], "column phase_deg, row 1.*missing value"),
    (HEADER, [ROWS[0].replace("123.25", "abc")] + ROWS[1:], "not a number"),
    (HEADER, ROWS + [ROWS[0]], "rows 1, 4.*LFI-27M, ring 10, jupiter.*duplicated"),
    (HEADER + ",channel_ghz", [ROWS[0] + ",44"] + [r + ",30" for r in ROWS[1:2]] + [ROWS[2] + ",217"],
     r"column channel_ghz, rows 1 = 44: disagrees with detector LFI-27M's channel \(30 GHz\)"),
    (HEADER, [ROWS[0].replace(",2.5,", ",-2.5,", 1)] + ROWS[1:], "phase_err_arcsec.*positive"),
    (HEADER, [ROWS[0].replace("10,", "10.5,", 1)] + ROWS[1:], "column ring, row 1.*integer"),
    (HEADER, [ROWS[0] + ",1"] + ROWS[1:], "row 1"),
])
def test_bad_files_name_the_column_and_value(tmp_path, header, rows, match):
    with pytest.raises(InputError, match=match):
        read_detections_csv(_write(tmp_path, header, rows), rings=RINGS)


def test_epochs_and_rings(tmp_path):
    path = _write(tmp_path)
    with pytest.raises(InputError, match="mjd_tdb.*no ring table"):
        read_detections_csv(path)
    with pytest.raises(InputError, match="column ring, rows 3 = 11: not in the ring table"):
        read_detections_csv(path, rings=RINGS[:2])
    with pytest.raises(InputError, match="file not found"):
        read_detections_csv(tmp_path / "none.csv")
    (tmp_path / "empty.csv").write_text("# nothing\n")
    with pytest.raises(InputError, match="empty"):
        read_detections_csv(tmp_path / "empty.csv")


def test_a_simulated_list_through_csv_is_the_same_list(tmp_path):
    """A simulation's detections, written as CSV without the optional columns
    and read back with its ring table, are its ECSV table, and join the ring
    table as the original does."""
    from planck_bayes.detections.observations import Observations
    from planck_bayes.config import Config
    from planck_bayes.simulation.simulator import simulate

    cfg = Config().override(mission__n_rings=2400, mission__planets=["jupiter"],
                            mission__channels=[30, 44])
    sim = simulate(cfg)
    assert len(sim.detections) > 50
    minimal = sim.detections.copy()
    minimal.remove_columns(["mjd_tdb", "channel_ghz", "snr"])
    path = write_detections_csv(minimal, tmp_path / "sim.csv")
    back = read_detections_csv(path, rings=sim.rings)
    for name in ("ring", "detector", "channel_ghz", "planet", "phase_deg", "phase_err_arcsec",
                 "amplitude_k", "amplitude_err_k", "mjd_tdb"):
        assert np.array_equal(np.asarray(back[name]), np.asarray(sim.detections[name])), name
    a = Observations.from_tables(back, sim.rings, cfg)
    b = Observations.from_tables(sim.detections, sim.rings, cfg)
    assert np.array_equal(a.phase, b.phase) and np.array_equal(a.planet_vec, b.planet_vec)


def test_a_byte_order_mark_is_dropped(tmp_path):
    """Spreadsheets save CSV with a UTF-8 byte-order mark: the same list as
    without (it named column 'ring' missing while listing it)."""
    plain = read_detections_csv(_write(tmp_path), rings=RINGS)
    path = tmp_path / "bom.csv"
    path.write_bytes(b"\xef\xbb\xbf" + "\n".join([HEADER] + ROWS).encode() + b"\n")
    bom = read_detections_csv(path, rings=RINGS)
    assert bom.colnames == plain.colnames
    assert all(np.array_equal(bom[c], plain[c]) for c in plain.colnames)
