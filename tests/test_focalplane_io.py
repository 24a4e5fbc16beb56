"""Focal planes from RIMO FITS and Level-S files, and as quaternions and
(xi, eta, gamma): round trips, a hand-computed quaternion, bad input."""

import itertools
import math
from pathlib import Path

import numpy as np
import pytest
from astropy.io import fits
from scipy.spatial.transform import Rotation

from planck_bayes.errors import InputError
from planck_bayes.mission import focalplane_io as fio
from planck_bayes.config import load_config
from planck_bayes.mission.focalplane import FocalPlane, default_focal_plane
from planck_bayes.mission.focalplane_io import focal_plane_of
from planck_bayes.units import ARCMIN, DEG

LEVELS = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "planck_levels_fp_database_v6.1.txt"


def _synthetic(x_deg, y_deg, psi_uv_deg):
    n = len(x_deg)
    return FocalPlane(names=[f"D{i}" for i in range(n)], instrument=["HFI"] * n,
                      channel_ghz=[217] * n, x=np.asarray(x_deg) * DEG, y=np.asarray(y_deg) * DEG,
                      fwhm=np.full(n, 5 * ARCMIN), net_k_sqrt_s=np.ones(n),
                      psi_uv=np.asarray(psi_uv_deg) * DEG)


def _wrap(a):
    return np.angle(np.exp(1j * np.asarray(a)))


def test_quaternion_round_trip_of_the_shipped_table():
    fp = default_focal_plane()
    psi_pol = np.linspace(-1.5, 1.5, len(fp))
    for frame, scalar_first in itertools.product(fio.QUATERNION_FRAMES, (False, True)):
        q = fio.to_quaternions(fp, frame=frame, psi_pol=psi_pol, scalar_first=scalar_first)
        assert q.shape == (len(fp), 4)
        x, y, gamma = fio.from_quaternions(q, frame=frame, scalar_first=scalar_first)
        assert np.max(np.abs(x - fp.x)) < 1e-12
        assert np.max(np.abs(y - fp.y)) < 1e-12
        assert np.max(np.abs(_wrap(gamma - psi_pol - fp.psi_uv))) < 1e-12
    # either sign of a quaternion is the same rotation
    for frame in fio.QUATERNION_FRAMES:
        x2, y2, _ = fio.from_quaternions(-fio.to_quaternions(fp, frame=frame), frame=frame)
        assert np.max(np.abs(x2 - fp.x)) < 1e-12 and np.max(np.abs(y2 - fp.y)) < 1e-12


def test_xieta_round_trip_and_orthographic_projection():
    fp = default_focal_plane()
    xi, eta, gamma = fio.to_xieta(fp)
    x, y, g = fio.from_xieta(xi, eta, gamma)
    assert np.max(np.abs(x - fp.x)) < 1e-12 and np.max(np.abs(y - fp.y)) < 1e-12
    assert np.max(np.abs(g - fp.psi_uv)) < 1e-12
    r = np.hypot(fp.x, fp.y)
    assert np.allclose(np.hypot(xi, eta), np.sin(r), rtol=0, atol=1e-15)
    # sotodlib (so3g proj.quat): direction = (-eta, -xi, cos theta), and its
    # decompose_xieta formulae on the (w, x, y, z) quaternion
    q = fio.to_quaternions(fp, frame="levels")
    d = Rotation.from_quat(q).apply([0.0, 0.0, 1.0])
    assert np.max(np.abs(-d[:, 1] - xi)) < 1e-14 and np.max(np.abs(-d[:, 0] - eta)) < 1e-14
    a, b, c, dd = fio.to_quaternions(fp, frame="levels", scalar_first=True).T
    assert np.max(np.abs(2 * (a * b - c * dd) - xi)) < 1e-14
    assert np.max(np.abs(-2 * (a * c + b * dd) - eta)) < 1e-14
    assert np.max(np.abs(_wrap(np.arctan2(2 * a * dd, a * a - dd * dd) - gamma))) < 1e-12


