"""Posterior samples as arviz data (NetCDF) and their summary table.

The groups (docs/bayes.md has the table): posterior and sample_stats;
log_likelihood, the log-likelihood per ring (``az.loo``, ``az.compare``:
:func:`compare_loo`); observed_data (phase, amplitude) and constant_data
(their errors) on a ``detection`` dimension with ring, detector, planet
and transit coordinates; truth, lsq_estimate and lsq_sd, the truth, the
least-squares estimate and its sd in the posterior's variables and
dimensions; with the ring-error widths marginalised, width_posterior,
each width's reported posterior (:func:`width_rows`; a summary, not
draws: the widths are integrated over, never sampled). Every variable has
``attrs["units"]``.

Works with the arviz that installs on Python 3.11 (0.2x, InferenceData)
and with arviz 1.x (DataTree): the two differ in ``from_dict`` (groups as
keywords, or one dict of groups), in the name of the HDI's probability
(``hdi_prob``, ``prob``) and in the tail ESS, whose quantiles 1.x asks for
(0.05 and 0.95, 0.2x's default). tests/test_sampling.py runs on either.
"""

from __future__ import annotations

import json
from importlib.metadata import version
from pathlib import Path

import warnings

import numpy as np

with warnings.catch_warnings():
    warnings.simplefilter("ignore", FutureWarning)  # arviz 0.2x's notice of its 1.x refactor
    import arviz as az

from planck_bayes import __version__
from planck_bayes._io import write_bytes_atomic

ARVIZ_1 = int(az.__version__.split(".")[0]) >= 1
_LIBRARY = {"inference_library": "emcee", "inference_library_version": version("emcee"),
            "package": "planck_bayes", "planck_bayes_version": __version__}
"""arviz's attributes of the library that sampled, and the package's."""
_TAIL = (0.05, 0.95)  # quantiles of the tail ESS

__all__ = ["HDI_PROB", "to_inference_data", "save_netcdf", "load_netcdf", "summary",
           "summary_frame", "parameter_names_from", "compare_loo", "LOG_LIKELIHOOD",
           "LOG_LIKELIHOOD_TRANSIT", "transit_groups", "loo_pit", "WIDTH_GROUP", "WIDTH_STATISTICS",
           "width_rows"]

HDI_PROB = 0.68
"""Probability of the summary's highest-density interval (1 sigma)."""

LOG_LIKELIHOOD = "detections"
"""The log_likelihood group's variable: the detections' log-likelihood per
ring (dimension ``ring``) [nat]."""

LOG_LIKELIHOOD_TRANSIT = "transits"
"""The log_likelihood group's second variable: the same summed over each
transit's rings (dimension ``transit``) [nat], for leave-one-transit-out
(``az.loo(idata, var_name="transits")``)."""


WIDTH_GROUP = "width_posterior"
"""The group of the marginalised ring-error widths' posterior: one variable
per width, ``sigma_star_tracker``, ``sigma_nutation`` [arcsec], on the
``statistic`` dimension (:data:`WIDTH_STATISTICS`)."""

WIDTH_STATISTICS = ("median", "mean", "sd", "low_68", "high_68")
"""The ``statistic`` coordinate of :data:`WIDTH_GROUP`: the log-normal's
median, mean, sd and central 68 % interval [arcsec]."""


def _split_name(name):
    """'dx[217-1]' -> ('dx', '217-1'); 'rho0' -> ('rho0', None)."""
    if name.endswith("]") and "[" in name:
        var, det = name[:-1].split("[", 1)
        return var, det
    return name, None


def _per_variable(samples, names):
    """(draws, walkers, ndim, ...) -> {variable: (walkers, draws, [detector,] ...)}
    and the detectors, in order."""
    post, detectors = {}, []
    for k, name in enumerate(names):
        var, det = _split_name(name)
        if det is None:
            post[var] = np.swapaxes(samples[:, :, k], 0, 1)
        elif det not in detectors:
            detectors.append(det)
    for var in ("dx", "dy") if detectors else ():
        idx = [names.index(f"{var}[{d}]") for d in detectors]
        post[var] = np.transpose(samples[:, :, idx], (1, 0, 2))
    return post, detectors


