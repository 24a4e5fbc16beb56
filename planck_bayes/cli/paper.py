"""``tables``, ``bias`` and ``figures``: the paper's Tables 2-5, its cross-scan
bias and Figures 2-3.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from planck_bayes.cli._common import (_check_realisations, _config_from, _executor, _say,
                                      _write_png, _write_text_atomic)
from planck_bayes.cli.render import _bias_markdown, _tables_text

__all__ = []


def _cmd_tables(args) -> int:
    config = _config_from(args)
    cells, text, _ = _tables_text(config, args)
    sys.stdout.write(text)
    if args.json:
        _write_text_atomic(args.json, json.dumps(cells, indent=2) + "\n")
        if args.json != "-":
            _say(f"wrote {args.json}")
    return 0


def _cmd_bias(args) -> int:
    from planck_bayes.studies.figures import bias_by_channel, plot_bias

    config = _config_from(args)
    _check_realisations(args.realisations)
    with _executor(args) as ex:
        rows = bias_by_channel(config, realisations=args.realisations, max_workers=args.workers,
                               executor=ex, progress=not args.no_progress)
    sys.stdout.write(_bias_markdown(rows))
    png = _write_png(plot_bias(rows), Path(args.output_dir) / "cross_scan_bias.png", dpi=120)
    _say(f"wrote {png}")
    if args.json:
        _write_text_atomic(args.json, json.dumps(rows, indent=2) + "\n")
    return 0


def _cmd_figures(args) -> int:
    from planck_bayes.studies.figures import figure2_data, figure3_data, plot_figure2, plot_figure3

    config = _config_from(args)
    _check_realisations(args.realisations)
    out = Path(args.output_dir)
    with _executor(args) as ex:
        kw = dict(realisations=args.realisations, max_workers=args.workers, executor=ex,
                  progress=not args.no_progress)
        data2, data3 = figure2_data(config, **kw), figure3_data(config, **kw)
    p2 = _write_png(plot_figure2(data2), out / "figure2.png", dpi=120)
    _say(f"wrote {p2}")
    p3 = _write_png(plot_figure3(data3), out / "figure3.png", dpi=120)
    _say(f"wrote {p3}")
    return 0
