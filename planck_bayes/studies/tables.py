"""The paper's Tables 2-5 beside ours.

Each cell: the paper's value, our Monte Carlo dispersion, our mean formal
error, and the ratio dispersion / paper. All in arcsec.

* Table 2: the instantaneous errors at the first transit of each planet
  (single-transit solutions), for a mission starting before March 2008.
* Table 3: the errors of the offsets and drifts from the whole mission
  (July 2008 start), sinusoidal and precessional scanning.
* Tables 4 and 5: the maximum line-of-sight error of the named detectors
  over the mission, propagated from the covariance of the six parameters
  (Table 5 adds the error of the detector's own recovered position).

"Maximum line-of-sight error" (the paper does not define it): for each
detector of the channel and each mission time ``t`` in [-1/2, 1/2] (the
extremes are the start and the end of the mission), the 1-sigma error of
the detector's line of sight, propagated exactly through the forward model
from the covariance ``C`` of the six parameters: the scan component is
``sin(alpha_d)`` times the error of its phase (lead minus reference
phase), the cross-scan component the error of its opening angle. Table 4
gives the largest total ``sqrt(scan^2 + cross^2)``; Table 5 the largest of
each component separately, with the variance of the recovered detector
offset (its Monte Carlo dispersion) added. ``C`` is the Monte Carlo
covariance of the estimates (with correlations) for the dispersion
column, and the mean formal covariance for the formal column.
"""

from __future__ import annotations

import numpy as np

from planck_bayes.mission.ephemeris import PLANETS
from planck_bayes.model.geometry import detector_expansion, roll_offsets
from planck_bayes.studies.montecarlo import NAMES, SINGLE_NAMES, MonteCarloResult
from planck_bayes.units import ARCSEC

__all__ = [
    "PAPER_TABLE2",
    "PAPER_TABLE3",
    "PAPER_TABLE4",
    "PAPER_TABLE5",
    "los_errors",
    "max_los_error",
    "table2_cells",
    "table3_cells",
    "table45_cells",
    "to_markdown",
    "table_missions",
    "run_tables",
]

PLANET_ORDER = PLANETS  # the columns of the paper's Table 2 (its order is PLANETS')
PAPER_TABLE2 = {  # row -> planet -> arcsec (the paper's Table 2)
    "sigma_psi_ref": dict(zip(PLANET_ORDER, (0.06, 0.06, 0.07, 0.16, 0.28))),
    "sigma_alpha_frp": dict(zip(PLANET_ORDER, (0.17, 0.23, 0.23, 0.38, 0.62))),
    "sigma_rho": dict(zip(PLANET_ORDER, (3.71, 1.98, 3.51, 12.6, 25.2))),
}
PAPER_TABLE3 = {  # parameter -> strategy -> arcsec
    "psi_ref0": {"sinusoidal": 0.03, "precessional": 0.03},
    "psi_ref1": {"sinusoidal": 0.13, "precessional": 0.13},
    "alpha_frp0": {"sinusoidal": 0.11, "precessional": 0.10},
    "alpha_frp1": {"sinusoidal": 0.49, "precessional": 0.47},
    "rho0": {"sinusoidal": 1.20, "precessional": 1.19},
    "rho1": {"sinusoidal": 4.82, "precessional": 5.27},
}
PAPER_TABLE4 = {  # row (channel) -> strategy -> arcsec
    545: {"sinusoidal": 0.29, "precessional": 0.28},
    44: {"sinusoidal": 0.36, "precessional": 0.36},
}
PAPER_TABLE5 = {  # channel -> (strategy, component) -> arcsec
    217: {("sinusoidal", "cross-scan"): 0.34, ("sinusoidal", "scan"): 0.22,
          ("precessional", "cross-scan"): 0.32, ("precessional", "scan"): 0.21},
    30: {("sinusoidal", "cross-scan"): 0.43, ("sinusoidal", "scan"): 0.41,
         ("precessional", "cross-scan"): 0.44, ("precessional", "scan"): 0.44},
}
_ROW2 = dict(zip(("sigma_psi_ref", "sigma_alpha_frp", "sigma_rho"), SINGLE_NAMES))
_CHANNEL_LABEL = {545: "HFI (545 GHz)", 44: "LFI (44 GHz)", 217: "HFI (217 GHz)", 30: "LFI (30 GHz)"}
_H = 1e-6


def _cell(table, row, column, paper, disp, formal):
    return {"table": table, "row": row, "column": column, "paper": paper,
            "mc_dispersion": float(disp), "formal_error": float(formal),
            "ratio": float(disp / paper)}


