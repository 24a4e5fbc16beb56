"""The package's frames and calibration parameters against litebird_sim itself
(and TOAST's boresight frame against TOAST's own scanning code).

The interop tier: skipped without litebird_sim (and the TOAST test without
toast; ``pip install ".[interop]"``, docs/interop.md). litebird_sim computes every pointing here with its own
code -- ``InstrumentInfo.bore2spin_quat``, ``Observation.prepare_pointings``
and ``get_pointings`` (its quaternion products, slerp and angles) -- from the
package's focal plane written by ``focalplane_io.to_quaternions(fp,
frame="litebird")``, and each result is held against
``geometry.detector_direction``, ``geometry.transit`` and
``model.quaternions``.

The sign relations between litebird_sim's instrument angles and the
package's calibration parameters, each checked here with its opposite sign
as a negative control::

    spin_rotangle_rad        = -psi_ref      (on-board phase = geometric FRP phase + psi_ref)
    spin_boresight_angle_rad = 85 deg + alpha_frp
    boresight_rotangle_rad   = rho
"""

import json
from dataclasses import asdict

import numpy as np
import pytest

from planck_bayes.mission import focalplane_io as fio
from planck_bayes.mission.focalplane import default_focal_plane
from planck_bayes.model import quaternions as qt
from planck_bayes.model.geometry import (
    NOMINAL_BORESIGHT,
    detector_direction,
    lonlat_to_vector,
    transit,
)
from planck_bayes.units import ARCSEC

SPIN = 2.0 * np.pi / 60.0  # 1 rpm [rad/s]
RATE_HZ = 4.0  # samples
QUAT_RATE_HZ = 1.0  # attitude quaternions
N_SAMPLES = 240  # one minute: one turn
PHASE0 = 0.3  # on-board phase of the first sample [rad]
SPIN_AXIS = lonlat_to_vector(1.1, 0.2)


def _lines_of_sight(pointings):
    theta, phi = pointings[..., 0], pointings[..., 1]
    return np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], axis=-1)


def _observation(lbs, quats, *, spin_rotangle=0.0, spin_boresight_angle=NOMINAL_BORESIGHT,
                 boresight_rotangle=0.0, names=None):
    """A litebird_sim observation of one 1-rpm turn about a fixed spin axis.

    The spin-to-ecliptic quaternions are ``M(s) R_z(phase(t))``, the package's
    spin frame turned by the on-board phase: litebird_sim's custom
    ``spin2ecl``. Returns the observation (pointings prepared) and the
    on-board phase of each sample [rad].
    """
    names = names or [f"D{k:02d}" for k in range(len(quats))]
    detectors = [asdict(lbs.DetectorInfo(name=n, sampling_rate_hz=RATE_HZ, quat=q))
                 for n, q in zip(names, quats)]
    obs = lbs.Observation(detectors=detectors, n_samples_global=N_SAMPLES,
                          start_time_global=0.0, sampling_rate_hz=RATE_HZ)
    t_q = np.arange(int(N_SAMPLES / RATE_HZ * QUAT_RATE_HZ) + 2) / QUAT_RATE_HZ
    spin2ecl = qt.multiply(qt.spin_frame_rotation(SPIN_AXIS), qt.rotation_z(PHASE0 + SPIN * t_q))
    instrument = lbs.InstrumentInfo(spin_rotangle_rad=spin_rotangle,
                                    spin_boresight_angle_rad=spin_boresight_angle,
                                    boresight_rotangle_rad=boresight_rotangle)
    obs.prepare_pointings(instrument, lbs.RotQuaternion(spin2ecl, start_time=0.0,
                                                        sampling_rate_hz=QUAT_RATE_HZ))
    return obs, PHASE0 + SPIN * np.arange(N_SAMPLES) / RATE_HZ


@pytest.fixture(scope="module")
def focal_plane():
    return default_focal_plane()


@pytest.fixture(scope="module")
def lbs():
    """litebird_sim; the test is skipped without it."""
    return pytest.importorskip("litebird_sim")


def _worst_arcsec(a, b):
    return float(np.max(np.linalg.norm(a - b, axis=-1)) / ARCSEC)


def test_every_detector_points_as_the_package_geometry(lbs, focal_plane):
    """All 74 detectors, the nominal instrument: litebird_sim's lines of sight are
    geometry.detector_direction's to 1e-8 arcsec (measured 4e-10), and its psi
    that of the package's own chain det2ecl = bore2ecl det2bore."""
    fp = focal_plane
    obs, phase = _observation(lbs, fio.to_quaternions(fp, frame="litebird"), names=list(fp.names))
    pointings, _ = obs.get_pointings("all")
    want = detector_direction(SPIN_AXIS, fp.x[:, None], fp.y[:, None],
                              boresight=NOMINAL_BORESIGHT, frp_phase=phase)
    assert _worst_arcsec(_lines_of_sight(pointings), want) < 1e-8
    # the orientation angle: litebird_sim's psi of the package's quaternion chain
    q = qt.multiply(qt.boresight_attitude(SPIN_AXIS, phase, boresight=NOMINAL_BORESIGHT)[None],
                    fio.to_quaternions(fp, frame="litebird")[:, None])
    d = qt.line_of_sight(q)
    ex = qt.rotate(q, np.array([1.0, 0.0, 0.0]))
    theta, lon = np.arccos(d[..., 2]), np.arctan2(d[..., 1], d[..., 0])
    north = np.stack([-np.cos(theta) * np.cos(lon), -np.cos(theta) * np.sin(lon), np.sin(theta)], -1)
    east = np.stack([-np.sin(lon), np.cos(lon), np.zeros_like(lon)], -1)
    psi = np.arctan2(np.sum(ex * north, -1), np.sum(ex * east, -1))
    assert np.max(np.abs(np.angle(np.exp(1j * (pointings[..., 2] - psi))))) / ARCSEC < 1e-6


