"""The detection step: time-ordered data in, the detection list out.

What a Level-2 pipeline does with the time streams (the paper's Sections
2-3; docs/detect.md for every choice and its reason):

1. Pointing periods (:mod:`planck_bayes.tod.periods`): each ring's start
   and stop, its reported spin axis (the mean of the attitude's) and its
   mid epoch.
2. Prediction: each planet at the ring's mid epoch (the ephemeris, as the
   estimators place it) and each detector at its nominal focal-plane
   position give the crossing's on-board phase and ordinate
   (:func:`~planck_bayes.model.geometry.transit`, nominal boresight,
   ``psi_ref = 0``, no roll); candidates are the (ring, detector, planet)
   with ``|eta|`` within :data:`CANDIDATE_FWHM` beams.
3. Windows: on each circle of the ring, ``+- window_fwhm`` beam FWHM
   (along the scan, on the sky) about the predicted phase; only those
   samples are used (:class:`~planck_bayes.tod.streams.TodSource` reads by
   windows of time).
4. Each sample's on-board FRP phase from the attitude: the phase at the
   attitude's knots (about each knot's own spin axis), unwrapped, and
   interpolated linearly in time -- exactly slerp's phase when the axis
   is still between knots (tests/test_detect.py measures it with a
   moving axis).
5. The numerical core, :func:`fit_crossing`: a straight baseline per
   circle fitted off the source (sigma-clipped), the noise measured there
   (median absolute deviation), the circles binned in phase, and the
   forward model's along-scan profile (the table's circular Gaussian beam
   convolved with the planet's disc,
   :func:`~planck_bayes.model.photometry.disc_beam_response`) fitted for
   the crossing's phase and its peak amplitude; samples more than
   :data:`CLIP_SIGMA` noise sd from the model (glitches) are dropped and
   the fit repeated. Errors: the fit's covariance plus the baseline's,
   propagated.

Only :func:`fit_crossing` and :class:`Profile` are numerics; the
driver :func:`detect` reads sources and returns tables.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from astropy.table import Table

from planck_bayes.errors import InputError
from planck_bayes.mission.focalplane import FocalPlane
from planck_bayes.mission.focalplane_io import focal_plane_of
from planck_bayes.mission.orbit import observer_of
from planck_bayes.mission.rings import MJD_TO_JD, RingTable, planet_geometry
from planck_bayes.model.geometry import transit, vector_to_lonlat
from planck_bayes.model.photometry import disc_beam_response
from planck_bayes.tod.periods import (EDGE_S, period_attitude, period_axis, pointing_periods,
                                      sample_phase)
from planck_bayes.units import ARCSEC, DEG, FWHM_TO_SIGMA

__all__ = ["CrossingFit", "Profile", "fit_crossing", "detect", "Detections", "mission_ends",
           "write_detections", "DETECT_COLUMNS", "CANDIDATE_FWHM", "ON_SOURCE_FWHM",
           "BIN_FWHM", "CLIP_SIGMA"]

#: A (ring, detector, planet) is a candidate when the predicted |eta| is
#: within this many beam FWHM (at 3 FWHM a point source's peak is 2e-11
#: of its on-axis value).
CANDIDATE_FWHM = 3.0
#: Samples within this many FWHM (on the sky, along the scan) of the
#: predicted crossing are on the source; the rest of the window fits the
#: baseline and measures the noise.
ON_SOURCE_FWHM = 3.0
#: Width of a phase bin [beam FWHM along the scan].
BIN_FWHM = 1.0 / 8.0
#: Samples this many noise sd from the baseline (off source) or the model
#: (on source) are glitches, dropped.
CLIP_SIGMA = 5.0
#: On the source a sample is a glitch only if it is also this fraction of
#: the peak from the model (what the forward model may miss: a beam's
#: shape, the planet's motion), whatever the noise.
MODEL_FLOOR = 1e-3
# Added to the coarse band about the FRP's circle (the roll and the
# boresight's offset move a detector by arcmin at most) [rad].
_COARSE_MARGIN = 0.5 * DEG
#: Least samples off the source on each side of a circle for its baseline.
_MIN_SIDE = 3
_MAD_TO_SD = 1.482602218505602
#: Chebyshev nodes of the disc's correction to the profile.
_PROFILE_NODES = 16
#: Points of its table, uniform in x^2.
_PROFILE_TABLE = 4096
#: Samples held in memory by the reader, over all detectors.
_READ_BUDGET = 4_000_000

#: The detection list's columns: the simulator's
#: (:data:`planck_bayes.simulation.storage.DETECTION_COLUMNS`), then the
#: fit's own phase error and its quality. ``phase_err_arcsec`` is the
#: paper's eq. (9): the fit's error and ``noise.sigma_nu_arcsec`` in
#: quadrature (the floor the simulator's list carries too, which the
#: least squares weights by); ``phase_fit_err_arcsec`` the fit's alone.
DETECT_COLUMNS = (
    "ring", "mjd_tdb", "detector", "channel_ghz", "planet",
    "phase_deg", "phase_err_arcsec", "amplitude_k", "amplitude_err_k", "snr",
    "phase_fit_err_arcsec", "chi2_red", "n_samples", "n_circles", "flagged_fraction", "noise_k",
)


@dataclass(frozen=True)
class CrossingFit:
    """The fit of one ring's profile.

    Attributes
    ----------
    delta : float
        Phase of the crossing minus the predicted phase [rad].
    amplitude : float
        Peak of the profile [signal units].
    cov : ndarray, shape (2, 2)
        Covariance of ``(amplitude, delta)``, the baselines' errors included.
    chi2_red : float
        Reduced chi-square of the binned profile fit.
    n_samples : int
        Samples in the fit (on the source, unflagged, not clipped).
    n_circles : int
        Circles used (each with a baseline on both sides).
    flagged_fraction : float
        Fraction of the window's samples flagged (or not finite).
    n_clipped : int
        Samples dropped as glitches.
    noise : float
        Per-sample noise sd measured off the source.
    converged : bool
    """

    delta: float
    amplitude: float
    cov: np.ndarray
    chi2_red: float
    n_samples: int
    n_circles: int
    flagged_fraction: float
    n_clipped: int
    noise: float
    converged: bool

    @property
    def delta_err(self) -> float:
        return float(np.sqrt(self.cov[1, 1]))

    @property
    def amplitude_err(self) -> float:
        return float(np.sqrt(self.cov[0, 0]))


class Profile:
    """The forward model's profile of a ring along the scan, in phase.

    The planet's disc convolved with the circular Gaussian beam
    (:func:`~planck_bayes.model.photometry.disc_beam_response`) at the
    sky distance ``d = sqrt(scale^2 x^2 + eta^2)`` of a detector ``x`` of
    phase from the crossing (``scale = sqrt(sin(alpha_d) sin(alpha_p))``,
    the detector's and the planet's angles from the spin axis; exact to
    ``x^2``), divided by its peak::

        g(x) = exp(-scale^2 x^2 / 2 sigma^2) c(x),

    the Gaussian of a point source times the disc's correction ``c``
    (1 at 0, within ``(R / sigma)^2`` of 1 everywhere). ``c`` is a smooth
    (analytic) function of ``w = x^2``: a Chebyshev series in ``w`` over
    ``[0, halfwidth^2]`` fitted on :data:`_PROFILE_NODES` nodes (the disc
    computed at 17 distances), tabulated with its derivatives on
    :data:`_PROFILE_TABLE` points uniform in ``w`` and interpolated
    linearly there (error below 1e-8 of the peak for a disc up to a
    quarter of the beam's sigma: tests/test_detect.py); beyond
    ``halfwidth`` ``c`` is held at its last value.

    Parameters
    ----------
    eta, radius, sigma_beam : float [rad]
        Ordinate, disc radius, beam sigma.
    scale : float
        Sky angle per phase angle along the scan.
    halfwidth : float
        Largest ``|x|`` of the series [rad].
    """

    def __init__(self, eta, radius, sigma_beam, scale, halfwidth):
        xn, to_table = _chebyshev_tables()
        self.a = 0.5 * (scale / sigma_beam) ** 2  # g = exp(-a x^2) c(x^2)
        w_max = float(halfwidth) ** 2
        w = 0.5 * (xn + 1.0) * w_max
        d = np.sqrt(scale * scale * np.concatenate([[0.0], w]) + eta * eta)
        s = disc_beam_response(d, radius, sigma_beam, 1.0)
        # the series' values and derivatives (in xn) on the table, from its
        # values at the nodes: one matrix (interpolation, then evaluation)
        c, c_x, c_xx = to_table @ (s[1:] / s[0] * np.exp(self.a * w))
        k = 2.0 / w_max  # d(xn) / dw
        self.w = 0.5 * (np.linspace(-1.0, 1.0, _PROFILE_TABLE) + 1.0) * w_max
        self.c, self.cw, self.cww = c, c_x * k, c_xx * k * k
        self.cw[-1] = self.cww[-1] = 0.0  # beyond the table: c held

    def value(self, x):
        """``g(x)``."""
        x = np.asarray(x, dtype=float)
        w = x * x
        return np.exp(-self.a * w) * np.interp(w, self.w, self.c)

    def derivatives(self, x):
        """``g, g', g''`` at ``x``."""
        x = np.asarray(x, dtype=float)
        w = x * x
        e = np.exp(-self.a * w)
        c = np.interp(w, self.w, self.c)
        cw = np.interp(w, self.w, self.cw)
        cww = np.interp(w, self.w, self.cww)
        c1 = 2.0 * x * cw  # dc/dx
        c2 = 2.0 * cw + 4.0 * w * cww
        q = -2.0 * self.a * x  # (exp)' / exp
        g = e * c
        g1 = e * (q * c + c1)
        g2 = e * ((q * q - 2.0 * self.a) * c + 2.0 * q * c1 + c2)
        return g, g1, g2


_TABLES = []


def _chebyshev_tables():
    """The Chebyshev nodes on [-1, 1] and the matrix (3, table, nodes) that
    takes a function's values at the nodes to its interpolating series'
    values, first and second derivatives on the table's points (computed
    once)."""
    if not _TABLES:
        from numpy.polynomial import chebyshev

        n = _PROFILE_NODES
        xn = np.cos(np.pi * (np.arange(n) + 0.5) / n)
        fit = np.linalg.inv(chebyshev.chebvander(xn, n - 1))  # values -> coefficients
        xt = np.linspace(-1.0, 1.0, _PROFILE_TABLE)
        eye = np.eye(n)
        ev = [chebyshev.chebvander(xt, n - 1)]
        for order in (1, 2):
            ev.append(np.stack([chebyshev.chebval(xt, chebyshev.chebder(eye[i], order))
                                for i in range(n)], axis=1))
        _TABLES.append((xn, np.stack([e @ fit for e in ev])))
    return _TABLES[0]


def _robust_sd(r):
    return _MAD_TO_SD * float(np.median(np.abs(r))) if len(r) else np.nan


def fit_crossing(u, circle, signal, good, *, profile, on_halfwidth, bin_width,
                 max_shift, clip=CLIP_SIGMA, rounds=2) -> CrossingFit | None:
    """Fit one ring's crossing: baselines, noise, binning, profile.

    Parameters
    ----------
    u : ndarray, shape (n,)
        Each sample's on-board phase minus the predicted crossing phase on
        its circle [rad], within the window.
    circle : ndarray of int, shape (n,)
        Circle of each sample, 0 ... n_c - 1.
    signal : ndarray, shape (n,)
    good : ndarray of bool, shape (n,)
        False where flagged.
    profile : Profile
        The along-scan profile of the crossing.
    on_halfwidth : float
        ``|u|`` below which a sample is on the source [rad].
    bin_width : float
        Phase bin [rad].
    max_shift : float
        The fit's phase is refused (not converged) beyond this of the
        prediction [rad].
    clip : float
        Glitch threshold [noise sd].
    rounds : int
        Clipping rounds at most, each on the previous fit's model (then a
        last fit).

    Returns
    -------
    CrossingFit, or None when no circle has a baseline on both sides or
    nothing is on the source.
    """
    u = np.asarray(u, dtype=float)
    y = np.asarray(signal, dtype=float)
    circle = np.asarray(circle, dtype=np.int64)
    n_total = len(u)
    if n_total == 0:
        return None
    ok = np.asarray(good, dtype=bool) & np.isfinite(y)
    flagged = 1.0 - np.count_nonzero(ok) / n_total
    n_c = int(circle.max()) + 1
    off = ok & (np.abs(u) > on_halfwidth)
    left = np.bincount(circle[off & (u < 0)], minlength=n_c)
    right = np.bincount(circle[off & (u > 0)], minlength=n_c)
    use = (left >= _MIN_SIDE) & (right >= _MIN_SIDE)
    if not use.any():
        return None
    off &= use[circle]

    # baselines: a straight line per circle off the source, clipped
    keep = off.copy()
    sigma = np.nan
    for _ in range(3):
        a, b, m = _lines(u[keep], y[keep], circle[keep], n_c)
        r_off = y[off] - a[circle[off]] - b[circle[off]] * u[off]
        n_fit = np.count_nonzero(keep)
        dof = n_fit - 2 * np.count_nonzero(m[:, 0, 0] > 0)
        if dof <= 0:
            return None
        sigma = _robust_sd(r_off) * np.sqrt(n_fit / dof)
        new = off.copy()
        new[off] = np.abs(r_off) < clip * sigma
        if np.array_equal(new, keep):
            break
        keep = new
    if not sigma > 0:
        return None
    m_inv = np.linalg.inv(np.where(m[:, :1, :1] > 0, m, np.eye(2)))

    on = ok & ~(np.abs(u) > on_halfwidth) & use[circle]
    if not on.any():
        return None
    uo, co = u[on], circle[on]
    zo = y[on] - a[co] - b[co] * uo
    n_bins = int(np.ceil(2 * on_halfwidth / bin_width))
    bo = np.clip(((uo + on_halfwidth) / bin_width).astype(np.int64), 0, n_bins - 1)

    sel = np.ones(len(uo), dtype=bool)
    amp, delta = 0.0, 0.0
    converged = False
    for round_ in range(rounds + 1):  # the last fit is always on the final selection
        nb = np.bincount(bo[sel], minlength=n_bins).astype(float)
        filled = nb > 0
        su = np.bincount(bo[sel], uo[sel], n_bins)[filled]
        suu = np.bincount(bo[sel], uo[sel] ** 2, n_bins)[filled]
        sz = np.bincount(bo[sel], zo[sel], n_bins)[filled]
        n_b = nb[filled]
        ub = su / n_b
        vb = np.maximum(suu / n_b - ub * ub, 0.0)
        zb = sz / n_b
        amp, delta, converged, jac = _profile_fit(ub, vb, zb, n_b, profile, delta, max_shift)
        if round_ == rounds:
            break
        model = amp * profile.value(uo - delta)
        # the profile is no better than the forward model: a residual
        # below MODEL_FLOOR of the peak is never a glitch
        new = np.abs(zo - model) < max(clip * sigma, MODEL_FLOOR * abs(amp))
        if np.array_equal(new, sel):
            break
        sel = new
    # the final binned model, chi-square and covariance
    x = ub - delta
    g, _, g2 = profile.derivatives(x)
    mb = amp * (g + 0.5 * g2 * vb)
    w = n_b / sigma**2
    chi2 = float(np.sum(w * (zb - mb) ** 2))
    h = (jac.T * w) @ jac
    h_inv = np.linalg.inv(h)
    # the baselines' errors, propagated: each circle's line (a, b) moves
    # the fit by -H^-1 / sigma^2 G_c (a, b), G_c = sum over the circle's
    # samples of J_bin(i) (1, u_i)
    filled_idx = np.flatnonzero(filled)
    pos = np.full(n_bins, -1)
    pos[filled_idx] = np.arange(len(filled_idx))
    ji = jac[pos[bo[sel]]]
    cs, us = co[sel], uo[sel]
    gmat = np.zeros((n_c, 2, 2))
    for p in range(2):
        gmat[:, p, 0] = np.bincount(cs, ji[:, p], n_c)
        gmat[:, p, 1] = np.bincount(cs, ji[:, p] * us, n_c)
    inner = np.einsum("cij,cjk,clk->il", gmat, m_inv * use[:, None, None], gmat) / sigma**2
    cov = h_inv + h_inv @ inner @ h_inv
    n_used = int(np.count_nonzero(sel))
    return CrossingFit(delta=float(delta), amplitude=float(amp), cov=cov,
                       chi2_red=chi2 / max(len(n_b) - 2, 1), n_samples=n_used,
                       n_circles=int(np.count_nonzero(use)), flagged_fraction=float(flagged),
                       n_clipped=int(len(sel) - n_used + np.count_nonzero(off & ~keep)),
                       noise=float(sigma), converged=bool(converged))


def _lines(u, y, c, n_c):
    """Least-squares lines ``a + b u`` per circle; their normal matrices."""
    s0 = np.bincount(c, minlength=n_c).astype(float)
    su = np.bincount(c, u, n_c)
    suu = np.bincount(c, u * u, n_c)
    sy = np.bincount(c, y, n_c)
    suy = np.bincount(c, u * y, n_c)
    det = s0 * suu - su * su
    ok = det > 0
    safe = np.where(ok, det, 1.0)
    a = np.where(ok, (suu * sy - su * suy) / safe, 0.0)
    b = np.where(ok, (s0 * suy - su * sy) / safe, 0.0)
    m = np.stack([np.stack([s0, su], -1), np.stack([su, suu], -1)], -2)
    m[~ok] = 0.0
    return a, b, m


def _profile_fit(ub, vb, zb, n_b, profile, delta, max_shift, iterations=30):
    """Gauss-Newton for (amplitude, delta) on the binned profile.

    Each bin's model is the profile averaged over its samples, to second
    order: ``A [g(u_b - delta) + g''(u_b - delta) v_b / 2]`` with ``u_b``
    and ``v_b`` the mean and variance of the bin's phases. The amplitude
    is solved exactly at each step (the model is linear in it).
    """
    converged = False

    def at(delta):
        g, g1, g2 = profile.derivatives(ub - delta)
        shape = g + 0.5 * g2 * vb
        amp = float(np.sum(n_b * shape * zb) / np.sum(n_b * shape * shape))
        return amp, np.stack([shape, -amp * g1], axis=1)

    for _ in range(iterations):
        amp, jac = at(delta)
        r = zb - amp * jac[:, 0]
        h = (jac.T * n_b) @ jac
        try:
            step = np.linalg.solve(h, (jac.T * n_b) @ r)
        except np.linalg.LinAlgError:
            return amp, delta, False, jac
        d = float(np.clip(step[1], -0.25 * max_shift, 0.25 * max_shift))
        delta += d
        if abs(delta) > max_shift:
            return amp, delta, False, jac
        if abs(d) < 1e-7 * max_shift:
            converged = True
            break
    amp, jac = at(delta)
    return amp, delta, converged, jac


# ---------------------------------------------------------------------------
# The driver: sources in, tables out.
# ---------------------------------------------------------------------------


@dataclass
class Detections:
    """What :func:`detect` found.

    Attributes
    ----------
    detections : astropy.table.Table
        Columns :data:`DETECT_COLUMNS`, sorted by ring, detector, planet.
    rings : astropy.table.Table
        The ring table (:data:`~planck_bayes.mission.rings.RING_COLUMNS`):
        every pointing period of the data, its mid epoch and mean spin axis.
    config : Config
    counts : dict
        Candidates examined, and those dropped: ``empty`` (no sample in
        the windows), ``no_baseline`` (no circle with a baseline on both
        sides), ``not_converged`` and ``below_snr`` (``noise.snr_min``);
        ``samples``: the samples in the windows; ``clock_rings``: the rings
        :func:`mission_ends` added; before the candidates were counted:
        ``undetectable`` (the table's noise says so) and ``confused`` (a
        brighter planet's crossing within the window).
    """

    detections: Table
    rings: Table
    config: object
    counts: dict


def _check_detectors(source, fp: FocalPlane) -> np.ndarray:
    names = [str(n) for n in source.detectors]
    unknown = [n for n in names if n not in fp]
    if unknown:
        raise InputError(f"{_name(source)}: detector", unknown[0],
                         "unknown to the focal plane (the mission's [focal_plane])")
    return np.array([fp.index(n) for n in names], dtype=np.int64)


def _name(source) -> str:
    return str(getattr(source, "path", "TOD"))


def _mid_jd(source, t):
    """Two-part TDB JD of ``t`` [s from the source's epoch]."""
    tt = source.epoch.time(np.asarray(t, dtype=float)).tdb
    return np.asarray(tt.jd1, dtype=float), np.asarray(tt.jd2, dtype=float)


class _Reader:
    """Reads a detector's windows with few calls, in memory bounded by
    :data:`_READ_BUDGET` samples over all detectors.

    The first read of a detector spans one ring's windows. When most of
    what it returned lies in the windows (a file holding only windows),
    later reads span as many rings as the detector's share of the budget
    holds, kept until a window falls beyond them; when little of it does
    (a full stream), every later window is read by itself."""

    def __init__(self, source):
        self.source = source
        self.cap = _READ_BUDGET // max(len(source.detectors), 1)
        self.per_window = set()
        self.density = {}
        self.cache = {}

    def read(self, det: str, t_lo, t_hi):
        src = self.source
        a, b = float(np.min(t_lo)), float(np.max(t_hi))
        if det in self.per_window:
            parts = [src.window(det, float(x), float(y)) for x, y in zip(t_lo, t_hi)]
            t = np.concatenate([p.t for p in parts])
            y = np.concatenate([p.signal for p in parts])
            ok = np.concatenate([p.good for p in parts])
            return _checked(det, t, y, ok)
        held = self.cache.get(det)
        if held is not None and held[0] <= a and b <= held[1]:
            return held[2:]
        dens = self.density.get(det)
        end = b if dens is None else max(b, min(a + self.cap / dens, src.t_stop))
        w = src.window(det, a, end)
        got = _checked(det, w.t, w.signal, w.good)
        self.cache[det] = (a, end) + got
        if dens is None and len(got[0]):  # an empty first read says nothing of the density
            self.density[det] = len(got[0]) / max(end - a, 1e-9)
        return got

    def first_use(self, det: str, n_read: int, n_used: int) -> None:
        """After a detector's first read: a full stream goes window by window."""
        if det not in self.per_window and n_read > 20 * n_used + 1000:
            self.per_window.add(det)
            self.cache.pop(det, None)


def _checked(det, t, y, ok):
    t = np.asarray(t, dtype=float) if t is not None else None
    if t is None or t.ndim != 1 or len(t) != len(y) or len(ok) != len(y):
        raise InputError(f"detector {det}: time stamps", None if t is None else f"{len(t)} of them",
                         f"a stream needs one time stamp per sample ({len(y)} samples)")
    if len(t) and not (np.all(np.isfinite(t)) and np.all(np.diff(t) > 0)):
        raise InputError(f"detector {det}: time stamps", "not finite or not increasing",
                         "must increase strictly")
    return t, np.asarray(y, dtype=float), np.asarray(ok, dtype=bool)


def _windows(t_knots, phi_knots, t0, t1, psi_c, half):
    """Circles whose window ``psi_c + 2 pi n +- half`` lies in ``[t0, t1]``:
    their ``n`` and their windows' times."""
    phi0, phi1 = np.interp([t0, t1], t_knots, phi_knots)
    n_lo = int(np.ceil((phi0 - psi_c + half) / (2 * np.pi)))
    n_hi = int(np.floor((phi1 - psi_c - half) / (2 * np.pi)))
    n = np.arange(n_lo, n_hi + 1)
    centre = psi_c + 2 * np.pi * n
    return n, np.interp(centre - half, phi_knots, t_knots), np.interp(centre + half, phi_knots, t_knots)


def _select(t, t_lo, t_hi):
    """Indices of ``t`` inside each window, and each one's window."""
    lo = np.searchsorted(t, t_lo, side="left")
    hi = np.searchsorted(t, t_hi, side="right")
    lens = np.maximum(hi - lo, 0)
    total = int(lens.sum())
    which = np.repeat(np.arange(len(lo)), lens)
    start = np.repeat(lo - np.concatenate([[0], np.cumsum(lens)[:-1]]), lens)
    return start + np.arange(total), which


def mission_ends(config) -> RingTable:
    """The configured mission's first and last rings (0 and
    ``mission.n_rings - 1``): their mid epochs and spin axes from the
    ``[attitude]`` table, else from ``mission.start``, ``ring_hours`` and
    the scanning law (:mod:`planck_bayes.mission.scanning`, as the
    simulator's nominal axes). They set the mission time ``t`` of eq. (1)
    (:class:`~planck_bayes.model.clock.MissionClock`: the ring table's
    first and last epochs)."""
    import astropy.units as u

    from planck_bayes.mission import ephemeris as _eph
    from planck_bayes.mission.attitude import read_attitude
    from planck_bayes.mission.scanning import get_law

    m = config.mission
    ends = np.array([0, m.n_rings - 1], dtype=np.int64)
    if config.attitude.file:
        att = read_attitude(config.attitude.file, time_scale=config.attitude.time_scale).head(m.n_rings)
        table = att.ring_table()
        return RingTable(ends, table.jd_tdb[ends], table.spin_lon[ends], table.spin_lat[ends])
    jd = _eph.to_jd_tdb(config.start_time + (ends + 0.5) * m.ring_hours * u.hour)
    lambda0 = (float(_eph.sun_longitude(config.start_time, observer=observer_of(config))) + 180.0) * DEG
    sc = config.scanning
    law = get_law(m.strategy, theta_arcmin=sc.theta_arcmin, amplitude_deg=sc.amplitude_deg,
                  n_s=sc.n_s, n_p=sc.n_p)
    lon, lat = law.spin_axis(ends, lambda0)
    return RingTable(ends, np.asarray(jd, dtype=float), np.asarray(lon, float), np.asarray(lat, float))


def detect(sources, config, *, focal_plane: FocalPlane | None = None, progress=None,
           mission_clock: bool = True) -> Detections:
    """The detection list of time-ordered data.

    Parameters
    ----------
    sources : sequence of TodSource
        Readers of the data (:mod:`planck_bayes.tod.streams`), any number
        of files; their pointing periods must not repeat a ring.
    config : Config
        The mission: focal plane, boresight angle, planets, observer,
        spin rate, ``noise.snr_min``, ``[tod] window_fwhm``, an
        ``[attitude]`` table when the files carry no pointing periods.
    focal_plane : FocalPlane, optional
        Default the configuration's.
    progress : callable, optional
        ``progress(iterable, total=, desc=)`` wrapping the loop over
        periods (e.g. tqdm).
    mission_clock : bool
        Add the configured mission's first and last rings
        (:func:`mission_ends`) to the ring table when the data do not
        hold them, so that the mission time of eq. (1) -- the drifts'
        ``t`` -- is the mission's, as ``simulate``'s ring table makes it;
        False: the ring table holds the data's periods only (``t`` then
        spans the data).

    Returns
    -------
    Detections

    Raises
    ------
    InputError
        A detector unknown to the focal plane; pointing that does not
        cover the data; no pointing period in the data; a continuous scan
        without periods; every candidate's windows empty; a ring repeated
        between sources.
    """
    fp = focal_plane_of(config) if focal_plane is None else focal_plane
    boresight = config.mission.boresight_deg * DEG
    window_fwhm = float(config.tod.window_fwhm)
    if window_fwhm < ON_SOURCE_FWHM + 1.0:
        raise InputError("tod.window_fwhm", window_fwhm,
                         f"detect needs windows of at least {ON_SOURCE_FWHM + 1:g} FWHM on each side "
                         f"of a crossing ({ON_SOURCE_FWHM:g} on the source, the rest for its baseline)")
    rows, ring_parts = [], []
    counts = dict(candidates=0, empty=0, no_baseline=0, not_converged=0, below_snr=0, samples=0,
                  undetectable=0, confused=0)
    for source in sources:
        r, rt = _detect_source(source, config, fp, boresight, window_fwhm, counts, progress)
        rows.extend(r)
        ring_parts.append(rt)
    if counts["candidates"] and counts["empty"] == counts["candidates"]:
        raise InputError("TOD windows", f"{counts['candidates']} predicted crossings",
                         "every window is empty: no sample of the crossing's detector near any "
                         "predicted crossing (the data and the pointing do not belong together?)")
    ring = np.concatenate([p[0] for p in ring_parts])
    order = np.argsort(ring, kind="stable")
    ring = ring[order]
    if (np.diff(ring) == 0).any():
        raise InputError("pointing periods: ring", int(ring[np.flatnonzero(np.diff(ring) == 0)[0]]),
                         "appears in two sources")
    jd = np.concatenate([p[1] for p in ring_parts])[order]
    lon = np.concatenate([p[2] for p in ring_parts])[order]
    lat = np.concatenate([p[3] for p in ring_parts])[order]
    counts["clock_rings"] = []
    if mission_clock:
        ends = mission_ends(config)
        for k in range(2):
            r, e = int(ends.ring[k]), float(ends.jd_tdb[k])
            before = r < ring[0] and e < jd[0]
            after = r > ring[-1] and e > jd[-1]
            if before or after:
                at = 0 if before else len(ring)
                ring = np.insert(ring, at, r)
                jd = np.insert(jd, at, e)
                lon = np.insert(lon, at, ends.spin_lon[k])
                lat = np.insert(lat, at, ends.spin_lat[k])
                counts["clock_rings"].append(r)
    rings = RingTable(ring, jd, lon, lat)
    rings.validate(source="detect: ring table")
    return Detections(_table(rows), rings.to_table(), config, counts)


def _detect_source(source, config, fp, boresight, window_fwhm, counts, progress):
    name = _name(source)
    det_idx = _check_detectors(source, fp)
    periods = pointing_periods(source, config, boresight=boresight)
    n_p = len(periods)
    # pass 1: each period's reported axis
    axes = np.empty((n_p, 3))
    for k in range(n_p):
        att = period_attitude(source, float(periods.t_start[k]), float(periods.t_stop[k]))
        axes[k] = period_axis(att, periods.t_start[k], periods.t_stop[k], boresight=boresight)[0]
    jd1, jd2 = _mid_jd(source, periods.t_mid)
    jd_mid = jd1 + jd2
    planets = tuple(str(p).lower() for p in config.mission.planets)
    geo = planet_geometry(planets, jd_mid, aberration=config.mission.aberration,
                          observer=observer_of(config))
    # the candidates: first the (period, planet) pairs whose planet is near
    # the FRP's circle (the focal plane's extent plus the beams), then
    # every detector of those, vectorised
    cos_a = np.einsum("prk,rk->pr", geo.vectors, axes)
    alpha_p = np.arccos(np.clip(cos_a, -1.0, 1.0))
    reach = np.hypot(fp.x[det_idx], fp.y[det_idx]).max() + CANDIDATE_FWHM * fp.fwhm[det_idx].max()
    Q, P = np.nonzero(np.abs(alpha_p - boresight) < reach + _COARSE_MARGIN)
    order = np.argsort(P, kind="stable")
    P, Q = P[order], Q[order]
    n_d = len(det_idx)
    P, Q = np.repeat(P, n_d), np.repeat(Q, n_d)
    D = np.tile(np.arange(n_d), len(P) // max(n_d, 1))
    j = det_idx[D]
    psi_c, eta = transit(axes[P], geo.vectors[Q, P], fp.x[j], fp.y[j], boresight=boresight)
    keep = np.abs(eta) < CANDIDATE_FWHM * fp.fwhm[j]
    P, D, Q, psi_c, eta = P[keep], D[keep], Q[keep], psi_c[keep], eta[keep]
    P, D, Q, psi_c, eta = _detectable(P, D, Q, psi_c, eta, det_idx, fp, geo, planets, config,
                                      boresight, window_fwhm, counts)
    counts["candidates"] += len(P)
    sigma_nu = float(config.noise.sigma_nu_arcsec)  # eq. (9)'s floor [arcsec]
    reader = _Reader(source)
    first_done = set()
    rows = []
    by_period = np.split(np.arange(len(P)), np.flatnonzero(np.diff(P)) + 1) if len(P) else []
    loop = by_period if progress is None else progress(by_period, total=len(by_period),
                                                          desc=f"detect {Path(name).name}")
    for cand in loop:
        k = int(P[cand[0]])
        t0, t1 = float(periods.t_start[k]), float(periods.t_stop[k])
        att = period_attitude(source, t0, t1)
        _, t_knots, phi_knots, _, still = period_axis(att, t0, t1, boresight=boresight)
        for d in np.unique(D[cand]):
            mine = cand[D[cand] == d]
            det = str(source.detectors[d])
            jj = int(det_idx[d])
            fwhm = float(fp.fwhm[jj])
            plan = []
            for c in mine:
                q = geo.vectors[Q[c], k]
                alpha_p = float(np.arccos(np.clip(np.dot(q, axes[k]), -1.0, 1.0)))
                alpha_d = alpha_p - float(eta[c])
                scale = float(np.sqrt(np.sin(alpha_d) * np.sin(alpha_p)))
                half = window_fwhm * fwhm / scale
                n, lo, hi = _windows(t_knots, phi_knots, t0 + EDGE_S, t1 - EDGE_S,
                                     float(psi_c[c]), half)
                plan.append((c, scale, half, n, lo, hi))
            plan = [p for p in plan if len(p[3])]
            counts["empty"] += len(mine) - len(plan)
            if not plan:
                continue
            t, y, ok = reader.read(det, np.concatenate([p[4] for p in plan]),
                                   np.concatenate([p[5] for p in plan]))
            n_used = 0
            for c, scale, half, n, lo, hi in plan:
                idx, which = _select(t, lo, hi)
                n_used += len(idx)
                counts["samples"] += len(idx)
                if not len(idx):
                    counts["empty"] += 1
                    continue
                ts = t[idx]
                phi = sample_phase(att, t_knots, phi_knots, ts, boresight=boresight, still=still)
                u = phi - float(psi_c[c]) - 2 * np.pi * n[which]
                shift = fwhm / scale
                profile = Profile(float(eta[c]), float(geo.radius[Q[c], k]),
                                  fwhm * FWHM_TO_SIGMA, scale, (ON_SOURCE_FWHM + 2.0) * shift)
                fit = fit_crossing(u, which, y[idx], ok[idx], profile=profile,
                                   on_halfwidth=ON_SOURCE_FWHM * fwhm / scale,
                                   bin_width=BIN_FWHM * fwhm / scale, max_shift=shift)
                if fit is None:
                    counts["no_baseline"] += 1
                    continue
                if not fit.converged or not np.all(np.isfinite(fit.cov)) or fit.cov[0, 0] <= 0:
                    counts["not_converged"] += 1
                    continue
                snr = fit.amplitude / fit.amplitude_err
                if not snr >= config.noise.snr_min:
                    counts["below_snr"] += 1
                    continue
                fit_err = fit.delta_err / ARCSEC
                rows.append((int(periods.ring[k]), float(jd_mid[k] - MJD_TO_JD), det,
                             int(fp.channel_ghz[jj]), planets[Q[c]],
                             float(np.mod(psi_c[c] + fit.delta, 2 * np.pi) / DEG),
                             float(np.hypot(fit_err, sigma_nu)), fit.amplitude, fit.amplitude_err,
                             float(snr), fit_err, fit.chi2_red, fit.n_samples, fit.n_circles,
                             fit.flagged_fraction,
                             fit.noise))
            if det not in first_done and len(t):
                reader.first_use(det, len(t), n_used)
                first_done.add(det)
    lon, lat = vector_to_lonlat(axes)
    return rows, (periods.ring, jd_mid, lon, lat)


def _detectable(P, D, Q, psi_c, eta, det_idx, fp, geo, planets, config, boresight, window_fwhm,
                counts):
    """The candidates a ring could detect, and not confused with another planet.

    Detectable: the predicted peak (the disc in the beam at ``|eta|`` less
    a quarter beam, for the calibration's offsets) over the table's ring
    noise (:func:`~planck_bayes.model.photometry.ring_noise`, the
    simulator's) at least ``noise.snr_min / 3``. Confused: another
    planet's predicted crossing on the same ring and detector within the
    window plus the source's half-width, and brighter -- its signal would
    be fitted as this one's (counted in ``counts["confused"]``).
    """
    from planck_bayes.model.photometry import brightness_temperature, ring_noise

    if not len(P):
        return P, D, Q, psi_c, eta
    j = det_idx[D]
    t_b = np.zeros(len(P))
    table = config.brightness_table()
    for k, planet in enumerate(planets):
        sel = Q == k
        if sel.any():
            t_b[sel] = brightness_temperature(planet, fp.channel_ghz[j[sel]], table)
    sigma_b = fp.sigma_beam[j]
    near = np.maximum(np.abs(eta) - 0.25 * fp.fwhm[j], 0.0)
    peak = disc_beam_response(near, geo.radius[Q, P], sigma_b, t_b)
    noise = ring_noise(fp.net_k_sqrt_s[j], fp.fwhm[j], boresight + fp.y[j],
                       n_circles=config.noise.n_circles, spin_rpm=config.noise.spin_rpm)
    keep = peak / noise >= config.noise.snr_min / 3.0
    counts["undetectable"] = counts.get("undetectable", 0) + int(np.count_nonzero(~keep))
    P, D, Q, psi_c, eta, peak, j = (a[keep] for a in (P, D, Q, psi_c, eta, peak, j))
    # confusion: pairs on one (period, detector) -- few; sort to find them
    key = P.astype(np.int64) * (len(det_idx) + 1) + D
    order = np.argsort(key, kind="stable")
    confused = np.zeros(len(P), dtype=bool)
    same = np.flatnonzero(np.diff(key[order]) == 0)
    reach = (window_fwhm + ON_SOURCE_FWHM) * fp.fwhm[j]  # on the sky; phase ~ sky / sin(85 deg)
    for i in same:
        a, b = order[i], order[i + 1]
        dpsi = abs(np.mod(psi_c[a] - psi_c[b] + np.pi, 2 * np.pi) - np.pi) * np.sin(boresight)
        if Q[a] != Q[b] and dpsi < reach[a]:
            confused[a if peak[a] < peak[b] else b] = True
    counts["confused"] = counts.get("confused", 0) + int(np.count_nonzero(confused))
    ok = ~confused
    return P[ok], D[ok], Q[ok], psi_c[ok], eta[ok]


_UNITS = {"mjd_tdb": "d", "phase_deg": "deg", "phase_err_arcsec": "arcsec",
          "phase_fit_err_arcsec": "arcsec", "amplitude_k": "K",
          "amplitude_err_k": "K", "noise_k": "K"}
_DTYPES = (np.int32, float, str, np.int32, str, float, float, float, float, float, float, float,
           np.int64, np.int32, float, float)


def _table(rows) -> Table:
    cols = list(zip(*rows)) if rows else [[] for _ in DETECT_COLUMNS]
    t = Table()
    for name, dtype, col in zip(DETECT_COLUMNS, _DTYPES, cols):
        t[name] = np.asarray(col, dtype=dtype if dtype is not str else "U16")
        if name in _UNITS:
            t[name].unit = _UNITS[name]
    if len(t):
        t.sort(["ring", "detector", "planet"])
    return t


def write_detections(result: Detections, path, *, meta: dict | None = None) -> list[Path]:
    """Write the detection list (ECSV, or CSV when ``path`` ends ``.csv``)
    and the ring table ``STEM.rings.ecsv`` beside it, atomically, as
    ``planck-bayes lsq`` and ``sample`` read them; the ECSV's metadata
    holds the configuration (as the simulator's does). Returns the paths."""
    from planck_bayes import __version__
    from planck_bayes._io import atomic_path, companion
    from planck_bayes.detections.csv import write_detections_csv

    path = Path(path)
    det_path = path if path.suffix else path.with_name(path.name + ".ecsv")
    ring_path = companion(det_path, "rings", ".ecsv")
    common = {"package": "planck_bayes", "version": __version__, "seed": int(result.config.seed),
              "config": json.loads(json.dumps(result.config.to_dict()))}
    rings = result.rings.copy(copy_data=False)
    rings.meta = dict(common, kind="rings")
    det = result.detections.copy(copy_data=False)
    det.meta = dict(common, kind="detections", rings_file=ring_path.name,
                    detect=dict(meta or {}, counts=result.counts))
    if det_path.suffix.lower() == ".csv":
        write_detections_csv(det, det_path)
    else:
        with atomic_path(det_path, ".tmp") as tmp:
            det.write(tmp, format="ascii.ecsv", overwrite=True)
    with atomic_path(ring_path, ".tmp") as tmp:
        rings.write(tmp, format="ascii.ecsv", overwrite=True)
    return [det_path, ring_path]
