"""Tests of planck_bayes.mission.focalplane and the shipped focal-plane table."""

from __future__ import annotations

import math
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from astropy.table import Table

from planck_bayes.mission import focalplane as fpmod
from planck_bayes.mission._make_focalplane_table import LEVEL_S_SCAN_SIGN, build_table
from planck_bayes.errors import InputError
from planck_bayes.mission.focalplane import (
    TOP_FOUR_CHANNELS,
    FocalPlane,
    default_focal_plane,
    level_s_direction,
    load_focal_plane,
)
from planck_bayes.units import ARCMIN, DEG, FWHM_TO_SIGMA

DB_NAME = "planck_levels_fp_database_v6.1.txt"
_HERE = Path(__file__).resolve()
_CANDIDATES = [
    _HERE.parents[2] / "shared" / "data" / DB_NAME,
    _HERE.parents[1].parent / "shared" / "data" / DB_NAME,
    _HERE.parents[1] / "shared" / "data" / DB_NAME,
]


def _database():
    for p in _CANDIDATES:
        if p.is_file():
            return p
    pytest.skip(f"source database {DB_NAME} not available")


@pytest.fixture(scope="module")
def fp():
    return default_focal_plane()


@pytest.fixture(scope="module")
def shipped():
    return Table.read(
        Path(fpmod.__file__).parents[1] / "data" / "focalplane.ecsv", format="ascii.ecsv"
    )


# --- the sign ------------------------------------------------------------


def test_scan_sign_is_minus_one():
    # Level-S spins right-handedly about the spin axis (+x of its spin-axis
    # frame); the line of sight then moves along telescope -y.  See
    # docs/focalplane.md for the evidence.
    assert LEVEL_S_SCAN_SIGN == -1


# --- hand conversions ----------------------------------------------------

S = -1  # x = S * theta_uv * sin(phi_uv), y = -theta_uv * cos(phi_uv)


def test_hand_conversion_217_1(fp):
    # database: 217-1  phi_uv = -134.7711 deg, theta_uv = 1.3990 deg
    theta, phi = 1.3990, math.radians(-134.7711)
    x = S * theta * math.sin(phi)  # = -1 * 1.3990 * (-0.70993) = +0.99319 deg
    y = -theta * math.cos(phi)  # = -1.3990 * (-0.70428) = +0.98528 deg
    assert x == pytest.approx(0.99319, abs=1e-5)
    assert y == pytest.approx(0.98528, abs=1e-5)
    i = fp.index("217-1")
    assert fp.x[i] == pytest.approx(x * DEG, abs=1e-14)
    assert fp.y[i] == pytest.approx(y * DEG, abs=1e-14)
    assert fp.fwhm[i] == pytest.approx(4.7263 * ARCMIN, rel=1e-12)
    assert fp.net_k_sqrt_s[i] == pytest.approx(3.041e-5, rel=1e-12)
    assert fp.channel_ghz[i] == 217 and fp.instrument[i] == "HFI"


def test_hand_conversion_lfi_27m(fp):
    # database: LFI-27M  phi_uv = 153.6074 deg, theta_uv = 4.3466 deg
    theta, phi = 4.3466, math.radians(153.6074)
    x = S * theta * math.sin(phi)  # = -1 * 4.3466 * 0.44452 = -1.93215 deg
    y = -theta * math.cos(phi)  # = -4.3466 * (-0.89577) = +3.89355 deg
    assert x == pytest.approx(-1.93215, abs=1e-5)
    assert y == pytest.approx(3.89355, abs=1e-5)
    i = fp.index("LFI-27M")
    assert fp.x[i] == pytest.approx(x * DEG, abs=1e-14)
    assert fp.y[i] == pytest.approx(y * DEG, abs=1e-14)
    assert fp.fwhm[i] == pytest.approx(32.1377 * ARCMIN, rel=1e-12)
    assert fp.net_k_sqrt_s[i] == pytest.approx(1.802e-4, rel=1e-12)
    assert fp.f_samp_hz[i] == 32.5
    assert fp.channel_ghz[i] == 30 and fp.instrument[i] == "LFI"