def test_level_s_quaternions_land_half_a_turn_away(lbs, focal_plane):
    """The Level-S frame's quaternions, given to litebird_sim, put every detector
    at (-x, -y): the frames differ by half a turn about the line of sight."""
    fp = focal_plane
    obs, phase = _observation(lbs, fio.to_quaternions(fp, frame="levels"))
    pointings, _ = obs.get_pointings("all")
    flipped = detector_direction(SPIN_AXIS, -fp.x[:, None], -fp.y[:, None],
                                 boresight=NOMINAL_BORESIGHT, frp_phase=phase)
    assert _worst_arcsec(_lines_of_sight(pointings), flipped) < 1e-8


def test_the_attitude_gives_back_the_spin_axis_and_the_on_board_phase(lbs):
    """model.quaternions.spin_and_phase of litebird_sim's boresight-to-ecliptic
    quaternions (nominal instrument) returns its spin axis and phase."""
    obs, _ = _observation(lbs, np.array([[0.0, 0.0, 0.0, 1.0]]))
    bore = obs.pointing_provider.bore2ecliptic_quats
    s, phase = qt.spin_and_phase(bore.quats, boresight=NOMINAL_BORESIGHT)
    t_q = np.arange(len(bore.quats)) / bore.sampling_rate_hz
    assert np.max(np.linalg.norm(s - SPIN_AXIS, axis=-1)) / ARCSEC < 1e-8
    assert np.max(np.abs(np.angle(np.exp(1j * (phase - PHASE0 - SPIN * t_q))))) / ARCSEC < 1e-8
    want = qt.boresight_attitude(SPIN_AXIS, PHASE0 + SPIN * t_q, boresight=NOMINAL_BORESIGHT)
    assert np.max(np.abs(np.abs(np.sum(bore.quats * want, axis=-1)) - 1.0)) < 1e-14


CASES = {  # (psi_ref, alpha_frp, rho) [arcsec]
    "psi_ref": (900.0, 0.0, 0.0),
    "alpha_frp": (0.0, 900.0, 0.0),
    "rho": (0.0, 0.0, 900.0),
    "all three": (-300.0, 200.0, 500.0),
}


@pytest.mark.parametrize("case", list(CASES))
def test_instrument_angles_are_the_calibration_parameters(lbs, focal_plane, case):
    """spin_rotangle = -psi_ref, spin_boresight_angle = 85 deg + alpha_frp,
    boresight_rotangle = rho: litebird_sim's pointing equals the package's
    geometry with those calibration parameters, and litebird_sim's line of
    sight at on-board phase psi is a transit whose observed phase (the
    detection list's, geometric + psi_ref) is psi; the opposite sign misses
    by about twice the angle."""
    fp = focal_plane
    psi_ref, alpha, rho = (v * ARCSEC for v in CASES[case])
    quats = fio.to_quaternions(fp, frame="litebird")

    def pointing(sign):
        obs, phase = _observation(lbs, quats, spin_rotangle=-sign * psi_ref,
                                  spin_boresight_angle=NOMINAL_BORESIGHT + sign * alpha,
                                  boresight_rotangle=sign * rho)
        return _lines_of_sight(obs.get_pointings("all")[0]), phase

    got, phase = pointing(+1)
    want = detector_direction(SPIN_AXIS, fp.x[:, None], fp.y[:, None],
                              boresight=NOMINAL_BORESIGHT + alpha, roll=rho,
                              frp_phase=phase - psi_ref)
    assert _worst_arcsec(got, want) < 1e-8
    # a planet exactly on the line of sight at sample i is a transit at that sample's on-board phase
    i = np.arange(0, N_SAMPLES, 7)
    planet = got[:, i]
    observed, eta = transit(SPIN_AXIS, planet, fp.x[:, None], fp.y[:, None],
                            boresight=NOMINAL_BORESIGHT + alpha, psi_ref=psi_ref, roll=rho)
    assert np.max(np.abs(np.angle(np.exp(1j * (observed - phase[i]))))) / ARCSEC < 1e-6
    assert np.max(np.abs(eta)) / ARCSEC < 1e-6
    # negative control: the opposite signs move the lines of sight by about twice
    # the angles (a roll by twice rho times the detector's distance from the FRP)
    wrong, _ = pointing(-1)
    r_max = float(np.max(np.hypot(fp.x, fp.y)))
    expected = 2.0 * max(abs(CASES[case][0]) * np.sin(NOMINAL_BORESIGHT), abs(CASES[case][1]),
                         abs(CASES[case][2]) * r_max)
    assert _worst_arcsec(wrong, want) > 0.75 * expected


