"""The ``planck-bayes`` command's entry point: the command line's modules
(numpy, astropy, the package) loaded under the same Ctrl-C rule as the
command itself, one line and status 130, instead of an import traceback."""

from __future__ import annotations

import sys

__all__ = ["main"]


def main(argv=None) -> int:
    try:
        from planck_bayes.cli import main as command
    except KeyboardInterrupt:
        print("planck-bayes: interrupted", file=sys.stderr)
        return 130
    return command(argv)
