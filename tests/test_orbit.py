"""The orbit: the Lissajous preset, orbit tables (Horizons CSV), SPK
segments, and the configuration's choice among them."""

import numpy as np
import pytest
from astropy.time import Time

from planck_bayes.errors import InputError
from planck_bayes.mission import ephemeris as eph
from planck_bayes.config import Config, load_config
from planck_bayes.mission.orbit import (
    LissajousObserver, SPKObserver, observer_of, read_orbit_table, write_orbit_table,
)

T0 = float(Time("2009-08-12", scale="utc").tdb.jd)
DAYS = T0 + np.arange(0.0, 366.0, 1.0)
ARCSEC = np.pi / 180 / 3600


def _angle_arcsec(u, v):
    return np.arctan2(np.linalg.norm(np.cross(u, v), axis=-1), np.sum(u * v, axis=-1)) / ARCSEC


def test_lissajous_moves_jupiter_by_its_parallax():
    """A Lissajous orbit of a few 1e5 km moves Jupiter by tens of arcsec
    against the exact-L2 observer: the small-angle parallax of the offset
    across the line of sight, |d x u| / distance."""
    lis = LissajousObserver(epoch_jd_tdb=T0)
    l2 = eph.L2Observer()
    u_l, _ = eph.apparent_vectors("jupiter", DAYS, observer=lis, aberration=False)
    u_0, dist = eph.apparent_vectors("jupiter", DAYS, observer=l2, aberration=False)
    shift = _angle_arcsec(u_l[0], u_0[0])
    d_icrf = lis.posvel(DAYS)[0] - l2.posvel(DAYS)[0]
    d = eph._to_ecliptic(d_icrf)
    parallax = np.linalg.norm(np.cross(d, u_0[0]), axis=-1) / (dist[0] * eph.AU_KM) / ARCSEC
    assert 20.0 < shift.max() < 300.0  # tens of arcsec, up to ~2 arcmin
    np.testing.assert_allclose(shift, parallax, rtol=2e-3, atol=0.05)
    # apparent (aberrated) directions too: the offset's velocity (0.1 km/s) adds < 0.2 arcsec
    u_la, _ = eph.apparent_vectors("jupiter", DAYS, observer=lis)
    u_0a, _ = eph.apparent_vectors("jupiter", DAYS, observer=l2)
    assert np.abs(_angle_arcsec(u_la[0], u_0a[0]) - shift).max() < 0.2


def test_lissajous_geometry_and_velocity():
    lis = LissajousObserver(epoch_jd_tdb=T0, amplitude_x_km=1e5, amplitude_y_km=3e5,
                            amplitude_z_km=2e5)
    pos, vel = lis.posvel(DAYS)
    off = np.linalg.norm(pos - eph.L2Observer().posvel(DAYS)[0], axis=-1)
    assert off.min() >= 1e5 * (1 - 1e-9) - 1e-3 and off.max() <= np.sqrt(9e10 + 4e10) * (1 + 1e-9)
    h = 1e-3  # days: the velocity is the position's derivative
    num = (lis.posvel(DAYS + h)[0] - lis.posvel(DAYS - h)[0]) / (2 * h * 86400)
    np.testing.assert_allclose(vel, num, rtol=0, atol=1e-4)
    # out of the ecliptic by A_z sin(...): the ecliptic z of the offset
    d = eph._to_ecliptic(pos - eph.L2Observer().posvel(DAYS)[0])
    assert np.abs(d[:, 2]).max() == pytest.approx(2e5, rel=2e-3)


@pytest.mark.parametrize("bad", [dict(amplitude_y_km=-1.0), dict(period_z_days=0.0),
                                 dict(phase_xy_deg=float("nan"))])
def test_lissajous_bad_parameters(bad):
    with pytest.raises(InputError, match=f"orbit.{next(iter(bad))}"):
        LissajousObserver(**bad)


@pytest.mark.parametrize("frame, center", [("ecliptic", "ssb"), ("equatorial", "sun"),
                                           ("ecliptic", "earth")])
def test_orbit_table_round_trip(tmp_path, frame, center):
    lis = LissajousObserver(epoch_jd_tdb=T0)
    path = write_orbit_table(tmp_path / "orbit.csv", DAYS[:60], lis, frame=frame, center=center)
    table = read_orbit_table(path, frame=frame, center=center)
    mid = DAYS[:59] + 0.37
    p, v = table.posvel(mid)
    p0, v0 = lis.posvel(mid)
    assert np.abs(p - p0).max() < 1.0  # km, daily nodes, cubic Hermite
    assert np.abs(v - v0).max() < 1e-5


