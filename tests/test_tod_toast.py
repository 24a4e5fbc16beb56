"""planck_bayes/tod/toast3.py: TOAST 3's HDF5 observations read as a TodSource.

The files here are written with h5py in the layout docs/interop.md gives
for ``toast.io.save_hdf5`` (format version 2); tests/test_interop_litebird.py
checks that layout, and this reader, on files TOAST itself writes. The
streams are tests/_tod_fake.py's (the package's forward model, a known
crossing), a full stream at 100 Hz so that the periods are segmented from
the attitude as they must be for a TOAST file (it has no pointing periods).
"""

from __future__ import annotations

import dataclasses
import functools
import json
import sys
from dataclasses import replace
from pathlib import Path

import h5py
import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from _tod_fake import make_fake  # noqa: E402

from planck_bayes.cli import main  # noqa: E402
from planck_bayes.errors import InputError  # noqa: E402
from planck_bayes.config import Config  # noqa: E402
from planck_bayes.mission.focalplane import default_focal_plane  # noqa: E402
from planck_bayes.mission.focalplane_io import to_quaternions  # noqa: E402
from planck_bayes.model.quaternions import conjugate, multiply, rotation_z  # noqa: E402
from planck_bayes.tod.detect import detect  # noqa: E402
from planck_bayes.tod.sources import kind_of, open_source  # noqa: E402
from planck_bayes.tod.toast3 import _frame_rotation, open_toast  # noqa: E402
from planck_bayes.units import ARCSEC  # noqa: E402


def toast_attitude(q_package, coord="C"):
    """The package's boresight-to-ecliptic quaternions in TOAST's boresight
    frame and sky frame (the inverse of the reader's conversion)."""
    rot = _frame_rotation(coord)
    return multiply(multiply(conjugate(rot), q_package), conjugate(rotation_z(np.pi)))


@functools.lru_cache(maxsize=4)
def _unix_cached(epoch, t_bytes):
    t = np.frombuffer(t_bytes)
    nodes = np.linspace(t[0], t[-1], 101)  # TDB - UTC is smooth: linear between nodes
    return np.interp(t, nodes, epoch.time(nodes).utc.unix)  # to 1e-11 s, nodes a minute apart


def _unix(epoch, t):
    """UNIX seconds of times ``t`` [s from the TDB ``epoch``]."""
    return _unix_cached(epoch, np.ascontiguousarray(t, dtype=float).tobytes()).copy()


def _attitude_at(source, t):
    return source.attitude(t[0], t[-1]).at(t)


def write_toast_layout(path, source, *, coord="C", detector_flags=None, quat_shift_arcsec=0.0,
                       signal_as_group=False, times=None):
    """``source`` (one detector, every sample) as TOAST's save_hdf5 lays it out."""
    det = source.detectors[0]
    w = source.window(det, source.t_start, source.t_stop)
    unix = _unix(source.epoch, w.t) if times is None else times
    q = toast_attitude(_attitude_at(source, w.t), coord)
    fp = default_focal_plane()
    if quat_shift_arcsec:  # the detector written that far from its nominal position, along x
        x = fp.x + quat_shift_arcsec * ARCSEC * (np.arange(len(fp)) == fp.index(det))
        fp = dataclasses.replace(fp, x=x)
    qd = to_quaternions(fp, frame="toast")[fp.index(det)]
    with h5py.File(path, "w") as f:
        f.attrs["toast_format_version"] = 2
        f.attrs["observation_name"] = "fake"
        f.attrs["observation_detectors"] = json.dumps([det])
        f.attrs["observation_samples"] = len(w.t)
        f.attrs["observation_detector_flags"] = json.dumps(detector_flags or {det: 0})
        f["shared/times"] = unix
        f["shared/boresight_radec"] = q
        f["shared/flags"] = np.zeros(len(w.t), np.uint8)
        if signal_as_group:
            f.create_group("detdata/signal")
        else:
            f["detdata/signal"] = w.signal[None, :]
            f["detdata/signal"].attrs["units"] = "K"
        f["detdata/flags"] = (~w.good).astype(np.uint8)[None, :]
        table = np.zeros(1, np.dtype([("name", "S16"), ("quat", "f8", (4,))]))
        table["name"] = det.encode()
        table["quat"] = qd
        f["instrument/focalplane"] = table
    return path


#: module fixtures built once under -n: their tests on one worker (tests/conftest.py)
XDIST_SHARED = ("streams",)


