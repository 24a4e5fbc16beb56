"""The package's own TOD layout (planck_bayes/tod/hdf5.py): a round trip to
the bit, reads by window, every bad input named with its file, and memory
bounded by the window when the file is larger than what a reader may use."""

import tracemalloc

import h5py
import numpy as np
import pytest
from astropy.time import Time

from planck_bayes.errors import InputError
from planck_bayes.model.quaternions import boresight_attitude
from planck_bayes.tod.hdf5 import FORMAT, TodWriter, open_tod, write_tod
from planck_bayes.tod.streams import Epoch
from planck_bayes.units import DEG

EPOCH = Epoch.from_time(Time("2008-09-20T00:00:00", scale="tdb"))


def _attitude(t):
    s = np.array([0.3, -0.9, 0.2])
    s = s / np.linalg.norm(s)
    return boresight_attitude(np.broadcast_to(s, (len(t), 3)), 2 * np.pi * t / 60.0,
                              boresight=85 * DEG)


def _sample_file(path, *, chunk=1000, flags=True):
    """Two detectors (one with flags), irregular times with gaps, an attitude."""
    rng = np.random.default_rng(1)
    t_a = np.cumsum(rng.uniform(0.001, 0.01, 5500)) + 1e6 / 3  # not round numbers
    t_a[3000:] += 100.0  # a gap
    t_b = np.arange(0, 2345) / 76.8 + 1e6 / 3 + 0.1
    s_a = rng.standard_normal(len(t_a))
    s_b = rng.standard_normal(len(t_b)).astype(np.float32)
    f_a = (rng.uniform(size=len(t_a)) < 0.05).astype(np.uint8)
    t_q = np.arange(1e6 / 3 - 20, t_a[-1] + 20, 7.0)
    q = _attitude(t_q)
    dets = {"LFI-27M": (t_a, s_a, f_a) if flags else (t_a, s_a), "217-1": (t_b, s_b)}
    write_tod(path, epoch=EPOCH, attitude_t=t_q, attitude_quat=q, detectors=dets,
              pointing_periods=([10, 11], [t_q[0], t_q[0] + 3600.0], [t_q[0] + 3600.0, t_q[0] + 7200.0]),
              boresight_deg=85.0, spin_rpm=1.0, chunk=chunk)
    return dets, t_q, q


def test_round_trip_to_the_bit(tmp_path):
    path = tmp_path / "a.h5"
    dets, t_q, q = _sample_file(path)
    with open_tod(path) as tod:
        assert tod.epoch == EPOCH  # both parts of the two-part JD kept
        assert (tod.epoch.jd1, tod.epoch.jd2) == (EPOCH.jd1, EPOCH.jd2)
        assert tod.units == "K_RJ" and tod.boresight_deg == 85.0 and tod.spin_rpm == 1.0
        assert set(tod.detectors) == set(dets)
        t_a, s_a, f_a = dets["LFI-27M"]
        w = tod.window("LFI-27M", -np.inf, np.inf)
        assert np.array_equal(w.t, t_a)  # exact, bit for bit
        assert w.t.tobytes() == t_a.tobytes()
        assert np.array_equal(w.signal, s_a)
        assert np.array_equal(w.good, f_a == 0)
        t_b, s_b = dets["217-1"]
        w = tod.window("217-1", -np.inf, np.inf)
        assert np.array_equal(w.t, t_b) and np.array_equal(w.signal, s_b) and w.good.all()
        att = tod.attitude(t_q[0], t_q[-1])
        assert np.array_equal(att.t, t_q) and np.array_equal(att.quat, q)
        ring, t0, t1 = tod.pointing_periods
        assert ring.tolist() == [10, 11] and t1[0] == t0[1]
        assert tod.t_start == min(t_a[0], t_b[0]) and tod.t_stop == max(t_a[-1], t_b[-1])
    with h5py.File(path) as h5:  # the layout as documented
        assert h5.attrs["format"] == FORMAT and h5.attrs["version"] == 1
        assert h5["detectors/LFI-27M"].attrs["chunk"] == 1000
        assert h5["detectors/LFI-27M/t"].chunks == (1000,)
        assert np.array_equal(h5["detectors/LFI-27M/t_index"][()], t_a[::1000])
        assert h5["detectors/217-1/signal"].dtype == np.float64
        assert "flags" not in h5["detectors/217-1"]


def test_windows_read_what_they_span(tmp_path):
    path = tmp_path / "a.h5"
    dets, t_q, _ = _sample_file(path)
    t_a, s_a, f_a = dets["LFI-27M"]
    rng = np.random.default_rng(2)
    with open_tod(path) as tod:
        for _ in range(200):
            t0 = rng.uniform(t_a[0] - 5, t_a[-1] + 5)
            t1 = t0 + rng.exponential(10.0)
            sel = (t_a >= t0) & (t_a <= t1)
            w = tod.window("LFI-27M", t0, t1)
            assert np.array_equal(w.t, t_a[sel]) and np.array_equal(w.signal, s_a[sel])
            assert np.array_equal(w.good, f_a[sel] == 0)
        # edges: a window on one sample, on a chunk boundary, in the gap
        w = tod.window("LFI-27M", t_a[1000], t_a[1000])
        assert w.t.tolist() == [t_a[1000]]
        w = tod.window("LFI-27M", t_a[999], t_a[1001])
        assert np.array_equal(w.t, t_a[999:1002])
        assert len(tod.window("LFI-27M", t_a[2999] + 1, t_a[3000] - 1).t) == 0
        # the attitude: one quaternion beyond each end
        att = tod.attitude(t_q[3] + 1.0, t_q[5] + 1.0)
        assert np.array_equal(att.t, t_q[3:7])
        assert att.at([t_q[3] + 1.0]).shape == (1, 4)


