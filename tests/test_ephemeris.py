"""Tests of planck_bayes.mission.ephemeris."""

from __future__ import annotations

import math

import numpy as np
import pytest
import astropy.units as u
from astropy.coordinates import get_body_barycentric
from astropy.time import Time
from jplephem.spk import SPK
from scipy.optimize import brentq

from planck_bayes.mission import ephemeris as eph
from planck_bayes.errors import InputError
from planck_bayes.units import ARCSEC

C = 299792.458  # km/s
AU = 149597870.700  # km
MAS = ARCSEC / 1000.0

EPOCHS_2008_2010 = [
    "2008-02-01T00:00:00",
    "2008-06-15T06:00:00",
    "2008-11-20T12:00:00",
    "2009-04-10T18:00:00",
    "2009-08-30T03:00:00",
    "2010-01-15T00:00:00",
    "2010-06-01T09:00:00",
    "2010-10-25T21:00:00",
]


def _sep(a, b):
    """Angle between unit vectors along the last axis, radians."""
    a = np.asarray(a)
    b = np.asarray(b)
    return np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.sum(a * b, axis=-1))


# ---------------------------------------------------------------------------
# An independent, deliberately plain reference computation
# ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def kernel():
    k = SPK.open(eph.de421_path())
    yield k
    k.close()


def _rot1(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, s], [0, -s, c]], dtype=float)


def _rot2(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, -s], [0, 1, 0], [s, 0, c]], dtype=float)


def _rot3(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, s, 0], [-s, c, 0], [0, 0, 1]], dtype=float)


def _icrs_to_ecliptic_reference():
    """Frame bias (IERS Conventions 2010) then the IAU 2006 obliquity."""
    d_alpha0 = -0.0146 * ARCSEC
    xi0 = -0.016617 * ARCSEC
    eta0 = -0.0068192 * ARCSEC
    bias = _rot1(-eta0) @ _rot2(xi0) @ _rot3(d_alpha0)
    return _rot1(84381.406 * ARCSEC) @ bias


def _ref_bary(kernel, planet, jd):
    if planet == "mars":
        return kernel[0, 4].compute(jd) + kernel[4, 499].compute(jd)
    naif = {"jupiter": 5, "saturn": 6, "uranus": 7, "neptune": 8}[planet]
    return kernel[0, naif].compute(jd)


def _ref_l2(kernel, jd):
    emb = kernel[0, 3].compute(jd)
    sun = kernel[0, 10].compute(jd)
    r = emb - sun
    return emb + 1.5e6 * r / np.linalg.norm(r)


def _ref_apparent(kernel, planet, jd, aberration=True):
    """(lon_deg, lat_deg, distance_au) from the L2 model, one epoch."""
    obs = _ref_l2(kernel, jd)
    h = 60.0 / 86400.0
    vel = (_ref_l2(kernel, jd + h) - _ref_l2(kernel, jd - h)) / (2 * 60.0)

    def f(tau):
        return np.linalg.norm(_ref_bary(kernel, planet, jd - tau / 86400.0) - obs) - C * tau

    tau = brentq(f, 0.0, 50000.0, xtol=1e-9)
    rho = _ref_bary(kernel, planet, jd - tau / 86400.0) - obs
    p = rho / np.linalg.norm(rho)
    if aberration:  # classical first-order formula
        p = p + vel / C
        p = p / np.linalg.norm(p)
    x, y, z = _icrs_to_ecliptic_reference() @ p
    lon = math.degrees(math.atan2(y, x)) % 360.0
    lat = math.degrees(math.asin(z))
    return lon, lat, C * tau / AU


def test_rotation_matrix_matches_explicit_bias_and_obliquity():
    diff = np.abs(eph._ecliptic_matrix() - _icrs_to_ecliptic_reference()).max()
    assert diff < 1e-3 * MAS


@pytest.mark.parametrize("planet", eph.PLANETS)
def test_against_independent_jplephem_computation(kernel, planet):
    times = Time(EPOCHS_2008_2010, scale="tdb")
    lon, lat, dist = eph.apparent_position(planet, times)
    for i, t in enumerate(times):
        rlon, rlat, rdist = _ref_apparent(kernel, planet, t.jd)
        dlon = ((lon[i] - rlon + 180.0) % 360.0 - 180.0) * math.cos(math.radians(rlat))
        assert abs(dlon) * 3600.0 < 0.05
        assert abs(lat[i] - rlat) * 3600.0 < 0.05
        assert abs(dist[i] - rdist) * AU < 1.0  # km