@pytest.fixture(scope="module")
def streams():
    """Two rings' full streams at 100 Hz with noise, and the same streams with
    the attitude at every sample (as a TOAST file holds it)."""
    fake = make_fake(n_periods=2, period_s=3000.0, window_fwhm=1e4, rate_hz=100.0,
                     with_periods=False)
    src = fake.draw(np.random.default_rng(3), sigma=3 * fake.truth["sigma_white"],
                    flagged_fraction=0.01)
    w = src.window(src.detectors[0], src.t_start, src.t_stop)
    per_sample = replace(src, att_t=w.t.copy(), att_q=src.attitude(w.t[0], w.t[-1]).at(w.t))
    return src, per_sample


@pytest.fixture(scope="module")
def toast_file(streams, tmp_path_factory):
    return write_toast_layout(tmp_path_factory.mktemp("toast") / "obs.h5", streams[0])


def test_recognised_as_toast_and_read_in_utc(toast_file, streams):
    src, _ = streams
    assert kind_of(toast_file) == "toast"
    with open_source(toast_file) as tod:
        assert tod.epoch.scale == "utc"
        assert tod.detectors == src.detectors and tod.units == "K"
        # the first sample's time, to the float64 UNIX second's resolution (0.24 us)
        assert abs((tod.epoch.time(0.0) - src.epoch.time(src.t_start)).sec) < 5e-7
        assert tod.t_stop == pytest.approx(src.t_stop - src.t_start, abs=1e-6)


def test_windows_and_attitude_are_the_streams(toast_file, streams):
    src, per_sample = streams
    det = src.detectors[0]
    with open_toast(toast_file) as tod:
        t0, t1 = 1000.0, 1100.0
        w = tod.window(det, t0, t1)
        ref = src.window(det, t0 + src.t_start, t1 + src.t_start)
        assert np.array_equal(w.signal, ref.signal) and np.array_equal(w.good, ref.good)
        assert np.max(np.abs(w.t - (ref.t - src.t_start))) < 5e-7
        q = tod.attitude(t0, t1).at(w.t)
        want = per_sample.attitude(ref.t[0], ref.t[-1]).at(ref.t)
        assert np.max(np.minimum(np.abs(q - want), np.abs(q + want)).sum(axis=1)) < 1e-12


def test_detections_equal_the_streams_own_to_the_formats_time_resolution(toast_file, streams):
    """detect on the TOAST file against detect on the same samples with the
    same attitude samples: only the UNIX seconds' rounding differs, half a
    unit of the last place (0.12 us in 2009) on the epoch and on each
    sample, so every phase within 2 x 0.12 us of spin (5 mas at 1 rpm), a
    tenth of the phases' errors here; a 1 us slip would be 21 mas."""
    _, per_sample = streams
    want = detect([per_sample], Config()).detections
    with open_toast(toast_file) as tod:
        got = detect([tod], Config()).detections
        half_ulp = 0.5 * np.spacing(tod._t0)
    assert len(got) == len(want) == 2
    assert np.array_equal(got["ring"], want["ring"])
    spin_arcsec_per_s = 360.0 * 3600.0 / 60.0
    dphase = (np.asarray(got["phase_deg"]) - np.asarray(want["phase_deg"])) * 3600.0
    assert np.all(np.abs(dphase) <= 2 * half_ulp * spin_arcsec_per_s)
    damp = np.asarray(got["amplitude_k"]) - np.asarray(want["amplitude_k"])
    assert np.all(np.abs(damp / np.asarray(want["amplitude_err_k"])) < 0.01)
    assert np.array_equal(got["n_samples"], want["n_samples"])


def test_the_stated_frame_matters(toast_file):
    """The same file read as TOAST's ecliptic (coord E) turns the attitude
    by about the obliquity: the frame is not a no-op."""
    with open_toast(toast_file, coord="E") as tod:
        q_e = tod.attitude(1000.0, 1000.5).quat
    with open_toast(toast_file) as tod:
        q_c = tod.attitude(1000.0, 1000.5).quat
    angle = 2 * np.arccos(np.clip(np.abs(np.sum(q_e * q_c, axis=1)), 0, 1))
    assert np.all(np.degrees(angle) > 10.0)


def test_an_ecliptic_file_read_with_coord_e(streams, tmp_path):
    src, _ = streams
    c = write_toast_layout(tmp_path / "c.h5", src)
    e = write_toast_layout(tmp_path / "e.h5", src, coord="E")
    with open_toast(c) as a, open_toast(e, coord="E") as b:
        qa, qb = a.attitude(2000.0, 2001.0).quat, b.attitude(2000.0, 2001.0).quat
    assert np.max(np.minimum(np.abs(qa - qb), np.abs(qa + qb))) < 1e-14


