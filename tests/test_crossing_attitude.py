"""A crossing list's attitude from the time streams' own
(planck_bayes/tod/crossing_attitude.py), on the package's streams of
tests/test_detect_crossings.py (LiteBIRD's scan, Jupiter, three days)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from planck_bayes.errors import InputError
from planck_bayes.tod.crossing_attitude import on_attitude_stream
from planck_bayes.tod.hdf5 import open_tod
from planck_bayes.tod.streams import AttitudeStream
from planck_bayes.units import ARCSEC

from test_detect_crossings import PLANETS, _detect, case, streams


def _law_list(table):
    from planck_bayes.detections.crossings import CrossingList

    found, sim, truth, fp, scan, start = case()
    return CrossingList.from_table(table, scan=scan, focal_plane=fp, planets=PLANETS,
                                   start=start, duration_days=3.0)


def _predicted(crossings):
    """The truth's crossing time [s from each epoch] and opening angle [rad]
    of each crossing."""
    from planck_bayes.model.local_attitude import crossing_observables

    truth, fp = case()[2], case()[3]
    psi, d_alpha, rho = truth.at(crossings.day, crossings.clock)
    _, eta, t_rel = crossing_observables(crossings.attitude, crossings.planet_track,
                                         fp.x[crossings.det] + truth.dx[crossings.det],
                                         fp.y[crossings.det] + truth.dy[crossings.det],
                                         psi, d_alpha, rho)
    return np.asarray(t_rel), np.asarray(eta)


@pytest.fixture(scope="module")
def detected(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("streams")
    path = streams(tmp / "tod.h5")
    return path, _detect(path, tmp).table


def test_the_streams_attitude_predicts_as_the_law(detected):
    """The streams are the law's attitude sampled every 0.5 s: the forward
    model on the stream predicts each crossing's time and opening angle as
    on the law, to the slerp's error (measured: 44 us, 0.036 arcsec along
    the scan at 826 arcsec/s, and 0.005 arcsec across; bounds 100 us and
    0.02 arcsec); the stream's clock is the mission's: for a stream 0.1 s
    late every crossing is 0.1 s late. (Before the simulator took each
    knot from its nearest pass in time, a third of the knots came from
    passes hours away, 0.1 arcsec off: this test found it.)"""
    path, table = detected
    law = _law_list(table)
    start, scan = case()[5], case()[4]
    with open_tod(path) as src:
        on = on_attitude_stream(law, [src], start=start, scan=scan)
        late = on_attitude_stream(law, [_Shifted(src, 0.1)], start=start, scan=scan)
    t_law, e_law = _predicted(law)
    t_on, e_on = _predicted(on)
    assert len(on) == len(law) > 10
    assert np.max(np.abs(t_on - t_law)) < 1e-4
    assert np.max(np.abs(e_on - e_law)) / ARCSEC < 0.02, np.max(np.abs(e_on - e_law)) / ARCSEC
    t_late, _ = _predicted(late)
    np.testing.assert_allclose(t_late - t_law, 0.1, atol=1e-4)


def test_a_gap_at_a_crossing_or_a_stream_that_ends_before_it_is_refused(detected, tmp_path):
    path, table = detected
    law = _law_list(table)
    start, scan = case()[5], case()[4]
    with open_tod(path) as src:
        a = src.attitude(src.t_start, src.t_stop)
        epoch = _epochs(law, start)
        k = len(law) // 2
        gap = _Masked(src, keep=np.abs(a.t + _offset(src, start) - epoch[k]) > 3.0)
        with pytest.raises(InputError, match="gap") as info:
            on_attitude_stream(law, [gap], start=start, scan=scan)
        assert f"crossing {k}" in str(info.value)
        short = _Masked(src, keep=a.t + _offset(src, start) < epoch[k] - 30.0)
        with pytest.raises(InputError, match="does not cover"):
            on_attitude_stream(law, [short], start=start, scan=scan)


def test_files_that_share_a_time_stamp_must_agree(detected):
    path, table = detected
    law = _law_list(table)
    start, scan = case()[5], case()[4]
    with open_tod(path) as src:
        a = src.attitude(src.t_start, src.t_stop)
        half = len(a.t) // 2
        first = _Masked(src, keep=np.arange(len(a.t)) <= half)
        second = _Masked(src, keep=np.arange(len(a.t)) >= half)  # shares one stamp
        whole = on_attitude_stream(law, [src], start=start, scan=scan)
        joined = on_attitude_stream(law, [second, first], start=start, scan=scan)
        np.testing.assert_array_equal(joined.attitude.times_s, whole.attitude.times_s)
        np.testing.assert_array_equal(joined.attitude.quaternions, whole.attitude.quaternions)
        flipped = _Masked(src, keep=np.arange(len(a.t)) >= half, negate=half)  # -q: the same
        on_attitude_stream(law, [first, flipped], start=start, scan=scan)
        turned = _Masked(src, keep=np.arange(len(a.t)) >= half, turn=half)
        with pytest.raises(InputError, match="two attitudes"):
            on_attitude_stream(law, [first, turned], start=start, scan=scan)


def _offset(src, start):
    return float((src.epoch.time(0.0) - start).sec)


def _epochs(crossings, start):
    from astropy.time import Time

    e1, e2 = crossings.epoch_jd
    return (Time(e1, e2, format="jd", scale="tdb") - start.tdb).sec + crossings.time_s


@dataclass
class _Shifted:
    """A source whose attitude's time stamps are ``dt`` [s] late."""

    src: object
    dt: float

    def __getattr__(self, name):
        return getattr(self.src, name)

    def attitude(self, t0, t1):
        a = self.src.attitude(t0, t1)
        return AttitudeStream(t=a.t + self.dt, quat=a.quat)