def table2_cells(mc: MonteCarloResult) -> list[dict]:
    """Table 2 from a Monte Carlo whose mission holds each planet's first
    transit (the keys ``planet#1`` of ``mc.single``)."""
    cells = []
    for row, values in PAPER_TABLE2.items():
        k = SINGLE_NAMES.index(_ROW2[row])
        for planet, paper in values.items():
            key = f"{planet}#1"
            if key not in mc.single:
                raise KeyError(f"no transit of {planet} in the Monte Carlo's mission "
                               f"(start {mc.config.mission.start})")
            est, err = mc.single[key]
            cells.append(_cell(2, row, planet, paper, est[:, k].std(ddof=1) / ARCSEC,
                               err[:, k].mean() / ARCSEC))
    return cells


def table3_cells(mcs: dict) -> list[dict]:
    """Table 3 from ``{strategy: MonteCarloResult}``."""
    cells = []
    for name, values in PAPER_TABLE3.items():
        k = NAMES.index(name)
        for strategy, paper in values.items():
            mc = mcs[strategy]
            cells.append(_cell(3, f"sigma_{name}", strategy, paper,
                               mc.theta[:, k].std(ddof=1) / ARCSEC, mc.err[:, k].mean() / ARCSEC))
    return cells


def los_errors(cov, x, y, *, boresight, t, rho=0.0):
    """1-sigma line-of-sight errors of detectors over mission times.

    Parameters
    ----------
    cov : ndarray, shape (6, 6) [rad^2]
        Covariance of the six parameters (:data:`NAMES` order).
    x, y : ndarray, shape (D,) [rad]
        Nominal focal-plane positions.
    boresight : float [rad]
    t : ndarray, shape (T,)
        Mission times.
    rho : float
        Roll at which to evaluate the derivatives [rad].

    Returns
    -------
    scan, cross : ndarray, shape (D, T) [rad]
    """
    xr, yr = roll_offsets(np.asarray(x, dtype=float), np.asarray(y, dtype=float), rho)
    value, grad, _ = detector_expansion(xr, yr, boresight, step=_H, order=1)
    # d/d(rho) by the chain rule: d(xr, yr)/d(rho) = (yr, -xr)
    d_db = grad[:, 2]  # (D, (alpha_d, lead))
    d_dr = grad[:, 0] * yr[:, None] - grad[:, 1] * xr[:, None]
    a0 = value[:, :1]  # (D, 1), as the derivatives below
    da_db, dl_db = d_db[:, :1], d_db[:, 1:]
    da_dr, dl_dr = d_dr[:, :1], d_dr[:, 1:]
    t = np.asarray(t, dtype=float)[None, :]
    one = np.ones((len(xr), t.shape[1]))
    tt = t * one
    s = np.sin(a0)
    # rows: d(los)/d(psi_ref0, psi_ref1, alpha0, alpha1, rho0, rho1)
    j_scan = np.stack([-s * one, -s * tt, s * dl_db * one, s * dl_db * tt,
                       s * dl_dr * one, s * dl_dr * tt], axis=-1)
    j_cross = np.stack([0 * one, 0 * tt, da_db * one, da_db * tt, da_dr * one, da_dr * tt], axis=-1)
    scan = np.sqrt(np.einsum("dti,ij,dtj->dt", j_scan, cov, j_scan))
    cross = np.sqrt(np.einsum("dti,ij,dtj->dt", j_cross, cov, j_cross))
    return scan, cross


def max_los_error(mc: MonteCarloResult, channel: int, *, formal=False, with_position=False,
                  n_times=101):
    """The maximum 1-sigma LOS error over the mission and the channel's
    detectors [rad]: (total, scan, cross-scan), each maximised apart."""
    from planck_bayes.mission.focalplane import default_focal_plane

    fp = default_focal_plane()
    sel = fp.channel_ghz == channel
    if not sel.any():
        raise KeyError(f"no detector in channel {channel} GHz")
    cov = mc.formal_covariance() if formal else mc.covariance()
    t = np.linspace(-0.5, 0.5, n_times)
    boresight = mc.config.mission.boresight_deg * np.pi / 180
    scan, cross = los_errors(cov, fp.x[sel], fp.y[sel], boresight=boresight, t=t)
    if with_position:
        idx = np.nonzero(np.isin(np.asarray(mc.detectors), fp.names[sel]))[0]
        if formal:
            vx, vy = np.nanmean(mc.dx_err[:, idx] ** 2, 0), np.nanmean(mc.dy_err[:, idx] ** 2, 0)
        else:
            vx, vy = np.nanvar(mc.dx[:, idx], 0, ddof=1), np.nanvar(mc.dy[:, idx], 0, ddof=1)
        scan = np.sqrt(scan**2 + vx[:, None])
        cross = np.sqrt(cross**2 + vy[:, None])
    return float(np.max(np.hypot(scan, cross))), float(scan.max()), float(cross.max())