def test_quaternion_pinned_by_hand():
    # LFI-24S: phi_uv = 180 deg, psi_uv = 0: R_z(pi) R_y(theta) R_z(-pi) = R_y(-theta)
    fp = default_focal_plane()
    k = fp.index("LFI-24S")
    theta = 4.0536 * DEG
    q = fio.to_quaternions(fp, frame="levels")[k]
    assert np.allclose(q, [0.0, -math.sin(theta / 2), 0.0, math.cos(theta / 2)], atol=1e-12)
    # a detector at x = +t (phi_uv = -90 deg) with psi_uv = -90 deg: R_z(-pi/2) R_y(t)
    # = (s45 st, c45 st, -s45 ct, c45 ct) with half angles st, ct
    t = 2.0 * DEG
    q = fio.to_quaternions(_synthetic([2.0], [0.0], [-90.0]), frame="levels")[0]
    s45, st, ct = math.sin(math.pi / 4), math.sin(t / 2), math.cos(t / 2)
    assert np.allclose(q, [s45 * st, s45 * st, -s45 * ct, s45 * ct], atol=1e-15)
    # its line of sight: telescope -y (along the scan), so xi = sin t, eta = 0
    xi, eta, gamma = fio.to_xieta(_synthetic([2.0], [0.0], [-90.0]))
    assert xi[0] == pytest.approx(math.sin(t), abs=1e-15) and abs(eta[0]) < 1e-15
    assert gamma[0] == pytest.approx(-math.pi / 2)


def test_bad_quaternions_and_xieta_are_input_errors():
    with pytest.raises(InputError, match="unit quaternion"):
        fio.from_quaternions([[0.0, 0.0, 0.0, 2.0]], frame="levels")
    with pytest.raises(InputError, match=r"\(n_detectors, 4\)"):
        fio.from_quaternions([0.0, 0.0, 0.0, 1.0], frame="litebird")
    with pytest.raises(InputError, match="finite"):
        fio.from_quaternions([[np.nan, 0.0, 0.0, 1.0]], frame="levels")
    with pytest.raises(InputError, match="<= 1"):
        fio.from_xieta([0.9], [0.9], [0.0])
    with pytest.raises(InputError, match="quaternion frame"):
        fio.to_quaternions(default_focal_plane(), frame="telescope")
    with pytest.raises(InputError, match="quaternion frame"):
        fio.from_quaternions([[0.0, 0.0, 0.0, 1.0]], frame="LEVELS")
    # no default frame: a caller says which one it writes
    with pytest.raises(TypeError):
        fio.to_quaternions(default_focal_plane())


def test_litebird_frame_is_the_levels_frame_turned_half_a_turn():
    """litebird_sim's quaternions: R_z(pi) q_levels R_z(-pi); with no polarisation
    angle they are model.quaternions.detector_rotation, and their line of sight is
    (sin r y / r, sin r x / r, cos r) -- x along the scan is the frame's +y."""
    from planck_bayes.model import quaternions as qt

    fp = default_focal_plane()
    levels = fio.to_quaternions(fp, frame="levels")
    lite = fio.to_quaternions(fp, frame="litebird")
    half = np.array([0.0, 0.0, 1.0, 0.0])
    turned = qt.normalise(qt.multiply(qt.multiply(half, levels), qt.conjugate(half)))
    assert np.max(np.abs(lite - turned)) < 1e-15
    assert np.array_equal(fio.to_quaternions(fp, frame="toast"), levels)
    base = _synthetic(np.degrees(fp.x), np.degrees(fp.y), np.zeros(len(fp)))
    assert np.max(np.abs(fio.to_quaternions(base, frame="litebird")
                         - qt.detector_rotation(base.x, base.y))) < 1e-15
    r = np.hypot(fp.x, fp.y)
    k = np.sinc(r / np.pi)
    want = np.stack([k * fp.y, k * fp.x, np.cos(r)], axis=-1)
    assert np.max(np.abs(qt.line_of_sight(lite) - want)) < 1e-15
    assert np.max(np.abs(qt.line_of_sight(levels) - want * [-1, -1, 1])) < 1e-15


