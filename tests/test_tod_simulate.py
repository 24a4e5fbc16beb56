"""simulate --tod (planck_bayes/tod/simulate.py): the streams peak where the
forward model says, at the direct list's amplitude; the white noise has the
NET's sd; same seed, same bytes; the detection list simulate writes is
unchanged; the attitude is reproduced by slerp; bad input refused."""

import h5py
import numpy as np
import pytest

from planck_bayes.cli import main
from planck_bayes.errors import InputError
from planck_bayes.config import Config
from planck_bayes.mission.rings import planet_geometry, planets_at_epochs
from planck_bayes.model.geometry import transit
from planck_bayes.model.photometry import disc_beam_response
from planck_bayes.model.quaternions import (boresight_attitude, line_of_sight, rotate, slerp,
                                            spin_and_phase)
from planck_bayes.simulation.simulator import prepare, simulate
from planck_bayes.simulation.truth import beam_stream, noise_streams, seeds, tod_stream
from planck_bayes.tod.hdf5 import open_tod
from planck_bayes.tod.simulate import (RING_GUARD_S, _one_over_f, _planet_interpolants, planet_at,
                                       plan_tod, ring_attitude, simulate_tod, stretches)
from planck_bayes.units import ARCSEC, DEG

# the autumn 2008 transit of Jupiter (tests/test_simulate.py's), a few detectors
MISSION = dict(mission__start="2008-09-20", mission__n_rings=300,
               mission__detectors=["LFI-25M", "LFI-26S", "143-5", "217-1", "857-1"])
# noise-free streams, sampled densely enough to find each peak's height by a fit
CLEAN = Config().override(**MISSION, noise__planet_at_crossing=True, tod__white_noise=False,
                          tod__rate_hz=1000.0)


def _circles(t, signal, gap=1.0):
    """Split a ring's samples into the windows of its circles."""
    cut = np.flatnonzero(np.diff(t) > gap) + 1
    return list(zip(np.split(t, cut), np.split(signal, cut)))


#: module fixtures built once under -n: their tests on one worker (tests/conftest.py)
XDIST_SHARED = ("noisy",)


@pytest.fixture(scope="module")
def clean(tmp_path_factory):
    """Noise-free list and streams (no star tracker, no nutation)."""
    prep = prepare(CLEAN)
    sim = simulate(CLEAN, prepared=prep, noise_free=True)
    paths = simulate_tod(CLEAN, tmp_path_factory.mktemp("clean"), prepared=prep, simulation=sim)
    return prep, sim, paths


def _ring_file(paths, ring):
    for p in paths:
        with open_tod(p) as tod:
            if ring in tod.pointing_periods[0]:
                return p
    raise AssertionError(f"ring {ring} in no file")