def to_inference_data(samples, log_prob, acceptance, names, *, observed=None, attrs=None,
                      tau=None, log_likelihood=None, rings=None, constant=None,
                      detection_coords=None, parameter_data=None, units=None, steps=None,
                      ring_transit=None, transits=None, posterior_predictive=None, widths=None):
    """Posterior samples (draws, walkers, ndim) [arcsec] -> InferenceData.

    Globals become scalar variables; detector offsets the variables ``dx``
    and ``dy`` with a ``detector`` dimension. Walkers are arviz chains;
    ``draw`` is numbered by ``steps``.

    Parameters
    ----------
    samples : ndarray, shape (draws, walkers, ndim) [arcsec]
    log_prob : ndarray, shape (draws, walkers)
    acceptance : ndarray, shape (walkers,)
    names : list of str
    observed : dict of str -> ndarray (N,), optional
        The data (group ``observed_data``), on the ``detection`` dimension.
    constant : dict of str -> ndarray (N,), optional
        Per-detection constants (the errors: group ``constant_data``), on
        the ``detection`` dimension.
    detection_coords : dict of str -> ndarray (N,), optional
        Coordinates along ``detection`` of both groups (ring, detector,
        planet).
    parameter_data : dict of str -> dict(name -> value), optional
        Per-parameter values (the truth, the least-squares estimate and its
        sd [arcsec]): each a group of that name with the posterior's
        variables and dimensions but ``chain`` and ``draw`` (``truth.rho0``,
        ``truth.dx`` on ``detector``), NaN where a parameter has no value.
    log_likelihood : ndarray, shape (draws, walkers, R), optional
        Pointwise log-likelihood per ring [nat] (group ``log_likelihood``,
        variable :data:`LOG_LIKELIHOOD`, dimension ``ring``), stored as
        float32 (its rounding, 6e-8 of each value, is far below the
        draw-to-draw spread PSIS-LOO works from).
    rings : ndarray, shape (R,)
        The ring numbers of its last axis.
    ring_transit : ndarray of int, shape (R,), optional
        With ``transits``: the transit (index into ``transits``) of each
        ring; the per-ring terms are summed (in float64) into the variable
        :data:`LOG_LIKELIHOOD_TRANSIT` on the dimension ``transit``.
    transits : sequence of str, shape (T,), optional
        The transits' labels (:func:`transit_groups`).
    posterior_predictive : dict, optional
        Replicated detections (:func:`planck_bayes.bayes.job.posterior_predictive`):
        ``draw_index`` (D,) into ``samples``, and per variable of
        ``observed`` an array (D, walkers, N): group ``posterior_predictive``
        on the ``detection`` dimension, its ``draw`` coordinate the steps of
        those draws (a subset of the posterior's).
    units : dict of str -> str, optional
        ``attrs["units"]`` per variable of the data groups (the posterior's
        variables are in arcsec).
    tau : ndarray, shape (ndim,), optional
        emcee's integrated autocorrelation time per parameter [steps].
    steps : ndarray of int, shape (draws,), optional
        The emcee step of each draw (after burn-in and thinning:
        ``range(burn, n_steps, thin)``), the ``draw`` coordinate. Default
        0 .. draws - 1.
    widths : dict, optional
        The marginalised ring-error widths' posterior
        (:meth:`~planck_bayes.bayes.posterior.hyper.WidthMarginal.width_posterior`):
        group :data:`WIDTH_GROUP`.
    """
    samples = np.asarray(samples)
    post, detectors = _per_variable(samples, list(names))
    dims, coords = {}, {}
    if detectors:
        dims.update(dx=["detector"], dy=["detector"])
        coords["detector"] = detectors
    if steps is not None:
        steps = np.asarray(steps, dtype=np.int64)
        if steps.shape != (samples.shape[0],):
            raise ValueError(f"{steps.shape} steps for {samples.shape[0]} draws")
        coords["draw"] = steps
    stats = {
        "lp": np.asarray(log_prob).T,
        "acceptance_rate": np.broadcast_to(np.asarray(acceptance)[:, None],
                                           (samples.shape[1], samples.shape[0])).copy(),
    }
    attrs = {**_LIBRARY, **(attrs or {})}
    attrs["parameter_names"] = json.dumps(list(names))
    attrs["units"] = "arcsec"
    if tau is not None:
        attrs["tau"] = json.dumps([float(t) if np.isfinite(t) else None for t in tau])
    groups = {"posterior": post, "sample_stats": stats}
    if log_likelihood is not None:
        groups["log_likelihood"] = {LOG_LIKELIHOOD: np.swapaxes(
            np.asarray(log_likelihood, dtype=np.float32), 0, 1)}
        dims[LOG_LIKELIHOOD] = ["ring"]
        coords["ring"] = np.asarray(rings)
        if ring_transit is not None:
            ll = np.asarray(log_likelihood, dtype=float)
            per = np.zeros(ll.shape[:2] + (len(transits),))
            np.add.at(per, (slice(None), slice(None), np.asarray(ring_transit)), ll)
            groups["log_likelihood"][LOG_LIKELIHOOD_TRANSIT] = np.swapaxes(
                per.astype(np.float32), 0, 1)
            dims[LOG_LIKELIHOOD_TRANSIT] = ["transit"]
            coords["transit"] = np.asarray(list(transits), dtype=str)
    data = _data_groups(observed, constant, detection_coords)
    if posterior_predictive is not None:
        data["posterior_predictive"] = _predictive_group(
            posterior_predictive, coords.get("draw", np.arange(samples.shape[0])),
            data.get("observed_data"))
    data.update(_parameter_groups(parameter_data, list(names)))
    if widths:
        data[WIDTH_GROUP] = _width_group(widths)
    if ARVIZ_1:
        # the posterior's attributes are where readers look for them
        idata = az.from_dict(groups, coords=coords, dims=dims,
                             attrs={"posterior": attrs, "/": attrs})
        for group, ds in data.items():
            idata[group] = ds
    else:
        idata = az.from_dict(**groups, coords=coords, dims=dims, attrs=attrs)
        idata.posterior.attrs.update(attrs)
        if data:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)  # truth, lsq_*: not arviz's names
                idata.add_groups(data)
    _set_units(idata, units or {})
    for group in _groups(idata):
        idata[group].attrs.update(_LIBRARY)
    return idata


