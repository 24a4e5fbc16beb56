"""Mission planning: the posterior's expected precision from its Fisher
(Laplace) information at the truth, over a grid of missions, in seconds
and without noise draws.

For one mission the forecast is built as the posterior itself is, on the
detection list the mission would give without noise
(:func:`~planck_bayes.simulation.simulator.simulate` with
``noise_free=True``: phases and amplitudes at their model values, the
detection errors and the selection those of the noise-free SNR):

* the posterior that ``planck-bayes sample`` fits by default
  (:func:`~planck_bayes.bayes.job.build_posterior`: the six globals, the
  ring errors and the groups' peak amplitudes marginalised, the
  configuration's priors), built with its reference at the truth;
* its Gauss-Newton Hessian at the truth, ``J^T Pi J + Lambda``
  (:meth:`~planck_bayes.bayes.posterior.density.Posterior.mode` with one step
  returns its inverse): at noise-free data the residuals vanish, so this
  is the Fisher information plus the prior precision, and its inverse is
  the expected posterior covariance;
* optionally the offsets of chosen detectors, with the rest of the focal
  plane at nominal (``"fixed"``) or every detector's offsets free under
  the gauge prior (``"free"``);
* the least squares' formal errors on the same list (cheap: one solve);
* the transit calendar (:func:`~planck_bayes.detections.transits.find_transits`)
  and the transit-free gaps within the mission, its edges included.

Speed: the planets are computed once for all the grid's missions, on one
hourly grid of epochs per group of start dates a whole number of rings
apart (:class:`SharedPlanets`), and the focal plane is read once. A
forecast mission's ring epochs are ``start + (k + 1/2) ring_hours`` in TDB
from the start's TDB date, which differs from the simulator's UTC
arithmetic by the periodic TDB - TT term (below 2 ms).
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import time
from dataclasses import dataclass, field

import numpy as np

from planck_bayes.bayes.posterior.density import GLOBAL_NAMES, Posterior
from planck_bayes.detections.observations import Observations
from planck_bayes.detections.transits import find_transits
from planck_bayes.errors import InputError
from planck_bayes.mission import ephemeris as _eph
from planck_bayes.config import Config
from planck_bayes.mission.ephemeris import PLANETS
from planck_bayes.mission.focalplane_io import focal_plane_of
from planck_bayes.mission.orbit import observer_of
from planck_bayes.mission.rings import PlanetGeometry, planet_geometry
from planck_bayes.model.drift import DriftModel
from planck_bayes.units import ARCSEC

__all__ = [
    "Grid",
    "SharedPlanets",
    "PointForecast",
    "noise_free_simulation",
    "fisher_covariance",
    "transit_gaps",
    "forecast_point",
    "forecast",
    "end_anchor",
    "posterior_mean",
    "monte_carlo_means",
]

_FOCAL_PLANE_MODES = ("fixed", "free")


@dataclass(frozen=True)
class Grid:
    """A grid of missions: the Cartesian product of ``axes`` applied to
    ``base`` through :meth:`Config.override`.

    Parameters
    ----------
    base : Config
    axes : dict
        ``{"section__key": [values...]}``, e.g. ``{"mission__start":
        ["2008-01-01", "2008-07-01"], "mission__strategy": ["sinusoidal",
        "precessional"]}``; the first key varies slowest.

    Raises
    ------
    InputError
        An empty axis, or a value the configuration rejects (named by
        its field).
    """

    base: Config
    axes: dict = field(default_factory=dict)

    def points(self) -> list[tuple[dict, Config]]:
        """``[(overrides, config), ...]`` in grid order."""
        for key, values in self.axes.items():
            if len(values) == 0:
                raise InputError(key.replace("__", "."), list(values), "an empty grid axis")
        keys = list(self.axes)
        out = []
        for combo in itertools.product(*(self.axes[k] for k in keys)):
            overrides = dict(zip(keys, combo))
            out.append((overrides, self.base.override(**overrides)))
        return out

    def __len__(self) -> int:
        return int(np.prod([len(v) for v in self.axes.values()])) if self.axes else 1


def _start_jd(config: Config) -> float:
    """TDB Julian date of ``mission.start``."""
    return float(_eph.to_jd_tdb(config.start_time))


class SharedPlanets:
    """The planets of many missions, computed once.

    Missions with the same ring length, aberration and observer whose
    starts are a whole number of rings apart (to 10 ms) share one grid of
    epochs ``base + (j + 1/2) ring_hours``; all of
    :data:`~planck_bayes.mission.ephemeris.PLANETS` are computed on it and
    each mission takes its slice and its planets.

    Parameters
    ----------
    configs : sequence of Config
    """

    _TOL_DAYS = 0.01 / 86400.0

    def __init__(self, configs):
        self._groups: dict = {}
        self._where: dict = {}
        pending: dict = {}
        for config in configs:
            m = config.mission
            key = (m.ring_hours, m.aberration, m.observer_distance_km, self._orbit_key(config))
            pending.setdefault(key, []).append(config)
        for key, group in pending.items():
            ring_days = key[0] / 24.0
            jd0 = np.array([_start_jd(c) for c in group])
            # split into families a whole number of rings apart
            families: list = []
            for c, j in zip(group, jd0):
                for fam in families:
                    k = (j - fam["base"]) / ring_days
                    if abs(k - round(k)) * ring_days < self._TOL_DAYS:
                        fam["members"].append((c, j))
                        break
                else:
                    families.append({"base": j, "members": [(c, j)]})
            for fam in families:
                base = min(j for _, j in fam["members"])
                offsets = {}
                last = 0
                for c, j in fam["members"]:
                    k = int(round((j - base) / ring_days))
                    offsets[self._config_key(c)] = k
                    last = max(last, k + c.mission.n_rings)
                jd = base + (np.arange(last) + 0.5) * ring_days
                observer = observer_of(fam["members"][0][0])
                geo = planet_geometry(PLANETS, jd, aberration=key[1], observer=observer)
                gid = len(self._groups)
                self._groups[gid] = geo
                for ck, k in offsets.items():
                    self._where[ck] = (gid, k)

    @staticmethod
    def _orbit_key(config: Config):
        """Missions share planets only where they share the observer: any
        mission at the L2 point; on another orbit (its phase tied to the
        mission's start, or a file), only missions of the same start."""
        o = config.orbit
        if o.kind == "l2":
            return "l2"
        return json.dumps(dataclasses.asdict(o), sort_keys=True, default=str) + str(config.mission.start)

    @staticmethod
    def _config_key(config: Config):
        m = config.mission
        return (str(m.start), m.ring_hours, m.aberration, m.observer_distance_km,
                SharedPlanets._orbit_key(config))

    def epochs_and_planets(self, config: Config) -> tuple[np.ndarray, PlanetGeometry]:
        """The mission's ring epochs (TDB JD, shape (n_rings,)) and its
        planets there.

        Raises
        ------
        KeyError
            A mission this object was not built with.
        """
        gid, k = self._where[self._config_key(config)]
        geo = self._groups[gid]
        n = config.mission.n_rings
        names = tuple(str(p).lower() for p in config.mission.planets)
        idx = [PLANETS.index(p) for p in names]
        sl = slice(k, k + n)
        return geo.jd_tdb[sl], PlanetGeometry(
            planets=names, jd_tdb=geo.jd_tdb[sl], vectors=geo.vectors[idx, sl],
            distance_au=geo.distance_au[idx, sl], radius=geo.radius[idx, sl])


def noise_free_simulation(config: Config, *, shared: SharedPlanets | None = None,
                          focal_plane=None):
    """The detection list of ``config`` without noise (see the module notes).

    Parameters
    ----------
    config : Config
    shared : SharedPlanets, optional
        Planets computed for a grid that holds ``config``; default: the
        simulator's own geometry.
    focal_plane : FocalPlane, optional
        Default: the configuration's.

    Returns
    -------
    Simulation
    """
    from planck_bayes.simulation.simulator import mission_geometry, prepare, simulate

    geometry = None
    if shared is not None:
        jd, planets = shared.epochs_and_planets(config)
        geometry = mission_geometry(config, focal_plane=focal_plane, ring_epochs=jd, planets=planets)
    elif focal_plane is not None:
        geometry = mission_geometry(config, focal_plane=focal_plane)
    prep = prepare(config, geometry=geometry)
    return simulate(config, prepared=prep, noise_free=True)


def _truth_params(sim, detectors) -> np.ndarray:
    """The truth in a posterior's parameters [arcsec]: the six globals, a
    non-linear drift's coefficients, the detectors' offsets."""
    truth = sim.truth
    names = [str(n) for n in truth.detectors]
    off = [(truth.dx[names.index(d)], truth.dy[names.index(d)]) for d in detectors]
    return np.concatenate([truth.calibration.as_vector(), truth.drift.ravel(), np.ravel(off)]) / ARCSEC


def fisher_covariance(sim, *, detectors=(), ring_errors=True, model_diameter=True,
                      config: Config | None = None, observations: Observations | None = None):
    """The expected posterior covariance: the inverse of the Fisher
    information plus the prior precision, at the truth.

    Parameters
    ----------
    sim : Simulation
        A noise-free detection list (:func:`noise_free_simulation`), with
        its truth.
    detectors : sequence of str or "all"
        Detectors whose offsets are free (the others at nominal); "all"
        frees every detector, under the gauge prior.
    ring_errors, model_diameter : bool
        The posterior's switches (:class:`~planck_bayes.bayes.posterior.density.Posterior`).
    config : Config, optional
        Priors (default: the simulation's).
    observations : Observations, optional
        ``Observations.from_simulation(sim)``, if already built.

    Returns
    -------
    names : list of str
    cov : ndarray, shape (ndim, ndim) [arcsec^2]
    """
    from planck_bayes.model.geometry import CalibrationParameters

    config = sim.config if config is None else config
    obs = Observations.from_simulation(sim) if observations is None else observations
    if detectors == "all":
        detectors = tuple(str(n) for n in obs.focal_plane.names)
    detectors = tuple(detectors)
    x = _truth_params(sim, detectors)
    # the beam model `sample` fits by default (build_posterior's "auto"):
    # the extended one when the mission's [beams] or [priors.beams] is set
    kw = {}
    from planck_bayes.bayes.job import extended_by_default, extended_model

    if extended_by_default(sim.config, config):
        obs, kw = extended_model(obs, sim.config, config)
    drift = DriftModel.from_config(sim.config.drift, sim.config.mission,
                                   mission_days=sim.config.drift_span_days)
    g = drift.n_globals
    post = Posterior(obs, detectors=detectors, priors=config.priors, ring_errors=ring_errors,
                     model_diameter=model_diameter,
                     reference=CalibrationParameters.from_vector(x[:6] * ARCSEC),
                     drift=drift, reference_drift_arcsec=x[6:g],
                     reference_offsets_arcsec=x[g:].reshape(-1, 2), **kw)
    _, cov = post.mode(x, iterations=1)
    return list(post.names), cov


def transit_gaps(transits, n_rings: int, ring_hours: float) -> list[tuple[float, float]]:
    """The transit-free intervals of a mission [days from its start].

    A transit covers its rings ``first_ring .. last_ring``; the mission
    covers rings ``0 .. n_rings - 1``; overlapping transits merge; the
    intervals before the first and after the last transit count.

    Parameters
    ----------
    transits : list of dict
        :func:`~planck_bayes.detections.transits.find_transits`'s rows.

    Returns
    -------
    list of (start_day, end_day)
        In mission order (empty intervals left out).
    """
    spans = sorted((t["first_ring"], t["last_ring"] + 1) for t in transits)
    gaps, cursor = [], 0
    for a, b in spans:
        if a > cursor:
            gaps.append((cursor, a))
        cursor = max(cursor, b)
    if cursor < n_rings:
        gaps.append((cursor, n_rings))
    day = ring_hours / 24.0
    return [(a * day, b * day) for a, b in gaps]


@dataclass
class PointForecast:
    """The forecast of one mission.

    Attributes
    ----------
    overrides : dict
        The grid's values at this point (``section__key``).
    config : Config
    names : list of str
        The six globals, then a non-linear ``[drift]`` model's coefficients
        (``psi_ref_c2 ..``, marginalised with the rest: the globals' sd is
        the one that model leaves).
    cov : ndarray, shape (n, n) [arcsec^2]
        Expected posterior covariance of ``names`` (focal plane at
        nominal apart from ``detectors``, see ``offsets``).
    n_detections : int
    transits : list of dict
    gaps : list of (float, float)
        Transit-free intervals [days from the start].
    lsq_sd : ndarray, shape (6,) [arcsec], or None
        The least squares' formal errors (NaN where a parameter is not
        constrained).
    offsets : dict
        ``{mode: {"globals_sd": (6,), "dx_sd": {det: sd}, "dy_sd": {...}}}``
        for the focal-plane modes asked ("fixed", "free") [arcsec].
    seconds : float
        Wall time of this point.
    """

    overrides: dict
    config: Config
    names: list
    cov: np.ndarray
    n_detections: int
    transits: list
    gaps: list
    lsq_sd: np.ndarray | None = None
    offsets: dict = field(default_factory=dict)
    seconds: float = 0.0

    @property
    def sd(self) -> np.ndarray:
        """Expected posterior sd of :attr:`names`, shape (n,) [arcsec]."""
        return np.sqrt(np.diag(self.cov))

    @property
    def longest_gap_days(self) -> float:
        return max((b - a for a, b in self.gaps), default=0.0)

    @property
    def longest_gap(self) -> tuple[float, float]:
        """(start_day, end_day) of the longest transit-free interval."""
        return max(self.gaps, key=lambda g: g[1] - g[0], default=(0.0, 0.0))

    @property
    def longest_gap_at(self) -> str:
        """Where the longest gap lies: "start", "middle" or "end" of the mission."""
        m = self.config.mission
        a, b = self.longest_gap
        if b >= m.n_rings * m.ring_hours / 24.0 - 1e-9:
            return "end"
        return "start" if a == 0 else "middle"

    def to_dict(self) -> dict:
        """JSON-safe summary."""
        m = self.config.mission
        a, b = self.longest_gap
        out = {
            "grid": {k.replace("__", "."): (list(v) if isinstance(v, tuple) else v)
                     for k, v in self.overrides.items()},
            "start": m.start, "n_rings": m.n_rings, "strategy": m.strategy,
            "planets": list(m.planets),
            "n_detections": self.n_detections,
            "sd_arcsec": dict(zip(self.names, self.sd.tolist())),
            "correlation": (self.cov / np.outer(self.sd, self.sd)).tolist(),
            "longest_gap_days": self.longest_gap_days,
            "longest_gap": {"from_day": a, "to_day": b, "at": self.longest_gap_at},
            "gaps_days": [list(g) for g in self.gaps],
            "transits": self.transits,
            "seconds": self.seconds,
        }
        if self.lsq_sd is not None:
            out["lsq_formal_sd_arcsec"] = {n: (None if not np.isfinite(v) else float(v))
                                           for n, v in zip(self.names, self.lsq_sd)}
        if self.offsets:
            out["offsets"] = {
                mode: {"globals_sd_arcsec": dict(zip(self.names, np.asarray(v["globals_sd"]).tolist())),
                       "dx_sd_arcsec": v["dx_sd"], "dy_sd_arcsec": v["dy_sd"]}
                for mode, v in self.offsets.items()}
        return out


def _lsq_sd(obs) -> np.ndarray:
    from planck_bayes.lsq.method import NotConstrainedError, solve

    try:
        res = solve(obs)
    except NotConstrainedError:
        return np.full(6, np.nan)
    return np.array([res.errors[n] for n in GLOBAL_NAMES]) / ARCSEC


def forecast_point(config: Config, *, overrides=None, shared: SharedPlanets | None = None,
                   focal_plane=None, detectors=(), focal_plane_modes=("fixed",), lsq=True,
                   ring_errors=True, model_diameter=True) -> PointForecast:
    """Forecast one mission (see the module notes).

    Parameters
    ----------
    config : Config
    overrides : dict, optional
        Recorded in the result (the grid's values).
    shared : SharedPlanets, optional
    focal_plane : FocalPlane, optional
    detectors : sequence of str
        Detectors whose offsets are forecast (none: the globals only, as
        ``planck-bayes sample`` by default).
    focal_plane_modes : sequence of {"fixed", "free"}
        With ``detectors``: the other detectors at nominal ("fixed"), or
        every detector free under the gauge prior ("free").
    lsq : bool
        Also the least squares' formal errors.
    ring_errors, model_diameter : bool
        The posterior's switches.

    Raises
    ------
    InputError
        A mission without detections; an unknown detector or mode.
    """
    t0 = time.perf_counter()
    for mode in focal_plane_modes:
        if mode not in _FOCAL_PLANE_MODES:
            raise InputError("focal_plane", mode, "must be 'fixed' or 'free'")
    sim = noise_free_simulation(config, shared=shared, focal_plane=focal_plane)
    if len(sim.detections) == 0:
        raise InputError("mission", f"{config.mission.start}, {config.mission.n_rings} rings",
                         "no planet transit: nothing to forecast")
    obs = Observations.from_simulation(sim, focal_plane=focal_plane)
    names, cov = fisher_covariance(sim, ring_errors=ring_errors, model_diameter=model_diameter,
                                   observations=obs)
    known = [str(n) for n in obs.focal_plane.names]
    for d in detectors:
        if d not in known:
            raise InputError("detectors", d, "not in the mission's focal plane")
    offsets = {}
    if detectors:
        for mode in focal_plane_modes:
            free = tuple(detectors) if mode == "fixed" else "all"
            n_o, c_o = fisher_covariance(sim, detectors=free, ring_errors=ring_errors,
                                         model_diameter=model_diameter, observations=obs)
            sd = np.sqrt(np.diag(c_o))
            offsets[mode] = {
                "globals_sd": sd[:6].tolist(),
                "dx_sd": {d: float(sd[n_o.index(f"dx[{d}]")]) for d in detectors},
                "dy_sd": {d: float(sd[n_o.index(f"dy[{d}]")]) for d in detectors},
            }
    transits = find_transits(sim.detections)
    m = config.mission
    return PointForecast(
        overrides=dict(overrides or {}), config=config, names=names, cov=cov,
        n_detections=len(sim.detections), transits=transits,
        gaps=transit_gaps(transits, m.n_rings, m.ring_hours),
        lsq_sd=_lsq_sd(obs) if lsq else None, offsets=offsets,
        seconds=time.perf_counter() - t0,
    )


def forecast(grid: Grid, *, detectors=(), focal_plane_modes=("fixed",), lsq=True,
             ring_errors=True, model_diameter=True, progress=None) -> list[PointForecast]:
    """Forecast every mission of ``grid`` (see :func:`forecast_point`).

    The planets are computed once for the whole grid
    (:class:`SharedPlanets`) and each focal plane is read once.

    Parameters
    ----------
    progress : callable, optional
        Called as ``progress(k, n)`` after each point.
    """
    points = grid.points()
    shared = SharedPlanets([c for _, c in points])
    planes: dict = {}
    out = []
    for k, (overrides, config) in enumerate(points):
        m = config.mission
        fkey = (m.focal_plane, m.detectors, m.channels)
        if fkey not in planes:
            planes[fkey] = focal_plane_of(config)
        out.append(forecast_point(config, overrides=overrides, shared=shared,
                                  focal_plane=planes[fkey], detectors=detectors,
                                  focal_plane_modes=focal_plane_modes, lsq=lsq,
                                  ring_errors=ring_errors, model_diameter=model_diameter))
        if progress is not None:
            progress(k + 1, len(points))
    return out


def end_anchor(point: PointForecast, sigma_arcsec: float, *, at: str = "end") -> np.ndarray:
    """The globals' sd with one more measurement of the three angles
    (reference phase, boresight, roll), each with error ``sigma_arcsec``,
    at the mission's end (``at="end"``) or in the middle of its longest
    gap (``at="gap"``): e.g. bright point sources checking a drift where
    no planet is seen.

    The measurement adds ``a a^T / sigma^2`` to the information of each
    angle's drift coefficients, ``a = (1, t)`` with ``t`` the mission
    time of eq. (1) of the epoch, followed by a non-linear ``[drift]``
    model's columns there.

    Returns
    -------
    ndarray, shape (n,) [arcsec]
        The sd of the point's parameters (:attr:`PointForecast.names`: the
        six globals, then any drift coefficients).
    """
    if not sigma_arcsec > 0:
        raise InputError("sigma_arcsec", sigma_arcsec, "must be positive")
    m = point.config.mission
    drift = DriftModel.from_config(point.config.drift, m)
    clock = drift.clock  # the forecast's rings are regular: start + (k + 1/2) ring_hours
    if at == "end":
        day = clock.last_day
    elif at == "gap":
        a, b = point.longest_gap
        day = 0.5 * (a + b)
    else:
        raise InputError("at", at, "must be 'end' or 'gap'")
    t = float(clock.t(day))
    info = np.linalg.inv(point.cov)
    k = drift.n_extra
    extra = drift.extra_basis(np.array([day]))[0] if k else np.zeros(0)
    a = np.concatenate([[1.0, t], extra])
    for i in range(3):  # psi_ref, alpha_frp, rho: (offset, slope, the model's columns)
        idx = np.concatenate([[2 * i, 2 * i + 1], 6 + k * i + np.arange(k)]).astype(int)
        info[np.ix_(idx, idx)] += np.outer(a, a) / sigma_arcsec**2
    return np.sqrt(np.diag(np.linalg.inv(info)))


# -- validation: the dispersion of the posterior's means over noise draws ----

_PREPARED: dict = {}


def posterior_mean(config: Config, seed, *, ring_errors=True, model_diameter=True) -> np.ndarray:
    """The posterior mean (Laplace: its mode, as :func:`~planck_bayes.bayes.job.build_posterior`
    finds it) of the six globals and any drift coefficients for one noise
    realisation, shape (6 + 3 m,) [arcsec].

    ``seed`` seeds the noise (a ``SeedSequence`` child); the mission's
    geometry and candidates are prepared once per configuration.
    """
    from planck_bayes.bayes.job import build_posterior
    from planck_bayes.simulation.simulator import prepare, simulate

    key = repr(config.to_dict())
    if key not in _PREPARED:
        _PREPARED.clear()
        _PREPARED[key] = prepare(config)
    sim = simulate(config, prepared=_PREPARED[key], noise_seed=seed)
    setup = build_posterior(sim, ring_errors=ring_errors, model_diameter=model_diameter)
    post = setup.posterior
    return post.reference_params[:post.n_globals].copy()


def monte_carlo_means(config: Config, realisations: int, *, max_workers: int = 1,
                      progress: bool = False, **options) -> np.ndarray:
    """:func:`posterior_mean` over ``realisations`` noise draws (children of
    ``SeedSequence(config.seed)``), shape (R, 6 + 3 m) [arcsec] (m: a
    non-linear drift model's columns): their sample sd is what
    :func:`forecast_point` forecasts.

    ``max_workers > 1`` runs them in a process pool
    (:func:`~planck_bayes.studies.montecarlo.map_realisations`).
    """
    if realisations < 2:
        raise InputError("realisations", realisations, "must be at least 2")
    if max_workers > 1:
        from planck_bayes.studies.montecarlo import map_realisations

        return np.array(map_realisations(posterior_mean, config, realisations, options,
                                         max_workers=max_workers, progress=progress,
                                         description="posterior means"))
    seeds = np.random.SeedSequence(config.seed).spawn(realisations)
    return np.array([posterior_mean(config, s, **options) for s in seeds])
