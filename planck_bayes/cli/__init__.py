"""The ``planck-bayes`` command line: a thin layer over the package.

One module per command (``simulate``, ``detect``, ``sample``...), what they
share (``_common``), their Markdown (``render``), the parser, the checks
made before any work (``checks``) and ``main``. Bad input -- a bad option,
file or value -- gives one line on standard error naming the field and the
value, and exit status 2; no traceback, and no half-written output file.
"""

from planck_bayes.cli._common import EXIT_NOT_CONVERGED
from planck_bayes.cli.app import main
from planck_bayes.cli.parser import build_parser

__all__ = ["main", "build_parser", "EXIT_NOT_CONVERGED"]
