"""How far the paper's approximate equations are from the exact model.

For every detector of the default focal plane this compares
:func:`planck_bayes.model.geometry.transit` (exact, on the sphere) with the
paper's equations as implemented in :mod:`planck_bayes.model.geometry`:

(a) phase: exact observed phase vs ``paper_expected_phase`` (eq. 3, the
    scan offset entering as a flat phase offset ``x``);
(b) ordinate: exact ``eta`` vs ``paper_ordinate`` (eqs. 5-6,
    ``alpha_d = alpha_FRP + y``);
(c) roll: the exact change of phase caused by a roll ``rho`` vs eq. (4)'s
    ``-y rho``, and the exact change of ordinate vs the linear ``x rho``
    implied by eq. (6) with the rotated ``y``
    (``y(rho) = -x sin rho + y cos rho``);
(d) boresight: how the differences (a) and (b) change when the boresight
    angle moves (eq. 3 has no boresight in it; the exact phase does);
(e) the change of the differences over a mission with the package's default
    calibration drifts, and what the per-detector constants do to psi_ref,
    rho and alpha_FRP if they are not absorbed by detector offsets.

Rings: spin axes at ecliptic latitudes -10 ... +10 deg (the sinusoidal
law's range) and a few longitudes; the planet is put at a given phase psi_p
about the spin axis and at ordinate eta = 0 (on the detector's scan circle)
or eta = +-1 FWHM (the range of ordinates inside a transit). The part of
each difference that is the same on every ring is a per-detector constant:
a fit that uses the paper's equations absorbs it into the detector's
offsets. The part that changes from ring to ring (max - min over the grid)
cannot be absorbed.

Phase differences are in arcsec *of phase* (multiply by sin(alpha_d),
about 0.996, for arcsec on the sky); ordinates in arcsec on the sky.

Run from the repository root::

    python benchmarks/paper_vs_exact.py            # channel tables
    python benchmarks/paper_vs_exact.py --detectors  # also one line per detector
"""

from __future__ import annotations

import argparse

import numpy as np

try:
    from planck_bayes.model import geometry as geo
except ImportError:  # run from a checkout without installing the package
    import os
    import sys

    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    from planck_bayes.model import geometry as geo
from planck_bayes.mission.focalplane import default_focal_plane
from planck_bayes.units import ARCMIN, ARCSEC, DEG

BORESIGHT = geo.NOMINAL_BORESIGHT
SPIN_LAT_DEG = (-10.0, -5.0, 0.0, 5.0, 10.0)
SPIN_LON_DEG = (0.0, 117.0, 243.0)
PLANET_PHASE_DEG = (5.0, 90.0, 160.0, 270.0, 330.0)
ETA_IN_FWHM = (-1.0, 0.0, 1.0)
ROLLS = (60.0 * ARCSEC, 10.0 * ARCMIN)
BORESIGHT_SHIFT = 60.0 * ARCSEC
# rho0, rho1, alpha_FRP0, alpha_FRP1 [arcsec]: the default truth of planck_bayes.config
DRIFTS_ARCSEC = (60.0, 30.0, 20.0, -10.0)


def wrap(a):
    """Angles to (-pi, pi]."""
    return np.pi - np.mod(np.pi - np.asarray(a), 2.0 * np.pi)


def ring_grid():
    """Spin axes (lon, lat) [rad] and planet phases [rad] of the test rings."""
    lon, lat, psi = np.meshgrid(np.radians(SPIN_LON_DEG), np.radians(SPIN_LAT_DEG),
                                np.radians(PLANET_PHASE_DEG), indexing="ij")
    return lon.ravel(), lat.ravel(), psi.ravel()


def planet_at(spin_lon, spin_lat, psi_p, alpha_p):
    """Planet vector at phase ``psi_p`` and distance ``alpha_p`` from the spin axis."""
    s = geo.lonlat_to_vector(spin_lon, spin_lat)
    e_n, e_t = geo.spin_frame(s)
    ca, sa = np.cos(alpha_p)[..., None], np.sin(alpha_p)[..., None]
    q = ca * s + sa * (np.cos(psi_p)[..., None] * e_n + np.sin(psi_p)[..., None] * e_t)
    return s, q


