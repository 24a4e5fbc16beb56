"""Are the credible intervals honest? A small simulation-based calibration
through the public function behind ``planck-bayes validate``.

    python examples/validate_uncertainties.py [--realisations R] [--method laplace|emcee]
                                              [--inflate K] [--independent] [--rings N]

Each realisation draws its truth from the ``[validation]`` prior (the six
globals uniform within +-60 arcsec of the configured values, every
detector's offsets normal with 1 arcsec), simulates, builds the posterior
and ranks the truth among L posterior draws; the summary says whether the
ranks are uniform, the coverages nominal and rms z one. ``--inflate 0.7``
or ``--independent`` must fail. The full command, with its tables, plots
and resumable records, is ``planck-bayes validate`` (docs/validation.md).
"""

import argparse

from planck_bayes.studies.validate import ValidationOptions
from planck_bayes.studies.validation_run import run_validation, summary_markdown
from planck_bayes.config import Config


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--realisations", type=int, default=30)
    ap.add_argument("--method", choices=("laplace", "emcee"), default="laplace")
    ap.add_argument("--inflate", type=float, default=1.0)
    ap.add_argument("--independent", action="store_true")
    ap.add_argument("--rings", type=int, default=1500,
                    help="rings from 2008-09-15 (default 1500: the autumn 2008 Jupiter transit)")
    ap.add_argument("--workers", type=int, default=None)
    args = ap.parse_args(argv)
    config = Config().override(mission__start="2008-09-15", mission__n_rings=args.rings)
    options = ValidationOptions(method=args.method, inflate=args.inflate,
                                ring_errors=not args.independent)
    summary, _ = run_validation(config, options, args.realisations, max_workers=args.workers)
    print(summary_markdown(summary, title=f"{args.method}, K = {args.inflate:g}"
                           + (", detections independent" if args.independent else "")))
    return summary


if __name__ == "__main__":
    main()