def test_hand_conversion_857_2(fp):
    # database: 857-2  phi_uv = -21.9841 deg, theta_uv = 0.6085 deg
    theta, phi = 0.6085, math.radians(-21.9841)
    x = S * theta * math.sin(phi)  # = -1 * 0.6085 * (-0.37435) = +0.22779 deg
    y = -theta * math.cos(phi)  # = -0.6085 * 0.92729 = -0.56425 deg
    assert x == pytest.approx(0.22779, abs=1e-5)
    assert y == pytest.approx(-0.56425, abs=1e-5)
    i = fp.index("857-2")
    assert fp.x[i] == pytest.approx(x * DEG, abs=1e-14)
    assert fp.y[i] == pytest.approx(y * DEG, abs=1e-14)
    assert fp.fwhm[i] == pytest.approx(4.2908 * ARCMIN, rel=1e-12)
    assert fp.net_k_sqrt_s[i] == pytest.approx(5.080e-6, rel=1e-12)


# --- the convention, pinned against the Level-S construction --------------

B = 85.0 * DEG
SPIN = np.array([1.0, 0.0, 0.0])  # spin axis of the Level-S spin-axis frame


def _frp_frame():
    """f (FRP), u (scan direction), w (away from spin axis), computed here."""
    f = level_s_direction(0.0, 0.0)
    assert math.acos(f @ SPIN) == pytest.approx(B, abs=1e-14)
    # the satellite spins right-handedly about SPIN: f moves along SPIN x f
    u = np.cross(SPIN, f)
    u /= np.linalg.norm(u)
    # direction of increasing angle from the spin axis
    w = (math.cos(B) * f - SPIN) / math.sin(B)
    assert np.linalg.norm(w) == pytest.approx(1.0, abs=1e-14)
    assert abs(w @ f) < 1e-15 and abs(u @ f) < 1e-15 and abs(u @ w) < 1e-15
    return f, u, w


def _our_direction(x, y):
    f, u, w = _frp_frame()
    r = np.hypot(x, y)
    return (
        np.cos(r)[:, None] * f
        + (np.sin(r) / r)[:, None] * (x[:, None] * u + y[:, None] * w)
    )


def test_level_s_direction_basics():
    f = level_s_direction(0.0, 0.0)
    assert np.allclose(f, [math.cos(B), 0.0, math.sin(B)], atol=1e-15)
    d = level_s_direction(np.full((2, 3), 0.01), np.zeros((2, 3)))
    assert d.shape == (2, 3, 3)
    assert np.allclose(np.linalg.norm(d, axis=-1), 1.0, atol=1e-15)
    # the telescope x axis (phi_uv = 0) points towards the spin axis
    assert math.acos(level_s_direction(0.01, 0.0) @ SPIN) == pytest.approx(
        B - 0.01, abs=1e-12
    )


def test_spin_moves_line_of_sight_along_minus_telescope_y():
    # Level-S nominal pointing: sky = M0 * R_x(+omega t) * v (right-handed)
    f, u, _ = _frp_frame()
    eps = 1e-6
    c, s = math.cos(eps), math.sin(eps)
    rx = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    v = (rx @ f - f) / eps
    v /= np.linalg.norm(v)
    assert np.allclose(v, u, atol=1e-6)
    assert np.allclose(u, [0.0, -1.0, 0.0], atol=1e-15)  # = telescope -y