def transit_grid(x, y, x_scan, y_scan, fwhm, boresight):
    """Planets on the scan circle of detectors at (x_scan, y_scan), at
    ``ETA_IN_FWHM`` beams from it, over :func:`ring_grid`'s spin axes and
    phases: spin axes, planets, the detectors' (x, y) and the spin axes'
    longitude and latitude, each shaped (detectors, rings, ordinates)."""
    lon, lat, psi = ring_grid()
    eta_off = np.asarray(ETA_IN_FWHM)
    alpha_d, _ = geo.detector_in_spin_frame(x_scan, y_scan, boresight)
    alpha_p = (alpha_d[:, None, None] + fwhm[:, None, None] * eta_off[None, None, :]
               + 0.0 * lon[None, :, None])
    shape = alpha_p.shape
    grid = [np.broadcast_to(v[None, :, None], shape) for v in (lon, lat, psi)]
    s, q = planet_at(*grid, alpha_p)
    X = np.broadcast_to(x[:, None, None], shape)
    Y = np.broadcast_to(y[:, None, None], shape)
    return s, q, X, Y, grid[0], grid[1]


def differences(x, y, fwhm, *, roll=0.0, boresight=BORESIGHT):
    """Exact minus paper, phase and ordinate, on every test ring.

    Parameters
    ----------
    x, y, fwhm : ndarray, shape (n_det,) [rad]

    Returns
    -------
    d_phase, d_eta : ndarray, shape (n_det, n_rings) [rad]
        Wrapped phase difference and ordinate difference; the ring axis
        runs over spin axes, planet phases and ordinates.
    """
    xr, yr = geo.roll_offsets(x, y, roll)
    s, q, X, Y, LON, LAT = transit_grid(x, y, xr, yr, fwhm, boresight)
    phase_e, eta_e = geo.transit(s, q, X, Y, boresight=boresight, roll=roll)
    p_lon, p_lat = geo.vector_to_lonlat(q)
    XR = np.broadcast_to(xr[:, None, None], X.shape)
    YR = np.broadcast_to(yr[:, None, None], X.shape)
    phase_p = geo.paper_expected_phase(LON, LAT, p_lon, p_lat, XR)
    eta_p = geo.paper_ordinate(LON, LAT, p_lon, p_lat, boresight, YR)
    n = X.shape[0]
    return wrap(phase_e - phase_p).reshape(n, -1), (eta_e - eta_p).reshape(n, -1)


def brute_force_check(x, y, fwhm, *, roll=ROLLS[1]):
    """Largest disagreement of transit() with a brute-force crossing search.

    For each test ring the FRP phase at which the detector (built by
    :func:`planck_bayes.model.geometry.detector_direction`) crosses the planet's
    meridian is found by bisection on ``q . (s x d(psi))``, starting from a
    bracket of +-0.2 rad around the paper's phase, and the angular distance
    of the planet from the detector at that phase is compared with |eta|.

    Returns
    -------
    d_phase, d_eta : float [rad]
    """
    lon, lat, psi = ring_grid()
    X, LON = np.meshgrid(x, lon, indexing="ij")
    Y, LAT = np.meshgrid(y, lat, indexing="ij")
    F, PSI = np.meshgrid(fwhm, psi, indexing="ij")
    xr, yr = geo.roll_offsets(X, Y, roll)
    alpha_d, _ = geo.detector_in_spin_frame(xr, yr, BORESIGHT)
    s, q = planet_at(LON, LAT, PSI, alpha_d + 0.5 * F)
    phase, eta = geo.transit(s, q, X, Y, boresight=BORESIGHT, roll=roll)
    p_lon, p_lat = geo.vector_to_lonlat(q)
    guess = geo.paper_expected_phase(LON, LAT, p_lon, p_lat, xr)
    lo, hi = guess - 0.2, guess + 0.2

    def g(ph):
        d = geo.detector_direction(s, X, Y, boresight=BORESIGHT, roll=roll, frp_phase=ph)
        return np.sum(q * np.cross(s, d), axis=-1), d

    for _ in range(80):
        mid = 0.5 * (lo + hi)
        gm, _ = g(mid)
        ahead = gm > 0  # planet still ahead of the detector: crossing later
        lo = np.where(ahead, mid, lo)
        hi = np.where(ahead, hi, mid)
    mid = 0.5 * (lo + hi)
    _, d = g(mid)
    dist = np.arctan2(np.linalg.norm(np.cross(d, q), axis=-1), np.sum(d * q, axis=-1))
    return (np.abs(wrap(mid - phase)).max(), np.abs(dist - np.abs(eta)).max())


