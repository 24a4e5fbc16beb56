"""Beam shape, time constant and nonlinearity of a planet crossing.

Where along the scan a detector's response to a planet peaks, and how
high: an elliptical Gaussian beam tilted against the scan, the planet's
disc, a bolometer's single-pole time response and a compressive
nonlinearity. Pure functions of arrays, radians, seconds and kelvin,
broadcasting against each other; the simulator calls them, and a
likelihood that models the beams should call the same ones.

Frame: (along, cross) axes at the detector, ``along`` in the direction the
detector moves on the sky (the focal plane's +x), ``cross`` away from the
spin axis (+y); ``p = (a, eta)`` is the planet's position relative to the
beam centre, so ``eta`` is :func:`~planck_bayes.model.geometry.transit`'s
ordinate and ``a > 0`` means the planet is ahead of the beam (it is
crossed later). The beam angle is the major axis from +along towards
+cross (:attr:`~planck_bayes.mission.focalplane.FocalPlane.beam_angle`).

The beam (unit peak, solid angle ``2 pi sigma^2``)::

    B(p) = exp(-p^T Sigma^-1 p / 2),
    Sigma = R(angle) diag(sigma^2 e, sigma^2 / e) R(angle)^T

with ``sigma`` the geometric-mean width and ``e`` the ellipticity
(max FWHM / min FWHM).

**Disc in the beam.** A uniform disc of radius ``R`` has the second moment
of a Gaussian of variance ``R^2 / 4`` per axis; the disc-convolved beam is
taken as the Gaussian of covariance ``Sigma' = Sigma + (R^2 / 4) I``
(moment matching, exact to first order in ``R^2 / sigma^2``: the mean of a
function over a disc is ``f + (R^2/8) lap f + (R^4/192) lap^2 f + ...``
and the Gaussian gives ``(R^4/128) lap^2 f`` for the third term). That
fixes where the response peaks along the scan and the shape of the
cross-scan profile; the height keeps the *exact* circular result of
:func:`~planck_bayes.model.photometry.disc_beam_response`, stretched::

    A(eta) = disc_beam_response(eta_eq, R, sigma, T_b) (sigma^2 + R^2/4) / sqrt(det Sigma')
    eta_eq = eta sqrt((sigma^2 + R^2/4) / Sigma'_cc)

which is that function exactly (to the last bit) for a circular beam, and
has the moment-matched Gaussian's ellipticity dependence. Its error
against the exact disc-in-elliptical-beam integral is of order
``(R/sigma)^4 (e - 1)`` of the amplitude (tests/test_beams.py measures it
against a brute-force integral).

**Peak along the scan.** For fixed ``eta`` the Gaussian is largest at::

    a* = Sigma'_ac / Sigma'_cc eta

(the conditional mean), with the along-scan profile about it of variance
``det Sigma' / Sigma'_cc`` (the conditional variance) and the cross-scan
profile of the peaks of variance ``Sigma'_cc``. A planet at ``a* > 0`` is
seen before the beam centre crosses it: the detection's phase is
``a* / sin(alpha_d)`` *earlier* than the crossing of
:func:`~planck_bayes.model.geometry.transit`.

**Time constant.** A bolometer of time constant ``tau`` filters the
crossing ``exp(-t^2 / 2 sigma_t^2)`` (``sigma_t`` = along-scan width over
the scan speed ``v = omega sin(alpha_d)``, ``omega = 2 pi rpm / 60``) with
``exp(-t / tau) / tau``, ``t >= 0``: an exponentially modified Gaussian,
``k sqrt(pi/2) exp(-z^2/2) erfcx((k - z)/sqrt 2)`` at ``z = t / sigma_t``,
``k = sigma_t / tau``. Its peak is at ``erfcx((k - z*)/sqrt 2) = sqrt(2/pi)
/ k``, of height ``exp(-z*^2 / 2)``: the response peaks ``z* sigma_t``
later (``-> tau`` for ``tau << sigma_t``), a phase ``omega z* sigma_t``
*later*, i.e. the detector appears displaced by ``v z* sigma_t`` against
the scan (towards -x). Solved by Newton's method to machine precision.

**Nonlinearity.** ``A_obs = A / (1 + A / A_sat)``, applied to the peak of
the filtered signal (a static response of the bolometer after its
thermal filter): it lowers amplitudes and moves no peak.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.special import erfcx

from planck_bayes.model.photometry import disc_beam_response

__all__ = [
    "beam_covariance",
    "disc_beam_peak",
    "time_constant_peak",
    "compress",
    "detection_response",
    "BeamResponse",
    "Beams",
    "nominal_beams",
]

_SQRT2 = np.sqrt(2.0)
_SQRT_2_OVER_PI = np.sqrt(2.0 / np.pi)
_NEWTON_TOL = 1e-9  # time_constant_peak: a detection's last Newton step, relative


def beam_covariance(sigma, ellipticity, angle):
    """Covariance of an elliptical Gaussian beam in (along, cross) axes.

    Parameters
    ----------
    sigma : array_like [rad]
        Geometric-mean width, ``sqrt(sigma_major sigma_minor)``.
    ellipticity : array_like
        ``sigma_major / sigma_minor >= 1``.
    angle : array_like [rad]
        Major axis from +along towards +cross.

    Returns
    -------
    s_aa, s_ac, s_cc : ndarray [rad^2], the broadcast shape
        ``Sigma = R(angle) diag(sigma^2 e, sigma^2 / e) R(angle)^T``;
        for ``e = 1`` exactly ``(sigma^2, 0, sigma^2)``.
    """
    s2 = np.asarray(sigma, dtype=float) ** 2
    e = np.asarray(ellipticity, dtype=float)
    mean = 0.5 * (e + 1.0 / e) * s2
    half = 0.5 * (e - 1.0 / e) * s2
    c2, sn2 = np.cos(2.0 * np.asarray(angle, dtype=float)), np.sin(2.0 * np.asarray(angle, dtype=float))
    return mean + half * c2, half * sn2, mean - half * c2


def disc_beam_peak(eta, radius, t_b, *, sigma, ellipticity=1.0, angle=0.0):
    """Peak along the scan of a disc crossing an elliptical Gaussian beam.

    Parameters
    ----------
    eta : array_like [rad]
        Cross-scan distance of the planet from the beam centre
        (:func:`~planck_bayes.model.geometry.transit`'s ordinate).
    radius : array_like [rad]
        Angular radius of the disc.
    t_b : array_like [K]
        Brightness temperature.
    sigma, ellipticity, angle : array_like
        The beam, as in :func:`beam_covariance`.

    Returns
    -------
    a_peak : ndarray [rad]
        Along-scan position of the planet relative to the beam centre at
        the peak, ``Sigma'_ac / Sigma'_cc eta`` (> 0: ahead of the beam,
        seen earlier).
    amplitude : ndarray [K]
        Height of the peak (module docstring; exactly
        :func:`~planck_bayes.model.photometry.disc_beam_response` for
        ``ellipticity = 1``).
    sigma_along : ndarray [rad]
        Width of the along-scan profile through the peak,
        ``sqrt(det Sigma' / Sigma'_cc)``.

    All arrays have the broadcast shape of the inputs.
    """
    eta = np.asarray(eta, dtype=float)
    slope, eta_scale, height_scale, sigma_along = _disc_in_beam(radius, sigma, ellipticity, angle)
    amplitude = disc_beam_response(eta * eta_scale, radius, sigma, t_b) * height_scale
    return slope * eta, amplitude, sigma_along


def _disc_in_beam(radius, sigma, ellipticity, angle):
    """What :func:`disc_beam_peak` needs of the disc-convolved beam
    ``Sigma'``, independent of the ordinate: ``Sigma'_ac / Sigma'_cc``,
    ``sqrt((sigma^2 + R^2/4) / Sigma'_cc)``, ``(sigma^2 + R^2/4) / sqrt(det
    Sigma')`` and ``sqrt(det Sigma' / Sigma'_cc)`` (module notes), each of
    the broadcast shape of the arguments."""
    radius = np.asarray(radius, dtype=float)
    sigma = np.asarray(sigma, dtype=float)
    s_aa, s_ac, s_cc = beam_covariance(sigma, ellipticity, angle)
    disc = 0.25 * radius * radius
    s_aa, s_cc = s_aa + disc, s_cc + disc
    det = s_aa * s_cc - s_ac * s_ac
    circ = sigma * sigma + disc
    return s_ac / s_cc, np.sqrt(circ / s_cc), circ / np.sqrt(det), np.sqrt(det / s_cc)


def time_constant_peak(sigma_t, tau, *, iterations=60):
    """Delay and height of the peak of a Gaussian through a single-pole filter.

    The exact peak of ``exp(-t^2 / 2 sigma_t^2)`` convolved with
    ``exp(-t / tau) / tau`` (t >= 0).

    Parameters
    ----------
    sigma_t : array_like [s]
        Width of the crossing in time (> 0).
    tau : array_like [s]
        Time constant (>= 0; 0 = no filter).
    iterations : int
        Cap on Newton steps, each detection's stopping after a step below
        1e-9 of its ``z = delay / sigma_t`` (convergence takes < 10 for
        ``tau / sigma_t`` between 1e-3 and 1e2).

    Returns
    -------
    delay : ndarray [s]
        Time of the peak after the unfiltered one (>= 0; ``-> tau`` for
        ``tau << sigma_t``).
    gain : ndarray
        Peak height over the unfiltered peak, in (0, 1].
    """
    sigma_t, tau = np.broadcast_arrays(np.asarray(sigma_t, dtype=float),
                                       np.asarray(tau, dtype=float))
    on = tau > 0
    k = np.where(on, sigma_t / np.where(on, tau, 1.0), 1.0)
    log_c = np.log(_SQRT_2_OVER_PI / k)
    # g(z) = log erfcx((k - z)/sqrt2) - log c is convex and increasing in z;
    # from z = 1/k (above the root) Newton's steps decrease monotonically to it
    z = np.where(on, 1.0 / k, 0.0).ravel()
    k, log_c = k.ravel(), log_c.ravel()
    todo = np.flatnonzero(on)  # each filtered detection until its own steps converge
    for _ in range(iterations):
        if not todo.size:
            break
        kt, zt = k[todo], z[todo]
        w = (kt - zt) / _SQRT2
        ex = erfcx(w)
        g = np.log(ex) - log_c[todo]
        dg = -(2.0 * w - 2.0 / (np.sqrt(np.pi) * ex)) / _SQRT2
        step = g / dg
        zt = zt - step
        z[todo] = zt
        # the convergence is quadratic: after a step below 1e-9 of z what is
        # left is below rounding (the steps then wander at a few 1e-15 of z,
        # the rounding of g: a tolerance there is never met)
        todo = todo[~(np.abs(step) <= _NEWTON_TOL * np.abs(zt))]
    z = z.reshape(on.shape)
    return z * sigma_t, np.exp(-0.5 * z * z)


def compress(amplitude, a_sat):
    """Compressive nonlinearity ``A / (1 + A / A_sat)`` [K].

    Parameters
    ----------
    amplitude : array_like [K]
    a_sat : array_like [K]
        Saturation scale (> 0; ``inf`` = linear).
    """
    amplitude = np.asarray(amplitude, dtype=float)
    return amplitude / (1.0 + amplitude / np.asarray(a_sat, dtype=float))


def detection_response(eta, radius, t_b, *, sigma, opening_angle, ellipticity=1.0,
                       angle=0.0, tau=0.0, spin_rpm=1.0, a_sat=np.inf):
    """Phase shift and amplitude of a detection, all beam effects together.

    Parameters
    ----------
    eta, radius, t_b : array_like
        As in :func:`disc_beam_peak`.
    sigma, ellipticity, angle : array_like
        The beam (:func:`beam_covariance`).
    opening_angle : array_like [rad]
        The detector's angle from the spin axis (for the scan speed).
    tau : array_like [s]
        Bolometer time constant (0: none).
    spin_rpm : float
        Spin rate.
    a_sat : array_like [K]
        Nonlinearity scale (:func:`compress`; ``inf``: linear).

    Returns
    -------
    dphase : ndarray [rad]
        Observed phase minus :func:`~planck_bayes.model.geometry.transit`'s
        phase: ``-a_peak / sin(alpha_d) + omega delay``.
    amplitude : ndarray [K]
        Observed peak height (beam and disc, filter, nonlinearity).
    """
    response = BeamResponse(radius, sigma=sigma, opening_angle=opening_angle,
                            ellipticity=ellipticity, angle=angle, tau=tau, spin_rpm=spin_rpm,
                            a_sat=a_sat)
    return response.phase(eta), response.amplitude(eta, t_b)


class BeamResponse:
    """:func:`detection_response` of fixed detections (their discs, beams,
    time constants and nonlinearity), as functions of the ordinate: what
    does not depend on it, the time constant's peak above all (a Newton
    iteration), computed once. ``BeamResponse(radius, **kw).phase(eta)``
    and ``.amplitude(eta, t_b)`` are ``detection_response(eta, radius,
    t_b, **kw)``'s two results, to the last bit.

    Parameters
    ----------
    radius : array_like [rad]
    sigma, opening_angle, ellipticity, angle, tau, spin_rpm, a_sat
        As in :func:`detection_response`.
    """

    def __init__(self, radius, *, sigma, opening_angle, ellipticity=1.0, angle=0.0, tau=0.0,
                 spin_rpm=1.0, a_sat=np.inf):
        self.radius, self.sigma = np.asarray(radius, dtype=float), np.asarray(sigma, dtype=float)
        self.a_sat = a_sat
        self._slope, self._eta_scale, self._height, sigma_along = _disc_in_beam(
            radius, sigma, ellipticity, angle)
        self._sin_a = np.sin(np.asarray(opening_angle, dtype=float))
        omega = 2.0 * np.pi * spin_rpm / 60.0
        delay, self._gain = time_constant_peak(sigma_along / (omega * self._sin_a), tau)
        self._lag = omega * delay

    def subset(self, rows) -> "BeamResponse":
        """The response of the detections ``rows`` (an index into them, any
        order, repeats allowed) alone: ``BeamResponse`` of their arguments,
        to the last bit (each detection's peak is its own Newton solve),
        without solving again."""
        out = object.__new__(BeamResponse)
        names = ("radius", "sigma", "_slope", "_eta_scale", "_height", "_sin_a", "_gain", "_lag",
                 "a_sat")
        for name, value in zip(names, np.broadcast_arrays(*(getattr(self, n) for n in names))):
            setattr(out, name, value[rows])
        return out

    def phase(self, eta):
        """Observed phase minus the crossing's [rad] at ordinates ``eta``
        (broadcast against the detections)."""
        return -(self._slope * np.asarray(eta, dtype=float)) / self._sin_a + self._lag

    def amplitude(self, eta, t_b):
        """Observed peak height [K] at ordinates ``eta``, brightness ``t_b``."""
        eta_eq = np.asarray(eta, dtype=float) * self._eta_scale
        height = disc_beam_response(eta_eq, self.radius, self.sigma, t_b) * self._height
        return compress(height * self._gain, self.a_sat)


class Beams(NamedTuple):
    """Each detector's beam and response, arrays of shape (n_det,)."""

    fwhm: np.ndarray  #: geometric-mean FWHM [rad]
    ellipticity: np.ndarray  #: max / min FWHM (1: circular)
    angle: np.ndarray  #: major axis from +along towards +cross [rad]
    tau_bol: np.ndarray  #: time constant [s] (0: instantaneous)
    a_sat: np.ndarray  #: nonlinearity scale [K] (inf: linear)


def nominal_beams(beams_config, focal_plane) -> Beams:
    """The instrument's nominal beams: the focal-plane table with the
    ``[beams]`` section's model and per-channel replacements, without the
    per-detector scatter of a simulation's true beams.

    Parameters
    ----------
    beams_config : BeamsConfig
        ``Config.beams``.
    focal_plane : FocalPlane
    """
    b = beams_config
    n = len(focal_plane)
    ch = focal_plane.channel_ghz
    elliptical = b.model == "elliptical"
    ell = np.array(focal_plane.ellipticity, dtype=float) if elliptical else np.ones(n)
    if elliptical:
        for c, e in b.ellipticity:
            ell[ch == c] = e
    angle = np.array(focal_plane.beam_angle, dtype=float) if elliptical else np.zeros(n)
    tau = np.array(focal_plane.tau_bol, dtype=float) if b.time_constants else np.zeros(n)
    if b.time_constants:
        for c, t in b.tau_bol_s:
            tau[ch == c] = t
    a_sat = np.full(n, np.inf)
    for c, a in b.saturation_k:  # sorted: channel 0 ("all") first
        a_sat[(ch == c) | (c == 0)] = a
    return Beams(np.array(focal_plane.fwhm, dtype=float), ell, angle, tau, a_sat)
