"""How far is astropy's 'builtin' ephemeris from JPL DE421?

For each planet, at daily epochs over 2008-2010 (TDB), compute the
astrometric direction (light-time corrected, no aberration) of the planet
from the Earth-Moon barycentre twice with astropy's
``get_body_barycentric``: once with ``ephemeris='builtin'`` (ERFA's epv00
/ plan94 series) and once with the DE421 kernel shipped by skyfield-data,
and print the angular separation (median, 95th percentile, max) in arcsec.
As a sanity check it also prints the largest separation between astropy's
DE421 result and planck_bayes.mission.ephemeris (observer at the EMB, no
aberration), which should be well below a milliarcsecond.

Run from the repository root::

    python benchmarks/ephemeris_builtin_vs_de421.py
"""

from __future__ import annotations

import numpy as np
import astropy.units as u
from astropy.coordinates import get_body_barycentric
from astropy.time import Time

try:
    from planck_bayes.mission import ephemeris as eph
except ImportError:  # run from a checkout without installing the package
    import os
    import sys

    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    from planck_bayes.mission import ephemeris as eph
C_KM_S = eph.C_KM_S


def astrometric_from_emb(body, t, ephemeris, n_iter=4):
    """ICRS unit vectors (n, 3) of `body` from the EMB, light-time corrected."""
    emb = get_body_barycentric("earth-moon-barycenter", t, ephemeris=ephemeris)
    o = emb.xyz.to_value(u.km).T
    tau = np.zeros(len(t))
    for _ in range(n_iter):
        p = get_body_barycentric(body, t - tau * u.s, ephemeris=ephemeris)
        rho = p.xyz.to_value(u.km).T - o
        tau = np.linalg.norm(rho, axis=1) / C_KM_S
    return rho / np.linalg.norm(rho, axis=1, keepdims=True)


def sep_arcsec(a, b):
    return np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b), axis=1),
                                 np.sum(a * b, axis=1))) * 3600.0


def main():
    t = Time("2008-01-01", scale="tdb") + np.arange(0, 3 * 365 + 1, 1.0) * u.day
    path = eph.de421_path()
    emb_observer = eph.L2Observer(distance_km=0.0)
    # planck_bayes returns ecliptic vectors; rotate astropy's ICRS ones alike.
    m = eph._ecliptic_matrix()
    print(f"{len(t)} daily epochs, {t[0].iso[:10]} .. {t[-1].iso[:10]} TDB; "
          "astrometric directions from the Earth-Moon barycentre")
    print(f"{'planet':8s} {'builtin-DE421 median':>21s} {'95%':>8s} {'max':>8s}"
          f" {'planck_bayes - astropy(DE421) max':>33s}")
    for planet in eph.PLANETS:
        de = astrometric_from_emb(planet, t, path) @ m.T
        bi = astrometric_from_emb(planet, t, "builtin") @ m.T
        ours, _ = eph.apparent_vectors(planet, eph.to_jd_tdb(t),
                                       aberration=False, observer=emb_observer)
        s = sep_arcsec(bi, de)
        s_ours = sep_arcsec(ours[0], de)
        print(f"{planet:8s} {np.median(s):18.2f} as {np.percentile(s, 95):8.2f}"
              f" {s.max():8.2f} {s_ours.max() * 1e6:29.1e} uas")


if __name__ == "__main__":
    main()
