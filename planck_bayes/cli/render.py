"""The commands' Markdown: tables of numbers already computed, nothing computed here."""

from __future__ import annotations

import time

from planck_bayes.cli._common import _check_realisations, _executor
from planck_bayes.errors import InputError

__all__ = []


def _markdown_transits(transits) -> str:
    if not transits:
        return ("No planet crosses the focal plane during this mission: there is nothing to "
                "calibrate from (a longer mission, or another start, has transits).\n")
    lines = [
        "| planet | start | end | first ring | last ring | rings | detections |",
        "|---|---|---|---:|---:|---:|---:|",
    ]
    for t in transits:
        lines.append(
            f"| {t['planet']} | {t['start']} | {t['end']} | {t['first_ring']} | "
            f"{t['last_ring']} | {t['n_rings']} | {t['n_detections']} |"
        )
    return "\n".join(lines) + "\n"


def _tables_text(config, args):
    from planck_bayes.studies.tables import run_tables, table_missions, to_markdown

    _check_realisations(args.realisations)
    t0 = time.perf_counter()
    with _executor(args) as ex:
        cells, mcs = run_tables(config, realisations=args.realisations, max_workers=args.workers,
                                executor=ex, progress=not args.no_progress)
    note = (f"{args.realisations} realisations per Monte Carlo, seed {config.seed}; "
            f"{time.perf_counter() - t0:.0f} s.")
    return cells, to_markdown(cells, realisations={k: note for k in (2, 3, 4, 5)},
                              missions=table_missions(config)), mcs