def test_cli_detect_reads_a_toast_file_and_refuses_another_time_scale(toast_file, tmp_path, capsys):
    out = tmp_path / "d.ecsv"
    assert main(["detect", str(toast_file), "-o", str(out), "--no-progress"]) == 0
    assert out.is_file() and (tmp_path / "d.rings.ecsv").is_file()
    capsys.readouterr()
    assert main(["detect", str(toast_file), "--time-scale", "tdb", "-o", str(out),
                 "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "UTC" in err and len(err.strip().splitlines()) == 1


# -- bad input: one InputError naming the file and the field ----------------------------------


def _refused(path, *words, **kw):
    with pytest.raises(InputError) as exc:
        open_toast(path, **kw).close()
    message = str(exc.value)
    for word in words:
        assert word in message, message
    return message


def test_compressed_detector_data_is_refused(streams, tmp_path):
    path = write_toast_layout(tmp_path / "z.h5", streams[0], signal_as_group=True)
    _refused(path, "z.h5", "detdata/signal", "compressed")


def test_a_stream_without_time_stamps_is_refused(toast_file, tmp_path):
    import shutil

    path = tmp_path / "nt.h5"
    shutil.copy(toast_file, path)
    with h5py.File(path, "a") as f:
        del f["shared/times"]
    _refused(path, "shared/times", "without time stamps")


def test_time_stamps_that_go_back_are_refused(streams, tmp_path):
    src = streams[0]
    w = src.window(src.detectors[0], src.t_start, src.t_stop)
    unix = _unix(src.epoch, w.t)
    unix[70000] = unix[69990]
    path = write_toast_layout(tmp_path / "b.h5", src, times=unix)
    with open_toast(path) as tod:  # found where it is read
        with pytest.raises(InputError, match=r"shared/times'\[70000\].*increase strictly"):
            tod.window(src.detectors[0], w.t[69000] - src.t_start, w.t[71000] - src.t_start)


def test_an_observation_across_a_leap_second_is_refused(streams, tmp_path):
    src = streams[0]
    w = src.window(src.detectors[0], src.t_start, src.t_stop)
    start = 1483225200.0  # 2016-12-31 23:00 UTC; the leap second at 23:59:60
    path = write_toast_layout(tmp_path / "leap.h5", src, times=start + (w.t - w.t[0]))
    _refused(path, "2016-12-31", "leap second")
    ok = write_toast_layout(tmp_path / "ok.h5", src, times=start + 86400.0 * 2 + (w.t - w.t[0]))
    with open_toast(ok) as tod:  # two days later: read, its epoch the UNIX time's
        assert tod.epoch.time(0.0).isot == "2017-01-02T23:00:00.000"


def test_a_detector_unknown_to_the_focal_plane_is_refused(toast_file, tmp_path):
    import shutil

    path = tmp_path / "u.h5"
    shutil.copy(toast_file, path)
    with h5py.File(path, "a") as f:
        f.attrs["observation_detectors"] = json.dumps(["999-9"])
        table = f["instrument/focalplane"][...]
        table["name"] = b"999-9"
        del f["instrument/focalplane"]
        f["instrument/focalplane"] = table
    _refused(path, "999-9", "unknown to the focal plane")


def test_a_detector_away_from_its_position_is_refused(streams, tmp_path):
    path = write_toast_layout(tmp_path / "far.h5", streams[0], quat_shift_arcsec=5.0)
    _refused(path, "instrument/focalplane", "5.000 arcsec", "position_tolerance_arcsec")
    with open_toast(path, position_tolerance_arcsec=6.0) as tod:
        assert tod.position_offsets_arcsec[0] == pytest.approx(5.0, abs=1e-6)


def test_a_flagged_detector_is_left_out(streams, tmp_path):
    det = streams[0].detectors[0]
    path = write_toast_layout(tmp_path / "f.h5", streams[0], detector_flags={det: 1})
    _refused(path, "every detector is flagged")
    with open_toast(path, detector_flag_mask=2) as tod:  # bit 0 not in the mask
        assert tod.detectors == (det,) and tod.flagged_detectors == ()


def test_an_unknown_format_version_is_refused(toast_file, tmp_path):
    import shutil

    path = tmp_path / "v.h5"
    shutil.copy(toast_file, path)
    with h5py.File(path, "a") as f:
        f.attrs["toast_format_version"] = 1
    _refused(path, "toast_format_version", "version 2")


def test_an_attitude_outside_the_observation_is_refused(toast_file):
    with open_toast(toast_file) as tod:
        with pytest.raises(InputError, match="does not cover"):
            tod.attitude(-10.0, 5.0)