def _edit(path, fn):
    with h5py.File(path, "r+") as h5:
        fn(h5)


def _replace(h5, name, data):
    del h5[name]
    h5[name] = data


BAD_FILES = {
    "not this format": (lambda h5: h5.attrs.__setitem__("format", "litebird"), "format"),
    "no format": (lambda h5: h5.attrs.__delitem__("format"), "format"),
    "unknown version": (lambda h5: h5.attrs.__setitem__("version", 2), "version"),
    "no epoch": (lambda h5: h5.attrs.__delitem__("epoch_jd2"), "epoch_jd2"),
    "bad time scale": (lambda h5: h5.attrs.__setitem__("time_scale", "gps"), "time_scale"),
    "no time stamps": (lambda h5: h5.__delitem__("detectors/217-1/t"), "detectors/217-1/t"),
    "no attitude time stamps": (lambda h5: h5.__delitem__("attitude/t"), "attitude/t"),
    "signal shorter": (lambda h5: _replace(h5, "detectors/217-1/signal", np.zeros(10)),
                       "detectors/217-1/signal"),
    "flags longer": (lambda h5: _replace(h5, "detectors/LFI-27M/flags", np.zeros(6000, np.uint8)),
                     "detectors/LFI-27M/flags"),
    "quaternion rows": (lambda h5: _replace(h5, "attitude/quat", h5["attitude/quat"][1:]),
                        "attitude/quat"),
    "attitude times back": (lambda h5: _replace(h5, "attitude/t", h5["attitude/t"][()][::-1]),
                            "attitude/t"),
    "attitude time NaN": (lambda h5: h5["attitude/t"].__setitem__(5, np.nan), "attitude/t[5]"),
    "index length": (lambda h5: _replace(h5, "detectors/217-1/t_index", np.zeros(7)),
                     "detectors/217-1/t_index"),
    "no chunk": (lambda h5: h5["detectors/217-1"].attrs.__delitem__("chunk"), "chunk"),
    "periods lengths": (lambda h5: _replace(h5, "pointing_periods/ring", np.arange(3)),
                        "pointing_periods"),
}


@pytest.mark.parametrize("case", sorted(BAD_FILES))
def test_bad_files_named_at_open(tmp_path, case):
    path = tmp_path / "bad.h5"
    _sample_file(path)
    edit, field = BAD_FILES[case]
    _edit(path, edit)
    with pytest.raises(InputError) as err:
        open_tod(path)
    assert str(path) in str(err.value) and field in str(err.value), str(err.value)


@pytest.mark.parametrize("case, value, field", [
    ("t", np.nan, "detectors/LFI-27M/t[1500]"),    # non-finite time stamp
    ("t", 0.0, "detectors/LFI-27M/t[1500]"),       # going back
])
def test_bad_samples_named_where_read(tmp_path, case, value, field):
    path = tmp_path / "bad.h5"
    dets, _, _ = _sample_file(path)
    _edit(path, lambda h5: h5[f"detectors/LFI-27M/{case}"].__setitem__(1500, value))
    t_a = dets["LFI-27M"][0]
    with open_tod(path) as tod:
        tod.window("LFI-27M", t_a[100], t_a[200])  # chunks elsewhere read well
        with pytest.raises(InputError) as err:
            tod.window("LFI-27M", t_a[1400], t_a[1600])
        assert str(path) in str(err.value) and field in str(err.value), str(err.value)
        with pytest.raises(InputError) as err:
            tod.check_all()
        assert str(path) in str(err.value) and field in str(err.value), str(err.value)


def test_bad_reads_named(tmp_path):
    path = tmp_path / "a.h5"
    _, t_q, _ = _sample_file(path)
    _edit(path, lambda h5: h5["attitude/quat"].__setitem__(4, [0.0, 0.0, 0.0, 1.0 + 1e-5]))
    with open_tod(path) as tod:
        with pytest.raises(InputError, match="not cover") as err:
            tod.attitude(t_q[0] - 1.0, t_q[2])  # before the attitude starts
        assert str(path) in str(err.value)
        with pytest.raises(InputError, match="not cover"):
            tod.attitude(t_q[-3], t_q[-1] + 1e-3)
        with pytest.raises(InputError, match=r"attitude/quat\[4\].*unit quaternion") as err:
            tod.attitude(t_q[2], t_q[6])
        assert str(path) in str(err.value)
        tod.attitude(t_q[6], t_q[9])  # unit norm there
        with pytest.raises(InputError, match="unit quaternion"):
            tod.check_all()
        with pytest.raises(InputError, match="not in the file") as err:
            tod.window("LFI-99M", 0.0, 1.0)
        assert str(path) in str(err.value) and "LFI-99M" in str(err.value)