def _data_groups(observed, constant, detection_coords):
    """The data groups as xarray Datasets: ``observed_data`` and
    ``constant_data`` on the ``detection`` dimension (with its
    coordinates)."""
    import xarray as xr

    out = {}
    det_coords = {"detection": None}
    if detection_coords:
        n = len(next(iter(detection_coords.values())))
        det_coords = {"detection": np.arange(n)}
        det_coords.update({k: ("detection", np.asarray(v)) for k, v in detection_coords.items()})
    for group, values in (("observed_data", observed), ("constant_data", constant)):
        if not values:
            continue
        variables = {k: ("detection", np.asarray(v)) for k, v in values.items()}
        if det_coords["detection"] is None:
            det_coords = {"detection": np.arange(len(next(iter(values.values()))))}
        out[group] = xr.Dataset(variables, coords=det_coords)
    return out


def _predictive_group(predictive, draws, observed):
    """The posterior_predictive group: (chain, draw, detection) per variable,
    ``draw`` the posterior's draw numbers of the replicates, the
    detections' coordinates those of ``observed_data``."""
    import xarray as xr

    index = np.asarray(predictive["draw_index"])
    variables = {}
    for name, values in predictive.items():
        if name == "draw_index":
            continue
        # float64: a phase of 1e6 arcsec in float32 is 0.06 arcsec coarse, a tenth of the errors
        values = np.swapaxes(np.asarray(values, dtype=float), 0, 1)  # (chain, draw, N)
        variables[name] = (("chain", "draw", "detection"), values)
    coords = {"chain": np.arange(next(iter(variables.values()))[1].shape[0]),
              "draw": np.asarray(draws)[index]}
    if observed is not None:
        coords.update({k: v for k, v in observed.coords.items()})
    return xr.Dataset(variables, coords=coords)


def _parameter_groups(parameter_data, names):
    """One Dataset per entry of ``parameter_data`` (name -> value, or
    None: no group), with the posterior's variables and dimensions but
    ``chain`` and ``draw``; NaN where a parameter has no value."""
    import xarray as xr

    out = {}
    for group, values in (parameter_data or {}).items():
        if values is None:
            continue
        flat = np.array([float(values.get(n, np.nan)) for n in names])
        post, detectors = _per_variable(flat[None, None, :], names)
        variables = {var: (("detector",) if var in ("dx", "dy") and detectors else (), x[0, 0])
                     for var, x in post.items()}
        out[group] = xr.Dataset(variables, coords={"detector": detectors} if detectors else None)
    return out


