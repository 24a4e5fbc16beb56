"""How far each beam effect moves the detections, in units of their errors.

    python benchmarks/beam_effects.py [--rings 1500] [--start 2008-09-15]

On a short mission (default: 1500 rings from 2008-09-15, the first
Jupiter transit), for every (ring, detector, planet) detected by the
default simulation (SNR >= 30), the noise-free shift that each effect of
``[beams]`` alone gives to the phase and to the amplitude
(:func:`planck_bayes.model.beams.detection_response` against today's
circular :func:`~planck_bayes.model.photometry.disc_beam_response`),
divided by the detection's reported error (eq. 9 phase error, ring-noise
amplitude error). Printed per effect and instrument: count, rms and max
of |shift| / error. The effects' settings are those of
examples/realistic.toml's ``[beams]`` alone, on the default noise and a
linear drift (the file's pointing noise and drift are not applied: these
are the beams' shifts of docs/robustness.md's first table); "scatter" is
measured against the table's elliptical beams, the others against the
default.
"""

import argparse
import os
import sys

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import numpy as np  # noqa: E402

from planck_bayes.config import Config, load_config  # noqa: E402
from planck_bayes.model.beams import detection_response  # noqa: E402
from planck_bayes.model.geometry import transit  # noqa: E402
from planck_bayes.model.photometry import (  # noqa: E402
    brightness_temperature, disc_beam_response, phase_error, ring_noise)
from planck_bayes.simulation.simulator import prepare  # noqa: E402
from planck_bayes.simulation.truth import beam_stream, true_beams  # noqa: E402
from planck_bayes.units import ARCSEC, FWHM_TO_SIGMA  # noqa: E402

REALISTIC = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "examples",
                         "realistic.toml")


def _crossings(config):
    """Noise-free eta, radius, T_b, opening angle and errors of the detected candidates."""
    prep = prepare(config)
    geo, truth, cand = prep.geometry, prep.truth, prep.candidates
    fp = geo.focal_plane
    ring, det, ip = cand["ring"], cand["det"], cand["planet"]
    _, d_alpha, rho = truth.calibration.at(geo.clock.t(geo.days[ring]))
    x, y = fp.x[det] + truth.dx[det], fp.y[det] + truth.dy[det]
    _, eta = transit(geo.spin_axis[ring], geo.planet_vectors[ip, ring], x, y,
                     boresight=geo.boresight + d_alpha, roll=rho)
    t_b = np.empty(len(ring))
    for k, planet in enumerate(geo.planets):
        sel = ip == k
        t_b[sel] = brightness_temperature(planet, fp.channel_ghz[det[sel]], config.brightness_table())
    radius = geo.planet_radius[ip, ring]
    alpha_d = geo.boresight + d_alpha + y
    base = disc_beam_response(eta, radius, fp.sigma_beam[det], t_b)
    noise = config.noise
    sigma_a = ring_noise(fp.net_k_sqrt_s[det], fp.fwhm[det], alpha_d,
                         n_circles=noise.n_circles, spin_rpm=noise.spin_rpm)
    snr = base / sigma_a
    sigma_phase = phase_error(snr, fp.sigma_beam[det], sigma_nu=noise.sigma_nu_arcsec * ARCSEC,
                              coefficient=noise.phase_coefficient) / np.sin(alpha_d)
    keep = snr >= noise.snr_min
    out = dict(eta=eta, radius=radius, t_b=t_b, alpha_d=alpha_d, base=base, sigma_a=sigma_a,
               sigma_phase=sigma_phase, det=det, lfi=fp.instrument[det] == "LFI")
    return fp, {k: v[keep] for k, v in out.items()}


def _response(config, fp, c):
    """(dphase, amplitude) of the candidates with ``config.beams`` (noise-free)."""
    b = true_beams(config, fp, beam_stream(config.seed))
    d = c["det"]
    return detection_response(c["eta"], c["radius"], c["t_b"], sigma=b.fwhm[d] * FWHM_TO_SIGMA,
                              ellipticity=b.ellipticity[d], angle=b.angle[d], tau=b.tau_bol[d],
                              opening_angle=c["alpha_d"], spin_rpm=config.noise.spin_rpm,
                              a_sat=b.a_sat[d])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rings", type=int, default=1500)
    ap.add_argument("--start", default="2008-09-15")
    args = ap.parse_args(argv)
    short = dict(mission__n_rings=args.rings, mission__start=args.start)
    real = load_config(REALISTIC).beams
    plain = Config().override(**short)
    fp, c = _crossings(plain)

    def beams(**kw):
        return plain.override(**{f"beams__{k}": v for k, v in kw.items()})

    table_ell = beams(model="elliptical")
    effects = [
        ("elliptical (table)", table_ell, None),
        ("FWHM scatter 3 %", beams(fwhm_scatter_percent=real.fwhm_scatter_percent), None),
        ("ell+angle scatter", beams(model="elliptical", ellipticity_scatter=real.ellipticity_scatter,
                                    angle_scatter_deg=real.angle_scatter_deg), table_ell),
        ("time constants", beams(time_constants=True), None),
        ("nonlinearity 545/857", beams(saturation_k={str(k): v for k, v in real.saturation_k}), None),
        ("all (realistic.toml)", plain.override(**{f"beams__{k}": v for k, v in
                                                   load_config(REALISTIC).to_dict()["beams"].items()}),
         None),
    ]
    print(f"{len(c['eta'])} detections (default simulation, SNR >= 30), "
          f"{args.rings} rings from {args.start}\n")
    print("| effect | instrument | n | phase rms | phase max | phase rms [arcsec] "
          "| amplitude rms | amplitude max | amplitude rms [%] |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|")
    for name, config, against in effects:
        dphase, amp = _response(config, fp, c)
        if against is None:
            ref_phase, ref_amp = 0.0, c["base"]
        else:
            ref_phase, ref_amp = _response(against, fp, c)
        sp = (dphase - ref_phase) / c["sigma_phase"]
        sa = (amp - ref_amp) / c["sigma_a"]
        for inst, sel in (("LFI", c["lfi"]), ("HFI", ~c["lfi"])):
            if not sel.any():
                continue
            rms_p, max_p = np.sqrt(np.mean(sp[sel] ** 2)), np.max(np.abs(sp[sel]))
            rms_a, max_a = np.sqrt(np.mean(sa[sel] ** 2)), np.max(np.abs(sa[sel]))
            arcsec = np.sqrt(np.mean((dphase - ref_phase)[sel] ** 2)) / ARCSEC
            percent = 100 * np.sqrt(np.mean(((amp - ref_amp) / ref_amp)[sel] ** 2))
            print(f"| {name} | {inst} | {sel.sum()} | {rms_p:.3g} | {max_p:.3g} | {arcsec:.3g} | "
                  f"{rms_a:.3g} | {max_a:.3g} | {percent:.3g} |")
    print("\nshifts in units of the detection's reported error (phase: eq. 9 over sin alpha_d; "
          "amplitude: ring noise)")


if __name__ == "__main__":
    main()