def test_horizons_csv_export(tmp_path):
    """The layout of a JPL Horizons vector table exported as CSV: header
    text, a column line, $$SOE .. $$EOE, a calendar column, trailing commas."""
    l2 = eph.L2Observer()
    jd = DAYS[:5]
    pos, vel = l2.posvel(jd)
    m = eph._ecliptic_matrix()
    pos, vel = pos @ m.T, vel @ m.T
    rows = [f"{t:.9f}, A.D. 2009-Aug-{12 + i:02d} 00:00:00.0000, "
            + ", ".join(f"{x:.9E}" for x in (*p, *w)) + ","
            for i, (t, p, w) in enumerate(zip(jd, pos, vel))]
    text = "\n".join([
        "*" * 60, "Ephemeris / API_USER", "Center body name: Solar System Barycenter (0)",
        "Reference frame : Ecliptic of J2000.0", "*" * 60,
        "            JDTDB,            Calendar Date (TDB),                      X,"
        "                      Y,                      Z,                     VX,"
        "                     VY,                     VZ,",
        "*" * 60, "$$SOE", *rows, "$$EOE", "*" * 60, "Coordinate system description: ..."])
    path = tmp_path / "horizons.csv"
    path.write_text(text)
    table = read_orbit_table(path)
    p, v = table.posvel(jd[1:3] + 0.5)
    p0, v0 = l2.posvel(jd[1:3] + 0.5)
    assert np.abs(p - p0).max() < 5.0 and np.abs(v - v0).max() < 1e-4
    path.write_text(text.replace("VZ,", "W,"))
    with pytest.raises(InputError, match="VZ"):
        read_orbit_table(path)
    path.write_text(text.replace(rows[2].split(",")[3], " nan-ish"))
    with pytest.raises(InputError, match="column Y, row 3"):
        read_orbit_table(path)


def test_orbit_table_unsorted(tmp_path):
    path = tmp_path / "o.csv"
    path.write_text("JDTDB,X,Y,Z,VX,VY,VZ\n2455056,1,2,3,0,0,0\n2455055,1,2,3,0,0,0\n")
    with pytest.raises(InputError, match="column JDTDB, row 2"):
        read_orbit_table(path)


def test_spk_segment_of_de421():
    """The reader on a kernel written by JPL: DE421's Earth segment (399
    about the EMB, 3) standing in for a spacecraft's: the EMB plus a few
    thousand km, moving at the Moon-induced ~12 m/s about it."""
    spk = SPKObserver(eph.de421_path(), target=399, center=3)
    pos, vel = spk.posvel(DAYS)
    emb, v_emb = eph.L2Observer(distance_km=0.0).posvel(DAYS)
    r = np.linalg.norm(pos - emb, axis=-1)
    assert 4.0e3 < r.min() and r.max() < 5.2e3
    dv = np.linalg.norm(vel - v_emb, axis=-1)
    assert 0.008 < dv.mean() < 0.016
    h = 1e-2  # days: the relative velocity is the relative position's derivative

    def rel(jd):
        return spk.posvel(jd)[0] - eph.L2Observer(distance_km=0.0).posvel(jd)[0]
    num = (rel(DAYS + h) - rel(DAYS - h)) / (2 * h * 86400)
    np.testing.assert_allclose(vel - v_emb, num, rtol=0, atol=1e-7)
    with pytest.raises(InputError, match="no segment"):
        SPKObserver(eph.de421_path(), target=-999, center=0)
    with pytest.raises(InputError, match="outside the SPK segment"):
        spk.posvel([3e6])


def _write_spk_type2(path, observer, jd0, jd1, *, target, center, days=4.0, n_coef=13):
    """Write ``observer``'s orbit relative to ``center`` (3: the EMB) as a
    one-segment SPK file of type 2 (Chebyshev position coefficients), with
    jplephem's DAF layer: the file record, an empty summary and name
    record, then the array (records [mid, radius, x, y, z coefficients],
    then [init, intlen, rsize, n]), as the SPICE "SPK Required Reading"
    describes type 2."""
    from struct import Struct

    from jplephem.daf import DAF, FTPSTR

    t0_j2000 = 2451545.0
    n_rec = int(np.ceil((jd1 - jd0) / days))
    nodes = np.cos(np.pi * (np.arange(4 * n_coef) + 0.5) / (4 * n_coef))  # Chebyshev nodes
    records = []
    for k in range(n_rec):
        a = jd0 + k * days
        mid, radius = a + days / 2, days / 2
        jd = mid + radius * nodes
        rel = observer.posvel(jd)[0] - eph.L2Observer(distance_km=0.0).posvel(jd)[0]
        coef = [np.polynomial.chebyshev.chebfit(nodes, rel[:, i], n_coef - 1) for i in range(3)]
        records.append(np.concatenate([[(mid - t0_j2000) * 86400, radius * 86400], *coef]))
    rsize = 2 + 3 * n_coef
    array = np.concatenate([*records, [(jd0 - t0_j2000) * 86400, days * 86400, rsize, n_rec]])
    record = Struct("<8sII60sIII8s603s28s297s").pack(
        b"DAF/SPK ", 2, 6, b"test spacecraft".ljust(60), 2, 2, 0, b"LTL-IEEE",
        b"\0" * 603, FTPSTR, b"\0" * 297)
    with open(path, "w+b") as f:
        f.write(record + b"\0" * (1024 - len(record)) + b"\0" * 1024 + b" " * 1024)
        f.seek(0)
        daf = DAF(f)
        daf.free = 3 * 128 + 1  # the first word after the three records
        daf.write_file_record()
        start, end = (jd0 - t0_j2000) * 86400, (jd0 + n_rec * days - t0_j2000) * 86400
        daf.add_array(b"spacecraft", (start, end, target, center, 1, 2), array)
    return jd0 + n_rec * days