def _width_group(widths):
    """:data:`WIDTH_GROUP` as a Dataset: per width ``sigma_<width>``
    [arcsec] on ``statistic``, with the sd of its log (the reported one and
    the Laplace curvature's) and how the interval was found in its attrs."""
    import xarray as xr

    variables = {}
    for w, rec in widths.items():
        variables[f"sigma_{w}"] = xr.Variable(
            ("statistic",), np.array([rec[k] for k in WIDTH_STATISTICS], dtype=float),
            attrs={"units": "arcsec", "sd_log": float(rec["sd_log"]),
                   "sd_log_laplace": float(rec["sd_log_laplace"]), "method": str(rec["method"]),
                   "long_name": f"ring-error width, {w.replace('_', ' ')}: marginalised, "
                                f"its log-normal posterior (a summary, not draws)"})
    return xr.Dataset(variables, coords={"statistic": list(WIDTH_STATISTICS)})


def width_rows(idata) -> list[dict]:
    """The marginalised widths' posterior as summary rows, one per width
    (none without :data:`WIDTH_GROUP`): ``parameter`` (``sigma_<width>``),
    ``hyperparameter`` (True), :data:`WIDTH_STATISTICS` [arcsec],
    ``sd_log``, ``sd_log_laplace``, ``method``, ``units``."""
    if WIDTH_GROUP not in _groups(idata):
        return []
    rows = []
    ds = idata[WIDTH_GROUP]
    for var in ds.data_vars:
        da = ds[var]
        row = {"parameter": str(var), "hyperparameter": True}
        row.update({k: float(da.sel(statistic=k)) for k in WIDTH_STATISTICS})
        row.update(sd_log=float(da.attrs["sd_log"]), sd_log_laplace=float(da.attrs["sd_log_laplace"]),
                   method=str(da.attrs["method"]), units=str(da.attrs["units"]))
        rows.append(row)
    return rows


def _set_units(idata, units):
    """``attrs["units"]`` of every variable: the posterior's and the
    parameter groups' in arcsec, the log-likelihood in nat, the data
    groups' and the posterior predictive's as ``units`` says."""
    for group in _groups(idata):
        if group == "sample_stats":
            continue
        ds = idata[group]
        for var in ds.data_vars:
            unit = ("nat" if group == "log_likelihood" else units.get(var)
                    if group in ("observed_data", "constant_data", "posterior_predictive")
                    else "arcsec")
            if unit is not None:
                ds[var].attrs["units"] = unit


def _groups(idata):
    return list(idata.children) if ARVIZ_1 else idata.groups()


def save_netcdf(idata, path) -> Path:
    """Write atomically (temporary file, then rename), as arviz's
    ``to_netcdf`` writes (its attributes, then each group, numbers
    compressed), but into memory first: the file's bytes are then written
    by plain file I/O, so that a full disk or a file size limit is an
    ``OSError`` naming ``path`` (HDF5 failing a write of its own ends in a
    traceback and a crash at exit). Memory: one copy of the file.

    Raises
    ------
    OSError
        The file could not be written (nothing is left behind).
    """
    import io

    import xarray as xr

    buf, mode = io.BytesIO(), "w"
    if idata.attrs:
        xr.Dataset(attrs=idata.attrs).to_netcdf(buf, mode=mode, engine="h5netcdf", group="/")
        mode = "a"
    for group in _groups(idata):
        data = idata[group]
        if ARVIZ_1:  # a DataTree node: its own variables, without its parents'
            data = data.to_dataset(inherit=False)
        encoding = {name: {"zlib": True} for name, v in data.variables.items()
                    if _compressible(v.dtype)}
        data.to_netcdf(buf, mode=mode, engine="h5netcdf", group=f"/{group}", encoding=encoding)
        mode = "a"
    return write_bytes_atomic(path, buf.getbuffer())


def _compressible(dtype) -> bool:
    """What arviz compresses: numbers, booleans, bytes (and records of them)."""
    if dtype.kind == "V":
        return all(_compressible(item) for item, _ in dtype.fields.values())
    return dtype.kind in "biufcS"


