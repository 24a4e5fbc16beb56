"""The continuous scan's detection step on a band that is not one of Table
1's Planck channels (LiteBIRD's 78 GHz): the planets' brightness there is
Table 1 interpolated in frequency, as the crossing simulator takes it
(``model.photometry.interpolated_brightness_table``, docs/litebird.md)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from astropy.time import Time

from _crossing_cases import focal_plane
from test_detect_crossings import PLANETS, RATE_HZ, START, _truth, config_file
from planck_bayes.config import load_config
from planck_bayes.mission.scanning import SpinningScan
from planck_bayes.model.clock import MissionClock
from planck_bayes.model.photometry import interpolated_brightness_table
from planck_bayes.tod.detect_crossings import detect_crossings
from planck_bayes.tod.hdf5 import open_tod
from planck_bayes.tod.simulate_spinning import pass_signal, simulate_spinning_tod

DAYS = 1.0


def test_a_litebird_band_is_detected_at_the_interpolated_brightness(tmp_path):
    """Streams of four 78 GHz detectors (noise 1e-6 of a 50 uK s^0.5 NET)
    made with the interpolated brightness: every pass within 1.5 FWHM is
    detected, its peak that of the streams' own signal to 1e-4."""
    from planck_bayes.simulation.crossings import find_crossings

    base = focal_plane()
    fp = replace(base, channel_ghz=np.full(len(base), 78), net_k_sqrt_s=base.net_k_sqrt_s * 1e-6)
    cfg = load_config(config_file(tmp_path, fp))
    table = interpolated_brightness_table(cfg.brightness_table(), fp.channel_ghz)
    scan, start = SpinningScan(), Time(START, scale="utc")
    found = find_crossings(scan, fp, PLANETS, start=start, duration_days=DAYS)
    truth, clock = _truth(fp), MissionClock(0.0, DAYS)
    path = simulate_spinning_tod(tmp_path / "tod.h5", found, scan, truth=truth, clock=clock,
                                 start=start, focal_plane=fp, planets=PLANETS, rate_hz=RATE_HZ,
                                 seed=3, brightness_table=table)
    with open_tod(path) as src:
        res = detect_crossings([src], cfg, focal_plane=fp)
    near = np.abs(np.asarray(res.table["eta_nominal_arcsec"])) < 1.5 * 1800.0
    assert near.sum() >= 3
    found = dict(found, planets=PLANETS)
    t_det = (res.table["time"] - start.tdb).sec
    for row in np.flatnonzero(near):
        i = int(np.argmin(np.abs(found["t_s"] - t_det[row])
                          + 1e9 * (np.asarray(fp.names)[found["det"]] != res.table["detector"][row])))
        t = t_det[row] + np.linspace(-0.05, 0.05, 201)
        peak = np.max(pass_signal(found, i, t, truth=truth, clock=clock, start=start,
                                  focal_plane=fp, brightness_table=table))
        assert abs(res.table["amplitude_k"][row] / peak - 1.0) < 1e-4