def test_cos_phi_positive_means_closer_to_spin_axis(fp, shipped):
    theta = np.asarray(shipped["theta_uv_deg"]) * DEG
    phi = np.asarray(shipped["phi_uv_deg"]) * DEG
    d = level_s_direction(theta, phi)
    opening = np.arccos(d @ SPIN)
    pos = np.cos(phi) > 1e-3
    neg = np.cos(phi) < -1e-3
    assert pos.any() and neg.any()
    assert np.all(opening[pos] < B)
    assert np.all(opening[neg] > B)
    y = fp.y[[fp.index(n) for n in shipped["detector"]]]
    assert np.all(y[pos] < 0)
    assert np.all(y[neg] > 0)


def test_opening_angle_and_direction_match_level_s_for_all(fp, shipped):
    idx = [fp.index(n) for n in shipped["detector"]]
    x, y = fp.x[idx], fp.y[idx]
    theta = np.asarray(shipped["theta_uv_deg"]) * DEG
    phi = np.asarray(shipped["phi_uv_deg"]) * DEG
    d_ls = level_s_direction(theta, phi)
    d_us = _our_direction(x, y)
    opening_ls = np.arccos(d_ls @ SPIN)
    opening_us = np.arccos(d_us @ SPIN)
    assert np.max(np.abs(opening_ls - opening_us)) < 1e-9
    # full direction (pins the sign of x as well, given the spin sense)
    assert np.max(np.abs(d_ls - d_us)) < 1e-9
    # first order: opening = 85 deg + y
    assert np.max(np.abs(opening_us - (B + y))) < 2e-3


def _level_s_beam_axis(theta_uv, phi_uv, psi_uv, psi_ell):
    """Sky direction of a beam's major axis, built here as Level-S does:
    R_y(90 deg - 85 deg) R_a(theta_uv) R_z(psi_uv) applied to the fiducial
    beam's major axis (cos psi_ell, sin psi_ell, 0); a = (-sin phi, cos phi, 0)."""
    out = []
    for th, ph, pu, pe in zip(theta_uv, phi_uv, psi_uv, psi_ell):
        a = np.array([-math.sin(ph), math.cos(ph), 0.0])
        k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
        r_a = np.eye(3) + math.sin(th) * k + (1 - math.cos(th)) * k @ k  # Rodrigues
        r_z = np.array([[math.cos(pu), -math.sin(pu), 0], [math.sin(pu), math.cos(pu), 0],
                        [0, 0, 1]])
        beta = math.pi / 2 - B
        r_y = np.array([[math.cos(beta), 0, math.sin(beta)], [0, 1, 0],
                        [-math.sin(beta), 0, math.cos(beta)]])
        out.append(r_y @ r_a @ r_z @ np.array([math.cos(pe), math.sin(pe), 0.0]))
    return np.array(out)


def _line_angle(a, b):
    """Angle between the lines of two sets of vectors (rad, in [0, pi/2])."""
    c = np.abs(np.sum(a * b, axis=-1)) / (np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1))
    return np.arccos(np.clip(c, 0.0, 1.0))