def load_netcdf(path, *, require=()):
    """Read what :func:`save_netcdf` wrote.

    Parameters
    ----------
    require : sequence of str
        Attributes of the posterior group the caller needs (e.g.
        ``"config"``), besides ``parameter_names``.

    Raises
    ------
    InputError
        A missing file; a file that is not NetCDF/HDF5 (garbage, cut
        short, another format); a NetCDF file that is not a planck_bayes
        run (no posterior group, or without the attributes required).
    """
    from planck_bayes.errors import InputError

    path = Path(path)
    if not path.is_file():
        raise InputError("RUN.nc", str(path), "file not found; run `planck-bayes sample` first")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            idata = az.from_netcdf(str(path))
    except Exception as exc:  # h5py/netCDF4 raise OSError, ValueError, KeyError...
        reason = str(exc).split("\n")[0] or type(exc).__name__
        raise InputError("RUN.nc", str(path), f"not a readable NetCDF file ({reason})") from None
    posterior = getattr(idata, "posterior", None) if "posterior" in _groups(idata) else None
    attrs = {} if posterior is None else posterior.attrs
    for key in ("parameter_names", *require):
        if key not in attrs:
            raise InputError("RUN.nc", str(path), f"not a planck_bayes run (no posterior attribute "
                             f"{key!r}): give the RUN.nc that `planck-bayes sample` wrote")
    return idata


def parameter_names_from(idata) -> list:
    return json.loads(idata.posterior.attrs["parameter_names"])


def _values(ds, name):
    """Parameter ``name`` ('dx[217-1]') of a Dataset in the posterior's
    variables (the posterior, the truth group...)."""
    var, det = _split_name(name)
    if var not in ds.data_vars:
        return np.nan
    da = ds[var]
    if det is not None:
        da = da.sel(detector=det)
    return np.asarray(da)


def _draws(idata, name):
    return _values(idata.posterior, name)  # (chain, draw)


def _truth_from(idata):
    """The truth stored in the ``truth`` group (NaN: unknown; or, in a
    RUN.nc written before that group, ``constant_data``'s ``truth`` on
    ``parameter``), or None."""
    if "truth" in _groups(idata):
        ds = idata["truth"]
        values = {n: float(_values(ds, n)) for n in parameter_names_from(idata)}
        return {n: v for n, v in values.items() if np.isfinite(v)}
    if "constant_data" not in _groups(idata) or "truth" not in idata["constant_data"].data_vars:
        return None
    ds = idata["constant_data"]
    values = np.asarray(ds["truth"])
    names = [str(n) for n in np.asarray(ds["parameter"])]
    return {n: float(v) for n, v in zip(names, values) if np.isfinite(v)}


def summary_frame(idata, *, truth=None):
    """arviz's summary of the posterior, with emcee's tau and the truth.

    One row per parameter (``dx[217-1]``: arviz's label, :attr:`names`
    order): ``mean``, ``sd``, ``hdi_low``, ``hdi_high`` (68 % HDI),
    ``mcse_mean``, ``mcse_sd``, ``ess_bulk``, ``ess_tail``, ``r_hat``
    (all from ``az.summary``; R-hat and ESS with the walkers as chains:
    docs/bayes.md says what that means for an ensemble), ``tau`` (emcee's
    integrated autocorrelation time [steps], NaN for parameters not
    sampled by emcee) and ``truth`` (NaN where unknown; the column only
    when a truth is known: ``truth``, else the data's ``constant_data``).
    Values in arcsec.

    Returns
    -------
    pandas.DataFrame
    """
    names = parameter_names_from(idata)
    if ARVIZ_1:
        df = az.summary(idata, ci_prob=HDI_PROB, ci_kind="hdi", round_to="none")
    else:
        df = az.summary(idata, hdi_prob=HDI_PROB, round_to="none")
    ci = [c for c in df.columns if "hdi" in str(c)]
    df = df.rename(columns={ci[0]: "hdi_low", ci[1]: "hdi_high"})
    df = df.reindex([str(n) for n in names])
    df.index.name = "parameter"
    cols = ["mean", "sd", "hdi_low", "hdi_high", "mcse_mean", "mcse_sd", "ess_bulk", "ess_tail",
            "r_hat"]
    df = df[cols].astype(float)
    if ARVIZ_1:
        # the tail ESS at 0.2x's quantiles, and the HDI itself (some 1.x
        # summaries label an equal-tailed interval "hdi")
        draws = [_draws(idata, n) for n in names]
        df["ess_tail"] = [float(az.ess(x, method="tail", prob=_TAIL)) for x in draws]
        hdi = np.array([np.asarray(az.hdi(x.ravel(), prob=HDI_PROB)).ravel() for x in draws])
        df["hdi_low"], df["hdi_high"] = hdi[:, 0], hdi[:, 1]
    tau = json.loads(idata.posterior.attrs.get("tau", "null")) or [None] * len(names)
    df["tau"] = [np.nan if t is None else float(t) for t in tau]
    truth = _truth_from(idata) if truth is None else truth
    if truth:
        df["truth"] = [float(truth.get(n, np.nan)) for n in names]
    return df