def test_toast_frame_is_the_level_s_frame(focal_plane):
    """TOAST 3's own satellite scanning (85 deg, 1 rpm) and its detector pointing
    (boresight times the focal plane's quat, toast.qarray): with
    to_quaternions(fp, frame="toast") every detector points where
    geometry.detector_direction puts it, the attitude read in the package's
    frame as q_toast R_z(pi); the litebird frame's quaternions miss."""
    toast = pytest.importorskip("toast")
    import astropy.units as u
    from toast import qarray as qa
    from toast.mpi import Comm
    from toast.ops.sim_satellite import satellite_scanning
    from toast.tests.helpers.space import create_space_telescope

    n = 600
    with np.errstate(divide="ignore"):  # TOAST's one-pixel fake focal plane
        telescope = create_space_telescope(group_size=1)
    ob = toast.Observation(Comm(world=None), telescope, n, name="frames")
    ob.shared.create_column("times", shape=(n,), dtype=np.float64)
    ob.shared["times"].set(np.arange(n) / 10.0, offset=(0,), fromrank=0)
    with np.errstate(divide="ignore"):  # no precession
        satellite_scanning(ob, "bore", spin_period=1.0 * u.minute, spin_angle=85.0 * u.degree,
                           prec_period=1e12 * u.minute, prec_angle=0.0 * u.degree)
    bore = np.array(ob.shared["bore"].data)
    # the package's boresight frame is TOAST's turned by half a turn about the line of sight
    s, phase = qt.spin_and_phase(qt.multiply(bore, qt.rotation_z(np.pi)), boresight=NOMINAL_BORESIGHT)
    assert np.max(np.linalg.norm(s - [1.0, 0.0, 0.0], axis=-1)) / ARCSEC < 1e-6
    step = np.angle(np.exp(1j * np.diff(phase)))
    assert np.max(np.abs(step - SPIN / 10.0)) / ARCSEC < 1e-6  # 1 rpm, right handed
    fp = focal_plane
    want = detector_direction(s[None], fp.x[:, None], fp.y[:, None],
                              boresight=NOMINAL_BORESIGHT, frp_phase=phase[None])

    def toast_los(frame):
        quats = fio.to_quaternions(fp, frame=frame)
        return np.stack([qa.rotate(qa.mult(bore, q), np.array([0.0, 0.0, 1.0])) for q in quats])

    assert _worst_arcsec(toast_los("toast"), want) < 1e-6
    assert _worst_arcsec(toast_los("litebird"), want) > 3600.0


# -- the reader of litebird_sim's files (planck_bayes/tod/litebird.py) ------------

READER_DETECTORS = ("LFI-27M", "100-1a", "857-1")
START = "2009-11-04T15:59:59.1234567"  # not on a whole millisecond
START_SCALE = "tdb"


def _write_with_litebird(lbs, directory, *, n_obs=1, duration_s=180.0, rate_hz=20.0):
    """Observations made and written by litebird_sim: 1 rpm, 85 deg, a fixed spin
    axis (its custom spin2ecl quaternions, one a second, from the first
    observation's start), three detectors of the focal plane, signal and flags."""
    import astropy.units as u
    from astropy.time import Time

    fp = default_focal_plane().select(detectors=list(READER_DETECTORS))
    quats = fio.to_quaternions(fp, frame="litebird")
    start = Time(START, scale=START_SCALE)
    t_q = np.arange(int(n_obs * duration_s) + 3, dtype=float)
    spin2ecl = lbs.RotQuaternion(
        qt.multiply(qt.spin_frame_rotation(SPIN_AXIS), qt.rotation_z(PHASE0 + SPIN * t_q)),
        start_time=start, sampling_rate_hz=1.0)
    instrument = lbs.InstrumentInfo(spin_boresight_angle_rad=NOMINAL_BORESIGHT)
    detectors = [asdict(lbs.DetectorInfo(name=str(n), sampling_rate_hz=rate_hz, quat=q,
                                         bandcenter_ghz=float(c), bandwidth_ghz=0.3 * float(c)))
                 for n, q, c in zip(fp.names, quats, fp.channel_ghz)]
    rng = np.random.default_rng(19)
    n = int(duration_s * rate_hz)
    observations = []
    for k in range(n_obs):
        obs = lbs.Observation(detectors=detectors, n_samples_global=n, sampling_rate_hz=rate_hz,
                              start_time_global=start + k * duration_s * u.s)
        obs.prepare_pointings(instrument, spin2ecl)
        obs.tod[:] = rng.normal(size=obs.tod.shape)
        obs.global_flags = np.zeros(n, dtype=np.uint32)
        obs.global_flags[100:130] = 4
        obs.local_flags = np.zeros(obs.tod.shape, dtype=np.uint16)
        obs.local_flags[1, 500:503] = 1
        observations.append(obs)
    files = lbs.write_list_of_observations(observations, directory)
    return fp, observations, files