def test_astropy_de421_agrees_and_builtin_differs():
    """Jupiter from the EMB, light time, no aberration, via astropy."""
    times = Time(EPOCHS_2008_2010, scale="tdb")
    ours, _ = eph.apparent_vectors(
        "jupiter", eph.to_jd_tdb(times), aberration=False,
        observer=eph.L2Observer(distance_km=0.0),
    )
    m = eph._ecliptic_matrix()

    def astropy_direction(ephemeris):
        o = get_body_barycentric("earth-moon-barycenter", times, ephemeris=ephemeris)
        o = o.xyz.to_value(u.km).T
        tau = np.zeros(len(times))
        for _ in range(4):
            p = get_body_barycentric("jupiter", times - tau * u.s, ephemeris=ephemeris)
            rho = p.xyz.to_value(u.km).T - o
            tau = np.linalg.norm(rho, axis=1) / C
        return (rho / np.linalg.norm(rho, axis=1, keepdims=True)) @ m.T

    sep_de421 = _sep(ours[0], astropy_direction(eph.de421_path()))
    sep_builtin = _sep(ours[0], astropy_direction("builtin"))
    # Measured (benchmarks/ephemeris_builtin_vs_de421.py): the DE421 results
    # agree to ~1e-5 uas; builtin differs by 4.7 .. 19.4 arcsec for Jupiter
    # over 2008-2010 (6 .. 18 arcsec at these epochs).
    assert sep_de421.max() < 1.0 * MAS
    assert sep_builtin.min() > 1.0 * ARCSEC
    assert sep_builtin.max() < 60.0 * ARCSEC


def test_aberration_switch():
    jd = eph.to_jd_tdb(Time("2008-01-01", scale="tdb")) + np.arange(0.0, 1096.0, 10.0)
    with_ab, d1 = eph.apparent_vectors(eph.PLANETS, jd)
    without, d2 = eph.apparent_vectors(eph.PLANETS, jd, aberration=False)
    np.testing.assert_array_equal(d1, d2)
    sep = _sep(with_ab, without)
    _, vel = eph.L2Observer().posvel(jd)
    v_over_c = np.linalg.norm(vel, axis=1) / C
    assert np.all(sep > 0.0)
    assert np.all(sep <= v_over_c * (1 + 1e-6))
    assert np.all(sep < 21.5 * ARCSEC)
    assert sep.max() > 15.0 * ARCSEC  # some planet near 90 deg from the apex


def test_light_time_distance(kernel):
    times = Time(EPOCHS_2008_2010, scale="tdb")
    _, _, dist = eph.apparent_position("jupiter", times)
    assert np.all((dist > 4.0) & (dist < 6.5))
    for t, d in zip(times, dist):
        tau = d * AU / C
        obs = _ref_l2(kernel, t.jd)
        retarded = np.linalg.norm(_ref_bary(kernel, "jupiter", t.jd - tau / 86400.0) - obs)
        geometric = np.linalg.norm(_ref_bary(kernel, "jupiter", t.jd) - obs)
        assert abs(retarded - d * AU) < 1e-3  # km: solves the light-time equation
        assert abs(geometric - d * AU) > 100.0  # and is not the geometric distance


def test_shapes_scalars_and_case():
    t = Time("2009-07-01T12:00:00", scale="utc")
    lon, lat, dist = eph.apparent_position("JuPiTeR", t)
    assert np.ndim(lon) == 0 and np.ndim(lat) == 0 and np.ndim(dist) == 0
    t2 = Time([["2009-07-01", "2009-07-02"], ["2009-07-03", "2009-07-04"]], scale="utc")
    lon2, lat2, dist2 = eph.apparent_position(" saturn ", t2)
    assert lon2.shape == lat2.shape == dist2.shape == (2, 2)
    jd = np.linspace(2454500.5, 2455500.5, 37)
    unit, d = eph.apparent_vectors(eph.PLANETS, jd)
    assert unit.shape == (5, 37, 3) and d.shape == (5, 37)
    np.testing.assert_allclose(np.linalg.norm(unit, axis=-1), 1.0, atol=1e-14)
    lon3, _, _ = eph.apparent_position("neptune", Time(jd, format="jd", scale="tdb"))
    assert np.all((lon3 >= 0.0) & (lon3 < 360.0))