def test_rimo_round_trip(tmp_path):
    fp = default_focal_plane()
    psi_pol = np.linspace(0.0, 1.0, len(fp))
    path = fio.write_rimo(fp, tmp_path / "rimo.fits", psi_pol=psi_pol)
    back, pol = fio.read_rimo(path, return_psi_pol=True)
    assert list(back.names) == list(fp.names)
    assert list(back.channel_ghz) == list(fp.channel_ghz)
    for attr in ("x", "y", "psi_uv", "psi_ell", "fwhm"):
        assert np.max(np.abs(getattr(back, attr) - getattr(fp, attr))) < 1e-12, attr
    assert np.max(np.abs(pol - psi_pol)) < 1e-12
    for attr in ("ellipticity", "net_k_sqrt_s", "f_samp_hz", "tau_bol"):
        assert np.array_equal(getattr(back, attr), getattr(fp, attr)), attr
    assert list(back.instrument) == list(fp.instrument)


def _rimo(tmp_path, columns, name="r.fits"):
    path = tmp_path / name
    fits.HDUList([fits.PrimaryHDU(), fits.BinTableHDU.from_columns(columns)]).writeto(path)
    return path


def test_rimo_units_channels_and_errors(tmp_path):
    names = np.array(["LFI-27M", "100-1a"])
    base = [fits.Column("DETECTOR", "8A", array=names),
            fits.Column("PHI_UV", "D", unit="rad", array=np.array([153.6074, -141.533]) * DEG),
            fits.Column("THETA_UV", "D", unit="arcmin", array=np.array([4.3466, 1.8994]) * 60),
            fits.Column("FWHM", "D", unit="deg", array=np.array([32.0, 9.6]) / 60),
            fits.Column("NET", "D", array=np.array([1e-4, 1e-5]))]
    fp = fio.read_rimo(_rimo(tmp_path, base))
    assert list(fp.channel_ghz) == [30, 100] and list(fp.instrument) == ["LFI", "HFI"]
    ship = default_focal_plane()
    k = ship.index("LFI-27M")
    assert abs(fp.x[0] - ship.x[k]) < 1e-12 and abs(fp.y[0] - ship.y[k]) < 1e-12
    assert fp.fwhm[0] == pytest.approx(32.0 * ARCMIN)
    with pytest.raises(InputError, match="FWHM.*required column missing"):
        fio.read_rimo(_rimo(tmp_path, [c for c in base if c.name != "FWHM"], "a.fits"))
    bad = base[:3] + [fits.Column("FWHM", "D", unit="deg", array=np.array([np.nan, 0.16])), base[4]]
    with pytest.raises(InputError, match="FWHM, row 1"):
        fio.read_rimo(_rimo(tmp_path, bad, "b.fits"))
    bad = base[:3] + [fits.Column("FWHM", "D", unit="Hz", array=np.array([0.5, 0.16])), base[4]]
    with pytest.raises(InputError, match="unit not convertible"):
        fio.read_rimo(_rimo(tmp_path, bad, "c.fits"))
    odd = [fits.Column("DETECTOR", "8A", array=np.array(["X1", "X2"]))] + base[1:]
    with pytest.raises(InputError, match="CHANNEL column"):
        fio.read_rimo(_rimo(tmp_path, odd, "d.fits"))
    dup = [fits.Column("DETECTOR", "8A", array=np.array(["LFI-27M", "LFI-27M"]))] + base[1:]
    with pytest.raises(InputError, match="duplicate"):
        fio.read_rimo(_rimo(tmp_path, dup, "e.fits"))
    spelled = [base[0], fits.Column("PHI_UV", "D", unit="DEGREES", array=np.array([153.6074, -141.533])),
               fits.Column("THETA_UV", "D", unit="Degrees", array=np.array([4.3466, 1.8994])),
               fits.Column("FWHM", "D", unit="ARCMIN", array=np.array([32.0, 9.6])),
               fits.Column("NET", "D", unit="K_CMB*sqrt(s)", array=np.array([1e-4, 1e-5]))]
    fp2 = fio.read_rimo(_rimo(tmp_path, spelled, "f.fits"))
    assert np.max(np.abs(fp2.x - fp.x)) < 1e-12 and np.allclose(fp2.net_k_sqrt_s, [1e-4, 1e-5])
    with pytest.raises(InputError, match="no such file"):
        fio.read_rimo(tmp_path / "missing.fits")
    (tmp_path / "junk.fits").write_text("not fits")
    with pytest.raises(InputError):
        fio.read_rimo(tmp_path / "junk.fits")


