"""The attitude table: reading CSV, ECSV and FITS, its checks, and the
simulator taking its ring epochs and spin axes from it."""

import numpy as np
import pytest
from astropy.table import Table

from planck_bayes.errors import InputError
from planck_bayes.mission.attitude import (
    AttitudeTable, attitude_from_table, read_attitude, write_attitude,
)
from planck_bayes.config import Config, load_config
from planck_bayes.model.geometry import vector_to_lonlat
from planck_bayes.simulation.simulator import mission_geometry, simulate
from planck_bayes.units import DEG

SHORT = dict(mission__start="2008-09-20", mission__n_rings=400)  # a Jupiter transit


def _law_attitude(config):
    """The scanning law's periods as an attitude table (one hour each)."""
    geo = mission_geometry(config)
    half = 0.5 * config.mission.ring_hours / 24.0
    lon, lat = vector_to_lonlat(geo.spin_axis)
    return AttitudeTable(geo.jd_tdb - half, geo.jd_tdb + half, lon, lat)


@pytest.fixture(scope="module")
def short_config():
    return Config().override(**SHORT)


@pytest.mark.parametrize("suffix", [".csv", ".ecsv", ".fits"])
def test_round_trip(tmp_path, short_config, suffix):
    att = _law_attitude(short_config)
    path = write_attitude(att, tmp_path / f"attitude{suffix}")
    back = read_attitude(path)
    assert len(back) == len(att)
    # ISO epochs to the millisecond
    np.testing.assert_allclose(back.start_jd_tdb, att.start_jd_tdb, rtol=0, atol=1e-3 / 86400)
    np.testing.assert_allclose(back.mid_jd_tdb, att.mid_jd_tdb, rtol=0, atol=1e-3 / 86400)
    np.testing.assert_allclose(np.cos(back.spin_lon - att.spin_lon), 1.0, atol=1e-15)
    np.testing.assert_allclose(back.spin_lat, att.spin_lat, atol=1e-12)


def test_time_scale_and_mjd(tmp_path):
    t = Table({"START": [55055.0, 55055.04], "End": [55055.03, 55055.07],
               "spin_lon_deg": [320.0, 320.04], "spin_lat_deg": [0.0, 0.1]})
    tdb = attitude_from_table(t, time_scale="tdb")
    utc = attitude_from_table(t, time_scale="utc")
    np.testing.assert_allclose(tdb.start_jd_tdb, np.array([55055.0, 55055.04]) + 2400000.5)
    # TDB - UTC in 2009: 32.184 s + 34 leap seconds, to 2 ms
    np.testing.assert_allclose((utc.start_jd_tdb - tdb.start_jd_tdb) * 86400, 66.184, atol=2e-3)


def test_iso_with_a_space():
    t = Table({"start": ["2009-08-12 00:00:00", "2009-08-12 01:00:00"],
               "end": ["2009-08-12 00:50:00", "2009-08-12 01:50:00"],
               "spin_lon_deg": [320.0, 320.04], "spin_lat_deg": [0.0, 0.1]})
    att = attitude_from_table(t)
    assert (att.start_jd_tdb[1] - att.start_jd_tdb[0]) * 24 == pytest.approx(1.0, abs=1e-7)  # float JD


def test_radian_column_is_converted():
    t = Table({"start": ["2009-08-12T00:00:00", "2009-08-12T01:00:00"],
               "end": ["2009-08-12T00:50:00", "2009-08-12T01:50:00"],
               "spin_lon_deg": [np.pi, 3.0], "spin_lat_deg": [0.1, 0.2]})
    t["spin_lon_deg"].unit = "rad"
    att = attitude_from_table(t)
    assert att.spin_lon == pytest.approx([np.pi, 3.0])
    assert att.spin_lat == pytest.approx([0.1 * DEG, 0.2 * DEG])


def _good():
    return {"start": ["2009-08-12T00:00:00", "2009-08-12T01:00:00", "2009-08-12T02:00:00"],
            "end": ["2009-08-12T00:50:00", "2009-08-12T01:50:00", "2009-08-12T02:50:00"],
            "spin_lon_deg": [320.0, 320.04, 320.08], "spin_lat_deg": [0.0, 0.1, 0.2]}


@pytest.mark.parametrize("change, field, value", [
    (lambda d: d.pop("spin_lat_deg"), "column", "spin_lat_deg"),
    (lambda d: d["spin_lat_deg"].__setitem__(1, float("nan")), "column spin_lat_deg, rows 2", "nan"),
    (lambda d: d["spin_lat_deg"].__setitem__(2, 91.0), "column spin_lat_deg, rows 3", 91.0),
    (lambda d: d["spin_lon_deg"].__setitem__(0, 400.0), "column spin_lon_deg, rows 1", 400.0),
    (lambda d: d["start"].__setitem__(1, "yesterday"), "column start, row 2", "yesterday"),
    (lambda d: d["end"].__setitem__(0, "2009-08-11T23:00:00"), "column end, rows 1",
     "2009-08-11T23:00:00.000 UTC"),
    (lambda d: [v.reverse() for v in d.values()], "column start, row 2",
     "2009-08-12T01:00:00.000 UTC"),  # unsorted
    (lambda d: d["end"].__setitem__(0, "2009-08-12T01:10:00"), "column start, row 2",
     "2009-08-12T01:00:00.000 UTC"),  # overlapping
])
def test_bad_tables_name_field_and_value(change, field, value):
    data = _good()
    change(data)
    with pytest.raises(InputError) as exc:
        attitude_from_table(Table(data), source="att.csv")
    assert exc.value.field.startswith(f"att.csv: {field}")
    if value is not None:
        assert str(value) in str(exc.value)