def test_spk_type2_file_written_here(tmp_path):
    """A real type-2 SPK file of a Lissajous orbit (about the EMB, a
    made-up NAIF id), written here and read back through the reader and
    the configuration: the orbit to a metre, its velocity to 1 mm/s."""
    lis = LissajousObserver(epoch_jd_tdb=T0)
    end = _write_spk_type2(tmp_path / "sc.bsp", lis, T0, T0 + 60.0, target=-900001, center=3)
    spk = SPKObserver(tmp_path / "sc.bsp", target=-900001, center=3)
    jd = np.linspace(T0 + 0.1, end - 0.1, 500)
    pos, vel = spk.posvel(jd)
    p0, v0 = lis.posvel(jd)
    assert np.abs(pos - p0).max() < 1e-3  # km
    assert np.abs(vel - v0).max() < 1e-6  # km/s
    toml = tmp_path / "m.toml"
    toml.write_text('[orbit]\nkind = "spk"\nfile = "sc.bsp"\nspk_target = -900001\nspk_center = 3\n')
    obs = observer_of(load_config(toml))
    assert np.array_equal(obs.posvel(jd[:5])[0], pos[:5])
    with pytest.raises(InputError, match="outside the SPK segment"):
        spk.posvel([end + 1.0])
    with pytest.raises(InputError, match="no segment"):
        SPKObserver(tmp_path / "sc.bsp", target=-900001, center=0)


def test_config_chooses_the_observer(tmp_path):
    assert isinstance(observer_of(Config()), eph.L2Observer)
    toml = tmp_path / "m.toml"
    toml.write_text('[orbit]\nkind = "lissajous"\namplitude_y_km = 4.0e5\n')
    c = load_config(toml)
    obs = observer_of(c)
    assert isinstance(obs, LissajousObserver) and obs.amplitude_km[1] == 4.0e5
    assert c.to_dict()["orbit"]["kind"] == "lissajous"
    assert "orbit" not in Config().to_dict()  # default files unchanged
    assert Config.from_dict(c.to_dict()) == c  # as stored in a simulation's metadata
    write_orbit_table(tmp_path / "sub" / "o.csv", DAYS[:30], obs)
    toml.write_text('[orbit]\nkind = "table"\nfile = "sub/o.csv"\n')  # relative to the TOML
    tab = observer_of(load_config(toml))
    np.testing.assert_allclose(tab.posvel(DAYS[3:5])[0], obs.posvel(DAYS[3:5])[0], atol=1e-3)
    toml.write_text('[orbit]\nkind = "spk"\nfile = "none.bsp"\n')
    with pytest.raises(InputError, match="file not found"):
        observer_of(load_config(toml))
    for text, field in (('kind = "halo"', "orbit.kind"), ('kind = "table"', "orbit.file"),
                        ('frame = "galactic"', "orbit.frame"), ('center = "moon"', "orbit.center"),
                        ('period_xy_days = -3.0', "orbit.period_xy_days")):
        toml.write_text(f"[orbit]\n{text}\n")
        with pytest.raises(InputError) as exc:
            load_config(toml)
        assert exc.value.field.endswith(field)


def test_simulation_and_fit_share_the_orbit():
    """A Lissajous simulation fitted with the same [orbit] gives phases
    that the exact-L2 planets would not: the observer reaches the fit."""
    from planck_bayes.detections.observations import Observations
    from planck_bayes.simulation.simulator import simulate

    base = Config().override(mission__start="2008-09-20", mission__n_rings=400,
                             mission__channels=[30])
    lis = base.override(orbit__kind="lissajous")
    sim = simulate(lis)
    obs = Observations.from_simulation(sim)
    obs_l2 = Observations.from_tables(sim.detections, sim.rings, base)
    shift = _angle_arcsec(obs.planet_vec, obs_l2.planet_vec)
    assert shift.min() > 5.0  # the fit sees the Lissajous planets
