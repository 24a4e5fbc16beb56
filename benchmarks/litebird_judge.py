"""The judge's generator: time-ordered data of Jupiter's transits made by
litebird_sim's pointing code, not the package's.

    python benchmarks/litebird_judge.py -o DIR [--config mission.toml] [--seed N]
        [--minutes 60] [--max-rings N] [--detectors A,B] [--fknee-mhz 50]

needs litebird_sim (``pip install ".[interop]"``). For every ring on which
a detector sees Jupiter (the configuration's mission: its rings, one
pointing period per ``mission.ring_hours``, its stepped spin axes and its
truth) it writes, with ``litebird_sim.write_list_of_observations``, one
file per ring and sampling rate (``DIR/tod/``), and beside them
``DIR/truth.json`` and ``DIR/mission.toml``.

What makes the data (litebird_sim's code throughout the pointing):

* the spin-to-ecliptic quaternions ``M(s) R_z(phase(t))`` of each ring
  (litebird_sim's custom ``spin2ecl``: the package's spin frame of the
  ring's axis, turned at 1 rpm, ``mission``'s spin rate, from a random
  on-board phase), one a second from the data's start;
* the TRUE instrument, litebird_sim's ``InstrumentInfo`` with the ring's
  calibration (``spin_rotangle = -psi_ref``, ``spin_boresight_angle = 85
  deg + alpha_frp``, ``boresight_rotangle = rho``; docs/interop.md) and
  ``DetectorInfo.quat`` of the true focal plane (nominal + the truth's
  offsets, ``to_quaternions(frame="litebird")``);
* litebird_sim's ``get_pointings`` of every sample (at the focal plane's
  sampling rate of each detector: instants, no integration);
* Jupiter (the package's ephemeris from L2, at mid-ring, as the package's
  default model) in a circular Gaussian beam of the focal plane's FWHM
  (``model.photometry.disc_beam_response`` at each sample's distance);
* white and 1/f noise from litebird_sim's ``add_noise_to_observations``
  (``one_over_f``, its ``toast`` model: the focal plane's NET, ``--fknee-mhz``,
  ``--alpha``, ``--fmin-hz``), one numpy Generator per detector and ring
  from the seed.

What the files carry is the attitude AS RECONSTRUCTED: the spin-to-ecliptic
quaternions of the spin axis the star tracker reports (the true one plus
``noise.star_tracker_arcsec`` in each coordinate, drawn per ring from the
seed; ``--no-star-tracker``: the true one), with the same on-board phase,
prepared with the NOMINAL instrument (85 deg, no roll, no reference phase),
and the nominal detector quaternions -- no calibration built in; the
samples are those the true instrument made about the true axis. The
time stamps are TDB (state ``time_scale = "tdb"``); every start time is
written with nanosecond precision, so no attitude start is rounded.

``truth.json``: the six globals and each detector's offsets [arcsec], each
ring's epoch, spin axis, on-board phase at the start and calibration, and
for each (ring, detector) the observed phase of the package's
``geometry.transit`` beside the on-board phase at which litebird_sim's true
line of sight crosses Jupiter's meridian (their largest difference is
printed, and must be below 1e-3 arcsec or the script fails: the sign
relations hold on every transit), and the star tracker's errors. Not
modelled: nutation and the velocity-phase error (a mission configuration
for the judge sets ``noise.nutation_arcsec = 0`` and
``noise.sigma_nu_arcsec = 0``, so that the posterior's model is the data's),
the planet's motion within a ring, beams other than circular.

The detection step (planck_bayes/tod/detect.py) reads the files with
planck_bayes.tod.litebird (``time_scale = "tdb"``).
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

SPIN_STEP_S = 1.0  # spin-to-ecliptic quaternions [s]


def _parse(argv):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("-o", "--output-dir", required=True, type=Path)
    p.add_argument("--config", type=Path, help="mission TOML (default: the built-in mission)")
    p.add_argument("--seed", type=int, help="overrides the configuration's seed")
    p.add_argument("--planet", default="jupiter")
    p.add_argument("--minutes", type=float, default=60.0,
                   help="data per ring, centred on mid-ring [min] (default the whole hour)")
    p.add_argument("--max-rings", type=int, help="only the first N rings with a transit")
    p.add_argument("--detectors", help="comma-separated detector names (default all that transit)")
    p.add_argument("--fknee-mhz", type=float, default=50.0, help="1/f knee [mHz]")
    p.add_argument("--alpha", type=float, default=1.7, help="1/f slope")
    p.add_argument("--fmin-hz", type=float, default=1.15e-5, help="1/f low-frequency limit [Hz]")
    p.add_argument("--no-noise", action="store_true", help="signal only (no white or 1/f noise)")
    p.add_argument("--no-star-tracker", action="store_true",
                   help="the reconstructed spin axis is the true one")
    return p.parse_args(argv)


def _lines_of_sight(pointings):
    theta, phi = pointings[..., 0], pointings[..., 1]
    st = np.sin(theta)
    return np.stack([st * np.cos(phi), st * np.sin(phi), np.cos(theta)], axis=-1)


def _meridian_phases(los, planet, spin_axis, phase_ob, ok):
    """On-board phases at which lines of sight (n, 3) cross the planet's
    meridian about the spin axis, near the planet (``ok``): azimuth about s
    is linear in time for a rigid spin, so a linear interpolation between
    the two samples either side is exact to rounding."""
    from planck_bayes.model.geometry import spin_frame

    e_n, e_t = spin_frame(spin_axis)
    az = np.arctan2(los @ e_t, los @ e_n)
    az_p = np.arctan2(planet @ e_t, planet @ e_n)
    d = np.angle(np.exp(1j * (az - az_p)))
    i = np.flatnonzero(ok[:-1] & ok[1:] & (d[:-1] < 0) & (d[1:] >= 0))
    f = -d[i] / (d[i + 1] - d[i])
    step = np.angle(np.exp(1j * (phase_ob[i + 1] - phase_ob[i])))
    return np.mod(phase_ob[i] + f * step, 2 * np.pi)


def main(argv=None) -> int:
    args = _parse(argv)
    try:
        import litebird_sim as lbs
    except ImportError:
        print("litebird_judge: needs litebird_sim (pip install '.[interop]')", file=sys.stderr)
        return 2
    import astropy.units as u
    from astropy.time import Time

    from planck_bayes.mission import focalplane_io as fio
    from planck_bayes.config import Config, load_config
    from planck_bayes.model import quaternions as qt
    from planck_bayes.model.drift import calibration_at
    from planck_bayes.model.geometry import lonlat_to_vector, transit, vector_to_lonlat
    from planck_bayes.model.perturbations import report_spin_axis
    from planck_bayes.model.photometry import brightness_temperature, disc_beam_response
    from planck_bayes.simulation.simulator import _drift_model, prepare
    from planck_bayes.units import ARCSEC, DEG

    t_begin = time.perf_counter()
    cfg = load_config(args.config) if args.config else Config()
    if args.seed is not None:
        cfg = cfg.override(seed=args.seed)
    if cfg.noise.nutation_arcsec > 0 or cfg.noise.sigma_nu_arcsec > 0:
        print(f"litebird_judge: note: the configuration's noise.nutation_arcsec = "
              f"{cfg.noise.nutation_arcsec:g} and sigma_nu_arcsec = {cfg.noise.sigma_nu_arcsec:g} "
              "are not in these data (set both to 0 for the posterior's model to be the data's)",
              file=sys.stderr)
    prep = prepare(cfg)
    geo, truth = prep.geometry, prep.truth
    fp = geo.focal_plane
    if args.planet not in geo.planets:
        print(f"litebird_judge: planet {args.planet!r} not in the mission's {geo.planets}",
              file=sys.stderr)
        return 2
    ip = geo.planets.index(args.planet)
    cand = prep.candidates
    sel = cand["planet"] == ip
    if args.detectors:
        wanted = [fp.index(n) for n in args.detectors.split(",")]
        sel &= np.isin(cand["det"], wanted)
    rings = np.unique(cand["ring"][sel])
    if args.max_rings:
        rings = rings[:args.max_rings]
    if not len(rings):
        print("litebird_judge: no ring with a transit of the detectors", file=sys.stderr)
        return 2
    out = args.output_dir
    (out / "tod").mkdir(parents=True, exist_ok=True)
    if args.config:
        shutil.copyfile(args.config, out / "mission.toml")

    spin = 2 * np.pi * cfg.noise.spin_rpm / 60.0  # [rad/s]
    psi_ref, d_alpha, rho = calibration_at(truth.calibration, truth.drift, _drift_model(geo),
                                           geo.days, geo.clock)
    true_x, true_y = fp.x + truth.dx, fp.y + truth.dy
    q_true = fio.to_quaternions(type(fp)(**{**_fields(fp), "x": true_x, "y": true_y}), frame="litebird")
    q_nominal = fio.to_quaternions(fp, frame="litebird")
    nominal = lbs.InstrumentInfo(name="nominal", spin_boresight_angle_rad=geo.boresight)
    ss = np.random.SeedSequence(cfg.seed)
    ring_seeds = ss.spawn(len(rings) + 2)
    phase_rng = np.random.default_rng(ring_seeds[-2])
    # the star tracker: reported minus true axis, (dlon cos lat, dlat), per ring
    tracker = np.random.default_rng(ring_seeds[-1]).standard_normal((len(rings), 2))
    tracker *= 0.0 if args.no_star_tracker else cfg.noise.star_tracker_arcsec * ARCSEC
    reported = lonlat_to_vector(*report_spin_axis(*vector_to_lonlat(geo.spin_axis[rings]), tracker))
    t_b_table = cfg.brightness_table()
    record = {"config_seed": cfg.seed, "time_scale": "tdb", "planet": args.planet,
              "calibration_arcsec": truth.calibration.as_arcsec(),
              "offsets_arcsec": truth.offsets_arcsec(),
              "noise": None if args.no_noise else {"model": "litebird_sim one_over_f (toast)",
                                                   "fknee_mhz": args.fknee_mhz, "alpha": args.alpha,
                                                   "fmin_hz": args.fmin_hz},
              "rings": [], "transits": []}
    worst = 0.0
    n_files = 0
    for k_ring, ring in enumerate(rings):
        dets = np.unique(cand["det"][sel & (cand["ring"] == ring)])
        s = geo.spin_axis[ring]
        s_reported = reported[k_ring]
        planet = geo.planet_vectors[ip, ring]
        radius = geo.planet_radius[ip, ring]
        mid = Time(geo.jd_tdb[ring], format="jd", scale="tdb")
        start = mid - args.minutes / 2.0 * u.min
        start.precision = 9
        start.format = "isot"
        phase0 = float(phase_rng.uniform(0.0, 2 * np.pi))
        span_s = args.minutes * 60.0
        t_q = np.arange(int(np.ceil(span_s / SPIN_STEP_S)) + 2) * SPIN_STEP_S
        spin2ecl, spin2ecl_reported = (lbs.RotQuaternion(
            qt.multiply(qt.spin_frame_rotation(axis), qt.rotation_z(phase0 + spin * t_q)),
            start_time=start, sampling_rate_hz=1.0 / SPIN_STEP_S) for axis in (s, s_reported))
        true_instrument = lbs.InstrumentInfo(
            name="true", spin_rotangle_rad=-float(psi_ref[ring]),
            spin_boresight_angle_rad=geo.boresight + float(d_alpha[ring]),
            boresight_rotangle_rad=float(rho[ring]))
        det_rngs = [np.random.default_rng(c) for c in ring_seeds[k_ring].spawn(len(dets))]
        files = []
        for rate in np.unique(fp.f_samp_hz[dets]):
            group = dets[fp.f_samp_hz[dets] == rate]
            n = int(round(span_s * rate))

            def detectors(quats):
                return [asdict(lbs.DetectorInfo(
                    name=str(fp.names[d]), sampling_rate_hz=float(rate), quat=quats[d],
                    bandcenter_ghz=float(fp.channel_ghz[d]), bandwidth_ghz=0.2 * float(fp.channel_ghz[d]),
                    net_ukrts=float(fp.net_k_sqrt_s[d]) * 1e6, fknee_mhz=args.fknee_mhz,
                    fmin_hz=args.fmin_hz, alpha=args.alpha, fwhm_arcmin=float(fp.fwhm[d] / DEG * 60)))
                    for d in group]

            true_obs = lbs.Observation(detectors=detectors(q_true), n_samples_global=n,
                                       start_time_global=start, sampling_rate_hz=float(rate))
            true_obs.prepare_pointings(true_instrument, spin2ecl)
            phase_ob = phase0 + spin * np.arange(n) / rate
            for j, d in enumerate(group):
                los = _lines_of_sight(true_obs.get_pointings(j)[0])
                dist = np.arccos(np.clip(los @ planet, -1.0, 1.0))
                sigma = float(fp.sigma_beam[d])
                near = dist < radius + 6.0 * sigma
                t_b = brightness_temperature(args.planet, fp.channel_ghz[d], t_b_table)
                signal = np.zeros(n)
                signal[near] = disc_beam_response(dist[near], radius, sigma, t_b)
                true_obs.tod[j] = signal.astype(true_obs.tod.dtype)
                predicted, eta = transit(s, planet, true_x[d], true_y[d],
                                         boresight=geo.boresight + d_alpha[ring],
                                         psi_ref=psi_ref[ring], roll=rho[ring])
                seen = _meridian_phases(los, planet, s, phase_ob, near)
                diff = np.angle(np.exp(1j * (seen - float(predicted)))) / ARCSEC
                if diff.size:
                    worst = max(worst, float(np.max(np.abs(diff))))
                record["transits"].append({
                    "ring": int(ring), "detector": str(fp.names[d]),
                    "phase_deg": float(predicted) / DEG, "eta_arcsec": float(eta) / ARCSEC,
                    "crossings": int(diff.size),
                    "litebird_minus_transit_arcsec": float(np.max(np.abs(diff))) if diff.size else None})
            if not args.no_noise:
                lbs.add_noise_to_observations(true_obs, "one_over_f",
                                              dets_random=[det_rngs[int(np.flatnonzero(dets == d)[0])]
                                                           for d in group])
            # the file: the reconstructed attitude (nominal instrument and
            # detector quaternions), the true instrument's samples
            written = lbs.Observation(detectors=detectors(q_nominal), n_samples_global=n,
                                      start_time_global=start, sampling_rate_hz=float(rate))
            written.prepare_pointings(nominal, spin2ecl_reported)
            written.tod[:] = true_obs.tod
            (path,) = lbs.write_list_of_observations(
                written, out / "tod", file_name_mask=f"ring{int(ring):05d}_{rate:g}hz.h5")
            files.append(path.name)
            n_files += 1
        record["rings"].append({
            "ring": int(ring), "jd_tdb_mid": float(geo.jd_tdb[ring]), "start_tdb": start.isot,
            "spin_axis": [float(v) for v in s], "spin_axis_reported": [float(v) for v in s_reported],
            "star_tracker_arcsec": [float(v) / ARCSEC for v in tracker[k_ring]],
            "phase0_deg": phase0 / DEG,
            "psi_ref_arcsec": float(psi_ref[ring]) / ARCSEC,
            "d_alpha_arcsec": float(d_alpha[ring]) / ARCSEC, "rho_arcsec": float(rho[ring]) / ARCSEC,
            "detectors": [str(fp.names[d]) for d in dets], "files": files})
    record["max_litebird_minus_transit_arcsec"] = worst
    (out / "truth.json").write_text(json.dumps(record, indent=1) + "\n", encoding="utf-8")
    print(f"litebird_judge: {len(rings)} rings, {len(record['transits'])} (ring, detector) transits, "
          f"{n_files} files in {out / 'tod'}; litebird_sim's meridian crossings minus "
          f"geometry.transit: {worst:.3g} arcsec at most; {time.perf_counter() - t_begin:.1f} s")
    if not worst < 1e-3:
        print("litebird_judge: litebird_sim's pointing and the package's transit disagree",
              file=sys.stderr)
        return 1
    return 0


def _fields(fp):
    """The FocalPlane's constructor arguments (to build the true one)."""
    return {name: getattr(fp, name) for name in
            ("names", "instrument", "channel_ghz", "x", "y", "fwhm", "net_k_sqrt_s", "ellipticity",
             "f_samp_hz", "psi_ell", "psi_uv", "tau_bol")}


if __name__ == "__main__":
    sys.exit(main())