def test_non_angle_unit_refused():
    t = Table(_good())
    t["spin_lon_deg"].unit = "m"
    with pytest.raises(InputError, match="spin_lon_deg unit"):
        attitude_from_table(t)


def test_overlap_message():
    data = _good()
    data["end"][0] = "2009-08-12T01:10:00"
    with pytest.raises(InputError, match="overlaps the previous period"):
        attitude_from_table(Table(data))
    data = _good()
    for v in data.values():  # rows 2 and 3 swapped
        v[1], v[2] = v[2], v[1]
    with pytest.raises(InputError, match="not in time order"):
        attitude_from_table(Table(data))


def test_missing_file_and_suffix(tmp_path):
    with pytest.raises(InputError, match="file not found"):
        read_attitude(tmp_path / "none.csv")
    (tmp_path / "a.txt").write_text("x")
    with pytest.raises(InputError, match="unknown format"):
        read_attitude(tmp_path / "a.txt")


def test_simulation_from_attitude_is_the_law_s(tmp_path, short_config):
    """The scanning law written as an attitude table and read back through
    the TOML gives the same detections as the law itself."""
    write_attitude(_law_attitude(short_config), tmp_path / "att.fits")
    (tmp_path / "m.toml").write_text('[attitude]\nfile = "att.fits"\n')
    config = load_config(tmp_path / "m.toml")
    assert config.mission.n_rings == 400  # from the table
    assert config.mission.start == "2008-09-20T00:00:00.000"  # the first period's start, UTC
    assert config.attitude.file == str((tmp_path / "att.fits").resolve())
    a = simulate(short_config).detections
    b = simulate(config).detections
    assert len(a) > 300 and len(a) == len(b)
    assert np.array_equal(a["ring"], b["ring"]) and np.array_equal(a["detector"], b["detector"])
    np.testing.assert_allclose(b["phase_deg"], a["phase_deg"], rtol=0, atol=1e-6 / 3600)
    # and the ring table comes from it: mid-period epochs
    sim = simulate(config.override(mission__n_rings=50))
    assert len(sim.rings) == 50
    expected = mission_geometry(short_config).jd_tdb[:50] - 2400000.5
    np.testing.assert_allclose(sim.rings["mjd_tdb"], expected, rtol=0, atol=2e-3 / 86400)


def test_more_rings_than_periods_refused(tmp_path, short_config):
    write_attitude(_law_attitude(short_config.override(mission__n_rings=10)), tmp_path / "a.csv")
    config = Config().override(attitude__file=str(tmp_path / "a.csv"), mission__n_rings=11)
    with pytest.raises(InputError, match="only 10 pointing periods"):
        simulate(config)


def test_ecsv_time_columns_carry_their_scale(tmp_path):
    from astropy.time import Time

    t = Table({"start": Time(["2009-08-12T00:00:00", "2009-08-12T01:00:00"], scale="tt"),
               "end": Time(["2009-08-12T00:50:00", "2009-08-12T01:50:00"], scale="tt"),
               "spin_lon_deg": [320.0, 320.04], "spin_lat_deg": [0.0, 0.1]})
    t.write(tmp_path / "a.ecsv")
    att = read_attitude(tmp_path / "a.ecsv", time_scale="utc")  # ignored for Time columns
    expected = Time("2009-08-12T00:00:00", scale="tt").tdb.jd
    assert abs(att.start_jd_tdb[0] - expected) * 86400 < 1e-4


def test_a_csv_with_a_byte_order_mark_reads(tmp_path):
    from planck_bayes.mission.attitude import read_attitude

    text = ("start,end,spin_lon_deg,spin_lat_deg\n"
            "2009-08-12T00:00:00,2009-08-12T00:50:00,320,0\n"
            "2009-08-12T01:00:00,2009-08-12T01:50:00,320.04,0.1\n")
    (tmp_path / "a.csv").write_text(text)
    (tmp_path / "bom.csv").write_bytes(b"\xef\xbb\xbf" + text.encode())
    a, b = read_attitude(tmp_path / "a.csv"), read_attitude(tmp_path / "bom.csv")
    assert np.array_equal(a.start_jd_tdb, b.start_jd_tdb) and np.array_equal(a.spin_lat, b.spin_lat)