def summary(idata, *, truth=None) -> list[dict]:
    """:func:`summary_frame` as one dict per parameter (JSON-ready: a
    missing tau or truth is None, or absent)."""
    rows = []
    for name, rec in summary_frame(idata, truth=truth).iterrows():
        row = {"parameter": name}
        for k, v in rec.items():
            if k == "truth":
                if np.isfinite(v):
                    row[k] = float(v)
            else:
                row[k] = float(v) if np.isfinite(v) else None
        rows.append(row)
    return rows


def _log_likelihood_float64(idata, var=LOG_LIKELIHOOD):
    """``idata`` with its log_likelihood group reduced to ``var``, in float64
    (a copy; the rest shared): one variable, so that arviz needs no
    ``var_name``."""
    if not ARVIZ_1:
        return idata.map(lambda ds: ds[[var]].astype("float64"), groups="log_likelihood")
    import xarray as xr

    out = idata.copy()
    out["log_likelihood"] = xr.DataTree(idata["log_likelihood"].to_dataset()[[var]].astype("float64"))
    return out


def transit_groups(ring, transit, transit_planet, rings):
    """The transit of each ring, for the per-transit log-likelihood.

    Transits that share a ring (two planets on one ring) are one group:
    a ring's term cannot be split between them.

    Parameters
    ----------
    ring, transit : ndarray of int, shape (N,)
        Each detection's ring number and transit index.
    transit_planet : sequence of str
        The planet of each transit index.
    rings : ndarray of int, shape (R,)
        The rings of the per-ring terms, sorted.

    Returns
    -------
    ring_group : ndarray of int, shape (R,)
        The group of each ring, numbered in the order of the transits.
    labels : list of str
        Each group's label: ``"<index> <planet>"`` of its transits, joined
        by ``" + "`` (``"0 jupiter"``, ``"3 saturn + 4 jupiter"``).
    """
    ring = np.asarray(ring)
    transit = np.asarray(transit)
    rings = np.asarray(rings)
    parent = list(range(len(transit_planet)))

    def root(k):
        while parent[k] != k:
            parent[k] = parent[parent[k]]
            k = parent[k]
        return k

    order = np.argsort(ring, kind="stable")
    r_sorted, t_sorted = ring[order], transit[order]
    starts = np.flatnonzero(np.r_[True, r_sorted[1:] != r_sorted[:-1]])
    for a, b in zip(starts, np.r_[starts[1:], len(r_sorted)]):
        for t in np.unique(t_sorted[a:b])[1:]:  # every transit of the ring joins its first
            parent[root(int(t))] = root(int(t_sorted[a:b].min()))
    roots = sorted({root(k) for k in range(len(transit_planet))})
    number = {r: i for i, r in enumerate(roots)}
    labels = [" + ".join(f"{k} {transit_planet[k]}" for k in range(len(transit_planet))
                         if root(k) == r) for r in roots]
    first = {int(r): int(t) for r, t in zip(r_sorted[starts], t_sorted[starts])}
    missing = [int(r) for r in rings if int(r) not in first]
    if missing:
        raise ValueError(f"rings without detections: {missing[:5]}")
    ring_group = np.array([number[root(first[int(r)])] for r in rings], dtype=np.int64)
    return ring_group, labels