def test_levels_round_trip_and_errors(tmp_path):
    fp = default_focal_plane()
    path = fio.write_levels(fp, tmp_path / "fp.txt", psi_pol=np.full(len(fp), 0.25))
    back, pol = fio.read_levels(path, return_psi_pol=True)
    assert list(back.names) == list(fp.names)
    for attr in ("x", "y", "psi_uv", "psi_ell", "fwhm"):
        assert np.max(np.abs(getattr(back, attr) - getattr(fp, attr))) < 1e-12, attr
    assert np.allclose(pol, 0.25, atol=1e-15)
    assert list(back.channel_ghz) == list(fp.channel_ghz)
    lines = path.read_text().splitlines()
    (tmp_path / "short.txt").write_text(lines[3].rsplit(" ", 1)[0] + "\n")
    with pytest.raises(InputError, match="line 1.*expected 23 columns"):
        fio.read_levels(tmp_path / "short.txt")
    fields = lines[3].split()
    fields[16] = "nan"
    (tmp_path / "nan.txt").write_text(" ".join(fields) + "\n")
    with pytest.raises(InputError, match="column 17 \\(fwhm\\)"):
        fio.read_levels(tmp_path / "nan.txt")
    (tmp_path / "dup.txt").write_text(lines[3] + "\n" + lines[3] + "\n")
    with pytest.raises(InputError, match="duplicate"):
        fio.read_levels(tmp_path / "dup.txt")


@pytest.mark.skipif(not LEVELS.is_file(), reason="reference data ../shared/data not present")
def test_levels_database_gives_the_shipped_positions():
    """The reader uses the mapping the shipped table was built with."""
    fp = fio.read_levels(LEVELS)
    ship = default_focal_plane()
    assert len(fp) == len(ship) == 74
    for name in ship.names:
        i, k = fp.index(name), ship.index(name)
        assert abs(fp.x[i] - ship.x[k]) < 1e-12 and abs(fp.y[i] - ship.y[k]) < 1e-12
        assert fp.channel_ghz[i] == ship.channel_ghz[k]


def test_config_chooses_the_focal_plane_file(tmp_path):
    sub = tmp_path / "mission"
    sub.mkdir()
    fp = default_focal_plane().select(channels=[30, 44])
    fio.write_rimo(fp, sub / "rimo.fits")
    toml = sub / "m.toml"
    toml.write_text('[focal_plane]\nfile = "rimo.fits"\nformat = "rimo"\n'
                    '[mission]\ndetectors = ["LFI-27M", "LFI-24S"]\n')
    config = load_config(toml)
    assert Path(config.focal_plane.file) == (sub / "rimo.fits").resolve()
    chosen = focal_plane_of(config)
    assert list(chosen.names) == ["LFI-27M", "LFI-24S"]
    assert chosen.x[0] == pytest.approx(fp.x[fp.index("LFI-27M")], abs=1e-12)
    assert "focal_plane" in config.to_dict()
    fio.write_levels(fp, sub / "fp.txt")
    toml.write_text('[focal_plane]\nfile = "fp.txt"\n')  # auto: Level-S
    assert len(focal_plane_of(load_config(toml))) == len(fp)
    toml.write_text('[focal_plane]\nfile = "fp.txt"\nformat = "xml"\n')
    with pytest.raises(InputError, match="focal_plane.format"):
        load_config(toml)
    toml.write_text('[focal_plane]\nfile = "fp.txt"\n[mission]\nfocal_plane = "x.ecsv"\n')
    with pytest.raises(InputError, match="once"):
        load_config(toml)
    assert "focal_plane" not in load_config(None).to_dict()