def test_not_hdf5_and_missing(tmp_path):
    path = tmp_path / "text.h5"
    path.write_text("hello\n")
    with pytest.raises(InputError, match="not an HDF5 file") as err:
        open_tod(path)
    assert str(path) in str(err.value)
    with pytest.raises(InputError, match="no such file"):
        open_tod(tmp_path / "absent.h5")


def test_writer_refuses_bad_input_and_leaves_nothing(tmp_path):
    path = tmp_path / "w.h5"
    t = np.arange(10.0)
    q = _attitude(t)
    kw = dict(epoch=EPOCH, boresight_deg=85.0, spin_rpm=1.0)
    bad = [
        dict(attitude_t=t, attitude_quat=q, detectors={"a": (t[::-1], t)}),       # not increasing
        dict(attitude_t=t, attitude_quat=q, detectors={"a": (t, t[:5])}),         # lengths
        dict(attitude_t=t, attitude_quat=q * 1.01, detectors={"a": (t, t)}),      # not unit
        dict(attitude_t=t, attitude_quat=q[:5], detectors={"a": (t, t)}),         # rows
        dict(attitude_t=t, attitude_quat=q, detectors={"a": (t + np.r_[np.nan, t[1:]], t)}),
    ]
    for case in bad:
        with pytest.raises(InputError) as err:
            write_tod(path, **kw, **case)
        assert str(path) in str(err.value)
        assert not path.exists() and not list(tmp_path.iterdir())  # no file, no temporary
    with pytest.raises(InputError, match="increase strictly"):
        with TodWriter(path, **kw) as w:
            w.append_attitude(t, q)
            w.append("a", t, t)
            w.append("a", t + 9.0, t)  # overlaps the first piece
    assert not list(tmp_path.iterdir())


def test_pieces_make_the_same_file(tmp_path):
    t = np.arange(25000) / 200.0
    s = np.sin(t)
    kw = dict(epoch=EPOCH, boresight_deg=85.0, spin_rpm=1.0, chunk=4096)
    write_tod(tmp_path / "one.h5", attitude_t=t[::100], attitude_quat=_attitude(t[::100]),
              detectors={"a": (t, s)}, **kw)
    with TodWriter(tmp_path / "pieces.h5", **kw) as w:
        w.append_attitude(t[::100], _attitude(t[::100]))
        for lo in range(0, len(t), 3333):
            w.append("a", t[lo:lo + 3333], s[lo:lo + 3333])
    with h5py.File(tmp_path / "one.h5") as a, h5py.File(tmp_path / "pieces.h5") as b:
        for name in ("t", "signal", "t_index"):
            assert np.array_equal(a[f"detectors/a/{name}"][()], b[f"detectors/a/{name}"][()]), name


def test_memory_bounded_by_the_window(tmp_path):
    """A 200 MB file read by windows under tracemalloc: the peak of traced
    memory is set by the chunks a window spans, not by the file."""
    path = tmp_path / "big.h5"
    rate, chunk = 200.0, 65536
    n_total, piece = 16_800_000, 1_050_000  # 12 bytes a sample: 201.6 MB of t and signal
    rng = np.random.default_rng(3)
    t_q = np.arange(-10.0, n_total / rate + 10.0, 10.0)
    with TodWriter(path, epoch=EPOCH, boresight_deg=85.0, spin_rpm=1.0, chunk=chunk,
                   signal_dtype="float32") as w:
        w.append_attitude(t_q, _attitude(t_q))
        for lo in range(0, n_total, piece):
            t = np.arange(lo, lo + piece) / rate
            w.append("217-1", t, rng.standard_normal(piece).astype(np.float32))
    size = path.stat().st_size
    assert size > 200e6
    window_s = 20.0  # 4000 samples: within two chunks
    bound = 3 * chunk * (8 + 8 + 1)  # t, signal as float64, good, of the chunks spanned, plus slack
    with open_tod(path) as tod:
        tod.window("217-1", 0.0, 1.0)  # h5py's first-use allocations out of the measure
        tracemalloc.start()
        try:
            for t0 in rng.uniform(0, n_total / rate - window_s, 50):
                w = tod.window("217-1", t0, t0 + window_s)
                assert abs(len(w.t) - window_s * rate) <= 1
                tod.attitude(t0, t0 + window_s).at(w.t)
            peak = tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()
    print(f"peak traced {peak / 1e6:.2f} MB, bound {bound / 1e6:.2f} MB, file {size / 1e6:.1f} MB")
    assert peak < bound, (peak, bound)
    assert peak < size / 50
    # a negative control: reading the whole stream does exceed the bound
    with open_tod(path) as tod:
        tracemalloc.start()
        try:
            tod.window("217-1", 0.0, 600.0 * 10)
            big = tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()
    assert big > bound