def test_beam_angle_matches_level_s_major_axis(fp, shipped):
    # the beam's major axis as Level-S puts it on the sky, against the
    # direction in which the package's (x, y) move along beam_angle
    idx = [fp.index(n) for n in shipped["detector"]]
    x, y = fp.x[idx], fp.y[idx]
    theta = np.asarray(shipped["theta_uv_deg"]) * DEG
    phi = np.asarray(shipped["phi_uv_deg"]) * DEG
    axis = _level_s_beam_axis(theta, phi, fp.psi_uv[idx], fp.psi_ell[idx])
    d = level_s_direction(theta, phi)
    assert np.max(np.abs(np.sum(axis * d, axis=-1))) < 1e-12  # tangent to the sky at d

    def along(angle, eps=1e-7):
        return (_our_direction(x + eps * np.cos(angle), y + eps * np.sin(angle))
                - _our_direction(x, y))

    # azimuthal-equidistant coordinates stretch azimuthal steps by
    # sin(r)/r (r <= 4.4 deg): angles agree to r^2/6 ~ 1e-3 rad
    beam = fp.beam_angle[idx]
    assert np.max(_line_angle(along(beam), axis)) < 1e-3
    # negative controls: the database angle taken as it is, or turned by
    # 90 deg without the reflection, are wrong for most detectors
    p = fp.psi_ell[idx] + fp.psi_uv[idx]
    for wrong in (p, p + np.pi / 2, np.pi / 2 + p):
        assert np.median(_line_angle(along(wrong), axis)) > 5 * DEG
    # relative to the local scan direction at the detector (spin x d), the
    # orientation differs from beam_angle by the convergence of the scan
    # circles across the focal plane, ~ |x| cot(85 deg): up to 0.48 deg
    # (LFI-25/26 at |x| = 4.8 deg), below 0.2 deg within |x| < 2 deg
    scan = np.cross(SPIN, d)
    local = _line_angle(scan, axis)  # angle of the major axis from the local scan line
    ours = np.minimum(beam, np.pi - beam)
    diff = np.abs(local - ours)
    assert np.max(diff) < 0.5 * DEG
    assert np.max(diff[np.abs(x) < 2 * DEG]) < 0.2 * DEG
    assert np.max(diff) > 0.3 * DEG  # the bound is not vacuous


def test_beam_angle_examples(fp):
    # 30 GHz: major axes near the scan direction, tilted by -/+ 10.8 deg,
    # mirror images across x = 0 (LFI-27 at x < 0, LFI-28 at x > 0)
    a27 = fp.beam_angle[fp.index("LFI-27M")]
    a28 = fp.beam_angle[fp.index("LFI-28M")]
    # database: LFI-27M psi_uv = -22.5, psi_ell = 100.89 -> 90 - 78.39 = 11.61 deg
    assert a27 / DEG == pytest.approx(90.0 - (-22.5 + 100.89), abs=1e-9)
    assert (a27 + a28) / DEG == pytest.approx(180.0, abs=0.5)
    # HFI: psi_uv ~ -90 deg, so the angle is ~ -psi_ell (mod 180)
    i = fp.index("100-1a")
    assert fp.beam_angle[i] / DEG == pytest.approx(90.0 - (-90.0878 + 11.2067), abs=1e-9)


def test_tau_bol(fp):
    assert np.all(fp.tau_bol[fp.instrument == "LFI"] == 0.0)
    by_channel = {c: set(fp.tau_bol[fp.channel_ghz == c].tolist()) for c in (100, 143, 217, 857)}
    assert by_channel == {100: {7.8e-3}, 143: {5.8e-3}, 217: {4.4e-3}, 857: {4.4e-3}}


def test_positive_x_leads(fp):
    # azimuth about the spin axis increases with time (right-handed spin);
    # a detector with x > 0 is ahead of the FRP in azimuth, so it reaches a
    # source first.
    f, _, _ = _frp_frame()
    d = _our_direction(fp.x, fp.y)
    az_f = math.atan2(f[2], f[1])
    az = np.arctan2(d[:, 2], d[:, 1])
    big = np.abs(fp.x) > 1e-6
    assert np.all(np.sign(az[big] - az_f) == np.sign(fp.x[big]))
    # first order: delta azimuth = x / sin(85 deg)
    assert np.max(np.abs((az - az_f) - fp.x / np.sin(B))) < 2e-3


# --- the shipped table against the source --------------------------------


def test_shipped_table_matches_source(shipped):
    src = build_table(_database())
    assert list(src["detector"]) == list(shipped["detector"])
    assert list(src["channel_ghz"]) == list(shipped["channel_ghz"])
    assert list(src["instrument"]) == list(shipped["instrument"])
    for col in ("x_deg", "y_deg", "fwhm_arcmin", "net_k_sqrt_s", "ellipticity",
                "f_samp_hz", "theta_uv_deg", "phi_uv_deg", "psi_uv_deg", "psi_ell_deg",
                "tau_bol_s"):
        assert np.max(np.abs(np.asarray(src[col]) - np.asarray(shipped[col]))) < 1e-12, col
        assert src[col].unit == shipped[col].unit