def test_reader_gives_litebird_sims_times_pointing_signal_and_flags(lbs, tmp_path):
    """A file litebird_sim wrote, read without it: times to 1 us (measured
    < 1 ns), every sample's line of sight equal to litebird_sim's own
    get_pointings of the observation it wrote (to 1e-6 arcsec: both sides' time
    arithmetic in double seconds, 1e-11 s, is 1e-7 arcsec of phase), the
    attitude its pointing provider's quaternions, the signal's bytes equal,
    the flags decoded."""
    from astropy.time import Time, TimeDelta

    from planck_bayes.tod.litebird import LitebirdTimeWarning, is_litebird_file, open_litebird

    fp, (obs,), (path,) = _write_with_litebird(lbs, tmp_path)
    assert is_litebird_file(path)
    # the quaternions' start is written rounded to 1 ms; it is the TOD's start, and said so
    with pytest.warns(LitebirdTimeWarning, match="rounded"):
        src = open_litebird(path, time_scale=START_SCALE, focal_plane=fp)
    assert src.detectors == READER_DETECTORS and src.units == "K_CMB"
    assert np.max(src.position_offsets_arcsec) < 1e-9
    pointings, _ = obs.get_pointings("all")
    start = Time(START, scale=START_SCALE)
    for d, name in enumerate(READER_DETECTORS):
        w = src.window(name, src.t_start, src.t_stop)
        assert len(w.t) == obs.n_samples
        i = np.arange(obs.n_samples)
        late = (src.epoch.time(w.t) - (start + TimeDelta(i / obs.sampling_rate_hz, format="sec"))).sec
        assert np.max(np.abs(late)) < 1e-6
        assert w.signal.tobytes() == obs.tod[d].tobytes()
        bad = (obs.global_flags != 0) | (obs.local_flags[d] != 0)
        assert np.array_equal(w.good, ~bad)
        q = qt.multiply(src.attitude(w.t[0], w.t[-1]).at(w.t),
                        qt.detector_rotation(*src.positions[name]))
        assert _worst_arcsec(qt.line_of_sight(q), _lines_of_sight(pointings[d])) < 1e-6
    att = src.attitude(src.t_start, src.t_stop)
    stored = obs.pointing_provider.bore2ecliptic_quats.quats
    assert np.array_equal(att.quat, stored[:len(att.quat)])
    # a window reads only its samples: 24.9 s to 25.2 s, samples 498 to 504
    w = src.window("100-1a", 24.9, 25.2)
    assert np.array_equal(w.t, np.arange(498, 505) / 20.0)
    assert w.signal.tobytes() == obs.tod[1, 498:505].tobytes()
    assert np.array_equal(w.good, [True, True, False, False, False, True, True])
    # litebird_sim's own reader takes the rounded string at its word: its pointing
    # of the file it wrote lags by the rounding, 0.4567 ms (about 9.8 arcsec)
    (back,) = lbs.read_list_of_observations([path])
    lag = _worst_arcsec(_lines_of_sight(back.get_pointings("all")[0]), _lines_of_sight(pointings))
    assert lag == pytest.approx(SPIN * 0.4567e-3 / ARCSEC * np.sin(NOMINAL_BORESIGHT), rel=0.05)


def test_rounded_attitude_start_is_refused_where_it_matters(lbs, tmp_path):
    """The second observation's file: its quaternions start with the first
    observation (written rounded to 1 ms), 180 s before its TOD -- refused
    without attitude_start, exact with it (to 1e-6 arcsec); taking the rounded string at its
    word moves the pointing by the rounding (0.43 ms here: 9.3 arcsec)."""
    from astropy.time import Time

    from planck_bayes.errors import InputError
    from planck_bayes.tod.litebird import open_litebird

    fp, observations, files = _write_with_litebird(lbs, tmp_path, n_obs=2, duration_s=60.0)
    with pytest.raises(InputError, match="rounded to"):
        open_litebird(files[1], time_scale=START_SCALE, focal_plane=fp)
    start = Time(START, scale=START_SCALE)
    src = open_litebird(files[1], time_scale=START_SCALE, focal_plane=fp, attitude_start=start)
    pointings, _ = observations[1].get_pointings("all")
    w = src.window("857-1", src.t_start, src.t_stop)
    q = qt.multiply(src.attitude(w.t[0], w.t[-1]).at(w.t), qt.detector_rotation(*src.positions["857-1"]))
    assert _worst_arcsec(qt.line_of_sight(q), _lines_of_sight(pointings[2])) < 1e-6
    # the rounded start taken as exact: the line of sight lags by spin x rounding
    rounded = Time(START[:23], scale=START_SCALE)
    wrong = open_litebird(files[1], time_scale=START_SCALE, focal_plane=fp, attitude_start=rounded)
    q = qt.multiply(wrong.attitude(w.t[0], w.t[-1]).at(w.t), qt.detector_rotation(*src.positions["857-1"]))
    miss = _worst_arcsec(qt.line_of_sight(q), _lines_of_sight(pointings[2]))
    lag_s = float((start - rounded).sec)
    sin_opening = np.sin(NOMINAL_BORESIGHT)  # the scan circle's radius, roughly
    assert miss == pytest.approx(SPIN * lag_s / ARCSEC * sin_opening, rel=0.05)


# -- the same reader on a file written here with h5py (no litebird_sim needed) -----

LAYOUT_START_MJD = "55139.6666565214895833"  # 2009-11-04T15:59:59.1234567 TDB


