"""The simulator's [beams] effects: defaults unchanged, each effect where it should be."""

from __future__ import annotations


import numpy as np
import pytest

from planck_bayes.config import Config
from planck_bayes.simulation.simulator import read_simulation, simulate
from planck_bayes.simulation.truth import beam_stream, seeds
from planck_bayes.units import ARCSEC, DEG

from conftest import realistic_beams

SHORT = dict(mission__n_rings=400, mission__start="2008-09-20")


def _rows(sim):
    d = sim.detections
    return {(int(r), str(n), str(p)): i for i, (r, n, p) in
            enumerate(zip(d["ring"], d["detector"], d["planet"]))}


def _matched(a, b):
    ra, rb = _rows(a), _rows(b)
    keys = sorted(set(ra) & set(rb))
    ia = np.array([ra[k] for k in keys])
    ib = np.array([rb[k] for k in keys])
    return a.detections[ia], b.detections[ib]


@pytest.fixture(scope="module")
def plain():
    return simulate(Config().override(**SHORT))


def test_explicit_default_beams_are_the_default(tmp_path, plain):
    cfg = Config.from_dict({"beams": {"model": "circular", "time_constants": False}})
    sim = simulate(cfg.override(**SHORT))
    assert sim.truth.beams is None and "beams" not in cfg.to_dict()
    p1 = plain.write(tmp_path / "a.ecsv")
    p2 = sim.write(tmp_path / "b.ecsv")
    for x, y in zip(p1, p2):
        assert x.read_bytes().replace(b"b.", b"a.") == y.read_bytes().replace(b"b.", b"a.")


def test_beam_stream_leaves_the_other_streams_alone():
    old = [g.standard_normal(3) for g in seeds(7)]
    new = [g.standard_normal(3) for g in np.random.SeedSequence(7).spawn(5)[:4]
           for g in [np.random.default_rng(g)]]
    assert all(np.array_equal(a, b) for a, b in zip(old, new))
    assert not np.array_equal(beam_stream(7).standard_normal(3), old[0])
    assert np.array_equal(beam_stream(7).standard_normal(3), beam_stream(7).standard_normal(3))


def test_time_constants_delay_hfi_phases(plain):
    sim = simulate(Config.from_dict({"beams": {"time_constants": True}}).override(**SHORT))
    a, b = _matched(sim, plain)
    assert len(a) > 0.95 * len(plain.detections)
    dphase = np.angle(np.exp(1j * (a["phase_deg"] - b["phase_deg"]) * DEG)) / ARCSEC
    hfi = a["channel_ghz"] >= 100
    assert hfi.any() and (~hfi).any()
    # the same candidates and noise draws: LFI (tau = 0) unchanged
    assert np.array_equal(a["phase_deg"][~hfi], b["phase_deg"][~hfi])
    assert np.array_equal(a["amplitude_k"][~hfi], b["amplitude_k"][~hfi])
    # HFI: later (the response lags), by far more than the errors; lower
    shift = dphase[hfi] / b["phase_err_arcsec"][hfi]
    assert np.all(dphase[hfi] > 0) and np.median(shift) > 10
    # omega tau ~ 2 pi / 60 s * 4.4 ms = 95 arcsec at 217-857 GHz (a bit less: z* < 1/k)
    top = a["channel_ghz"][hfi] >= 217
    assert 40 < np.median(dphase[hfi][top]) < 95.1
    assert np.median(a["amplitude_k"][hfi] / b["amplitude_k"][hfi]) < 0.97


def test_nonlinearity_compresses_jupiter_at_545_857(plain):
    cfg = Config.from_dict({"beams": {"saturation_k": {"545": 100.0, "857": 100.0}}})
    sim = simulate(cfg.override(**SHORT))
    a, b = _matched(sim, plain)
    hit = np.isin(a["channel_ghz"], [545, 857])
    jup = hit & (a["planet"] == "jupiter")
    assert jup.sum() >= 4
    assert np.array_equal(a["amplitude_k"][~hit], b["amplitude_k"][~hit])
    # compression of the signal, the noise added after it (same draws)
    expected = b["amplitude_k"][jup] / (1.0 + b["amplitude_k"][jup] / 100.0)
    err = a["amplitude_err_k"][jup]
    # (expected compresses the noisy amplitude: off by the noise times d(compression) ~ 2 A / A_sat)
    assert np.all(np.abs(a["amplitude_k"][jup] - expected) < 0.1 * err)
    # the bright crossings (near the beam centre, A > 1 K) lose > 1 %,
    # hundreds of amplitude errors
    bright = b["amplitude_k"][jup] > 1.0
    assert bright.sum() >= 4
    loss = (b["amplitude_k"][jup] - a["amplitude_k"][jup])[bright]
    assert np.all(loss > 0.01 * b["amplitude_k"][jup][bright])
    assert np.all(loss > 100 * err[bright])


def test_realistic_toml(tmp_path, plain):
    """examples/realistic.toml's real beams (its [beams] and [priors.beams]
    alone: conftest.realistic_beams; the file's pointing noise and drift are
    tests/test_examples.py's) on a short mission."""
    cfg = realistic_beams()
    assert cfg.beams.model == "elliptical" and cfg.beams.time_constants
    sim = simulate(cfg.override(**SHORT))
    assert len(sim.detections) > 0.9 * len(plain.detections)
    tb = sim.truth.beams
    # true beams recorded, and read back from the truth file
    sim.write(tmp_path / "r.ecsv")
    read = read_simulation(tmp_path / "r.ecsv").truth
    order = [list(read.detectors).index(n) for n in sim.truth.detectors]
    back = read.beams
    assert np.allclose(back.fwhm[order], tb.fwhm, rtol=1e-12)
    assert np.allclose(back.angle[order], tb.angle, rtol=1e-12)
    assert np.array_equal(back.a_sat[order], tb.a_sat)
    assert np.array_equal(back.tau_bol[order], tb.tau_bol)
    assert np.all(tb.ellipticity >= 1.0) and tb.ellipticity.max() > 1.3
    # scatter of ~3 % about the table's FWHM
    from planck_bayes.mission.focalplane import default_focal_plane
    rel = tb.fwhm / default_focal_plane().fwhm - 1
    assert 0.015 < np.std(rel) < 0.045
    # phases: HFI later than without the beam effects
    a, b = _matched(sim, plain)
    d = np.angle(np.exp(1j * (a["phase_deg"] - b["phase_deg"]) * DEG)) / ARCSEC
    hfi = a["channel_ghz"] >= 100
    assert np.median(d[hfi] / b["phase_err_arcsec"][hfi]) > 10
    jup = (np.isin(a["channel_ghz"], [545, 857]) & (a["planet"] == "jupiter")
           & (b["amplitude_k"] > 1.0))
    assert jup.sum() >= 4
    assert np.all(a["amplitude_k"][jup] < 0.97 * b["amplitude_k"][jup])