def compare_loo(models: dict, *, leave_out: str = "ring"):
    """``az.compare`` of named InferenceData by PSIS-LOO over rings (or transits).

    Parameters
    ----------
    models : dict of str -> InferenceData
        Each with a ``log_likelihood`` group on the same rings.
    leave_out : {"ring", "transit"}
        The unit left out: the variable :data:`LOG_LIKELIHOOD` or
        :data:`LOG_LIKELIHOOD_TRANSIT`.

    Returns
    -------
    pandas.DataFrame
        One row per model, best first, in arviz 0.2x's terms whichever
        arviz runs: ``rank``, ``elpd_loo`` [nat], ``p_loo``, ``elpd_diff``
        (the best model's elpd_loo minus this one's, >= 0), ``weight``
        (stacking), ``se``, ``dse`` (of the difference) and ``warning``
        (some Pareto k too high for PSIS to be trusted).
    """
    import pandas as pd

    # the per-ring log-likelihood is stored as float32, and arviz computes in
    # the stored type: a far-off model's PSIS weights (log-likelihoods of -1e4
    # per ring) then come out NaN, so the comparison runs in float64
    if leave_out not in ("ring", "transit"):
        raise ValueError(f"leave_out must be 'ring' or 'transit', not {leave_out!r}")
    var = LOG_LIKELIHOOD if leave_out == "ring" else LOG_LIKELIHOOD_TRANSIT
    models = {name: _log_likelihood_float64(m, var) for name, m in models.items()}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # Pareto k: reported in the table
        warnings.simplefilter("ignore", RuntimeWarning)  # exp overflow of far-off models' weights
        if not ARVIZ_1:
            table = az.compare(models, ic="loo")
            return table[["rank", "elpd_loo", "p_loo", "elpd_diff", "weight", "se", "dse",
                          "warning"]]
        table = az.compare(models, round_to="none")  # 1.x: its own names and signs
    warn = table["diag_elpd"].fillna("").astype(str).str.strip() != ""
    return pd.DataFrame({"rank": table["rank"], "elpd_loo": table["elpd"], "p_loo": table["p"],
                         "elpd_diff": 0.0 - table["elpd_diff"], "weight": table["weight"],
                         "se": table["se"], "dse": table["dse"], "warning": warn.astype(bool)},
                        index=table.index)


def loo_pit(idata, var: str = "phase"):
    """Leave-one-ring-out probability integral transform of each detection.

    ``PIT_i = sum_s w_rs [y_rep_si <= y_i]``: the posterior predictive's
    replicates of ``var`` (group ``posterior_predictive``), weighted by the
    importance weights that leave out detection i's ring ``r``
    (``-log_likelihood["detections"]`` at those draws, Pareto-smoothed by
    ``az.psislw``; truncated at ``sqrt(S)`` times their mean where arviz has
    no ``psislw``). The ring is the unit because the likelihood has no
    per-detection terms (docs/bayes.md). For a model that describes the
    data, the PITs are uniform on [0, 1]; too many near 0 and 1 say the
    replicates are too narrow, too many near 1/2 too wide.

    Returns
    -------
    pit : ndarray, shape (N,)
        In the order of ``observed_data``'s ``detection``.
    pareto_k : ndarray, shape (R,) or None
        Each ring's Pareto k (None without ``psislw``): above 0.7 its
        weights are not to be trusted.
    """
    pp = idata.posterior_predictive[var]
    ll = idata.log_likelihood[LOG_LIKELIHOOD].sel(draw=pp["draw"])
    rings = np.asarray(ll["ring"])
    n_chain, n_draw = pp.sizes["chain"], pp.sizes["draw"]
    s = n_chain * n_draw
    neg = -np.asarray(ll.transpose("chain", "draw", "ring"), dtype=float).reshape(s, -1).T  # (R, S)
    psislw = getattr(az, "psislw", None)
    k = None
    if psislw is not None:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            lw, k = psislw(neg)
        lw, k = np.asarray(lw), np.asarray(k)
    else:
        lw = neg - neg.max(axis=1, keepdims=True)
        w = np.exp(lw)
        w = np.minimum(w, w.mean(axis=1, keepdims=True) * np.sqrt(s))
        lw = np.log(w / w.sum(axis=1, keepdims=True))
    w = np.exp(lw - np.logaddexp.reduce(lw, axis=1, keepdims=True))  # (R, S), rows sum to 1
    col = np.searchsorted(rings, np.asarray(idata.observed_data["ring"]))
    y = np.asarray(idata.observed_data[var], dtype=float)
    y_rep = np.asarray(pp.transpose("chain", "draw", "detection"), dtype=float).reshape(s, -1)
    below = (y_rep <= y).astype(float)  # (S, N)
    pit = np.einsum("ns,sn->n", w[col], below)
    return np.clip(pit, 0.0, 1.0), k  # the weights sum to 1 to rounding