def _layout(path, *, drop=(), attrs=None, datasets=None, n=200, rate=10.0):
    """A small file in litebird_sim's layout (docs/interop.md): two detectors,
    n samples, an attitude at 1 Hz from 2 s before the TOD (ISO, microseconds),
    the detectors at their nominal positions; ``drop`` removes fields
    ("tod", "tod.start_time", ...), ``attrs`` / ``datasets`` replace them."""
    import json

    import h5py

    fp = default_focal_plane().select(detectors=["LFI-27M", "100-1a"])
    rng = np.random.default_rng(3)
    t_q = np.arange(-2.0, n / rate + 3.0)
    fields = {
        "tod": rng.normal(size=(2, n)).astype(np.float32),
        ATT: qt.boresight_attitude(SPIN_AXIS, PHASE0 + SPIN * t_q, boresight=NOMINAL_BORESIGHT),
        "rot_quaternion_0000": fio.to_quaternions(fp, frame="litebird")[:1],
        "rot_quaternion_0001": fio.to_quaternions(fp, frame="litebird")[1:],
        "global_flags": np.array([[10, 5, n - 15], [0, 2, 0]]),
        "flags_0001": np.array([[n - 1, 1], [0, 8]], dtype=np.uint16),
    }
    meta = {
        "tod.start_time": LAYOUT_START_MJD, "tod.mjd_time": True, "tod.sampling_rate_hz": rate,
        "tod.detectors": json.dumps([{"name": "LFI-27M"}, {"name": "100-1a"}]),
        "tod.units": "K_CMB", f"{ATT}.start_time": "2009-11-04T15:59:57.123456700",
        f"{ATT}.sampling_rate_hz": 1.0, ".det_idx": "[0, 1]",
    }
    fields.update(datasets or {})
    meta.update(attrs or {})
    with h5py.File(path, "w") as f:
        for key, value in fields.items():
            if key not in drop:
                f.create_dataset(key, data=value)
        for key, value in meta.items():
            owner, name = key.split(".", 1)
            if key not in drop and (owner == "" or owner in f):
                (f[owner] if owner else f).attrs[name] = value
    return path, fp, fields


ATT = "pointing_provider_rot_quaternion"


def test_reader_reads_the_documented_layout(tmp_path):
    from astropy.time import Time

    from planck_bayes.tod.litebird import is_litebird_file, open_litebird

    path, fp, fields = _layout(tmp_path / "obs.h5")
    assert is_litebird_file(path) and not is_litebird_file(tmp_path / "none.h5")
    src = open_litebird(path, time_scale="tdb", focal_plane=fp)
    assert src.detectors == ("LFI-27M", "100-1a") and src.units == "K_CMB"
    start = Time("2009-11-04T15:59:59.1234567", scale="tdb")
    assert abs((src.epoch.time() - start).sec) < 1e-9 and src.epoch.scale == "tdb"
    assert src.t_stop == pytest.approx(19.9, abs=1e-12)
    assert src.attitude_start_s == pytest.approx(-2.0, abs=1e-9)
    w = src.window("100-1a", 0.95, 1.61)  # samples 10 to 16
    assert np.array_equal(w.t, np.arange(10, 17) / 10.0)
    assert w.signal.tobytes() == fields["tod"][1, 10:17].tobytes()
    assert np.array_equal(w.good, [False] * 5 + [True, True])  # global flags 10-14
    w = src.window("100-1a", 19.0, 30.0)
    assert w.good[-1] == False and w.good[:-1].all()  # noqa: E712 -- its own last-sample flag
    assert src.window("LFI-27M", 19.0, 30.0).good.all()
    masked = open_litebird(path, time_scale="tdb", focal_plane=fp, flag_mask=1)
    assert masked.window("100-1a", 0.0, 20.0).good.all()  # flags 2 and 8 not in the mask
    att = src.attitude(3.2, 4.7)
    assert att.t[0] <= 3.2 and att.t[-1] >= 4.7 and len(att.t) <= 5
    s, phase = qt.spin_and_phase(att.at(np.array([4.0])), boresight=NOMINAL_BORESIGHT)
    assert np.allclose(s, SPIN_AXIS, atol=1e-14)
    assert phase[0] == pytest.approx(PHASE0 + SPIN * 4.0, abs=1e-12)
    # the scale is the caller's: the same file read as UTC starts TDB - UTC later (66.18 s)
    utc = open_litebird(path, time_scale="utc", focal_plane=fp)
    later = (Time(start.jd1, start.jd2, format="jd", scale="utc") - start).sec
    assert abs(later - 66.18) < 0.01
    assert abs((utc.epoch.time() - src.epoch.time()).sec - later) < 1e-9


def test_reader_opens_as_detect_opens_every_source(tmp_path):
    """detect enters every source in a context manager (tod/sources.py's
    open_source): a litebird_sim file's reader is one, and still reads
    after it is left (each read opens the file)."""
    from planck_bayes.tod.sources import open_source

    path, fp, _ = _layout(tmp_path / "obs.h5")
    with open_source(path, time_scale="tdb") as src:
        assert src.detectors == ("LFI-27M", "100-1a")
    assert len(src.window("100-1a", 0.95, 1.61).t) == 7


