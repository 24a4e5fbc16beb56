"""Corner and trace plots of a posterior run, with the truth and the
least-squares estimate and its 1 and 2 sigma ellipses.

    python examples/corner_diagnostics.py [RUN.nc]

RUN.nc defaults to chains/example.nc (from examples/sample_posterior.py,
which it runs first, briefly, if the file is absent). Writes
RUN_corner.png and RUN_trace.png beside it, and prints the R-hat and ESS
of each parameter.
"""

import sys
from pathlib import Path

from planck_bayes._io import atomic_path
from planck_bayes.bayes.sampling.inference import load_netcdf, summary
from planck_bayes.bayes.sampling.plots import corner_plot, trace_plot


def save_png(fig, path):
    """Write the figure to ``path`` atomically (no half-written PNG)."""
    with atomic_path(path, ".png") as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    return path


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    nc = Path(argv[0]) if argv else Path("chains/example.nc")
    if not nc.exists():
        sys.path.insert(0, str(Path(__file__).parent))
        import sample_posterior

        sample_posterior.main(["--max-steps", "1000", "--out", str(nc.parent)])
    idata = load_netcdf(nc)
    for row in summary(idata):
        print(f"{row['parameter']:14s} r_hat {row['r_hat']:.3f}  ess_bulk {row['ess_bulk']:7.0f}  "
              f"ess_tail {row['ess_tail']:7.0f}")
    # truth and least-squares overlays come from the run's attributes
    print(f"wrote {save_png(corner_plot(idata), nc.with_name(nc.stem + '_corner.png'))}")
    print(f"wrote {save_png(trace_plot(idata), nc.with_name(nc.stem + '_trace.png'))}")


if __name__ == "__main__":
    main()