@dataclass
class _Masked:
    """A source whose attitude keeps the quaternions ``keep`` of the whole
    file's stream; ``negate`` or ``turn``: that row's quaternion negated, or
    turned by 1e-6 rad."""

    src: object
    keep: np.ndarray
    negate: int | None = None
    turn: int | None = None

    def __getattr__(self, name):
        return getattr(self.src, name)

    def attitude(self, t0, t1):
        a = self.src.attitude(self.src.t_start, self.src.t_stop)
        q = np.array(a.quat)
        if self.negate is not None:
            q[self.negate] = -q[self.negate]
        if self.turn is not None:
            q[self.turn, 0] += 1e-6
            q[self.turn] /= np.linalg.norm(q[self.turn])
        return AttitudeStream(t=a.t[self.keep], quat=q[self.keep])


def test_the_simulated_stream_is_the_law_at_every_knot(detected):
    """The streams' quaternions (planck_bayes/tod/simulate_spinning.py) are
    the scanning law's at their own times, within 1e-4 arcsec: each knot's
    attitude from its nearest pass in time, not a pass hours away (before,
    knots were up to 0.13 arcsec off the law, 0.1 arcsec at some
    crossings)."""
    from planck_bayes.detections.crossings import scan_geometry
    from planck_bayes.model.quaternions import multiply

    path = detected[0]
    start, scan = case()[5], case()[4]
    with open_tod(path) as src:
        a = src.attitude(src.t_start, src.t_stop)
        t = a.t + _offset(src, start)
    j1, j2 = start.tdb.jd1, start.tdb.jd2
    epoch = (np.full(len(t), j1), j2 + t / 86400.0)
    law, _, _ = scan_geometry(scan, PLANETS, np.zeros(len(t), int), epoch, start=start)
    q = law(np.zeros(len(t)))
    d = multiply(q, a.quat * np.array([-1.0, -1.0, -1.0, 1.0]))
    angle = 2 * np.arcsin(np.clip(np.linalg.norm(d[:, :3], axis=1), 0, 1))
    print(f"largest: {np.max(angle) / ARCSEC:.2e} arcsec")
    assert np.max(angle) / ARCSEC < 1e-4, np.max(angle) / ARCSEC


@pytest.mark.slow  # detect, then two samplings: about 8 s
def test_sample_takes_the_files_attitude(detected, tmp_path, capsys):
    """``sample CROSSINGS --attitude TOD``: the chain's identity carries the
    stream's digest (so a rerun on the law's attitude is refused, not
    resumed), and an attitude file with a gap over a crossing is one line
    and exit status 2, before any chain is written."""
    import json

    from planck_bayes.cli import main

    from test_detect_crossings import config_file

    path = detected[0]
    table = tmp_path / "crossings.ecsv"
    assert main(["-q", "detect", str(path), "--config", str(config_file(tmp_path)),
                 "-o", str(table)]) == 0
    chains = tmp_path / "c"
    argv = ["-q", "sample", str(table), "--chains-dir", str(chains), "--no-progress",
            "--max-steps", "20"]
    assert main([*argv, "--attitude", str(path)]) == 0
    capsys.readouterr()
    with __import__("h5py").File(chains / "crossings.h5") as f:
        ident = json.loads(f["mcmc"].attrs["planck_bayes_identity"])
    assert ident["attitude_sha256"] not in ("", "law")
    assert main(argv) == 2  # the law's attitude: another posterior, refused
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "another attitude" in err[0]
    other = tmp_path / "other.h5"
    found = case()[0]
    t = float(found["t_s"][np.flatnonzero(found["det"] == 1)[0]])
    streams(other, attitude_gap=(t - 3.0, t + 4.0))  # no attitude over a crossing of d1
    assert main([*argv, "--run", "x", "--attitude", str(other)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--attitude" in err[0] and "gap" in err[0]
    assert not (chains / "x.h5").exists()


def test_attitude_files_are_for_a_crossing_table_only(tmp_path, capsys):
    from planck_bayes.cli import main

    ring = tmp_path / "d.ecsv"
    ring.write_text("# %ECSV 1.0\n# ---\n# datatype:\n# - {name: ring, datatype: int64}\nring\n1\n")
    assert main(["sample", str(ring), "--attitude", str(tmp_path / "tod.h5")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--attitude" in err[0] and "crossing table only" in err[0]