def test_out_of_range_time():
    with pytest.raises(InputError) as err:
        eph.apparent_position("mars", Time(["2009-01-01", "2060-03-01"], scale="tdb"))
    assert err.value.field == "times"
    assert "2060-03-01" in str(err.value)
    with pytest.raises(InputError) as err:
        eph.apparent_vectors(["mars"], [2400000.5])
    assert err.value.field == "times" and "1858-11-17" in str(err.value)
    with pytest.raises(InputError) as err:
        eph.sun_longitude(Time("1850-01-01", scale="tdb"))
    assert "1850-01-01" in str(err.value)


def test_unknown_planet():
    t = Time("2009-01-01", scale="tdb")
    with pytest.raises(InputError) as err:
        eph.apparent_position("pluto", t)
    assert err.value.field == "planet"
    assert all(p in str(err.value) for p in eph.PLANETS)
    with pytest.raises(InputError):
        eph.apparent_vectors(["jupiter", "vulcan"], [2455000.5])
    with pytest.raises(InputError):
        eph.angular_diameter("earth", 1.0)


def test_table_observer_reproduces_l2():
    start = Time("2009-06-01", scale="tdb")
    table_times = start + np.arange(0.0, 92.0, 0.5) * u.day
    pos, vel = eph.L2Observer().posvel(eph.to_jd_tdb(table_times))
    rng = np.random.default_rng(1)
    t = start + np.sort(rng.uniform(0.0, 91.5, 50)) * u.day
    for table in (
        eph.TableObserver(table_times, pos, vel),
        eph.TableObserver(table_times, pos),  # positions only: cubic spline
    ):
        for planet in eph.PLANETS:
            lon, lat, d = eph.apparent_position(planet, t)
            lon_t, lat_t, d_t = eph.apparent_position(planet, t, observer=table)
            dlon = ((lon_t - lon + 180) % 360 - 180) * np.cos(np.radians(lat))
            assert np.abs(dlon).max() * 3600 < 0.01
            assert np.abs(lat_t - lat).max() * 3600 < 0.01
            assert np.abs(d_t - d).max() * AU < 1.0
    with pytest.raises(InputError) as err:
        eph.apparent_position("jupiter", Time("2009-12-01", scale="tdb"), observer=table)
    assert err.value.field == "times" and "2009-12-01" in str(err.value)


def test_table_observer_rejects_bad_tables():
    t = Time("2009-06-01", scale="tdb") + np.arange(4.0) * u.day
    with pytest.raises(InputError):
        eph.TableObserver(t, np.zeros((3, 3)))
    with pytest.raises(InputError):
        eph.TableObserver(t[::-1], np.zeros((4, 3)))
    with pytest.raises(InputError):
        eph.TableObserver(t, np.zeros((4, 3)), np.zeros((4, 2)))
    with pytest.raises(InputError):
        eph.L2Observer(distance_km=-1.0)


def test_sun_direction_and_longitude():
    # Vernal equinox 2009-03-20 11:44 UTC: apparent longitude of date 0 deg.
    # Geometric J2000 longitude is smaller by ~9 years of precession
    # (0.127 deg) give or take aberration and nutation (< 0.01 deg).
    lam = eph.sun_longitude(Time("2009-03-20T11:44:00", scale="utc"))
    assert abs((lam + 180.0) % 360.0 - 180.0 + 0.127) < 0.02
    jd = np.linspace(2454500.5, 2455500.5, 11)
    s_l2 = eph.sun_direction(jd)
    s_emb = eph.sun_direction(jd, observer=eph.L2Observer(0.0))
    assert _sep(s_l2, s_emb).max() < 1e-3 * MAS  # L2 lies on the Sun-EMB line
    lon = eph.sun_longitude(Time(jd, format="jd", scale="tdb"))
    np.testing.assert_allclose(
        np.radians(lon), np.arctan2(s_l2[:, 1], s_l2[:, 0]) % (2 * np.pi), atol=1e-12
    )


def test_angular_diameter():
    expected = 2.0 * math.asin(71492.0 / (5.0 * AU))
    assert eph.angular_diameter("jupiter", 5.0) == pytest.approx(expected, rel=1e-12)
    assert eph.angular_diameter("Jupiter", 5.0) / ARCSEC == pytest.approx(39.43, abs=0.01)
    d = eph.angular_diameter("mars", np.array([0.5, 1.0, 2.0]))
    assert d.shape == (3,) and np.all(np.diff(d) < 0)
    with pytest.raises(InputError):
        eph.angular_diameter("jupiter", -1.0)