def test_loaded_focal_plane_matches_source():
    src = build_table(_database())
    fp = default_focal_plane()
    assert list(fp.names) == list(src["detector"])
    assert np.array_equal(fp.channel_ghz, np.asarray(src["channel_ghz"]))
    assert np.max(np.abs(fp.x - np.asarray(src["x_deg"]) * DEG)) < 1e-12
    assert np.max(np.abs(fp.y - np.asarray(src["y_deg"]) * DEG)) < 1e-12
    assert np.max(np.abs(fp.fwhm - np.asarray(src["fwhm_arcmin"]) * ARCMIN)) < 1e-12
    assert np.max(np.abs(fp.net_k_sqrt_s - np.asarray(src["net_k_sqrt_s"]))) < 1e-12
    assert np.max(np.abs(fp.psi_ell - np.asarray(src["psi_ell_deg"]) * DEG)) < 1e-12
    assert np.max(np.abs(fp.psi_uv - np.asarray(src["psi_uv_deg"]) * DEG)) < 1e-12
    assert np.array_equal(fp.tau_bol, np.asarray(src["tau_bol_s"]))
    assert np.array_equal(fp.ellipticity, np.asarray(src["ellipticity"]))


def test_source_columns_14_and_19():
    # read the two new columns straight from the database text
    rows = {}
    for line in _database().read_text().splitlines():
        f = line.split()
        if len(f) == 23 and not line.lstrip().startswith("#"):
            rows[f[0]] = (float(f[13]), float(f[18]))
    fp = default_focal_plane()
    for k, name in enumerate(fp.names):
        assert fp.tau_bol[k] == rows[name][0]
        assert fp.psi_ell[k] / DEG == pytest.approx(rows[name][1], abs=1e-12)


def test_shipped_meta(shipped):
    assert shipped.meta["source_version"] == "6.1"
    assert shipped.meta["source_date"] == "2009-03-27"
    assert shipped.meta["scan_sign_s"] == -1
    assert "sin(phi_uv)" in shipped.meta["conversion"]
    assert shipped["x_deg"].unit == "deg"
    assert shipped["fwhm_arcmin"].unit == "arcmin"


# --- counts --------------------------------------------------------------


def test_counts(fp):
    assert len(fp) == 74
    inst = Counter(fp.instrument.tolist())
    assert inst == {"LFI": 22, "HFI": 52}
    counts = Counter(zip(fp.instrument.tolist(), fp.channel_ghz.tolist()))
    assert counts == {
        ("LFI", 30): 4, ("LFI", 44): 6, ("LFI", 70): 12,
        ("HFI", 100): 8, ("HFI", 143): 12, ("HFI", 217): 12,
        ("HFI", 353): 12, ("HFI", 545): 4, ("HFI", 857): 4,
    }
    assert fp.channels == (30, 44, 70, 100, 143, 217, 353, 545, 857)
    assert len(set(fp.names.tolist())) == 74


def test_counts_from_source():
    src = build_table(_database())
    c = Counter(src["channel_ghz"].tolist())
    assert c == {30: 4, 44: 6, 70: 12, 100: 8, 143: 12, 217: 12, 353: 12, 545: 4, 857: 4}


def test_values_plausible(fp):
    r = np.hypot(fp.x, fp.y)
    assert np.all(r < 6 * DEG)
    assert np.all(fp.fwhm > 3 * ARCMIN) and np.all(fp.fwhm < 35 * ARCMIN)
    assert np.allclose(fp.sigma_beam, fp.fwhm * FWHM_TO_SIGMA)
    assert np.all(fp.ellipticity >= 1.0)
    assert np.all(fp.f_samp_hz[fp.instrument == "HFI"] == 200.0)


