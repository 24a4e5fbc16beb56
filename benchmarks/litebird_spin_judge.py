"""The continuous-scan judge's generator: time-ordered data of Jupiter's
crossings on LiteBIRD's scan, made by litebird_sim's pointing code.

    python benchmarks/litebird_spin_judge.py -o DIR --config mission.toml
        [--fknee-mhz 20] [--alpha 1] [--fmin-hz 1e-5] [--white-only] [--no-noise]
        [--no-star-tracker]

needs litebird_sim (``pip install ".[interop]"``). The configuration is a
continuous scan (``[scanning] law = "spinning"``, its time zero
``mission.start``, TDB time stamps: ``[tod] time_scale = "tdb"``); its
``[truth]`` (six globals with their linear drifts, detector offsets) is
what litebird_sim's true instrument carries. For every pass of a detector
within ``ETA_MAX_FWHM`` (2) FWHM of the planet on the scanning law (the
package's search, ``find_crossings``; farther passes peak below 1.5e-5 of
an on-axis one and get no file), it writes one file of that detector
(``DIR/tod/passNNNN.h5``, by ``litebird_sim.write_list_of_observations``;
a detector's passes closer in time than 14 of its FWHM along the scan
plus 60 s share one) over its
nominal crossing +- ``PAD_FWHM`` (7) of its FWHM along the scan, and
``DIR/truth.json``.

What makes the data (litebird_sim's code throughout the pointing):

* litebird_sim's ``SpinningScanningStrategy`` with the configuration's
  scan (spin-Sun angle, precession and spin periods), its spin-to-ecliptic
  quaternions once a second from ``mission.start`` (TDB) over the span;
* each pass's TRUE attitude: those quaternions turned by a small rotation
  in the ecliptic frame, ``R(epsilon_k) q(t)``, ``epsilon_k`` normal with
  ``noise.star_tracker_arcsec`` sd about each ecliptic axis, one per spin
  period ``k`` from the start (the crossing model's pass,
  ``CrossingList.from_table``), drawn from the seed (``--no-star-tracker``:
  none);
* the TRUE instrument, litebird_sim's ``InstrumentInfo`` with the
  calibration at the file's middle (``spin_rotangle = -psi_ref``,
  ``spin_boresight_angle = 50 deg + alpha_frp``, ``boresight_rotangle =
  rho``; the truth's linear drifts on the mission's clock, docs/drift.md),
  and ``DetectorInfo.quat`` of the true focal plane (nominal + the truth's
  offsets, ``to_quaternions(frame="litebird")``);
* litebird_sim's ``prepare_pointings`` and ``get_pointings`` of every
  sample at the focal plane's sampling rate (instants, no integration);
* Jupiter (the package's ephemeris from the observer, at the file's
  middle and 600 s either side, linear in time over the file) in a
  circular Gaussian beam of the focal plane's FWHM
  (``model.photometry.disc_beam_response`` at each sample's distance), its
  brightness Table 1 interpolated to the band (``crossing_mission``'s
  table);
* white and 1/f noise from litebird_sim's ``add_noise_to_observations``
  (``one_over_f``, its ``toast`` model: the focal plane's NET,
  ``--fknee-mhz``, ``--alpha``, ``--fmin-hz``; defaults the IMo's 20 mHz,
  1, 1e-5 Hz; ``--white-only``: its ``white``), one numpy Generator per
  file from the seed. The noise is
  generated over each file alone: 1/f power below one over the file's
  length (20-60 s) is not in it.

What the files carry is the attitude AS RECONSTRUCTED: litebird_sim's
spin-to-ecliptic quaternions without the pass's rotation, prepared with
the NOMINAL instrument (50 deg, no roll, no reference phase), and the
nominal detector quaternions; the samples are those the true pointing
made. Start times are written to the nanosecond, in TDB.

The generator's approximation, named: the calibration is held at its
value at each file's middle over the file (a file lasts under a minute; a
linear drift of 30 arcsec over the mission moves it by 3e-3 arcsec over
a minute of a week's span).

litebird_sim's pointing runs numba; with more than one numba thread on a
shared machine its small calls cost ten times more (measured: 8.9 s
against 1.6 s of CPU for a week's 79 files), so run it with
``NUMBA_NUM_THREADS=1`` (the runner sets it).

``truth.json``: the globals and each detector's offsets [arcsec], each
file's start, pass indices and calibration, and each pass's attitude
rotation [arcsec]. Not modelled: nutation, the velocity-phase error (the
judge's configuration sets ``noise.sigma_nu_arcsec = 0``), beams other
than circular Gaussians, time constants, flags and glitches.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

PAD_FWHM = 7.0  # each file spans its passes' nominal crossings +- this many FWHM along the scan
ETA_MAX_FWHM = 2.0  # passes farther than this from the planet get no file (peak below 1.5e-5)
ATTITUDE_STEP_S = 1.0  # litebird_sim's spin-to-ecliptic quaternions [s]


def _parse(argv):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("-o", "--output-dir", required=True, type=Path)
    p.add_argument("--config", required=True, type=Path, help="mission TOML (law = \"spinning\")")
    p.add_argument("--fknee-mhz", type=float, default=20.0, help="1/f knee [mHz] (the IMo's 20)")
    p.add_argument("--alpha", type=float, default=1.0, help="1/f slope (the IMo's 1)")
    p.add_argument("--fmin-hz", type=float, default=1e-5, help="1/f low-frequency limit [Hz]")
    p.add_argument("--white-only", action="store_true", help="white noise only (no 1/f)")
    p.add_argument("--no-noise", action="store_true", help="signal only (no white or 1/f noise)")
    p.add_argument("--no-star-tracker", action="store_true",
                   help="the reconstructed attitude is the true one")
    return p.parse_args(argv)


def _lines_of_sight(pointings):
    theta, phi = pointings[..., 0], pointings[..., 1]
    st = np.sin(theta)
    return np.stack([st * np.cos(phi), st * np.sin(phi), np.cos(theta)], axis=-1)


def _rotation_quaternion(w):
    """The quaternion (x, y, z, w) of rotation vectors ``w`` (n, 3) [rad]."""
    angle = np.linalg.norm(w, axis=-1, keepdims=True)
    axis = np.divide(w, angle, out=np.zeros_like(w), where=angle > 0)
    return np.concatenate([axis * np.sin(0.5 * angle), np.cos(0.5 * angle)], axis=-1)


def file_groups(t_s, half_s, gap_s=60.0):
    """Crossing times ``t_s`` [s] grouped into files: a new file where two
    successive crossings are more than ``2 half_s + gap_s`` apart. Returns
    a list of index arrays, in time order."""
    order = np.argsort(t_s)
    t = np.asarray(t_s)[order]
    return np.split(order, np.flatnonzero(np.diff(t) > 2 * half_s + gap_s) + 1)


def main(argv=None) -> int:
    args = _parse(argv)
    try:
        import litebird_sim as lbs
    except ImportError:
        print("litebird_spin_judge: needs litebird_sim (pip install '.[interop]')", file=sys.stderr)
        return 2
    from astropy.time import TimeDelta

    from planck_bayes.config import load_config
    from planck_bayes.errors import InputError
    from planck_bayes.mission import ephemeris as eph
    from planck_bayes.mission import focalplane_io as fio
    from planck_bayes.mission.rings import mission_days
    from planck_bayes.model.clock import MissionClock
    from planck_bayes.model.photometry import brightness_temperature, disc_beam_response
    from planck_bayes.simulation.crossing_mission import config_truth, crossing_mission
    from planck_bayes.units import ARCSEC, DEG, FWHM_TO_SIGMA

    t_begin = time.perf_counter()
    try:
        cfg = load_config(args.config)
        mission = crossing_mission(cfg)
    except InputError as exc:
        print(f"litebird_spin_judge: {exc}", file=sys.stderr)
        return 2
    if cfg.tod.time_scale != "tdb":
        print("litebird_spin_judge: the configuration must state [tod] time_scale = \"tdb\" "
              "(the files' time stamps)", file=sys.stderr)
        return 2
    scan, fp = mission.scan, mission.focal_plane
    if len(mission.planets) != 1:
        print(f"litebird_spin_judge: one planet only (mission.planets = {list(mission.planets)})",
              file=sys.stderr)
        return 2
    planet = mission.planets[0]
    truth = config_truth(cfg, fp)
    clock = MissionClock(0.0, mission.duration_days)
    start = mission.start.tdb  # litebird_sim's scan and the law share their zero
    out = args.output_dir
    (out / "tod").mkdir(parents=True, exist_ok=True)

    found = mission.find()
    if not len(found["t_s"]):
        print("litebird_spin_judge: no pass of the planet by the detectors", file=sys.stderr)
        return 2
    speed = 2 * np.pi / scan.spin_period_s * np.sin(scan.boresight)
    half_det = PAD_FWHM * fp.fwhm / speed  # each detector's file half-width [s]
    t_found = np.asarray(found["t_s"], dtype=float)
    det_found = np.asarray(found["det"])
    h = half_det[det_found]
    # passes near the planet, their files within the attitude's span (litebird_sim's
    # scan starts at mission.start)
    keep = ((np.abs(found["eta"]) < ETA_MAX_FWHM * fp.fwhm[det_found]) & (t_found > h + 3.0)
            & (t_found < mission.duration_days * 86400.0 - h))
    files = []  # (detector, its passes' times) of each file
    for d in range(len(fp)):
        t_d = t_found[keep & (det_found == d)]
        files += [(d, t_d[g]) for g in file_groups(t_d, half_det[d])]
    files.sort(key=lambda f: f[1].min())
    n_kept = int(keep.sum())

    span_s = mission.duration_days * 86400.0 + 600.0
    strategy = lbs.SpinningScanningStrategy(spin_sun_angle_rad=scan.spin_sun_angle,
                                            precession_rate_hz=1.0 / scan.precession_period_s,
                                            spin_rate_hz=1.0 / scan.spin_period_s)
    spin2ecl = strategy.generate_spin2ecl_quaternions(start_time=start, time_span_s=span_s,
                                                      delta_time_s=ATTITUDE_STEP_S)
    n_pass = int(np.ceil(span_s / scan.spin_period_s)) + 1
    ss = np.random.SeedSequence(cfg.seed)
    tracker_seed, noise_seed = ss.spawn(2)
    sigma_att = 0.0 if args.no_star_tracker else mission.sigma_attitude_arcsec * ARCSEC
    epsilon = np.random.default_rng(tracker_seed).standard_normal((n_pass, 3)) * sigma_att
    file_seeds = noise_seed.spawn(len(files))

    true_fp = replace(fp, x=fp.x + truth.dx, y=fp.y + truth.dy)
    q_true = fio.to_quaternions(true_fp, frame="litebird")
    q_nominal = fio.to_quaternions(fp, frame="litebird")
    nominal = lbs.InstrumentInfo(name="nominal", spin_boresight_angle_rad=scan.boresight)
    t_b = np.array([brightness_temperature(planet, c, mission.brightness) for c in fp.channel_ghz])
    sigma_beam = fp.fwhm * FWHM_TO_SIGMA
    record = {"config_seed": cfg.seed, "time_scale": "tdb", "planet": planet,
              "calibration_arcsec": truth.calibration.as_arcsec(),
              "offsets_arcsec": {str(n): [float(a) / ARCSEC, float(b) / ARCSEC]
                                 for n, a, b in zip(fp.names, truth.dx, truth.dy)},
              "star_tracker_arcsec": sigma_att / ARCSEC,
              "noise": None if args.no_noise else {"model": "litebird_sim white"} if args.white_only
              else {"model": "litebird_sim one_over_f (toast)", "fknee_mhz": args.fknee_mhz,
                    "alpha": args.alpha, "fmin_hz": args.fmin_hz},
              "files": [], "pass_rotation_arcsec": {}}
    rates = np.unique(fp.f_samp_hz)
    if len(rates) != 1:
        print(f"litebird_spin_judge: one sampling rate only (the focal plane's: {rates})",
              file=sys.stderr)
        return 2
    rate = float(rates[0])

    def detectors(quats):
        return [asdict(lbs.DetectorInfo(
            name=str(fp.names[d]), sampling_rate_hz=rate, quat=quats[d],
            bandcenter_ghz=float(fp.channel_ghz[d]), bandwidth_ghz=0.2 * float(fp.channel_ghz[d]),
            net_ukrts=float(fp.net_k_sqrt_s[d]) * 1e6, fknee_mhz=args.fknee_mhz,
            fmin_hz=args.fmin_hz, alpha=args.alpha, fwhm_arcmin=float(fp.fwhm[d] / DEG * 60)))
            for d in range(len(fp))]

    true_detectors, nominal_detectors = detectors(q_true), detectors(q_nominal)
    n_samples = 0
    for k, (det, tg) in enumerate(files):
        half = float(half_det[det])
        i0 = int(np.floor(tg[0] - half))  # whole seconds: the attitude's own grid
        n = int(round((tg[-1] - tg[0] + 2 * half) * rate))
        t0 = start + TimeDelta(float(i0), format="sec")
        t0.precision = 9
        t0.format = "isot"
        t_q = start + TimeDelta(float(i0 - 2), format="sec")
        t_q.precision = 9
        t_q.format = "isot"
        q_slice = spin2ecl.quats[i0 - 2:i0 + int(n / rate) + 4]
        law_t = i0 + np.arange(n) / rate  # [s from start]
        passes = np.floor(law_t / scan.spin_period_s).astype(np.int64)
        mid_day = mission_days(start.jd1 + start.jd2 + (i0 + 0.5 * n / rate) / 86400.0, start)
        psi, d_alpha, rho = (float(np.asarray(v).ravel()[0])
                             for v in truth.at(np.array([mid_day]), clock))
        true_instrument = lbs.InstrumentInfo(name="true", spin_rotangle_rad=-psi,
                                             spin_boresight_angle_rad=scan.boresight + d_alpha,
                                             boresight_rotangle_rad=rho)

        true_obs = lbs.Observation(detectors=[dict(true_detectors[det])], n_samples_global=n,
                                   start_time_global=t0, sampling_rate_hz=rate)
        mid = t0 + TimeDelta(0.5 * n / rate, format="sec")
        jd = (mid.tdb.jd1 + mid.tdb.jd2) + np.array([0.0, 600.0, -600.0]) / 86400.0
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=".*dubious year.*")
            vec, dist = eph.apparent_vectors((planet,), jd, aberration=mission.aberration,
                                             observer=mission.observer)
        p0, p_rate = vec[0, 0], (vec[0, 1] - vec[0, 2]) / 1200.0
        radius = 0.5 * eph.angular_diameter(planet, dist[0, 0])
        p = p0 + (np.arange(n) / rate - 0.5 * n / rate)[:, None] * p_rate
        p /= np.linalg.norm(p, axis=1, keepdims=True)
        signal = np.zeros(n)
        for kp in np.unique(passes):
            rot = np.broadcast_to(_rotation_quaternion(epsilon[kp][None])[0], q_slice.shape)
            provider = lbs.RotQuaternion(quats=_multiply(rot, q_slice), start_time=t_q,
                                         sampling_rate_hz=1.0 / ATTITUDE_STEP_S)
            true_obs.prepare_pointings(true_instrument, provider)
            here = passes == kp
            los = _lines_of_sight(true_obs.get_pointings(0)[0])[here]
            dist_los = np.arccos(np.clip(np.sum(los * p[here], axis=1), -1.0, 1.0))
            signal[here] = disc_beam_response(dist_los, radius, sigma_beam[det], t_b[det])
            record["pass_rotation_arcsec"][str(int(kp))] = [float(v) / ARCSEC for v in epsilon[kp]]
        true_obs.tod[0] = signal.astype(true_obs.tod.dtype)
        if not args.no_noise:
            lbs.add_noise_to_observations(true_obs, "white" if args.white_only else "one_over_f",
                                          dets_random=[np.random.default_rng(file_seeds[k])])
        written = lbs.Observation(detectors=[dict(nominal_detectors[det])], n_samples_global=n,
                                  start_time_global=t0, sampling_rate_hz=rate)
        provider = lbs.RotQuaternion(quats=q_slice, start_time=t_q,
                                     sampling_rate_hz=1.0 / ATTITUDE_STEP_S)
        written.prepare_pointings(nominal, provider)
        written.tod[:] = true_obs.tod
        (path,) = lbs.write_list_of_observations(written, out / "tod",
                                                 file_name_mask=f"pass{k:04d}.h5")
        n_samples += n
        record["files"].append({"file": path.name, "detector": str(fp.names[det]), "start_tdb": t0.isot, "samples": n,
                                "passes": [int(v) for v in np.unique(passes)],
                                "psi_ref_arcsec": psi / ARCSEC, "d_alpha_arcsec": d_alpha / ARCSEC,
                                "rho_arcsec": rho / ARCSEC})
    (out / "truth.json").write_text(json.dumps(record, indent=1) + "\n", encoding="utf-8")
    print(f"litebird_spin_judge: {n_kept} passes within {ETA_MAX_FWHM:g} FWHM, {len(files)} files, "
          f"{n_samples} samples in {out / 'tod'}; {time.perf_counter() - t_begin:.1f} s")
    return 0


def _multiply(a, b):
    """Hamilton products of (x, y, z, w) quaternions (n, 4)."""
    from planck_bayes.model.quaternions import multiply

    return multiply(a, b)


if __name__ == "__main__":
    sys.exit(main())
