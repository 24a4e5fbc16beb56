"""The paper's least-squares calibration (its Section 3).

The method, step by step, as the paper describes it:

a. reference phase and roll -- offsets and drifts from the phase
   differences of the detections (eqs. 2-4), by non-linear least squares
   (Gauss-Newton on the exact forward model; eq. 4 is its linearisation);
b. boresight angle -- for each detector and each planetary transit of the
   focal plane, a fit of the cross-scan transit (amplitude against
   ordinate over the rings, Gaussian beam of the detector's FWHM) whose
   peak is that detector's offset in opening angle; per transit, the
   weighted mean over the detectors of the top four frequency channels;
   a straight-line fit over the transits (eq. 7);
c. a and b iterated until no parameter moves by more than ``tol`` times
   its formal error (default 1e-3) between iterations;
d. the focal plane: per detector and per transit, the offsets in the
   current scan and cross-scan directions, turned to the nominal
   directions with the roll at that epoch (eq. 8), combined over transits
   by weighted mean; a bias estimated by simulation can be removed.

Predictions use the package's one forward model
(:func:`planck_bayes.model.geometry.transit`) with the detectors at their
nominal positions. The formal covariance of a and b is block-diagonal,
as the two are separate fits in the paper's method.

Choices the paper leaves open, made here and documented:

* The Gaussian fit has two free parameters (peak amplitude and peak
  ordinate); the width is the detector's beam. Its weights use the
  effective variance ``sigma_A^2 + (dA/deta)^2 sigma_pointing^2``, so the
  known per-ring pointing error (star tracker, nutation) enters the
  formal error of the peak. A cross-scan fit needs at least three
  detections.
* The epoch of a transit's boresight value is the mean mission time of
  the detections used (eq. 7's mean ring).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from planck_bayes.errors import PlanckBayesError
from planck_bayes.mission.focalplane import TOP_FOUR_CHANNELS
from planck_bayes.model.geometry import (
    CalibrationParameters,
    detector_expansion,
    paper_nominal_offsets,
    roll_offsets,
    transit,
)
from planck_bayes.detections.observations import Observations

__all__ = [
    "NotConstrainedError",
    "CrossScanFits",
    "FocalPlaneSolution",
    "LSQResult",
    "predict",
    "fit_phases",
    "fit_cross_scan",
    "disc_factor",
    "solve",
    "solve_single_transit",
]

NAMES = CalibrationParameters.NAMES
_PHASE_PARAMS = ("psi_ref0", "psi_ref1", "rho0", "rho1")
_H = 1e-6  # step of the numerical derivatives [rad]


class NotConstrainedError(PlanckBayesError, ValueError):
    """The data do not constrain a parameter (named in ``parameter``)."""

    def __init__(self, parameter: str, reason: str):
        self.parameter = parameter
        self.reason = reason
        super().__init__(f"parameter {parameter!r} is not constrained: {reason}")

    def __reduce__(self):  # picklable across process pools
        return (type(self), (self.parameter, self.reason))


def _wrap(a):
    return (a + np.pi) % (2.0 * np.pi) - np.pi


def predict(obs: Observations, theta: CalibrationParameters):
    """Expected phase and ordinate of every detection [rad] with the
    detectors at their nominal positions."""
    psi_ref, d_alpha, rho = theta.at(obs.t)
    return transit(obs.spin, obs.planet_vec, obs.x, obs.y,
                   boresight=obs.boresight + d_alpha, psi_ref=psi_ref, roll=rho)


def _solve_normal(normal, rhs, names, what):
    """Solve N p = b, naming the parameter of a (near-)null direction."""
    scale = np.sqrt(np.abs(np.diag(normal)))
    for k, s in enumerate(scale):
        if not np.isfinite(s) or s == 0:
            raise NotConstrainedError(names[k], f"no information on it in the {what}")
    corr = normal / np.outer(scale, scale)
    w, v = np.linalg.eigh(corr)
    if w[0] < 1e-10 * w[-1]:
        k = int(np.argmax(np.abs(v[:, 0])))
        raise NotConstrainedError(
            names[k], f"the {what} is singular (condition {w[-1] / max(w[0], 1e-300):.1e})"
        )
    cov = (v / w) @ v.T / np.outer(scale, scale)
    return cov @ rhs, cov


def _with(theta: CalibrationParameters, **changes) -> CalibrationParameters:
    values = {n: getattr(theta, n) for n in NAMES}
    values.update(changes)
    return CalibrationParameters(**values)


def fit_phases(obs: Observations, theta: CalibrationParameters, *, drifts=True, max_iter=10):
    """Step a: reference phase and roll from the phase differences.

    Returns
    -------
    theta : CalibrationParameters
        ``theta`` with psi_ref and rho (offsets, and drifts if asked)
        replaced by their least-squares values.
    cov : ndarray, shape (k, k)
        Formal covariance of the fitted parameters [rad^2].
    names : tuple of str
    """
    names = _PHASE_PARAMS if drifts else ("psi_ref0", "rho0")
    if drifts and np.ptp(obs.t) == 0:
        raise NotConstrainedError("psi_ref1", "all detections are on one ring epoch; drifts need "
                                  "detections spread over the mission (use drifts=False)")
    w = 1.0 / obs.phase_err**2
    cov = None
    for _ in range(max_iter):
        phase_e, _ = predict(obs, theta)
        r = _wrap(obs.phase - phase_e)
        up, _ = predict(obs, _with(theta, rho0=theta.rho0 + _H))
        dn, _ = predict(obs, _with(theta, rho0=theta.rho0 - _H))
        g = _wrap(up - dn) / (2 * _H)
        cols = {"psi_ref0": np.ones_like(obs.t), "psi_ref1": obs.t, "rho0": g, "rho1": g * obs.t}
        jac = np.stack([cols[n] for n in names], axis=1)
        normal = jac.T @ (jac * w[:, None])
        step, cov = _solve_normal(normal, jac.T @ (w * r), names, "phase normal matrix")
        theta = _with(theta, **{n: getattr(theta, n) + s for n, s in zip(names, step)})
        if np.all(np.abs(step) < 1e-6 * np.sqrt(np.diag(cov))):
            break
    return theta, cov, names


@dataclass(frozen=True)
class CrossScanFits:
    """Gaussian fits of the cross-scan transits, one per (detector, transit).

    Attributes
    ----------
    det, transit : ndarray of int, shape (G,)
    delta, delta_err : ndarray, shape (G,) [rad]
        Peak ordinate: the detector's opening angle minus the predicted one.
    amplitude : ndarray, shape (G,) [K]
    t : ndarray, shape (G,)
        Mean mission time of the group's detections.
    n : ndarray of int, shape (G,)
    ok : ndarray of bool, shape (G,)
        Fits with at least three detections and a positive-definite
        normal matrix.
    """

    det: np.ndarray
    transit: np.ndarray
    delta: np.ndarray
    delta_err: np.ndarray
    amplitude: np.ndarray
    t: np.ndarray
    n: np.ndarray
    ok: np.ndarray


def disc_factor(obs: Observations) -> np.ndarray:
    """Peak response of each detection's planetary disc relative to a unit
    point-source normalisation: ``1 - exp(-R^2 / 2 sigma_b^2)``, shape (N,).

    The planet's distance changes during a cross-scan transit, and with it
    its disc; dividing the amplitudes by this factor (``correct_diameter``)
    takes that change out of the Gaussian fit."""
    return -np.expm1(-obs.radius**2 / (2 * obs.sigma_beam**2))


def fit_cross_scan(obs: Observations, eta, *, n_iter=8, correct_diameter=False) -> CrossScanFits:
    """Step b's inner fits, vectorised over all (detector, transit) groups.

    ``A = A0 exp(-(eta - delta)^2 / 2 sigma_b^2)``, Gauss-Newton from a
    linear fit of ``ln A + eta^2 / 2 sigma_b^2 = a + b eta``.

    Parameters
    ----------
    obs : Observations
    eta : ndarray, shape (N,)
        Predicted ordinates [rad].
    correct_diameter : bool
        Divide each amplitude (and its error) by the planet's disc factor
        on its ring (:func:`disc_factor`, relative to its mean over the
        group), so that the peak amplitude ``A0`` is constant over the
        transit. The paper's method does not (``False``): the change of
        the planet's apparent diameter across the transit then biases the
        peak ordinate by about ``sigma_b^2 d(ln A0)/d(eta)``, the cross-scan
        bias (docs/cross_scan_bias.md).
    """
    key = obs.det * max(obs.n_transits, 1) + obs.transit
    groups, g = np.unique(key, return_inverse=True)
    n_groups = len(groups)
    s2 = obs.sigma_beam**2
    amp, err = obs.amp, obs.amp_err
    if correct_diameter:
        f = disc_factor(obs)
        f = f / (np.bincount(g, weights=f, minlength=n_groups) / np.bincount(g, minlength=n_groups))[g]
        amp, err = amp / f, err / f

    def sums(v):
        return np.bincount(g, weights=v, minlength=n_groups)

    n = np.bincount(g, minlength=n_groups)
    # linear start on the log: weight (A / sigma_A)^2
    wl = (amp / err) ** 2
    ylog = np.log(np.maximum(amp, 1e-300)) + eta**2 / (2 * s2)
    u = eta / s2  # b * eta = delta/s2 * eta: regress on u with slope delta
    s0, s1, s11 = sums(wl), sums(wl * u), sums(wl * u * u)
    sy, s1y = sums(wl * ylog), sums(wl * u * ylog)
    det_ = s0 * s11 - s1 * s1
    ok = (n >= 3) & (det_ > 0)
    safe = np.where(ok, det_, 1.0)
    delta = np.where(ok, (s0 * s1y - s1 * sy) / safe, 0.0)
    a = np.where(ok, (s11 * sy - s1 * s1y) / safe, 0.0)
    s2_group = np.bincount(g, weights=s2, minlength=n_groups) / np.maximum(n, 1)
    amp0 = np.exp(np.minimum(a + delta**2 / (2 * np.where(ok, s2_group, 1.0)), 700.0))
    for _ in range(n_iter):
        d = eta - delta[g]
        e = np.exp(-d * d / (2 * s2))
        m = amp0[g] * e
        dm_dd = m * d / s2
        var = err**2 + (dm_dd * obs.sigma_pointing) ** 2
        w = 1.0 / var
        r = amp - m
        naa, nad, ndd = sums(w * e * e), sums(w * e * dm_dd), sums(w * dm_dd * dm_dd)
        ba, bd = sums(w * e * r), sums(w * dm_dd * r)
        dn = naa * ndd - nad * nad
        good = ok & (dn > 0)
        dn = np.where(good, dn, 1.0)
        step_a = np.where(good, (ndd * ba - nad * bd) / dn, 0.0)
        step_d = np.where(good, (naa * bd - nad * ba) / dn, 0.0)
        amp0 = amp0 + step_a
        delta = delta + step_d
        ok = good
    delta_err = np.where(ok, np.sqrt(naa / dn), np.inf)
    t = sums(obs.t) / np.maximum(n, 1)
    return CrossScanFits(
        det=groups // max(obs.n_transits, 1), transit=groups % max(obs.n_transits, 1),
        delta=delta, delta_err=delta_err, amplitude=amp0, t=t, n=n, ok=ok & np.isfinite(delta_err),
    )


def _boresight_points(obs: Observations, fits: CrossScanFits, channels):
    """Per transit, the weighted mean peak ordinate of the chosen channels."""
    chan = obs.focal_plane.channel_ghz[fits.det]
    use = fits.ok & np.isin(chan, channels)
    if not use.any():
        raise NotConstrainedError(
            "alpha_frp0",
            f"no cross-scan fit in the channels {', '.join(str(c) for c in channels)} GHz "
            "(no detections there, or fewer than three per transit)",
        )
    out = []
    for k in np.unique(fits.transit[use]):
        sel = use & (fits.transit == k)
        w = 1.0 / fits.delta_err[sel] ** 2
        mean = np.sum(w * fits.delta[sel]) / w.sum()
        # epoch: mean time of the detections used (eq. 7)
        tk = np.sum(fits.t[sel] * fits.n[sel]) / fits.n[sel].sum()
        out.append((int(k), tk, mean, 1.0 / np.sqrt(w.sum()), int(sel.sum())))
    return np.array(out, dtype=float).reshape(-1, 5)


@dataclass(frozen=True)
class FocalPlaneSolution:
    """Recovered detector offsets in the nominal frame (step d).

    Attributes
    ----------
    detectors : ndarray of str, shape (D,)
    dx, dy : ndarray, shape (D,) [rad]
        NaN where the detector has no usable transit.
    cov : ndarray, shape (D, 2, 2) [rad^2]
    n_transits : ndarray of int, shape (D,)
    per_transit : dict
        Arrays ``det``, ``transit``, ``t``, ``dx``, ``dy`` (nominal frame) of
        each (detector, transit) estimate.
    """

    detectors: np.ndarray
    dx: np.ndarray
    dy: np.ndarray
    cov: np.ndarray
    n_transits: np.ndarray
    per_transit: dict = field(default_factory=dict)

    @property
    def dx_err(self):
        return np.sqrt(self.cov[:, 0, 0])

    @property
    def dy_err(self):
        return np.sqrt(self.cov[:, 1, 1])


@dataclass(frozen=True)
class LSQResult:
    """The least-squares solution.

    Attributes
    ----------
    calibration : CalibrationParameters
        Estimated offsets (and drifts) [rad].
    names : tuple of str
        The fitted parameters, in the order of ``covariance``.
    covariance : ndarray, shape (k, k) [rad^2]
        Formal covariance (block-diagonal: phase fit, boresight line fit).
    n_iterations : int
    converged : bool
    boresight_points : ndarray, shape (P, 5)
        Per transit: transit, epoch t, boresight offset, its error [rad],
        number of detectors used.
    cross_scan : CrossScanFits
    focal_plane : FocalPlaneSolution or None
    """

    calibration: CalibrationParameters
    names: tuple
    covariance: np.ndarray
    n_iterations: int
    converged: bool
    boresight_points: np.ndarray
    cross_scan: CrossScanFits
    focal_plane: FocalPlaneSolution | None = None

    @property
    def errors(self) -> dict:
        """Formal 1-sigma errors keyed by parameter [rad]."""
        return dict(zip(self.names, np.sqrt(np.diag(self.covariance))))

    def estimate(self, name: str) -> float:
        return getattr(self.calibration, name)


def _fit_boresight(obs, theta, channels, drifts, correct_diameter):
    _, eta = predict(obs, theta)
    fits = fit_cross_scan(obs, eta, correct_diameter=correct_diameter)
    points = _boresight_points(obs, fits, channels)
    tk, val, err = points[:, 1], points[:, 2], points[:, 3]
    if drifts:
        if len(points) < 2 or np.ptp(tk) == 0:
            raise NotConstrainedError(
                "alpha_frp1", f"a drift needs boresight values at two epochs or more; "
                f"the data have {len(points)} transit(s) with top-channel fits"
            )
        jac = np.stack([np.ones_like(tk), tk], axis=1)
        names = ("alpha_frp0", "alpha_frp1")
    else:
        jac = np.ones((len(tk), 1))
        names = ("alpha_frp0",)
    w = 1.0 / err**2
    step, cov = _solve_normal(jac.T @ (jac * w[:, None]), jac.T @ (w * val), names,
                              "boresight line fit")
    theta = _with(theta, **{n: getattr(theta, n) + s for n, s in zip(names, step)})
    return theta, cov, names, points, fits


def solve(obs: Observations, *, drifts: bool = True, channels=TOP_FOUR_CHANNELS,
          start: CalibrationParameters | None = None, tol: float = 1e-3, max_iter: int = 50,
          focal_plane: bool = True, bias=None, correct_diameter: bool = False) -> LSQResult:
    """The paper's least-squares solution of a detection set.

    Parameters
    ----------
    obs : Observations
    drifts : bool
        Fit the drifts ``gamma_1`` as well as the offsets ``gamma_0``.
        ``False`` gives the instantaneous values (single-transit mode).
    channels : sequence of int
        Channels whose detectors define the boresight (the paper: the top
        four, 217-857 GHz).
    start : CalibrationParameters, optional
        Starting point (default zero offsets).
    tol : float
        Convergence: every parameter moves by less than ``tol`` times its
        formal error between two iterations of steps a and b.
    max_iter : int
    focal_plane : bool
        Also recover the detector offsets (step d).
    bias : ndarray, shape (D, 2), optional
        Bias of (dx, dy) per detector of ``obs.focal_plane`` [rad],
        estimated by simulation, subtracted from the focal-plane solution.
    correct_diameter : bool
        Not the paper's method: take the change of the planet's apparent
        diameter during each cross-scan transit out of the Gaussian fits
        (see :func:`fit_cross_scan`), which removes the cross-scan bias at
        its source.

    Returns
    -------
    LSQResult

    Raises
    ------
    NotConstrainedError
        A parameter the data do not constrain (named).
    """
    if len(obs) == 0:
        raise NotConstrainedError("psi_ref0", "there are no detections")
    theta = CalibrationParameters() if start is None else start
    converged = False
    for iteration in range(1, max_iter + 1):
        before = theta.as_vector()
        theta, cov_a, names_a = fit_phases(obs, theta, drifts=drifts)
        theta, cov_b, names_b, points, fits = _fit_boresight(obs, theta, channels, drifts,
                                                             correct_diameter)
        names = names_a + names_b
        err = np.sqrt(np.concatenate([np.diag(cov_a), np.diag(cov_b)]))
        moved = np.array([getattr(theta, n) for n in names]) - np.array(
            [before[NAMES.index(n)] for n in names])
        if np.all(np.abs(moved) < tol * err):
            converged = True
            break
    order = [n for n in NAMES if n in names]
    cov = np.zeros((len(names), len(names)))
    ka = len(names_a)
    cov[:ka, :ka] = cov_a
    cov[ka:, ka:] = cov_b
    idx = [names.index(n) for n in order]
    cov = cov[np.ix_(idx, idx)]
    fp_solution = _solve_focal_plane(obs, theta, fits, bias) if focal_plane else None
    return LSQResult(calibration=theta, names=tuple(order), covariance=cov,
                     n_iterations=iteration, converged=converged, boresight_points=points,
                     cross_scan=fits, focal_plane=fp_solution)


def _solve_focal_plane(obs: Observations, theta, fits: CrossScanFits, bias) -> FocalPlaneSolution:
    """Step d: detector offsets per transit, turned to nominal, combined."""
    fp = obs.focal_plane
    phase_e, _ = predict(obs, theta)
    r = _wrap(obs.phase - phase_e)
    w = 1.0 / obs.phase_err**2
    key = obs.det * max(obs.n_transits, 1) + obs.transit
    pos = np.searchsorted(fits.det * max(obs.n_transits, 1) + fits.transit, key)
    n_g = len(fits.det)
    sw = np.bincount(pos, weights=w, minlength=n_g)
    lead_shift = -np.bincount(pos, weights=w * r, minlength=n_g) / np.maximum(sw, 1e-300)
    lead_err = 1.0 / np.sqrt(np.maximum(sw, 1e-300))
    # current-frame offsets: solve the exact 2x2 Jacobian of (lead, alpha_d)
    # with respect to the rolled coordinates at each group's epoch
    psi_ref, d_alpha, rho = theta.at(fits.t)
    xr, yr = roll_offsets(fp.x[fits.det], fp.y[fits.det], rho)
    b = obs.boresight + d_alpha
    _, grad, _ = detector_expansion(xr, yr, b, step=_H, order=1)  # (G, (x, y, b), (alpha, lead))
    # rows d(lead), d(alpha_d); columns d/dx, d/dy
    j = np.stack([grad[:, :2, 1], grad[:, :2, 0]], axis=1)
    jinv = np.linalg.inv(j)
    meas = np.stack([lead_shift, fits.delta], axis=1)
    dxy_r = np.einsum("gij,gj->gi", jinv, meas)
    ok = fits.ok & np.isfinite(lead_err)
    cov_meas = np.zeros((n_g, 2, 2))
    cov_meas[:, 0, 0] = np.where(ok, lead_err**2, 1.0)
    cov_meas[:, 1, 1] = np.where(ok, fits.delta_err**2, 1.0)
    cov_r = jinv @ cov_meas @ np.transpose(jinv, (0, 2, 1))
    # eq. (8): to the nominal frame with the roll at the epoch
    dx0, dy0 = paper_nominal_offsets(dxy_r[:, 0], dxy_r[:, 1], rho)
    c, s = np.cos(rho), np.sin(rho)
    rot = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)
    cov0 = rot @ cov_r @ np.transpose(rot, (0, 2, 1))
    n_det = len(fp)
    info = np.zeros((n_det, 2, 2))
    vec = np.zeros((n_det, 2))
    counts = np.zeros(n_det, dtype=int)
    inv0 = np.linalg.inv(np.where(ok[:, None, None], cov0, np.eye(2)))
    est = np.stack([dx0, dy0], axis=1)
    np.add.at(info, fits.det[ok], inv0[ok])
    np.add.at(vec, fits.det[ok], np.einsum("gij,gj->gi", inv0[ok], est[ok]))
    np.add.at(counts, fits.det[ok], 1)
    cov = np.full((n_det, 2, 2), np.nan)
    dxy = np.full((n_det, 2), np.nan)
    have = counts > 0
    cov[have] = np.linalg.inv(info[have])
    dxy[have] = np.einsum("dij,dj->di", cov[have], vec[have])
    if bias is not None:
        dxy = dxy - np.asarray(bias, dtype=float)
    return FocalPlaneSolution(
        detectors=np.asarray(fp.names), dx=dxy[:, 0], dy=dxy[:, 1], cov=cov, n_transits=counts,
        per_transit={"det": fits.det[ok], "transit": fits.transit[ok], "t": fits.t[ok],
                     "dx": dx0[ok], "dy": dy0[ok]},
    )


def solve_single_transit(obs: Observations, transit_index: int, **kwargs) -> LSQResult:
    """Single-transit mode: the instantaneous offsets (no drifts) at the
    epoch of one planetary transit of the focal plane (the paper's Table 2).

    Raises
    ------
    NotConstrainedError
        For a transit index out of range, or a transit that does not
        constrain a parameter.
    """
    if not 0 <= transit_index < obs.n_transits:
        raise NotConstrainedError("transit", f"index {transit_index} not in 0..{obs.n_transits - 1}")
    kwargs.setdefault("focal_plane", False)
    return solve(obs.subset(obs.transit == transit_index), drifts=False, **kwargs)