MALFORMED = {
    "no tod": (dict(drop=("tod",)), "dataset 'tod'"),
    "no time stamps": (dict(drop=("tod.start_time",)), "without time stamps"),
    "no sampling rate": (dict(drop=("tod.sampling_rate_hz",)), "without time stamps"),
    "zero sampling rate": (dict(attrs={"tod.sampling_rate_hz": 0.0}), "positive"),
    "coarse TOD start": (dict(attrs={"tod.start_time": "55139.66666"}), "resolves the start"),
    "garbled TOD start": (dict(attrs={"tod.start_time": "soon"}), "not a time"),
    "float start, no origin": (dict(attrs={"tod.start_time": 12.5, "tod.mjd_time": False}), "origin="),
    "mjd_time disagrees": (dict(attrs={"tod.start_time": 12.5}), "mjd_time"),
    "no detectors": (dict(drop=("tod.detectors",)), "detectors"),
    "detectors not JSON": (dict(attrs={"tod.detectors": "LFI-27M,100-1a"}), "JSON"),
    "unknown detector": (dict(attrs={"tod.detectors": '[{"name": "LFI-27M"}, {"name": "070-9z"}]'}),
                         "unknown to the focal plane"),
    "too few detectors": (dict(attrs={"tod.detectors": '[{"name": "LFI-27M"}]'}), "one detector per row"),
    "no det_idx": (dict(drop=(".det_idx",)), "det_idx"),
    "no pointing": (dict(drop=(ATT,)), "no pointing"),
    "pointing short": (dict(datasets={ATT: np.tile([0.0, 0.0, 0.0, 1.0], (10, 1))}), "does not cover"),
    "pointing late": (dict(attrs={f"{ATT}.start_time": "2009-11-04T15:59:59.200000000"}), "does not cover"),
    "rounded attitude start": (dict(attrs={f"{ATT}.start_time": "2009-11-04T15:59:57.123"}), "rounded to"),
    "no attitude rate": (dict(drop=(f"{ATT}.sampling_rate_hz",)), "sampling_rate_hz"),
    "no detector quaternion": (dict(drop=("rot_quaternion_0001",)), "rot_quaternion_0001"),
    "detector moved": (dict(datasets={"rot_quaternion_0001": qt.detector_rotation(
        np.array([0.01]), np.array([0.0]))}), "position_tolerance_arcsec"),
    "Level-S frame": (dict(datasets={"rot_quaternion_0000": fio.to_quaternions(
        default_focal_plane().select(detectors=["LFI-27M"]), frame="levels")}), "frame='litebird'"),
    "detector quaternion not unit": (dict(datasets={"rot_quaternion_0000": [[0.0, 0.0, 0.0, 2.0]]}),
                                     "not a unit quaternion"),
    "time-dependent detector": (dict(datasets={"rot_quaternion_0000": qt.rotation_z(
        np.array([0.0, 0.1]))}), "time-dependent"),
    "flags do not add up": (dict(datasets={"global_flags": np.array([[10, 5], [0, 2]])}), "add up"),
    "flags not RLE": (dict(datasets={"flags_0001": np.zeros(200, dtype=np.uint16)}), "n_runs"),
}


@pytest.mark.parametrize("case", list(MALFORMED))
def test_reader_refuses_malformed_files(tmp_path, case):
    from planck_bayes.errors import InputError
    from planck_bayes.tod.litebird import open_litebird

    kwargs, match = MALFORMED[case]
    path, fp, _ = _layout(tmp_path / "bad.h5", **kwargs)
    with pytest.raises(InputError, match=match) as err:
        open_litebird(path, time_scale="tdb", focal_plane=fp)
    assert "bad.h5" in str(err.value) or case == "unknown detector"


def test_reader_refuses_bad_calls(tmp_path):
    from planck_bayes.errors import InputError
    from planck_bayes.tod.litebird import open_litebird

    path, fp, _ = _layout(tmp_path / "obs.h5")
    with pytest.raises(InputError, match="time scale"):
        open_litebird(path, time_scale="TDB", focal_plane=fp)
    with pytest.raises(InputError, match="no such file"):
        open_litebird(tmp_path / "absent.h5", time_scale="tdb", focal_plane=fp)
    (tmp_path / "text.h5").write_text("not HDF5")
    with pytest.raises(InputError, match="not an HDF5 file"):
        open_litebird(tmp_path / "text.h5", time_scale="tdb", focal_plane=fp)
    src = open_litebird(path, time_scale="tdb", focal_plane=fp)
    with pytest.raises(InputError, match="empty window"):
        src.window("LFI-27M", 25.0, 26.0)
    with pytest.raises(InputError, match="empty window"):
        src.window("LFI-27M", 1.01, 1.09)
    with pytest.raises(InputError, match="not in the file"):
        src.window("857-1", 0.0, 1.0)
    with pytest.raises(InputError, match="does not cover"):
        src.attitude(0.0, 40.0)
    # a stated attitude start that contradicts the file's
    with pytest.raises(InputError, match="contradicts"):
        open_litebird(path, time_scale="tdb", focal_plane=fp, attitude_start=-1.0)
    # float times with an origin: seconds, both starts in it
    from astropy.time import Time

    path2, _, _ = _layout(tmp_path / "float.h5", attrs={"tod.start_time": 100.0, "tod.mjd_time": False,
                                                        f"{ATT}.start_time": 98.0})
    src = open_litebird(path2, time_scale="tdb", focal_plane=fp,
                        origin=Time("2009-11-04T00:00:00", scale="tdb"))
    assert src.attitude_start_s == -2.0
    assert abs((src.epoch.time() - Time("2009-11-04T00:01:40", scale="tdb")).sec) < 1e-9


# -- the judge's generator (benchmarks/litebird_judge.py) ---------------------------


