"""The reconstructed attitude about each crossing, and the crossing model on it.

A crossing (:mod:`planck_bayes.model.crossing`) is found on the attitude
stream near one time. Here the stream is held per crossing, as a function
of the time from the crossing's own epoch, ``t_rel`` [s]: every crossing's
attitude, planet and calibration are then arrays of one length N, and
Newton's method runs on all of them at once. Times from each crossing's
epoch stay small (seconds), so the spin phase keeps its full precision
however long the mission.

Three attitudes, one interface (``attitude(t_rel)`` quaternions (N, 4);
``phase(t_rel)`` the on-board spin phase [rad]; ``rate`` [rad/s];
``spin_axis()``; ``subset(index)``):

* :class:`RingAttitude`: Planck's ring, a fixed axis and a phase linear in
  time (``boresight_attitude(s, phase0 + omega t_rel)``);
* :class:`PrecessingAttitude`: a pass of a spin about an axis precessing
  about the anti-Sun line (:class:`~planck_bayes.mission.scanning.SpinningScan`'s
  chain, with the anti-Sun longitude linear in ``t_rel`` about the
  crossing);
* :class:`StreamAttitude`: an attitude stream, quaternions against time,
  interpolated as litebird_sim's pointing provider does
  (:func:`~planck_bayes.model.quaternions.slerp`); its phase is the time
  scaled by the nominal spin rate.

:func:`crossing_observables` is the crossing's forward model: the
calibration angles and the detector's position in, the on-board phase at
the closest approach and the ordinate out. An attitude error -- the true
attitude a small rotation ``R(epsilon)`` (ecliptic frame) of the
reconstructed one, common to a pass -- is :class:`RotatedAttitude`, and
:func:`attitude_error_responses` its first-order effect on the
observables. A nutation -- the body tilted against its spin axis by a
small rotation fixed in the spinning frame, so that in the ecliptic it
turns with the spin -- is :class:`TiltedAttitude`, and
:func:`nutation_responses` its first-order effect.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planck_bayes.model.crossing import calibration_rotation, closest_approach
from planck_bayes.model.quaternions import (boresight_attitude, multiply, rotate, rotation_x,
                                            rotation_y, rotation_z, slerp)

__all__ = ["RingAttitude", "PrecessingAttitude", "StreamAttitude", "RotatedAttitude",
           "TiltedAttitude", "LinearPlanet", "crossing_observables", "attitude_error_responses",
           "nutation_responses"]


@dataclass(frozen=True)
class RingAttitude:
    """A ring's reconstructed attitude about each crossing.

    Parameters
    ----------
    spin : ndarray, shape (N, 3)
        The ring's spin axis (ecliptic unit vectors).
    phase0 : ndarray, shape (N,) [rad]
        On-board phase at ``t_rel = 0``.
    rate : float [rad/s]
        The spin rate (2 pi / 60 at 1 rpm).
    boresight : float [rad]
        The nominal boresight angle the attitude assumes.
    """

    spin: np.ndarray
    phase0: np.ndarray
    rate: float
    boresight: float

    def __len__(self):
        return len(self.phase0)

    def __call__(self, t_rel):
        """Boresight-to-ecliptic quaternions (N, 4) at ``t_rel`` (N,) [s]."""
        return boresight_attitude(self.spin, self.phase(t_rel), boresight=self.boresight)

    def phase(self, t_rel):
        """The on-board phase (N,) [rad] at ``t_rel`` (N,) [s]."""
        return self.phase0 + self.rate * np.asarray(t_rel, dtype=float)

    def spin_axis(self):
        """The spin axis at each crossing (N, 3)."""
        return np.asarray(self.spin, dtype=float)

    def subset(self, index) -> "RingAttitude":
        return RingAttitude(np.asarray(self.spin)[index], np.asarray(self.phase0)[index],
                            self.rate, self.boresight)


@dataclass(frozen=True)
class PrecessingAttitude:
    """A spinning, precessing scan about each crossing::

        bore2ecl(t_rel) = R_z(lon0 + lon_rate t_rel) R_x(prec0 + prec_rate t_rel)
                          R_y(pi/2 - kappa) R_z(spin0 + rate t_rel) R_y(boresight)

    Parameters
    ----------
    anti_sun_lon, anti_sun_rate : ndarray, shape (N,) [rad], [rad/s]
        The anti-Sun line's ecliptic longitude at ``t_rel = 0`` and its rate.
    precession_phase0, spin_phase0 : ndarray, shape (N,) [rad]
        The precession and spin angles at ``t_rel = 0``.
    spin_sun_angle : float [rad]
        ``kappa``.
    precession_rate, rate : float [rad/s]
        The precession's and the spin's angular rates.
    boresight : float [rad]
        The nominal boresight angle.
    """

    anti_sun_lon: np.ndarray
    anti_sun_rate: np.ndarray
    precession_phase0: np.ndarray
    spin_phase0: np.ndarray
    spin_sun_angle: float
    precession_rate: float
    rate: float
    boresight: float

    @classmethod
    def from_scan(cls, scan, t0_s, anti_sun_lon, anti_sun_rate) -> "PrecessingAttitude":
        """The pass of ``scan`` (a :class:`~planck_bayes.mission.scanning.SpinningScan`)
        about times ``t0_s`` (N,) [s from the scan's zero], with the
        anti-Sun longitude ``anti_sun_lon`` (N,) [rad] and rate (N,) [rad/s]
        there. The angles are reduced modulo their periods before they are
        scaled, so ``t0_s`` of years keeps its precision."""
        t0 = np.asarray(t0_s, dtype=float)
        prec = 2 * np.pi * np.fmod(t0, scan.precession_period_s) / scan.precession_period_s
        spin = 2 * np.pi * np.fmod(t0, scan.spin_period_s) / scan.spin_period_s
        return cls(np.broadcast_to(np.asarray(anti_sun_lon, float), t0.shape).copy(),
                   np.broadcast_to(np.asarray(anti_sun_rate, float), t0.shape).copy(),
                   np.mod(prec + scan.precession_phase, 2 * np.pi),
                   np.mod(spin + scan.spin_phase, 2 * np.pi),
                   float(scan.spin_sun_angle), 2 * np.pi / scan.precession_period_s,
                   2 * np.pi / scan.spin_period_s, float(scan.boresight))

    def __len__(self):
        return len(self.spin_phase0)

    def _spin_frame(self, t):
        q = multiply(rotation_z(self.anti_sun_lon + self.anti_sun_rate * t),
                     rotation_x(self.precession_phase0 + self.precession_rate * t))
        return multiply(q, rotation_y(np.full(t.shape, 0.5 * np.pi - self.spin_sun_angle)))

    def __call__(self, t_rel):
        """Boresight-to-ecliptic quaternions (N, 4) at ``t_rel`` (N,) [s]."""
        t = np.asarray(t_rel, dtype=float)
        q = multiply(self._spin_frame(t), rotation_z(self.phase(t)))
        return multiply(q, rotation_y(np.full(t.shape, self.boresight)))

    def phase(self, t_rel):
        """The on-board spin phase (N,) [rad] at ``t_rel`` (N,) [s]."""
        return self.spin_phase0 + self.rate * np.asarray(t_rel, dtype=float)

    def spin_axis(self):
        """The spin axis at each crossing's ``t_rel = 0`` (N, 3)."""
        return rotate(self._spin_frame(np.zeros(len(self))), np.array([0.0, 0.0, 1.0]))

    def subset(self, index) -> "PrecessingAttitude":
        return PrecessingAttitude(self.anti_sun_lon[index], self.anti_sun_rate[index],
                                  self.precession_phase0[index], self.spin_phase0[index],
                                  self.spin_sun_angle, self.precession_rate, self.rate,
                                  self.boresight)


@dataclass(frozen=True)
class StreamAttitude:
    """An attitude stream about each crossing.

    Parameters
    ----------
    times_s : ndarray, shape (M,) [s]
        The stream's time stamps, strictly increasing.
    quaternions : ndarray, shape (M, 4)
        Reconstructed boresight-to-ecliptic attitudes there (the nominal
        boresight angle, no roll).
    epoch_s : ndarray, shape (N,) [s]
        Each crossing's epoch on the stream's clock.
    rate : float [rad/s]
        The nominal spin rate: the phase is ``rate t_rel``, the crossing's
        time in the phase's units.
    boresight : float [rad]
        The nominal boresight angle the stream assumes.

    The stream's time is ``epoch_s + t_rel``: with epochs of 1e8 s the
    interpolation's time carries 1.5e-8 s of rounding, 1e-5 arcsec of a
    0.05 rpm scan. Between samples the attitude turns at a constant rate
    (slerp): a scan whose rotation is not one constant turn (spin and
    precession) is met to an error growing as the samples' spacing
    squared (LiteBIRD's scan sampled every 0.5 s: 0.013 arcsec), and the
    closest approach also feels the kinks of the slerped angular velocity
    at the samples (four times that along the scan, 10 arcmin from the
    planet: tests/test_crossing_model.py).
    """

    times_s: np.ndarray
    quaternions: np.ndarray
    epoch_s: np.ndarray
    rate: float
    boresight: float

    def __len__(self):
        return len(self.epoch_s)

    def __call__(self, t_rel):
        """Boresight-to-ecliptic quaternions (N, 4) at ``t_rel`` (N,) [s]."""
        return slerp(self.times_s, self.quaternions, self.epoch_s + np.asarray(t_rel, dtype=float))

    def phase(self, t_rel):
        """``rate t_rel`` (N,) [rad]."""
        return self.rate * np.asarray(t_rel, dtype=float)

    def spin_axis(self):
        """The spin axis at each crossing's epoch (N, 3): ``q R_y(-boresight) z``."""
        q = self(np.zeros(len(self)))
        return rotate(multiply(q, rotation_y(np.full(len(self), -self.boresight))),
                      np.array([0.0, 0.0, 1.0]))

    def subset(self, index) -> "StreamAttitude":
        return StreamAttitude(self.times_s, self.quaternions, np.asarray(self.epoch_s)[index],
                              self.rate, self.boresight)


def _rotation_vector_quaternion(w):
    """Unit quaternions (N, 4) of rotation vectors ``w`` (N, 3) [rad]."""
    w = np.asarray(w, dtype=float)
    angle = np.linalg.norm(w, axis=-1, keepdims=True)
    half = 0.5 * angle
    k = np.sinc(half / np.pi) * 0.5  # sin(angle / 2) / angle, safe at 0
    return np.concatenate([w * k, np.cos(half)], axis=-1)


class _OnBase:
    """What an attitude changed about ``base`` keeps of it: the crossings,
    the spin rate, the nominal boresight angle and the phase."""

    def __len__(self):
        return len(self.base)

    @property
    def rate(self):
        return self.base.rate

    @property
    def boresight(self):
        return self.base.boresight

    def phase(self, t_rel):
        return self.base.phase(t_rel)


@dataclass(frozen=True)
class RotatedAttitude(_OnBase):
    """An attitude turned by a small rotation in the ecliptic frame:
    ``R(epsilon) base(t_rel)``, the same phase (the true attitude when the
    reconstructed one, ``base``, is off by ``epsilon``).

    Parameters
    ----------
    base : RingAttitude, PrecessingAttitude or StreamAttitude
    rotation : ndarray, shape (N, 3) [rad]
        Each crossing's rotation vector (ecliptic frame).
    """

    base: object
    rotation: np.ndarray


    def __call__(self, t_rel):
        return multiply(_rotation_vector_quaternion(self.rotation), self.base(t_rel))

    def spin_axis(self):
        return rotate(_rotation_vector_quaternion(self.rotation), self.base.spin_axis())

    def subset(self, index) -> "RotatedAttitude":
        return RotatedAttitude(self.base.subset(index), np.asarray(self.rotation)[index])


@dataclass(frozen=True)
class TiltedAttitude(_OnBase):
    """An attitude whose body is tilted against its spin axis by a small
    rotation fixed in the spinning frame (a nutation at the spin
    frequency, the ring model's body-fixed tilt)::

        bore2ecl(t_rel) = F(t_rel) R_z(phase) T R_y(boresight)
                        = base(t_rel) R_y(-boresight) T R_y(boresight)

    ``F R_z(phase)`` the spinning frame (its z the spin axis, its x the
    direction the boresight leans towards), ``T`` the rotation of vector
    ``(tilt_x, tilt_y, 0)`` in it: ``tilt_y`` opens the boresight's angle
    from the spin axis by itself, ``tilt_x`` moves the boresight along the
    scan by ``cos(boresight) tilt_x`` (tests/test_crossing_nutation.py).
    The same phase and spin axis as ``base``.

    Parameters
    ----------
    base : RingAttitude, PrecessingAttitude, StreamAttitude or RotatedAttitude
    tilt : ndarray, shape (N, 2) [rad]
        Each crossing's ``(tilt_x, tilt_y)``.
    """

    base: object
    tilt: np.ndarray


    def _body(self):
        """``R_y(-boresight) T R_y(boresight)``: T's vector in the boresight frame."""
        t = np.asarray(self.tilt, dtype=float)
        c, s = np.cos(self.boresight), np.sin(self.boresight)
        # R_y(-b) applied to (tx, ty, 0)
        w = np.stack([c * t[:, 0], t[:, 1], s * t[:, 0]], axis=1)
        return _rotation_vector_quaternion(w)

    def __call__(self, t_rel):
        return multiply(self.base(t_rel), self._body())

    def spin_axis(self):
        return self.base.spin_axis()

    def subset(self, index) -> "TiltedAttitude":
        return TiltedAttitude(self.base.subset(index), np.asarray(self.tilt)[index])


def nutation_responses(attitude, planet, x, y, psi_ref, d_alpha, rho, *, step=1e-7):
    """d(phase, ordinate) / d(tilt_x, tilt_y): the effect of a small body
    tilt (:class:`TiltedAttitude`), by central differences of
    :func:`crossing_observables`. Arguments as :func:`attitude_error_responses`'.

    Returns
    -------
    j_phase, j_eta : ndarray, shape (N, 2) [rad / rad]
    """
    n = len(attitude)
    cols_p, cols_e = [], []
    for k in range(2):
        w = np.zeros((n, 2))
        w[:, k] = step
        plus = crossing_observables(TiltedAttitude(attitude, w), planet, x, y, psi_ref, d_alpha,
                                    rho)
        minus = crossing_observables(TiltedAttitude(attitude, -w), planet, x, y, psi_ref,
                                     d_alpha, rho)
        cols_p.append((plus[0] - minus[0]) / (2 * step))
        cols_e.append((plus[1] - minus[1]) / (2 * step))
    return np.stack(cols_p, axis=1), np.stack(cols_e, axis=1)


def attitude_error_responses(attitude, planet, x, y, psi_ref, d_alpha, rho, *, step=1e-7):
    """d(phase, ordinate) / d(attitude error): the effect of a small
    rotation of the true attitude against the reconstructed one, about
    each ecliptic axis, by central differences of :func:`crossing_observables`.

    Parameters
    ----------
    attitude, planet, x, y, psi_ref, d_alpha, rho
        As :func:`crossing_observables`'s (N crossings).
    step : float
        The difference step [rad].

    Returns
    -------
    j_phase, j_eta : ndarray, shape (N, 3) [rad / rad]
    """
    n = len(attitude)
    cols_p, cols_e = [], []
    for k in range(3):
        w = np.zeros((n, 3))
        w[:, k] = step
        plus = crossing_observables(RotatedAttitude(attitude, w), planet, x, y, psi_ref, d_alpha, rho)
        minus = crossing_observables(RotatedAttitude(attitude, -w), planet, x, y, psi_ref, d_alpha,
                                     rho)
        cols_p.append((plus[0] - minus[0]) / (2 * step))
        cols_e.append((plus[1] - minus[1]) / (2 * step))
    return np.stack(cols_p, axis=1), np.stack(cols_e, axis=1)


@dataclass(frozen=True)
class LinearPlanet:
    """A planet's apparent direction about each crossing, linear in time:
    ``unit(direction + velocity t_rel)``.

    Parameters
    ----------
    direction : ndarray, shape (N, 3)
        Unit vectors at ``t_rel = 0``.
    velocity : ndarray, shape (N, 3) [rad/s], optional
        Their rate of change (default: still).
    """

    direction: np.ndarray
    velocity: np.ndarray | None = None

    def __call__(self, t_rel):
        if self.velocity is None:
            return np.asarray(self.direction, dtype=float)
        p = self.direction + np.asarray(t_rel, dtype=float)[:, None] * self.velocity
        return p / np.linalg.norm(p, axis=1, keepdims=True)

    def subset(self, index) -> "LinearPlanet":
        return LinearPlanet(np.asarray(self.direction)[index],
                            None if self.velocity is None else np.asarray(self.velocity)[index])


def crossing_observables(attitude, planet, x, y, psi_ref, d_alpha, rho, *, t_guess=0.0):
    """The forward model of a crossing: its on-board phase and ordinate.

    Parameters
    ----------
    attitude : RingAttitude, PrecessingAttitude, StreamAttitude, RotatedAttitude or TiltedAttitude
        Each crossing's attitude (N crossings).
    planet : LinearPlanet
        Each crossing's planet.
    x, y : array_like, shape (N,) [rad]
        The detector's position (nominal plus offset, before roll).
    psi_ref, d_alpha, rho : array_like, shape (N,) [rad]
        The calibration at each crossing: reference phase, boresight
        angle offset, roll (litebird_sim's ``R_z(psi) R_y(alpha) R_z(rho)``,
        :func:`~planck_bayes.model.crossing.calibration_rotation`).
    t_guess : float or array_like, shape (N,) [s]
        A start for Newton's method, within a quarter turn of the
        closest approach (from each crossing's epoch).

    Returns
    -------
    phase : ndarray, shape (N,) [rad]
        The on-board phase at the closest approach, unwrapped
        (``attitude.phase(t_c)``).
    eta : ndarray, shape (N,) [rad]
        The ordinate (:func:`~planck_bayes.model.crossing.closest_approach`).
    t_c : ndarray, shape (N,) [s]
        The closest approach's time from each crossing's epoch.

    Raises
    ------
    RuntimeError
        Newton's method did not settle, or found the planet behind the
        detector (a guess too far from the pass).
    """
    n = len(attitude)
    cal = calibration_rotation(psi_ref, d_alpha, rho, nominal_boresight=attitude.boresight)
    cal = np.broadcast_to(cal, (n, 4))
    t0 = np.broadcast_to(np.asarray(t_guess, dtype=float), (n,))
    t_c, eta, _ = closest_approach(attitude, planet, t0, np.broadcast_to(x, (n,)),
                                   np.broadcast_to(y, (n,)), cal,
                                   nominal_boresight=attitude.boresight)
    return attitude.phase(t_c), eta, t_c