def table45_cells(mcs: dict) -> list[dict]:
    """Tables 4 and 5 from ``{strategy: MonteCarloResult}``."""
    cells = []
    for channel, values in PAPER_TABLE4.items():
        for strategy, paper in values.items():
            mc = mcs[strategy]
            disp = max_los_error(mc, channel)[0] / ARCSEC
            formal = max_los_error(mc, channel, formal=True)[0] / ARCSEC
            cells.append(_cell(4, _CHANNEL_LABEL[channel], strategy, paper, disp, formal))
    for channel, values in PAPER_TABLE5.items():
        for (strategy, component), paper in values.items():
            mc = mcs[strategy]
            k = 2 if component == "cross-scan" else 1
            disp = max_los_error(mc, channel, with_position=True)[k] / ARCSEC
            formal = max_los_error(mc, channel, formal=True, with_position=True)[k] / ARCSEC
            cells.append(_cell(5, _CHANNEL_LABEL[channel], f"{strategy} {component}", paper,
                               disp, formal))
    return cells


_TITLES = {
    2: "Table 2: instantaneous errors at each planet's first transit (single-transit solutions)",
    3: "Table 3: errors of the offsets and drifts, whole mission",
    4: "Table 4: maximum line-of-sight error from the calibration parameters",
    5: "Table 5: maximum line-of-sight error including the detector's position",
}


def to_markdown(cells: list[dict], *, realisations: dict | None = None,
                missions: dict | None = None) -> str:
    """The cells as Markdown tables, one per paper table, in arcsec.

    ``missions``: per table number, the mission it was computed on
    (:func:`table_missions`), named in its heading."""
    out = []
    for table in sorted({c["table"] for c in cells}):
        rows = [c for c in cells if c["table"] == table]
        mission = f" -- mission: {missions[table]}" if missions and table in missions else ""
        out.append(f"### {_TITLES[table]}{mission}\n")
        if realisations and table in realisations:
            out.append(f"{realisations[table]}\n")
        out.append("| row | column | paper (arcsec) | ours: MC dispersion (arcsec) "
                   "| ours: mean formal error (arcsec) | ratio ours/paper |")
        out.append("|---|---|---:|---:|---:|---:|")
        for c in rows:
            out.append(f"| {c['row']} | {c['column']} | {c['paper']:.2f} | {c['mc_dispersion']:.3f} "
                       f"| {c['formal_error']:.3f} | {c['ratio']:.2f} |")
        out.append("")
    return "\n".join(out)


TABLE2_START = "2008-01-01"
TABLE2_RINGS = 6000


def _table2_config(config):
    """The mission of Table 2: ``config`` from 2008-01-01, 6000 rings (the
    first transit of every planet, Mars's of March 2008 among them)."""
    return config.override(mission__start=TABLE2_START, mission__n_rings=TABLE2_RINGS)


def _mission_label(config, strategies=None) -> str:
    """e.g. "8760 rings (365 d) from 2008-07-01, sinusoidal scanning"."""
    m = config.mission
    laws = " and ".join(strategies) if strategies else m.strategy
    return (f"{m.n_rings} rings ({m.n_rings * m.ring_hours / 24:.0f} d) from {m.start}, "
            f"{laws} scanning")


def table_missions(config) -> dict:
    """Per table number, the mission :func:`run_tables` computes it on."""
    rest = _mission_label(config, ("sinusoidal", "precessional"))
    return {2: _mission_label(_table2_config(config)), 3: rest, 4: rest, 5: rest}


def run_tables(config, *, realisations: int = 500, executor=None, max_workers=None,
               progress: bool = True):
    """Run the three Monte Carlos behind Tables 2-5 and return the cells.

    Table 2 uses ``config`` with the start moved to 2008-01-01 and 6000
    rings (the first transit of every planet, Mars's March 2008 among
    them); Tables 3-5 use ``config`` (by default the July 2008 start) with
    the sinusoidal and the precessional law.

    Returns
    -------
    cells : list of dict
    mcs : dict
        ``{"table2": MonteCarloResult, "sinusoidal": ..., "precessional": ...}``
    """
    from planck_bayes.studies.montecarlo import run_monte_carlo

    kw = dict(realisations=realisations, executor=executor, max_workers=max_workers,
              progress=progress)
    early = _table2_config(config)
    mcs = {"table2": run_monte_carlo(early, single_transit=True,
                                     description="Table 2 (single transits)", **kw)}
    for strategy in ("sinusoidal", "precessional"):
        mcs[strategy] = run_monte_carlo(config.override(mission__strategy=strategy),
                                        single_transit=False,
                                        description=f"Tables 3-5 ({strategy})", **kw)
    cells = table2_cells(mcs["table2"]) + table3_cells(mcs) + table45_cells(mcs)
    return cells, mcs