def _bias_markdown(rows) -> str:
    lines = ["| channel (GHz) | mean FWHM (arcmin) | cross-scan bias, paper's method (arcsec) "
             "| with diameter correction (arcsec) | scan bias, paper's method (arcsec) "
             "| paper (arcsec, magnitude) |", "|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        paper = "" if r["paper_arcsec"] is None else f"{r['paper_arcsec']:.2f}"
        lines.append(
            f"| {r['channel_ghz']} | {r['fwhm_arcmin']:.2f} | {r['dy_bias_paper_method']:+.3f} "
            f"+- {r['dy_bias_paper_method_err']:.3f} | {r['dy_bias_diameter_corrected']:+.3f} "
            f"+- {r['dy_bias_diameter_corrected_err']:.3f} | {r['dx_bias_paper_method']:+.3f} "
            f"+- {r['dx_bias_paper_method_err']:.3f} | {paper} |")
    return "\n".join(lines) + "\n"


def _summary_markdown(rows) -> str:
    widths = [r for r in rows if r.get("hyperparameter")]
    rows = [r for r in rows if not r.get("hyperparameter")]
    has_truth = any("truth" in r for r in rows)
    head = ("| parameter | mean | sd | 68% HDI | ESS bulk | ESS tail | R-hat | tau (steps) |"
            + (" truth |" if has_truth else ""))
    lines = [head, "|---|" + "---:|" * (7 + has_truth)]
    for r in rows:
        tau = "" if r["tau"] is None else f"{r['tau']:.0f}"
        line = (f"| {r['parameter']} | {r['mean']:.4f} | {r['sd']:.4f} | "
                f"[{r['hdi_low']:.4f}, {r['hdi_high']:.4f}] | {r['ess_bulk']:.0f} | "
                f"{r['ess_tail']:.0f} | {r['r_hat']:.3f} | {tau} |")
        if has_truth:
            line += f" {r['truth']:.4f} |" if "truth" in r else " |"
        lines.append(line)
    return "All in arcsec.\n\n" + "\n".join(lines) + "\n" + _widths_markdown(widths)


def _widths_markdown(rows) -> str:
    """The marginalised ring-error widths (``[priors] hyper_widths``): empty without them."""
    if not rows:
        return ""
    lines = ["", "Ring-error widths, marginalised (log-normal posterior: not sampled; "
             "the interval of its log by the sandwich of docs/noise.md where `method` says so):", "",
             "| width | median | mean | sd | 68% interval | sd of log | sd of log (Laplace) | method |",
             "|---|---:|---:|---:|---:|---:|---:|---|"]
    for r in rows:
        lines.append(f"| {r['parameter']} | {r['median']:.4f} | {r['mean']:.4f} | {r['sd']:.4f} | "
                     f"[{r['low_68']:.4f}, {r['high_68']:.4f}] | {r['sd_log']:.4f} | "
                     f"{r['sd_log_laplace']:.4f} | {r['method']} |")
    return "\n".join(lines) + "\n"


def _compare_markdown(rows) -> str:
    lines = ["| parameter | posterior sd | LSQ formal error | LSQ MC dispersion | paper (Table 3) |",
             "|---|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['parameter']} | {r['posterior_sd']:.3f} | {r['lsq_formal_error']:.3f} "
                     f"| {r['lsq_mc_dispersion']:.3f} | {r['paper']:.2f} |")
    return "All in arcsec.\n\n" + "\n".join(lines) + "\n"


def _loo_markdown(rows, leave_out="ring") -> str:
    lines = ["| model | rank | elpd_loo | p_loo | elpd_diff | weight | se | dse | warning |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---|"]
    for r in rows:
        lines.append(f"| {r['model']} | {r['rank']} | {r['elpd_loo']:.1f} | {r['p_loo']:.1f} | "
                     f"{r['elpd_diff']:.1f} | {r['weight']:.3f} | {r['se']:.1f} | {r['dse']:.1f} "
                     f"| {r['warning']} |")
    return (f"az.compare, PSIS-LOO over {leave_out}s (elpd in nat; docs/bayes.md: the pointwise "
            "log-likelihood).\n\n" + "\n".join(lines) + "\n")


def _number(field, text, kind):
    try:
        value = float(str(text).strip())
    except ValueError:
        raise InputError(field, text, "not a number") from None
    if kind is int:
        if value != int(value):
            raise InputError(field, text, "must be an integer")
        return int(value)
    if kind is bool:
        raise InputError(field, text, "a true/false field cannot be varied")
    return value


def _forecast_markdown(points, *, lsq, detectors) -> str:
    from planck_bayes.bayes.posterior.density import GLOBAL_NAMES

    varied = [k for k in points[0].overrides]
    cols = [k.split("__")[1] for k in varied]
    lines = ["## Expected posterior sd (arcsec), Fisher information at the truth\n",
             "| " + " | ".join(cols + ["detections", "longest gap (d, where)"] + list(points[0].names))
             + " |", "|" + "---|" * len(cols) + "---:|---|" + "---:|" * len(points[0].names)]

    def cells(p):
        return [(",".join(map(str, v)) if isinstance(v, (tuple, list)) else str(v))
                for v in p.overrides.values()]

    for p in points:
        lines.append("| " + " | ".join(cells(p) + [str(p.n_detections),
                     f"{p.longest_gap_days:.0f} ({p.longest_gap_at})"]
                     + [f"{v:.4f}" for v in p.sd]) + " |")
    if lsq:
        lines += ["", "## Least squares' formal errors (arcsec), same detections\n",
                  "| " + " | ".join(cols + list(GLOBAL_NAMES)) + " |",
                  "|" + "---|" * len(cols) + "---:|" * 6]
        for p in points:
            lines.append("| " + " | ".join(cells(p) + [f"{v:.4f}" for v in p.lsq_sd]) + " |")
    if detectors:
        lines += ["", "## Detector offsets: expected sd (arcsec)\n",
                  "| " + " | ".join(cols + ["focal plane", "detector", "dx", "dy"]) + " |",
                  "|" + "---|" * (len(cols) + 2) + "---:|---:|"]
        for p in points:
            for mode, v in p.offsets.items():
                for d in detectors:
                    lines.append("| " + " | ".join(cells(p) + [mode, d, f"{v['dx_sd'][d]:.4f}",
                                                               f"{v['dy_sd'][d]:.4f}"]) + " |")
    lines += ["", "## Transit calendar\n"]
    for p in points:
        head = ", ".join(cells(p)) or p.config.mission.start
        cal = "; ".join(f"{t['planet']} {t['start']}..{t['end']}" for t in p.transits)
        lines.append(f"- {head}: {cal}")
    return "\n".join(lines) + "\n"