# --- FocalPlane behaviour ------------------------------------------------


def test_select_and_top_four(fp):
    top = fp.top_four()
    assert top.channels == TOP_FOUR_CHANNELS == (217, 353, 545, 857)
    assert len(top) == 12 + 12 + 4 + 4
    assert set(top.instrument.tolist()) == {"HFI"}
    sub = fp.select(detectors=["857-2", "217-1"])
    assert list(sub.names) == ["217-1", "857-2"]  # focal-plane order
    assert sub.x[1] == fp.x[fp.index("857-2")]
    one = fp.select(detectors="LFI-27M")
    assert len(one) == 1 and one.names[0] == "LFI-27M"
    both = fp.select(detectors=["217-1", "857-2", "LFI-27M"], channels=[857, 30])
    assert list(both.names) == ["LFI-27M", "857-2"]
    assert len(fp.select(channels=143)) == 12
    assert fp.select(channels=[100]).channels == (100,)
    assert "217-1" in fp and "nope" not in fp


def test_select_errors(fp):
    with pytest.raises(InputError) as e:
        fp.select(detectors=["217-1", "999-9"])
    assert "999-9" in str(e.value) and "217-1" in str(e.value)  # lists names
    with pytest.raises(InputError) as e:
        fp.select(channels=[90])
    assert "90" in str(e.value) and "857" in str(e.value)
    with pytest.raises(InputError):
        fp.index("LFI-99S")
    with pytest.raises(InputError):
        fp.select(detectors=["217-1"], channels=[857])


def test_arrays_read_only(fp):
    with pytest.raises(ValueError):
        fp.x[0] = 1.0
    assert default_focal_plane() is default_focal_plane()


def test_to_table_units(fp):
    t = fp.to_table()
    assert len(t) == 74
    assert t["x_deg"].unit == "deg" and t["fwhm_arcmin"].unit == "arcmin"
    i = fp.index("217-1")
    assert t["x_deg"][i] == pytest.approx(fp.x[i] / DEG, rel=1e-15)
    assert t["fwhm_arcmin"][i] == pytest.approx(4.7263, rel=1e-12)


# --- user files ----------------------------------------------------------


@pytest.mark.parametrize("ext", ["ecsv", "csv"])
def test_round_trip(fp, tmp_path, ext):
    path = tmp_path / f"fp.{ext}"
    fp.to_table().write(path, format=f"ascii.{ext}")
    back = load_focal_plane(path)
    assert list(back.names) == list(fp.names)
    assert np.array_equal(back.channel_ghz, fp.channel_ghz)
    assert list(back.instrument) == list(fp.instrument)
    for attr in ("x", "y", "fwhm", "net_k_sqrt_s", "ellipticity", "f_samp_hz"):
        assert np.allclose(getattr(back, attr), getattr(fp, attr), rtol=1e-14, atol=0), attr


def _write_csv(path, rows, header="detector,channel_ghz,x_deg,y_deg,fwhm_arcmin,net_k_sqrt_s"):
    path.write_text(header + "\n" + "\n".join(rows) + "\n")
    return path


GOOD = ["A1,217,0.1,-0.2,5.0,3e-5", "B2,30,1.0,2.0,32.0,1.8e-4"]


def test_minimal_csv(tmp_path):
    fp = load_focal_plane(_write_csv(tmp_path / "m.csv", GOOD))
    assert list(fp.names) == ["A1", "B2"]
    assert list(fp.instrument) == ["HFI", "LFI"]  # derived from channel
    assert fp.x[0] == pytest.approx(0.1 * DEG)
    assert fp.fwhm[1] == pytest.approx(32.0 * ARCMIN)
    assert np.all(fp.ellipticity == 1.0) and np.all(np.isnan(fp.f_samp_hz))


