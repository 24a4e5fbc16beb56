"""The forward model of the pointing: where, and at which phase, a detector
crosses a planet.

This is the one geometry of the package. The simulator and the likelihood
both call :func:`transit`; the paper's approximate equations (3)-(6) and (8)
live at the bottom of this module under names that start with ``paper_``,
for the least-squares method and for measuring how far they are from the
exact model.

Conventions (written down once; see docs/geometry.md for a sketch)
-------------------------------------------------------------------
* Sky frame: J2000 mean ecliptic, unit vectors; the north ecliptic pole
  (NEP) is ``(0, 0, 1)``.
* Spin frame of a ring, built from the spin axis ``s``:
  ``e_n`` is the unit vector perpendicular to ``s`` towards the NEP and
  ``e_t = s x e_n``. For ``s`` at ecliptic (lon, lat),
  ``e_n = (-sin lat cos lon, -sin lat sin lon, cos lat)`` and
  ``e_t = (sin lon, -cos lon, 0)``.
* Phase ``psi``: the rotation angle of the satellite about ``s``, right
  handed, zero when the FRP lies on the great circle through ``s`` and the
  NEP, on the NEP side (the paper's reference point). The FRP at phase
  ``psi`` points to ``cos(a) s + sin(a) (cos(psi) e_n + sin(psi) e_t)``,
  with ``a`` the boresight angle (85 deg nominally).
* Focal-plane coordinates ``(x, y)`` of a detector about the FRP:
  ``x`` along the scan, positive in the direction in which the FRP moves
  (a detector with x > 0 leads: it sees a source before the FRP does);
  ``y`` across the scan, positive away from the spin axis (to first
  order the detector's opening angle is ``a + y``, the paper's eq. 6).
  They are azimuthal-equidistant coordinates: the detector points at
  ``cos(r) f + sin(r) (x u + y w) / r``, ``r = hypot(x, y)``, where ``f``
  is the FRP, ``u`` the scan direction and ``w`` the away-from-spin-axis
  direction at ``f``.
* Roll ``rho``: a rotation of the focal plane about the FRP,
  ``x' = x cos(rho) + y sin(rho)``, ``y' = -x sin(rho) + y cos(rho)``
  (positive roll turns the +y axis towards +x: a right-handed rotation
  about the FRP's line of sight, since ``w x u = f``). With this sign the
  paper's eqs. (4) and (8) hold as printed; eq. (3) then reads
  ``psi_e = ... - x_d`` (the paper's printed ``+ x_d`` corresponds to x
  measured against the scan; the paper does not define the sign).
* Observed phase of a detection: the on-board phase of the FRP at the
  moment the detector crosses the planet's meridian about ``s``, i.e. the
  geometric FRP phase plus the reference phase ``psi_ref``.
* Ordinate ``eta``: the planet's angular distance from the spin axis
  minus the detector's opening angle (eq. 5, exactly); ``|eta|`` is the
  closest approach of the detector's scan circle to the planet.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from planck_bayes.units import ARCSEC, DEG

__all__ = [
    "NOMINAL_BORESIGHT",
    "CalibrationParameters",
    "spin_frame",
    "lonlat_to_vector",
    "vector_to_lonlat",
    "roll_offsets",
    "detector_in_spin_frame",
    "detector_expansion",
    "transit",
    "detector_direction",
    "rotate_small",
    "paper_expected_phase",
    "paper_phase_difference",
    "paper_opening_angle",
    "paper_ordinate",
    "paper_nominal_offsets",
]

NOMINAL_BORESIGHT = 85.0 * DEG
"""Nominal angle between the spin axis and the FRP [rad]."""

TWO_PI = 2.0 * np.pi


@dataclass(frozen=True)
class CalibrationParameters:
    """Offsets and drifts of the geometric-calibration parameters [rad].

    Each parameter ``gamma`` in {psi_ref, alpha_frp, rho} follows eq. (1):
    ``gamma(t) = gamma0 + gamma1 * t`` with ``t`` the mission time of
    :class:`~planck_bayes.model.clock.MissionClock` (the ring's epoch
    scaled to the mission's first and last; the paper's
    ``(ring - ring_max / 2) / ring_max`` with equal rings). ``alpha_frp`` is the offset
    of the boresight angle from its nominal value, not the angle itself.
    """

    psi_ref0: float = 0.0
    psi_ref1: float = 0.0
    alpha_frp0: float = 0.0
    alpha_frp1: float = 0.0
    rho0: float = 0.0
    rho1: float = 0.0

    NAMES = ("psi_ref0", "psi_ref1", "alpha_frp0", "alpha_frp1", "rho0", "rho1")

    @classmethod
    def from_arcsec(cls, **values_arcsec: float) -> "CalibrationParameters":
        """Build from values in arcsec, keyed ``psi_ref0_arcsec`` or ``psi_ref0``."""
        kwargs = {}
        for key, value in values_arcsec.items():
            name = key.removesuffix("_arcsec")
            if name not in cls.NAMES:
                raise TypeError(f"unknown calibration parameter {key!r}")
            kwargs[name] = float(value) * ARCSEC
        return cls(**kwargs)

    @classmethod
    def from_vector(cls, theta) -> "CalibrationParameters":
        """Build from a length-6 vector in :attr:`NAMES` order [rad]."""
        theta = np.asarray(theta, dtype=float)
        return cls(*(float(v) for v in theta))

    def as_vector(self) -> np.ndarray:
        """The six values in :attr:`NAMES` order [rad], shape (6,)."""
        return np.array([getattr(self, f.name) for f in fields(self)])

    def as_arcsec(self) -> dict[str, float]:
        """The six values keyed ``<name>_arcsec`` [arcsec]."""
        return {f"{f.name}_arcsec": getattr(self, f.name) / ARCSEC for f in fields(self)}

    def at(self, t):
        """Instantaneous (psi_ref, d_alpha_frp, rho) at mission times ``t``.

        Parameters
        ----------
        t : array_like, shape (...)
            Mission time of eq. (1), from
            :meth:`~planck_bayes.model.clock.MissionClock.t`.

        Returns
        -------
        psi_ref, d_alpha, rho : ndarray, shape (...) [rad]
        """
        t = np.asarray(t, dtype=float)
        return (
            self.psi_ref0 + self.psi_ref1 * t,
            self.alpha_frp0 + self.alpha_frp1 * t,
            self.rho0 + self.rho1 * t,
        )


def lonlat_to_vector(lon, lat):
    """Unit vectors from longitude and latitude [rad]; shape (..., 3)."""
    lon = np.asarray(lon, dtype=float)
    lat = np.asarray(lat, dtype=float)
    cl = np.cos(lat)
    return np.stack([cl * np.cos(lon), cl * np.sin(lon), np.sin(lat)], axis=-1)


def vector_to_lonlat(v):
    """Longitude in [0, 2 pi) and latitude [rad] of vectors, shape (..., 3)."""
    v = np.asarray(v, dtype=float)
    lon = np.mod(np.arctan2(v[..., 1], v[..., 0]), TWO_PI)
    lat = np.arctan2(v[..., 2], np.hypot(v[..., 0], v[..., 1]))
    return lon, lat


def spin_frame(spin_axis):
    """The basis (e_n, e_t) of the spin frame for spin axes ``s``.

    Parameters
    ----------
    spin_axis : array_like, shape (..., 3)
        Unit vectors of the spin axis (ecliptic). Must not be a pole.

    Returns
    -------
    e_n, e_t : ndarray, shape (..., 3)
        ``e_n`` perpendicular to ``s`` towards the NEP, ``e_t = s x e_n``.
    """
    s = np.asarray(spin_axis, dtype=float)
    sz = s[..., 2]
    cos_lat = np.sqrt(np.maximum(1.0 - sz * sz, 0.0))
    e_n = np.stack([-sz * s[..., 0], -sz * s[..., 1], 1.0 - sz * sz], axis=-1)
    e_n = e_n / cos_lat[..., None]
    e_t = np.cross(s, e_n)
    return e_n, e_t


def roll_offsets(x, y, rho):
    """Focal-plane coordinates after a roll ``rho`` about the FRP (exact).

    ``x' = x cos(rho) + y sin(rho)``, ``y' = -x sin(rho) + y cos(rho)``.
    All in radians; arrays broadcast.
    """
    c, s = np.cos(rho), np.sin(rho)
    return x * c + y * s, -x * s + y * c


def _components(x, y, boresight):
    """Detector direction at FRP phase 0 in the basis (s, e_n, e_t)."""
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    r = np.hypot(x, y)
    k = np.sinc(r / np.pi)  # sin(r) / r, safe at r = 0
    cr = np.cos(r)
    ca, sa = np.cos(boresight), np.sin(boresight)
    return cr * ca - k * y * sa, cr * sa + k * y * ca, k * x


def detector_in_spin_frame(x, y, boresight):
    """Opening angle and phase lead of a detector, exactly.

    Parameters
    ----------
    x, y : array_like [rad]
        Focal-plane coordinates (already rolled), see module conventions.
    boresight : array_like [rad]
        Angle between the spin axis and the FRP.

    Returns
    -------
    alpha_d : ndarray [rad]
        Angle between the detector's line of sight and the spin axis.
    lead : ndarray [rad]
        Phase by which the detector leads the FRP about the spin axis
        (about ``x / sin(alpha_d)`` for small offsets).
    """
    d_s, d_n, d_t = _components(x, y, boresight)
    alpha_d = np.arctan2(np.hypot(d_n, d_t), d_s)
    lead = np.arctan2(d_t, d_n)
    return alpha_d, lead


def detector_expansion(x, y, boresight, *, step=1e-4, order=2):
    """Taylor coefficients of :func:`detector_in_spin_frame` in
    ``(x, y, boresight)``, by central differences: the one detector
    Jacobian of the package (least squares, tables and posterior).

    Parameters
    ----------
    x, y : array_like, shape (D,) [rad]
        Expansion points (rolled focal-plane coordinates).
    boresight : float or array_like, shape (D,) [rad]
    step : float
        Difference step [rad]; 1e-4 keeps the second derivatives' rounding
        and truncation errors both below 1e-10 rad over arcmin offsets.
    order : {1, 2}
        1: value and gradient; 2: also the Hessian.

    Returns
    -------
    value : ndarray, shape (D, 2)
        ``(alpha_d, lead)`` [rad].
    grad : ndarray, shape (D, 3, 2)
        ``d(alpha_d, lead) / d(x, y, boresight)``.
    hess : ndarray, shape (D, 3, 3, 2), or None when ``order == 1``.
    """
    if order not in (1, 2):
        raise ValueError(f"order must be 1 or 2, got {order!r}")
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    base = np.stack([x, y, np.broadcast_to(np.asarray(boresight, dtype=float), x.shape)], axis=1)
    h = float(step)
    steps = np.eye(3) * h

    def f(p):
        return np.stack(detector_in_spin_frame(p[..., 0], p[..., 1], p[..., 2]), axis=-1)

    f0 = f(base)
    grad = np.empty((len(x), 3, 2))
    hess = np.empty((len(x), 3, 3, 2)) if order == 2 else None
    for i in range(3):
        fp, fm = f(base + steps[i]), f(base - steps[i])
        grad[:, i] = (fp - fm) / (2 * h)
        if order == 2:
            hess[:, i, i] = (fp - 2 * f0 + fm) / h**2
            for j in range(i + 1, 3):
                fpp = f(base + steps[i] + steps[j])
                fpm = f(base + steps[i] - steps[j])
                fmp = f(base - steps[i] + steps[j])
                fmm = f(base - steps[i] - steps[j])
                hess[:, i, j] = hess[:, j, i] = (fpp - fpm - fmp + fmm) / (4 * h**2)
    return f0, grad, hess


def detector_direction(spin_axis, x, y, *, boresight, roll=0.0, frp_phase=0.0):
    """Line of sight of a detector on the sky when the FRP is at a phase.

    Parameters
    ----------
    spin_axis : array_like, shape (..., 3)
    x, y : array_like [rad]
        Focal-plane coordinates in the nominal frame, before roll.
    boresight, roll : array_like [rad]
    frp_phase : array_like [rad]
        Geometric phase of the FRP (without the reference phase).

    Returns
    -------
    ndarray, shape (..., 3)
        Unit vectors (ecliptic).
    """
    s = np.asarray(spin_axis, dtype=float)
    e_n, e_t = spin_frame(s)
    d_s, d_n, d_t = _components(*roll_offsets(x, y, roll), boresight)
    c, sn = np.cos(frp_phase), np.sin(frp_phase)
    a_n = d_n * c - d_t * sn
    a_t = d_n * sn + d_t * c
    return (np.asarray(d_s)[..., None] * s + np.asarray(a_n)[..., None] * e_n
            + np.asarray(a_t)[..., None] * e_t)


def rotate_small(v, axis_angle):
    """Rotate vectors ``v`` by rotation vectors ``axis_angle`` (Rodrigues).

    Parameters
    ----------
    v : array_like, shape (..., 3)
    axis_angle : array_like, shape (..., 3)
        Rotation axis times angle [rad].
    """
    v = np.asarray(v, dtype=float)
    w = np.asarray(axis_angle, dtype=float)
    angle = np.linalg.norm(w, axis=-1)
    k = np.where(angle[..., None] > 0, w / np.where(angle > 0, angle, 1.0)[..., None], 0.0)
    c, s = np.cos(angle)[..., None], np.sin(angle)[..., None]
    kv = np.sum(k * v, axis=-1, keepdims=True)
    return v * c + np.cross(k, v) * s + k * kv * (1.0 - c)


def transit(spin_axis, planet, x, y, *, boresight, psi_ref=0.0, roll=0.0):
    """Exact phase and ordinate of a detector's crossing of a planet.

    No small-angle approximation: the detector's line of sight is built
    on the sphere from its focal-plane coordinates, the roll is an exact
    rotation about the FRP, and phases are measured about the spin axis.

    Parameters
    ----------
    spin_axis : array_like, shape (N, 3)
        Unit spin-axis vectors of each detection's ring (ecliptic).
    planet : array_like, shape (N, 3)
        Unit vectors towards the planet (apparent, ecliptic).
    x, y : array_like, shape (N,) [rad]
        Focal-plane coordinates of the detector in the nominal frame
        (nominal position plus offset), before roll.
    boresight : array_like, shape (N,) [rad]
        Boresight angle on the ring (nominal + alpha_FRP offset).
    psi_ref : array_like, shape (N,) [rad]
        Reference phase on the ring.
    roll : array_like, shape (N,) [rad]
        Roll angle on the ring.

    All arguments broadcast against each other (e.g. a leading walker axis
    on ``x``, ``y``, ``boresight``...).

    Returns
    -------
    phase : ndarray [rad]
        Observed phase of the detection (FRP phase at the crossing plus
        ``psi_ref``), wrapped to [0, 2 pi).
    eta : ndarray [rad]
        Ordinate: planet's distance from the spin axis minus the
        detector's opening angle.
    """
    s = np.asarray(spin_axis, dtype=float)
    q = np.asarray(planet, dtype=float)
    e_n, e_t = spin_frame(s)
    q_s = np.sum(q * s, axis=-1)
    q_n = np.sum(q * e_n, axis=-1)
    q_t = np.sum(q * e_t, axis=-1)
    alpha_p = np.arctan2(np.hypot(q_n, q_t), q_s)
    psi_p = np.arctan2(q_t, q_n)
    xr, yr = roll_offsets(x, y, roll)
    alpha_d, lead = detector_in_spin_frame(xr, yr, boresight)
    phase = np.mod(psi_p - lead + psi_ref, TWO_PI)
    return phase, alpha_p - alpha_d


# ---------------------------------------------------------------------------
# The paper's approximations, kept apart and named as such.
# ---------------------------------------------------------------------------


def _planet_about_spin_axis(spin_lon, spin_lat, planet_lon, planet_lat):
    """alpha_i (eq. 5's angle) and phi_i (spin axis to NEP), in radians."""
    cos_alpha = np.sin(spin_lat) * np.sin(planet_lat) + np.cos(spin_lat) * np.cos(
        planet_lat
    ) * np.cos(planet_lon - spin_lon)
    alpha_i = np.arccos(np.clip(cos_alpha, -1.0, 1.0))
    phi_i = 0.5 * np.pi - spin_lat
    return alpha_i, phi_i


def paper_expected_phase(spin_lon, spin_lat, planet_lon, planet_lat, x_rolled):
    """The paper's eq. (3): expected phase of a detection [rad].

    ``psi_e = arccos[(sin b_p - cos a_i cos phi_i) / (sin a_i sin phi_i)] - x_d``,
    with ``a_i`` the planet-spin-axis separation and ``phi_i`` the angle
    from the spin axis to the NEP. The arccos is taken on the side of the
    planet (the paper leaves the branch implicit); the scan offset enters
    as a flat phase offset (no ``1/sin(alpha_d)``), which is the paper's
    approximation. The sign of ``x_d`` follows this package's convention
    (x along the scan motion). All angles in radians.
    """
    alpha_i, phi_i = _planet_about_spin_axis(spin_lon, spin_lat, planet_lon, planet_lat)
    c = (np.sin(planet_lat) - np.cos(alpha_i) * np.cos(phi_i)) / (
        np.sin(alpha_i) * np.sin(phi_i)
    )
    psi_p = np.arccos(np.clip(c, -1.0, 1.0))
    # branch: e_t = (sin lon, -cos lon, 0), so the planet is on the +e_t side
    # when sin(lon_s - lon_p) > 0
    side = np.sin(spin_lon - planet_lon) < 0
    psi_p = np.where(side, TWO_PI - psi_p, psi_p)
    return np.mod(psi_p - x_rolled, TWO_PI)


def paper_phase_difference(psi_ref, rho, y):
    """The paper's eq. (4): ``Delta psi = psi_ref - y_d rho`` [rad]."""
    return psi_ref - y * rho


def paper_opening_angle(boresight, y_rolled):
    """The paper's eq. (6): ``alpha_d = alpha_FRP + y_d(rho)`` [rad]."""
    return boresight + y_rolled


def paper_ordinate(spin_lon, spin_lat, planet_lon, planet_lat, boresight, y_rolled):
    """The paper's eq. (5) with eq. (6): ``eta = alpha_i - alpha_FRP - y_d`` [rad]."""
    alpha_i, _ = _planet_about_spin_axis(spin_lon, spin_lat, planet_lon, planet_lat)
    return alpha_i - paper_opening_angle(boresight, y_rolled)


def paper_nominal_offsets(dx_rho, dy_rho, rho):
    """The paper's eq. (8): offsets in the current frame turned to nominal.

    ``dx0 = dx_rho cos(rho) - dy_rho sin(rho)``,
    ``dy0 = dy_rho cos(rho) + dx_rho sin(rho)``: the inverse of
    :func:`roll_offsets`.
    """
    c, s = np.cos(rho), np.sin(rho)
    return dx_rho * c - dy_rho * s, dy_rho * c + dx_rho * s