@pytest.mark.slow
def test_judge_files_read_back_with_the_truth_at_each_crossing(lbs, tmp_path):
    """Two rings of Jupiter made by litebird_sim with the true instrument about
    the true spin axis, written with the reconstructed attitude (the star
    tracker's axis, 1 arcsec off), noise off: the reader opens them
    without a warning (nanosecond start times), every detector at its nominal
    position, and each crossing's signal-weighted centre, read through the
    file's attitude, is at the observed phase geometry.transit gives the truth
    (within 0.01 arcsec, measured 1.4e-6: the 857 GHz beam sampled at 200 Hz;
    the on-board phase does not depend on the axis reported), and the file's
    spin axis is the star tracker's; the generator's own check, litebird_sim's meridian
    crossings against geometry.transit, to 1e-3 arcsec)."""
    import importlib.util
    import json
    import warnings
    from pathlib import Path

    from planck_bayes.tod.litebird import open_litebird

    script = Path(__file__).resolve().parents[1] / "benchmarks" / "litebird_judge.py"
    spec = importlib.util.spec_from_file_location("litebird_judge", script)
    judge = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(judge)
    out = tmp_path / "judge"
    assert judge.main(["-o", str(out), "--minutes", "4", "--max-rings", "2", "--no-noise",
                       "--detectors", "857-1,353-3a"]) == 0
    truth = json.loads((out / "truth.json").read_text())
    assert truth["max_litebird_minus_transit_arcsec"] < 1e-3
    phases = {(t["ring"], t["detector"]): np.radians(t["phase_deg"]) for t in truth["transits"]}
    checked = 0
    for ring in truth["rings"]:
        for name in ring["files"]:
            with warnings.catch_warnings():
                warnings.simplefilter("error")
                src = open_litebird(out / "tod" / name, time_scale="tdb")
            assert np.max(src.position_offsets_arcsec) < 1e-9
            for det in src.detectors:
                w = src.window(det, src.t_start, src.t_stop)
                axis, phase = qt.spin_and_phase(src.attitude(w.t[0], w.t[-1]).at(w.t),
                                                boresight=NOMINAL_BORESIGHT)
                assert np.max(np.linalg.norm(axis - ring["spin_axis_reported"], axis=1)) < 1e-12
                off = np.linalg.norm(np.array(ring["spin_axis_reported"]) - ring["spin_axis"])
                assert off / ARCSEC == pytest.approx(np.hypot(*ring["star_tracker_arcsec"]), rel=1e-3)
                # one crossing a turn: each whole turn's samples within a quarter
                # turn of the predicted phase, their signal-weighted mean phase
                want = phases[(ring["ring"], det)]
                unwrapped = np.unwrap(phase) - want
                turn = np.round(unwrapped / (2 * np.pi))
                lag = unwrapped - 2 * np.pi * turn
                for k in np.unique(turn):
                    m = (turn == k) & (np.abs(lag) < np.pi / 2)
                    if lag[m].min() > -1.0 or lag[m].max() < 1.0:
                        continue  # a crossing cut by the file's ends
                    centre = np.sum(w.signal[m] * lag[m]) / np.sum(w.signal[m])
                    assert abs(centre) / ARCSEC < 0.01
                    checked += 1
    assert checked >= 6


def test_toast_hdf5_observation_layout_is_as_documented(tmp_path):
    """TOAST 3's HDF5 observation (toast.io.save_hdf5 of its own satellite
    simulation), the fields docs/interop.md names: times as UNIX seconds in
    shared/times, the boresight quaternions per sample, the focal-plane table
    with its quat column, detdata/signal and flags."""
    toast = pytest.importorskip("toast")
    import astropy.units as u
    import h5py
    from astropy.time import Time
    from toast import ops
    from toast.tests.helpers.space import create_satellite_data

    with np.errstate(all="ignore"):
        data = create_satellite_data(None, obs_per_group=1, obs_time=1 * u.minute, flagged_obs=False,
                                     flagged_pixels=False, hwp_rpm=0)
    ops.DefaultNoiseModel().apply(data)
    ops.SimNoise().apply(data)
    ob = data.obs[0]
    path = toast.io.save_hdf5(ob, str(tmp_path))
    with h5py.File(path, "r") as f:
        n = int(f.attrs["observation_samples"])
        names = json.loads(f.attrs["observation_detectors"])
        assert f["shared/times"].shape == (n,) and f["shared/times"].dtype == np.float64
        assert f["shared/boresight_radec"].shape == (n, 4)
        assert f["shared/flags"].shape == (n,)
        assert f["detdata/signal"].shape == (len(names), n)
        assert f["detdata/signal"].attrs["units"] == "K"
        assert f["detdata/flags"].shape == (len(names), n)
        table = f["instrument/focalplane"][...]
        assert [x.decode() for x in table["name"]] == names
        assert np.array_equal(table["quat"], np.array([ob.telescope.focalplane[d]["quat"] for d in names]))
        # UNIX seconds: the schedule's start, 2023-02-23 00:00 UTC
        t0 = Time(f["shared/times"][0], format="unix", scale="utc")
        assert abs((t0 - Time("2023-02-23T00:00:00", scale="utc")).sec) < 1e-6
        assert f["instrument"].attrs["session_start"] == f["shared/times"][0]


# -- the reader of TOAST's files (planck_bayes/tod/toast3.py) --------------------------------


def test_toasts_ecliptic_is_the_readers_coord_e():
    """TOAST's own equatorial-to-ecliptic rotation (toast.qarray.equ2ecl)
    is the reader's for coord = "E": the IAU 1976 obliquity about x."""
    pytest.importorskip("toast")
    from toast import qarray as qa

    from planck_bayes.tod.toast3 import _frame_rotation

    want = qt.multiply(_frame_rotation("C"), qt.conjugate(np.asarray(qa.equ2ecl())))
    got = _frame_rotation("E")
    assert np.min([np.max(np.abs(got - want)), np.max(np.abs(got + want))]) < 1e-15