def spread(a):
    """max - min along the ring axis."""
    return a.max(axis=1) - a.min(axis=1)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--detectors", action="store_true", help="also print one line per detector")
    args = ap.parse_args(argv)

    fp = default_focal_plane()
    x, y, fwhm = np.asarray(fp.x), np.asarray(fp.y), np.asarray(fp.fwhm)
    ch = np.asarray(fp.channel_ghz)
    names = np.asarray(fp.names)
    n_rings = len(ring_grid()[0]) * len(ETA_IN_FWHM)

    # (a), (b): no roll, nominal boresight
    dpsi, deta = differences(x, y, fwhm)
    const_psi = np.median(dpsi, axis=1)
    const_eta = np.median(deta, axis=1)
    var_psi, var_eta = spread(dpsi), spread(deta)

    # (c): roll terms, exact change vs eq. (4) and the linear term of eq. (6)
    roll = {}
    for rho in ROLLS:
        ph, et = roll_change(x, y, fwhm, rho)
        err_psi = ph - (-y * rho)[:, None]
        err_eta = et - (x * rho)[:, None]
        err_eta6 = et - (-(geo.roll_offsets(x, y, rho)[1] - y))[:, None]
        roll[rho] = (err_psi, err_eta, err_eta6)

    # (d): boresight shifted: change of the exact-minus-paper differences
    dpsi_b, deta_b = differences(x, y, fwhm, boresight=BORESIGHT + BORESIGHT_SHIFT)
    bs_psi = np.median(dpsi_b, axis=1) - const_psi
    bs_eta = np.median(deta_b, axis=1) - const_eta

    a = 1.0 / ARCSEC
    print("Exact model (planck_bayes.model.geometry.transit) minus the paper's equations")
    print(f"default focal plane, {len(fp)} detectors; boresight {BORESIGHT / DEG:.1f} deg; "
          f"{n_rings} test rings per detector:")
    print(f"  spin axis lon {SPIN_LON_DEG} deg x lat {SPIN_LAT_DEG} deg,")
    print(f"  planet phase {PLANET_PHASE_DEG} deg x ordinate {ETA_IN_FWHM} FWHM")
    print("phase in arcsec of phase (x sin(alpha_d) ~ 0.996 for sky), ordinate in arcsec on the sky;")
    print("max|.| = largest |exact - paper| over a channel's detectors and the test rings; "
          "vary = largest")
    print("max - min over the test rings of one detector: what a detector offset cannot absorb")
    print()
    print("Table 1. Phase (eq. 3) and ordinate (eqs. 5-6), no roll")
    hdr = (f"{'channel':>7} {'n':>3} {'max|x|':>7} {'max|y|':>7} | {'max|dpsi|':>10} "
           f"{'vary dpsi':>10} | {'max|deta|':>10} {'vary deta':>10}")
    units = (f"{'[GHz]':>7} {'':>3} {'[deg]':>7} {'[deg]':>7} | {'[arcsec]':>10} "
             f"{'[arcsec]':>10} | {'[arcsec]':>10} {'[arcsec]':>10}")
    print(hdr)
    print(units)
    print("-" * len(hdr))
    for c in sorted(set(ch.tolist())):
        m = ch == c
        print(f"{c:>7d} {m.sum():>3d} {np.abs(x[m]).max() / DEG:>7.2f} {np.abs(y[m]).max() / DEG:>7.2f} | "
              f"{np.abs(dpsi[m]).max() * a:>10.3f} {var_psi[m].max() * a:>10.1e} | "
              f"{np.abs(deta[m]).max() * a:>10.3f} {var_eta[m].max() * a:>10.1e}")
    print()
    print("Table 2. Terms that change when the calibration changes, exact minus paper")
    hdr2 = (f"{'channel':>7} | {'roll rho = 60 arcsec':^21} | {'roll rho = 10 arcmin':^21} | "
            f"{'boresight +60 arcsec':^21}")
    print(hdr2)
    print(f"{'[GHz]':>7} | " + " | ".join(f"{'dpsi':>9}  {'deta':>9}" for _ in range(3)))
    print(f"{'':>7} | " + " | ".join(f"{'[arcsec]':>9}  {'[arcsec]':>9}" for _ in range(3)))
    print("-" * len(hdr2))
    for c in sorted(set(ch.tolist())):
        m = ch == c
        vals = []
        for rho in ROLLS:
            e_psi, e_eta, _ = roll[rho]
            vals += [np.abs(e_psi[m]).max(), np.abs(e_eta[m]).max()]
        vals += [np.abs(bs_psi[m]).max(), np.abs(bs_eta[m]).max()]
        v = [f"{t * a:>9.4f}" for t in vals]
        print(f"{c:>7d} | {v[0]}  {v[1]} | {v[2]}  {v[3]} | {v[4]}  {v[5]}")
    print("  roll (max |.| over the channel's detectors): dpsi = exact phase change - (-y rho) "
          "[eq. 4];")
    print("    deta = exact ordinate change - x rho [eq. 6, linear in rho]")
    e6 = max(np.abs(roll[rho][2]).max() for rho in ROLLS)
    print(f"    (deta against eq. 6 with the exactly rotated y instead of x rho: max "
          f"{e6 * a:.4f} arcsec)")
    print("  boresight: change of the per-detector constants of Table 1 when alpha_FRP "
          "moves by +60 arcsec")
    for rho in ROLLS:
        e_psi, e_eta, _ = roll[rho]
        print(f"  spread over the test rings of the roll errors at rho = {rho / ARCSEC:.0f} arcsec: "
              f"dpsi {spread(e_psi).max() * a:.1e} arcsec, deta {spread(e_eta).max() * a:.1e} arcsec")

    # Table 3: start vs end of a mission with drifting calibration
    print()
    r0, r1, b0, b1 = (v * ARCSEC for v in DRIFTS_ARCSEC)
    print("Table 3. Not absorbable by constant offsets: change of (exact - paper eqs. 3, 5-6 with "
          "the exactly")
    print(f"rolled x, y) from the start (t = -1/2) to the end (t = +1/2) of a mission with "
          f"rho = {DRIFTS_ARCSEC[0]:g} + {DRIFTS_ARCSEC[1]:g} t arcsec,")
    print(f"alpha_FRP offset = {DRIFTS_ARCSEC[2]:g} {'-' if DRIFTS_ARCSEC[3] < 0 else '+'} {abs(DRIFTS_ARCSEC[3]):g} t arcsec "
          "(the package's default truth, eq. 1)")
    ends = []
    for t in (-0.5, 0.5):
        dp_t, de_t = differences(x, y, fwhm, roll=r0 + r1 * t,
                                       boresight=BORESIGHT + b0 + b1 * t)
        ends.append((np.median(dp_t, axis=1), np.median(de_t, axis=1)))
    mv_psi = ends[1][0] - ends[0][0]
    mv_eta = ends[1][1] - ends[0][1]
    hdr3 = f"{'channel':>7} | {'max|change dpsi|':>17} | {'max|change deta|':>17}"
    print(hdr3)
    print(f"{'[GHz]':>7} | {'[arcsec]':>17} | {'[arcsec]':>17}")
    print("-" * len(hdr3))
    for c in sorted(set(ch.tolist())):
        m = ch == c
        print(f"{c:>7d} | {np.abs(mv_psi[m]).max() * a:>17.4f} | {np.abs(mv_eta[m]).max() * a:>17.4f}")

    print()
    print("If the constants of Table 1 are not (yet) absorbed by detector offsets, i.e. the nominal")
    print("layout is assumed while psi_ref, rho and alpha_FRP are fitted with the paper's equations")
    print("(the paper's order), they go into the calibration parameters. Unweighted least squares,")
    print("one transit per detector:")
    for label, m in (("top four (217-857 GHz)", np.isin(ch, (217, 353, 545, 857))),
                     ("all 74 detectors", np.ones(len(ch), bool))):
        A = np.stack([np.ones(m.sum()), -y[m]], axis=1)
        (p_ref, p_rho), *_ = np.linalg.lstsq(A, const_psi[m], rcond=None)
        print(f"  {label:<22}: psi_ref {p_ref * a:+.3f} arcsec, rho {p_rho * a:+.1f} arcsec "
              f"(eq. 4), alpha_FRP {-np.mean(const_eta[m]) * a:+.3f} arcsec (mean of -deta)")

    i = int(np.argmax(np.abs(const_psi)))
    j = int(np.argmax(np.abs(const_eta)))
    r2 = ROLLS[1]
    k = int(np.argmax(np.abs(roll[r2][0]).max(axis=1)))
    kk = int(np.argmax(np.abs(roll[r2][1]).max(axis=1)))
    print()
    print("Worst detectors")
    for label, idx, val in (("phase", i, const_psi[i]), ("ordinate", j, const_eta[j]),
                            ("roll 10 arcmin, phase", k, roll[r2][0][k, 0]),
                            ("roll 10 arcmin, ordinate", kk, roll[r2][1][kk, 0])):
        print(f"  {label:<24} {names[idx]:<8} ({ch[idx]} GHz, x = {x[idx] / DEG:+.3f} deg, "
              f"y = {y[idx] / DEG:+.3f} deg): exact - paper {val * a:+.3f} arcsec")
    print(f"  largest ring-to-ring spread, any detector: phase {var_psi.max() * a:.1e} arcsec, "
          f"ordinate {var_eta.max() * a:.1e} arcsec")
    print()

    # sanity check against the small-offset formulas
    xs = np.array([3.0 * DEG, 0.0])
    ys = np.array([0.0, 3.0 * DEG])
    dp, de = differences(xs, ys, np.array([5.0, 5.0]) * ARCMIN)
    sa, ca = np.sin(BORESIGHT), np.cos(BORESIGHT)
    print("Check (x = 3 deg, y = 0): exact - paper phase "
          f"{np.median(dp[0]) * a:+.2f} arcsec, -x (1/sin 85 - 1) = {-xs[0] * (1 / sa - 1) * a:+.2f}; "
          f"ordinate {np.median(de[0]) * a:+.2f} arcsec, -x^2 cot(85)/2 = {-xs[0] ** 2 * ca / sa / 2 * a:+.2f}")
    print("Check (x = 0, y = 3 deg): exact - paper phase "
          f"{np.median(dp[1]) * a:+.2e} arcsec, ordinate {np.median(de[1]) * a:+.3f} arcsec")

    bf_psi, bf_eta = brute_force_check(x, y, fwhm)
    print(f"Check of transit() against a brute-force crossing search (roll 10 arcmin, every "
          f"detector, eta = FWHM/2): phase {bf_psi * a:.1e} arcsec, |eta| {bf_eta * a:.1e} arcsec")

    if args.detectors:
        print()
        print(f"{'detector':<8} {'ch':>4} {'x':>8} {'y':>8} {'dpsi':>9} {'deta':>9} "
              f"{'roll10am dpsi':>14} {'roll10am deta':>14}  (roll 10 arcmin; exact - paper)")
        print(f"{'':<8} {'[GHz]':>4} {'[deg]':>8} {'[deg]':>8} {'[arcsec]':>9} {'[arcsec]':>9} "
              f"{'[arcsec]':>14} {'[arcsec]':>14}")
        for n in range(len(fp)):
            print(f"{names[n]:<8} {ch[n]:>4d} {x[n] / DEG:>8.3f} {y[n] / DEG:>8.3f} "
                  f"{const_psi[n] * a:>9.3f} {const_eta[n] * a:>9.3f} "
                  f"{np.median(roll[r2][0][n]) * a:>14.4f} {np.median(roll[r2][1][n]) * a:>14.4f}")


def roll_change(x, y, fwhm, rho):
    """Exact change of phase and ordinate when the focal plane rolls by ``rho``.

    The planet and spin axis are the same with and without the roll (the
    planet on the unrolled detector's scan circle, at ``ETA_IN_FWHM``).

    Returns
    -------
    d_phase, d_eta : ndarray, shape (n_det, n_rings) [rad]
    """
    s, q, X, Y, _, _ = transit_grid(x, y, x, y, fwhm, BORESIGHT)
    ph0, et0 = geo.transit(s, q, X, Y, boresight=BORESIGHT)
    ph1, et1 = geo.transit(s, q, X, Y, boresight=BORESIGHT, roll=rho)
    n = X.shape[0]
    return wrap(ph1 - ph0).reshape(n, -1), (et1 - et0).reshape(n, -1)


if __name__ == "__main__":
    main()