def _expect(path, column, row):
    with pytest.raises(InputError) as e:
        load_focal_plane(path)
    msg = str(e.value)
    assert path.name in msg, msg
    assert column in msg, msg
    if row is not None:
        assert f"row {row}" in msg, msg
    return msg


def test_malformed_missing_column(tmp_path):
    p = _write_csv(
        tmp_path / "a.csv",
        ["A1,217,0.1,5.0,3e-5"],
        header="detector,channel_ghz,x_deg,fwhm_arcmin,net_k_sqrt_s",
    )
    _expect(p, "y_deg", None)


def test_malformed_nan(tmp_path):
    p = _write_csv(tmp_path / "b.csv", GOOD + ["C3,353,nan,0.0,4.5,2e-5"])
    _expect(p, "x_deg", 3)


def test_malformed_negative_fwhm(tmp_path):
    p = _write_csv(tmp_path / "c.csv", ["A1,217,0.1,-0.2,-5.0,3e-5"] + GOOD[1:])
    _expect(p, "fwhm_arcmin", 1)


def test_malformed_duplicate(tmp_path):
    p = _write_csv(tmp_path / "d.csv", GOOD + ["A1,545,0.3,0.3,4.0,1e-5"])
    msg = _expect(p, "detector", 3)
    assert "A1" in msg and "row 1" in msg


def test_malformed_other(tmp_path):
    _expect(_write_csv(tmp_path / "e.csv", GOOD + ["C3,353,0.1,zero,4.5,2e-5"]), "y_deg", 3)
    _expect(_write_csv(tmp_path / "f.csv", ["A1,217,0.1,-0.2,5.0,0"]), "net_k_sqrt_s", 1)
    _expect(_write_csv(tmp_path / "g.csv", ["A1,217,0.1,-0.2,5.0"]), "net_k_sqrt_s", 1)
    _expect(_write_csv(tmp_path / "h.csv", ["A1,21.5,0.1,-0.2,5.0,3e-5"]), "channel_ghz", 1)
    with pytest.raises(InputError) as e:
        load_focal_plane(tmp_path / "absent.csv")
    assert "absent.csv" in str(e.value)
    bad = tmp_path / "x.txt"
    bad.write_text("detector\n")
    with pytest.raises(InputError):
        load_focal_plane(bad)


def test_malformed_ecsv(fp, tmp_path):
    t = fp.to_table()
    t["fwhm_arcmin"][5] = -1.0
    p = tmp_path / "neg.ecsv"
    t.write(p, format="ascii.ecsv")
    _expect(p, "fwhm_arcmin", 6)
    t = fp.to_table()
    t["x_deg"][2] = np.nan
    p = tmp_path / "nan.ecsv"
    t.write(p, format="ascii.ecsv")
    _expect(p, "x_deg", 3)
    t = fp.to_table()
    t.remove_column("net_k_sqrt_s")
    p = tmp_path / "missing.ecsv"
    t.write(p, format="ascii.ecsv")
    _expect(p, "net_k_sqrt_s", None)
    text = (tmp_path / "neg.ecsv").read_text().replace(" -1.0 ", " abc ", 1)
    p = tmp_path / "abc.ecsv"
    p.write_text(text)
    _expect(p, "fwhm_arcmin", 6)


def test_ecsv_units_converted(fp, tmp_path):
    from astropy import units as u

    t = fp.to_table()
    t["x_deg"] = (np.asarray(t["x_deg"]) * u.deg).to(u.arcmin)
    p = tmp_path / "arcmin.ecsv"
    t.write(p, format="ascii.ecsv")
    back = load_focal_plane(p)
    assert np.allclose(back.x, fp.x, rtol=1e-13, atol=1e-18)


def test_focalplane_constructor_checks():
    with pytest.raises(ValueError):
        FocalPlane(["a", "a"], ["HFI", "HFI"], [217, 217], [0, 0], [0, 0],
                   [1e-3, 1e-3], [1e-5, 1e-5])