def test_a_file_toast_writes_is_read_and_detected(tmp_path):
    """The streams of tests/test_tod_toast.py put into a TOAST Observation
    (its focal plane from to_quaternions(frame="toast"), the attitude in
    TOAST's frame, UNIX times) and written by toast.io.save_hdf5: the reader
    gives the samples and the attitude back, and detect the detections of
    the same samples, to the UNIX seconds' resolution."""
    toast = pytest.importorskip("toast")
    import sys
    from dataclasses import replace
    from pathlib import Path

    import astropy.units as u
    from astropy.table import QTable
    from toast.instrument import Focalplane, SpaceSite, Telescope
    from toast.mpi import Comm

    sys.path.insert(0, str(Path(__file__).parent))
    from _tod_fake import make_fake
    from test_tod_toast import _unix, toast_attitude

    from planck_bayes.config import Config
    from planck_bayes.tod.detect import detect
    from planck_bayes.tod.toast3 import open_toast

    fake = make_fake(n_periods=2, period_s=3000.0, window_fwhm=1e4, rate_hz=100.0,
                     with_periods=False)
    src = fake.draw(np.random.default_rng(3), sigma=3 * fake.truth["sigma_white"],
                    flagged_fraction=0.01)
    det = src.detectors[0]
    w = src.window(det, src.t_start, src.t_stop)
    q_pkg = src.attitude(w.t[0], w.t[-1]).at(w.t)
    per_sample = replace(src, att_t=w.t.copy(), att_q=q_pkg)
    fp = default_focal_plane()
    table = QTable({"name": [det], "quat": fio.to_quaternions(fp, frame="toast")[[fp.index(det)]],
                    "fwhm": [7.0] * u.arcmin, "psd_net": [1e-4] * u.K * u.s ** 0.5})
    focalplane = Focalplane(detector_data=table, sample_rate=100.0 * u.Hz)
    telescope = Telescope("planck-like", focalplane=focalplane, site=SpaceSite("L2"))
    n = len(w.t)
    ob = toast.Observation(Comm(world=None), telescope, n, name="fake")
    ob.shared.create_column("times", shape=(n,), dtype=np.float64)
    ob.shared["times"].set(_unix(src.epoch, w.t), offset=(0,), fromrank=0)
    ob.shared.create_column("boresight_radec", shape=(n, 4), dtype=np.float64)
    ob.shared["boresight_radec"].set(toast_attitude(q_pkg), offset=(0, 0), fromrank=0)
    ob.shared.create_column("flags", shape=(n,), dtype=np.uint8)
    ob.shared["flags"].set(np.zeros(n, np.uint8), offset=(0,), fromrank=0)
    ob.detdata.create("signal", dtype=np.float64, units=u.K)
    ob.detdata["signal"][det, :] = w.signal
    ob.detdata.create("flags", dtype=np.uint8)
    ob.detdata["flags"][det, :] = (~w.good).astype(np.uint8)
    path = toast.io.save_hdf5(ob, str(tmp_path))

    with open_toast(path) as tod:
        got = tod.window(det, tod.t_start, tod.t_stop)
        assert np.array_equal(got.signal, w.signal) and np.array_equal(got.good, w.good)
        q = tod.attitude(tod.t_start, tod.t_stop).at(got.t)
        assert np.max(np.minimum(np.abs(q - q_pkg), np.abs(q + q_pkg))) < 1e-12
        found = detect([tod], Config()).detections
        half_ulp = 0.5 * np.spacing(tod._t0)
    want = detect([per_sample], Config()).detections
    assert len(found) == len(want) == 2
    dphase = (np.asarray(found["phase_deg"]) - np.asarray(want["phase_deg"])) * 3600.0
    assert np.all(np.abs(dphase) <= 2 * half_ulp * 360.0 * 3600.0 / 60.0)


def test_spinning_scan_is_litebird_sims_scanning_strategy():
    """planck_bayes.mission.scanning.SpinningScan (LiteBIRD's published
    scan) against litebird_sim's own SpinningScanningStrategy: its
    spin-to-ecliptic quaternions times the boresight's R_y are the
    package's attitude, given litebird_sim's anti-Sun longitude."""
    lbs = pytest.importorskip("litebird_sim")
    from litebird_sim.scanning import calculate_sun_earth_angles_rad

    from planck_bayes.mission.scanning import SpinningScan

    scan = SpinningScan()
    strategy = lbs.SpinningScanningStrategy(spin_sun_angle_rad=scan.spin_sun_angle,
                                            precession_rate_hz=1.0 / scan.precession_period_s,
                                            spin_rate_hz=1.0 / scan.spin_period_s)
    rq = strategy.generate_spin2ecl_quaternions(start_time=0.0, time_span_s=2 * 86400.0,
                                                delta_time_s=7.0)
    spin2ecl = np.asarray(rq.quats).reshape(-1, 4)
    t = np.arange(len(spin2ecl)) * 7.0
    theirs = qt.multiply(spin2ecl, qt.rotation_y(np.full(len(t), scan.boresight)))
    ours = scan.attitude(t, calculate_sun_earth_angles_rad(t))
    worst = np.minimum(np.abs(ours - theirs).max(axis=1), np.abs(ours + theirs).max(axis=1))
    assert len(t) > 20000 and worst.max() < 1e-12