@pytest.mark.slow
def test_peaks_where_the_forward_model_says(clean):
    """Each circle's crossing, found from the samples (the centroid of a
    symmetric profile) and turned into an on-board phase by the file's
    attitude, is the forward model's phase to < 0.01 arcsec; each circle's
    peak height is the forward model's amplitude; the ring's mean crossing
    and the middle circles' height are the direct list's."""
    prep, sim, paths = clean
    geo, truth = prep.geometry, prep.truth
    fp = geo.focal_plane
    det = sim.detections
    assert len(det) > 50
    plan = plan_tod(CLEAN, prepared=prep, simulation=sim)
    rows = np.linspace(0, len(det) - 1, 40).astype(int)
    worst = {"circle": 0.0, "ring": 0.0, "amp_circle": 0.0, "amp_ring": 0.0}
    for r in rows:
        row = det[r]
        ring, name = int(row["ring"]), str(row["detector"])
        d = list(fp.names).index(name)
        ip = list(geo.planets).index(str(row["planet"]))
        with open_tod(_ring_file(paths, ring)) as tod:
            rings, t0s, t1s = tod.pointing_periods
            k = int(np.flatnonzero(rings == ring)[0])
            w = tod.window(name, t0s[k], t1s[k])
            boresight = tod.boresight_deg * DEG
            phases, times, amps, mid = [], [], [], []
            for tw, sw in _circles(w.t, w.signal):
                if max(sw[0], sw[-1]) > 1e-9 * sw.max():
                    continue  # a window cut by the ring's edge
                tc = np.sum(tw * sw) / np.sum(sw)
                _, ph = spin_and_phase(tod.attitude(tc, tc).at([tc]), boresight=boresight)
                phases.append(ph[0])
                times.append(tc)
                j = int(np.argmax(sw))
                c = np.polyfit(tw[j - 3:j + 4] - tw[j], np.log(sw[j - 3:j + 4]), 2)
                amps.append(np.exp(c[2] - c[1] ** 2 / (4 * c[0])))
            epoch = tod.epoch
        assert len(phases) >= 55
        times = np.array(times)
        phases = np.unwrap(phases)
        # the forward model, circle by circle: the planet at that circle's crossing
        q, _, radius = planets_at_epochs(geo.planets, np.full(len(times), ip), epoch.jd_tdb(times),
                                         aberration=CLEAN.mission.aberration)
        n = len(times)
        model_phase, eta = transit(np.broadcast_to(geo.spin_axis[ring], (n, 3)), q,
                                   fp.x[d] + truth.dx[d], fp.y[d] + truth.dy[d],
                                   boresight=geo.boresight + plan.d_alpha[ring],
                                   psi_ref=plan.psi_ref[ring], roll=plan.rho[ring])
        model_amp = _model_amplitude(prep, ip, d, eta, radius)
        dphi = (np.mod(phases - model_phase + np.pi, 2 * np.pi) - np.pi) / ARCSEC
        worst["circle"] = max(worst["circle"], np.abs(dphi).max())
        assert np.abs(dphi).max() < 0.01, (name, ring, dphi)
        worst["amp_circle"] = max(worst["amp_circle"], np.abs(np.array(amps) / model_amp - 1).max())
        assert np.allclose(amps, model_amp, rtol=1e-4, atol=0), (name, ring)
        # the ring: its circles' mean crossing is the list's phase (planet at the
        # mean crossing time), the middle two circles' mean height its amplitude
        dring = (np.mod(np.mean(phases) - row["phase_deg"] * DEG + np.pi, 2 * np.pi) - np.pi) / ARCSEC
        worst["ring"] = max(worst["ring"], abs(dring))
        assert abs(dring) < 0.01, (name, ring, dring)
        if n == plan.n_circles[ring]:
            middle = np.mean(np.array(amps)[n // 2 - 1:n // 2 + 1])
            worst["amp_ring"] = max(worst["amp_ring"], abs(middle / row["amplitude_k"] - 1))
            assert middle == pytest.approx(row["amplitude_k"], rel=1e-4), (name, ring)
    print("worst:", {k: f"{v:.2e}" for k, v in worst.items()})


def _model_amplitude(prep, ip, d, eta, radius):
    from planck_bayes.model.photometry import brightness_temperature

    fp = prep.geometry.focal_plane
    t_b = brightness_temperature(prep.geometry.planets[ip], fp.channel_ghz[d:d + 1],
                                 prep.config.brightness_table())[0]
    return disc_beam_response(eta, radius, fp.sigma_beam[d], t_b)


@pytest.mark.slow
def test_nutation_and_star_tracker(tmp_path):
    """With the star tracker's error and the nutation on, each circle's
    crossing (the file's attitude: the REPORTED axis) is the forward model's
    with the TRUE axis and the body tilted as simulate tilts it."""
    from planck_bayes.model.perturbations import nutation_tilt

    prep = prepare(CLEAN)
    sim = simulate(CLEAN, prepared=prep)  # draws the star tracker and nutation
    assert np.abs(sim.truth.star_tracker).max() > 0.5 * ARCSEC
    paths = simulate_tod(CLEAN, tmp_path, prepared=prep, simulation=sim)
    plan = plan_tod(CLEAN, prepared=prep, simulation=sim)
    geo, truth = prep.geometry, prep.truth
    fp = geo.focal_plane
    det = sim.detections
    amp = CLEAN.noise.nutation_arcsec * ARCSEC
    shift = []
    for r in np.linspace(0, len(det) - 1, 8).astype(int):
        ring, name = int(det[r]["ring"]), str(det[r]["detector"])
        d, ip = list(fp.names).index(name), list(geo.planets).index(str(det[r]["planet"]))
        with open_tod(_ring_file(paths, ring)) as tod:
            rings, t0s, t1s = tod.pointing_periods
            k = int(np.flatnonzero(rings == ring)[0])
            w = tod.window(name, t0s[k], t1s[k])
            times = np.array([np.sum(tw * sw) / np.sum(sw) for tw, sw in _circles(w.t, w.signal)
                              if max(sw[0], sw[-1]) < 1e-9 * sw.max()])
            _, phases = spin_and_phase(np.concatenate([tod.attitude(t, t).at([t]) for t in times]),
                                       boresight=tod.boresight_deg * DEG)
            epoch = tod.epoch
        n = len(times)
        q, _, _ = planets_at_epochs(geo.planets, np.full(n, ip), epoch.jd_tdb(times),
                                    aberration=CLEAN.mission.aberration)
        s = np.broadcast_to(geo.spin_axis[ring], (n, 3))
        x, y = fp.x[d] + truth.dx[d], fp.y[d] + truth.dy[d]
        kw = dict(boresight=geo.boresight + plan.d_alpha[ring], roll=plan.rho[ring])
        frp, _ = transit(s, q, x, y, **kw)
        phi = sim.truth.nutation_phase[ring]
        tilted = nutation_tilt(s, q, frp, np.full(n, amp * np.cos(phi)), np.full(n, amp * np.sin(phi)))
        model, _ = transit(s, tilted, x, y, psi_ref=plan.psi_ref[ring], **kw)
        untilted, _ = transit(s, q, x, y, psi_ref=plan.psi_ref[ring], **kw)
        dphi = (np.mod(np.unwrap(phases) - model + np.pi, 2 * np.pi) - np.pi) / ARCSEC
        assert np.abs(dphi).max() < 0.01, (name, ring, dphi)
        shift.append(np.abs(np.mod(model - untilted + np.pi, 2 * np.pi) - np.pi).max() / ARCSEC)
    assert max(shift) > 0.1  # the nutation did move the crossings: the check has teeth


NOISY = Config().override(**MISSION)


@pytest.fixture(scope="module")
def noisy(tmp_path_factory):
    prep = prepare(NOISY)
    sim = simulate(NOISY, prepared=prep)
    paths = simulate_tod(NOISY, tmp_path_factory.mktemp("noisy"), prepared=prep, simulation=sim)
    quiet = NOISY.override(tod__white_noise=False)
    paths0 = simulate_tod(quiet, tmp_path_factory.mktemp("quiet"), prepared=prep, simulation=sim)
    return prep, sim, paths, paths0


@pytest.mark.slow
def test_white_noise_has_the_nets_sd(noisy):
    """Off the source (noise-free signal below 1e-3 sd) the samples' sd is
    NET * sqrt(rate), within 5 of its sampling errors."""
    prep, _, paths, paths0 = noisy
    fp = prep.geometry.focal_plane
    checked = 0
    for p, p0 in zip(paths, paths0):
        with open_tod(p) as tod, open_tod(p0) as tod0:
            assert tod.detectors == tod0.detectors
            for name in tod.detectors:
                d = list(fp.names).index(name)
                w, w0 = (s.window(name, s.t_start, s.t_stop) for s in (tod, tod0))
                assert np.array_equal(w.t, w0.t)
                rate = fp.f_samp_hz[d]
                assert np.allclose(np.diff(w.t * rate)[np.diff(w.t) < 1], 1.0)  # the table's rate
                sd = fp.net_k_sqrt_s[d] * np.sqrt(rate)
                off = w0.signal < 1e-3 * sd
                r = (w.signal - w0.signal)[off]
                n = len(r)
                assert n > 5000
                assert abs(r.mean()) < 5 * sd / np.sqrt(n)
                assert abs(r.std() / sd - 1) < 5 / np.sqrt(2 * n), (name, r.std() / sd)
                checked += 1
    assert checked >= 4


@pytest.mark.slow
def test_same_seed_same_bytes(noisy, tmp_path):
    prep, sim, paths, _ = noisy
    again = simulate_tod(NOISY, tmp_path / "again", prepared=prepare(NOISY), simulation=simulate(NOISY))
    assert [p.name for p in again] == [p.name for p in paths]
    for a, b in zip(paths, again):
        with h5py.File(a) as ha, h5py.File(b) as hb:
            names = []
            ha.visit(names.append)
            other = []
            hb.visit(other.append)
            assert names == other
            for n in names:
                if isinstance(ha[n], h5py.Dataset):
                    assert ha[n][()].tobytes() == hb[n][()].tobytes(), n
                    assert ha[n].dtype == hb[n].dtype
                assert dict(ha[n].attrs) == dict(hb[n].attrs)
            assert dict(ha.attrs) == dict(hb.attrs)
    other_seed = NOISY.override(seed=NOISY.seed + 1)
    paths2 = simulate_tod(other_seed, tmp_path / "seed", prepared=prepare(other_seed))
    with h5py.File(paths[0]) as ha, h5py.File(paths2[0]) as hb:
        name = f"detectors/{sorted(ha['detectors'])[0]}"
        assert np.array_equal(ha[f"{name}/t"][()], hb[f"{name}/t"][()])  # the same samples
        assert not np.array_equal(ha[f"{name}/signal"][:100], hb[f"{name}/signal"][:100])


@pytest.mark.slow
def test_simulate_is_unchanged(tmp_path, capsys):
    """The TOD's stream is the eighth child of the seed: the detection list,
    ring table and truth simulate writes are the same bytes with and without
    --tod, whatever the [tod] section says."""
    children = np.random.SeedSequence(7).spawn(8)
    for g, child in zip(seeds(7), children[:4]):
        assert g.integers(2**62) == np.random.default_rng(child).integers(2**62)
    assert beam_stream(7).integers(2**62) == np.random.default_rng(children[4]).integers(2**62)
    a, b = noise_streams(7)
    assert a.integers(2**62) == np.random.default_rng(children[5]).integers(2**62)
    assert b.integers(2**62) == np.random.default_rng(children[6]).integers(2**62)
    assert tod_stream(7).spawn_key == children[7].spawn_key
    assert (np.random.default_rng(tod_stream(7)).integers(2**62)
            == np.random.default_rng(children[7]).integers(2**62))

    base = Config().override(**MISSION)
    changed = base.override(tod__rate_hz=50.0, tod__knee_hz=0.1, tod__flagged_fraction=0.1)
    s0, s1 = simulate(base), simulate(changed)
    for t0, t1 in ((s0.detections, s1.detections), (s0.rings, s1.rings)):
        for col in t0.colnames:
            assert np.array_equal(t0[col], t1[col]), col
    assert np.array_equal(s0.truth.star_tracker, s1.truth.star_tracker)
    assert np.array_equal(s0.truth.nutation_phase, s1.truth.nutation_phase)

    argv = ["simulate", "--start", "2008-09-20", "--rings", "300", "--no-progress"]
    assert main([*argv, "-o", str(tmp_path / "plain" / "simulation.ecsv")]) == 0
    assert main([*argv, "--tod", str(tmp_path / "tod")]) == 0
    for suffix in (".ecsv", ".rings.ecsv", ".truth.ecsv"):
        a = (tmp_path / "plain" / f"simulation{suffix}").read_bytes()
        b = (tmp_path / "tod" / f"simulation{suffix}").read_bytes()
        assert a == b, suffix
    files = sorted((tmp_path / "tod").glob("tod_*.h5"))
    assert [f.name for f in files] == ["tod_0000.h5"]
    err = capsys.readouterr().err
    assert "simulated the time streams of" in err and "tod_0000.h5" in err
    with open_tod(files[0]) as tod:
        assert len(tod.detectors) > 40  # every detector that sees Jupiter
    # a second run into the same directory is refused, in one line, before any work
    assert main([*argv, "--tod", str(tmp_path / "tod")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--tod" in err[0] and "earlier run" in err[0]


def test_files_cover_their_rings(noisy):
    """Every ring of a file is a pointing period; every sample lies in one,
    on the sample clock n / rate, and the attitude covers it."""
    prep, sim, paths, _ = noisy
    plan = plan_tod(NOISY, prepared=prep, simulation=sim)
    groups = stretches(plan)
    assert len(groups) == len(paths)
    cand_rings = set(prep.candidates["ring"].tolist())
    for p, rings in zip(paths, groups):
        with open_tod(p) as tod:
            r, t0, t1 = tod.pointing_periods
            assert np.array_equal(r, rings) and np.all(t0[1:] == t1[:-1])
            assert cand_rings & set(r.tolist())
            for name in tod.detectors:
                w = tod.window(name, tod.t_start, tod.t_stop)
                k = np.searchsorted(t1, w.t, side="right")
                assert np.all(k < len(r)) and np.all(w.t >= t0[k]) and np.all(w.t <= t1[k] - RING_GUARD_S)
                n = w.t * prep.geometry.focal_plane.f_samp_hz[list(prep.geometry.focal_plane.names).index(name)]
                assert np.allclose(n, np.round(n), rtol=0, atol=1e-6)
                tod.attitude(w.t[0], w.t[-1]).at(w.t)  # covered


def _angle(a, b):
    """Angles between unit vectors, precise when small (not arccos of the dot)."""
    return np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.sum(a * b, axis=-1))


def test_attitude_reproduced_by_slerp(noisy):
    """Slerp between the file's quaternions (every tod.attitude_step_s = 10 s)
    gives the reconstructed attitude to < 1e-3 arcsec (line of sight and the
    turn about it), and spin_and_phase its reported axis and on-board phase."""
    prep, sim, paths, _ = noisy
    plan = plan_tod(NOISY, prepared=prep, simulation=sim)
    rng = np.random.default_rng(0)
    worst_los, worst_x, worst_phase = 0.0, 0.0, 0.0
    for ring in stretches(plan)[0][::7]:
        t_q, q = ring_attitude(plan, int(ring))
        assert np.all(np.diff(t_q) <= NOISY.tod.attitude_step_s)
        t = rng.uniform(t_q[0], t_q[-1], 2000)
        got = slerp(t_q, q, t)
        f = plan.omega * (t - (plan.t_mid[ring] - plan.n_circles[ring] * 30.0)) + plan.psi_ref[ring]
        exact = boresight_attitude(np.broadcast_to(plan.reported_axis[ring], (len(t), 3)), f,
                                   boresight=prep.geometry.boresight)
        los = _angle(line_of_sight(got), line_of_sight(exact))
        x = np.array([1.0, 0.0, 0.0])
        xa = _angle(rotate(got, x), rotate(exact, x))
        s, ph = spin_and_phase(got, boresight=prep.geometry.boresight)
        dph = np.mod(ph - f + np.pi, 2 * np.pi) - np.pi
        assert np.allclose(s, plan.reported_axis[ring], atol=1e-12)
        worst_los = max(worst_los, los.max() / ARCSEC)
        worst_x = max(worst_x, xa.max() / ARCSEC)
        worst_phase = max(worst_phase, np.abs(dph).max() / ARCSEC)
    print(f"slerp error: line of sight {worst_los:.1e}, x axis {worst_x:.1e}, phase {worst_phase:.1e} arcsec")
    assert worst_los < 1e-3 and worst_x < 1e-3 and worst_phase < 1e-3


def test_planet_interpolant_is_the_ephemeris(noisy):
    prep, sim, _, _ = noisy
    plan = plan_tod(NOISY, prepared=prep, simulation=sim)
    ring = int(stretches(plan)[0][10])
    interp = _planet_interpolants(plan, ring, [0])[0]
    t = np.linspace(plan.t_start[ring], plan.t_stop[ring], 37)
    q, radius = planet_at(interp, t)
    pg = planet_geometry([prep.geometry.planets[0]], plan.epoch.jd_tdb(t),
                         aberration=NOISY.mission.aberration)
    err = _angle(q, pg.vectors[0]) / ARCSEC
    assert err.max() < 1e-4, err.max()
    assert np.allclose(radius, pg.radius[0], rtol=1e-9)


def test_one_over_f_spectrum():
    """The 1/f generator's periodogram, averaged in bands, follows
    sd^2 / rate (knee / f)^slope within 5 sampling errors of each band."""
    rng = np.random.default_rng(5)
    n, rate, sigma, knee, slope = 2**18, 100.0, 2.0, 0.5, 1.5
    x = _one_over_f(rng, n, sigma, rate, knee, slope)
    spec = np.abs(np.fft.rfft(x)) ** 2 / (n * rate)  # two-sided PSD estimate
    f = np.fft.rfftfreq(n, 1.0 / rate)
    edges = np.geomspace(f[1], f[-2], 12)
    for lo, hi in zip(edges[:-1], edges[1:]):
        sel = (f >= lo) & (f < hi)
        m = sel.sum()
        if m < 20:
            continue
        expect = np.mean(sigma**2 / rate * (knee / f[sel]) ** slope)
        assert abs(spec[sel].mean() / expect - 1) < 5 / np.sqrt(m), (lo, hi)


@pytest.mark.slow
def test_flags_glitches_and_one_over_f_in_the_streams(noisy, tmp_path):
    prep, sim, _, paths0 = noisy
    cfg = NOISY.override(tod__white_noise=False, tod__flagged_fraction=0.02, tod__glitch_rate_hz=0.5,
                         tod__knee_hz=0.05, tod__baseline_k=1e-3)
    paths = simulate_tod(cfg, tmp_path, prepared=prep, simulation=sim)
    fp = prep.geometry.focal_plane
    n_flag = n_glitch = n_all = expect_glitch = 0
    with open_tod(paths[0]) as tod, open_tod(paths0[0]) as tod0:
        for name in tod.detectors:
            d = list(fp.names).index(name)
            sd = fp.net_k_sqrt_s[d] * np.sqrt(fp.f_samp_hz[d])
            w, w0 = (s.window(name, s.t_start, s.t_stop) for s in (tod, tod0))
            r = w.signal - w0.signal
            bad = ~w.good
            assert np.all(r[bad] > 50 * sd)  # flagged samples pushed up
            n_flag += bad.sum()
            n_all += len(r)
            # glitches: one-sample jumps of 30 sd over the smooth 1/f and baseline
            jump = r - np.median(np.lib.stride_tricks.sliding_window_view(
                np.pad(r, 2, mode="edge"), 5), axis=1)
            n_glitch += np.sum((jump > 15 * sd) & w.good)
            expect_glitch += 0.5 / fp.f_samp_hz[d] * w.good.sum()
            assert np.std(r[w.good & (jump < 15 * sd)]) > 0.1 * sd  # the 1/f and baseline are there
    assert abs(n_flag / n_all - 0.02) < 5 * np.sqrt(0.02 * 0.98 / n_all)
    assert abs(n_glitch - expect_glitch) < 5 * np.sqrt(expect_glitch) + 2


def test_refused(tmp_path, capsys):
    for change, field in ((dict(beams__model="elliptical"), "beams"),
                          (dict(beams__fwhm_scatter_percent=1.0), "beams"),
                          (dict(noise__gain_drift_percent=1.0), "noise.gain_drift_percent")):
        with pytest.raises(InputError) as err:
            plan_tod(NOISY.override(**change))
        assert err.value.field == field
    toml = tmp_path / "m.toml"
    toml.write_text('[beams]\nmodel = "elliptical"\n')
    out = tmp_path / "out"
    assert main(["simulate", "--config", str(toml), "--rings", "300", "--tod", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "beams" in err[0] and "circular" in err[0]
    assert not out.exists()
    (tmp_path / "afile").write_text("x")
    assert main(["simulate", "--rings", "300", "--tod", str(tmp_path / "afile")]) == 2
    assert "--tod" in capsys.readouterr().err


@pytest.mark.slow
def test_irregular_pointing_periods(tmp_path):
    """Periods of 40-55 min with gaps (an attitude table): each holds
    floor(duration x spin rate) circles centred on its middle, every sample
    lies in its period, and the ring's mean crossing is the direct list's."""
    from planck_bayes.mission.attitude import AttitudeTable, write_attitude
    from planck_bayes.simulation.simulator import mission_geometry

    geo = mission_geometry(CLEAN)
    rng = np.random.default_rng(4)
    half = rng.uniform(20.0, 27.5, len(geo.jd_tdb)) / 1440.0  # [d]
    lon, lat = (np.arctan2(geo.spin_axis[:, 1], geo.spin_axis[:, 0]) % (2 * np.pi),
                np.arcsin(geo.spin_axis[:, 2]))
    path = write_attitude(AttitudeTable(geo.jd_tdb - half, geo.jd_tdb + half, lon, lat),
                          tmp_path / "att.ecsv", time_scale="tdb")
    cfg = CLEAN.override(attitude__file=str(path), attitude__time_scale="tdb")
    prep = prepare(cfg)
    sim = simulate(cfg, prepared=prep, noise_free=True)
    paths = simulate_tod(cfg, tmp_path / "tod", prepared=prep, simulation=sim)
    plan = plan_tod(cfg, prepared=prep, simulation=sim)
    assert np.array_equal(plan.n_circles, np.floor(2 * half * 1440.0 * CLEAN.noise.spin_rpm).astype(int))
    # (the table keeps its epochs to the millisecond)
    assert np.allclose(plan.t_stop - plan.t_start, 2 * half * 86400.0, rtol=0, atol=2e-3)
    det = sim.detections
    for r in np.linspace(0, len(det) - 1, 6).astype(int):
        ring, name = int(det[r]["ring"]), str(det[r]["detector"])
        with open_tod(_ring_file(paths, ring)) as tod:
            rings, t0s, t1s = tod.pointing_periods
            assert np.all(t0s[1:] > t1s[:-1])  # the gaps are kept
            k = int(np.flatnonzero(rings == ring)[0])
            w = tod.window(name, t0s[k] - 200.0, t1s[k] + 200.0)  # nothing outside the period
            assert w.t.min() >= t0s[k] and w.t.max() < t1s[k]
            circles = [(tw, sw) for tw, sw in _circles(w.t, w.signal)
                       if max(sw[0], sw[-1]) < 1e-9 * sw.max()]
            assert len(circles) == plan.n_circles[ring]
            times = [np.sum(tw * sw) / np.sum(sw) for tw, sw in circles]
            _, ph = spin_and_phase(np.concatenate([tod.attitude(t, t).at([t]) for t in times]),
                                   boresight=tod.boresight_deg * DEG)
        d = (np.mod(np.mean(np.unwrap(ph)) - det[r]["phase_deg"] * DEG + np.pi, 2 * np.pi) - np.pi)
        assert abs(d) / ARCSEC < 0.01, (name, ring, d / ARCSEC)
