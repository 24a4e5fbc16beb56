"""The ``planck-bayes`` command's entry point: the command line's modules
(numpy, astropy, the package) loaded under the same Ctrl-C rule as the
command itself, one line and status 130, instead of an import traceback."""

from __future__ import annotations

import signal
import sys
import threading

__all__ = ["main"]


def main(argv=None) -> int:
    try:
        from planck_bayes.cli import main as command
    except KeyboardInterrupt:
        print("planck-bayes: interrupted", file=sys.stderr)
        return 130
    try:
        return command(argv)
    finally:
        # the status is decided: a Ctrl-C or SIGTERM that lands while the
        # interpreter shuts down (a second Ctrl-C just after the first ended
        # the run) must not turn it into death by signal
        if threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGINT, signal.SIG_IGN)
            signal.signal(signal.SIGTERM, signal.SIG_IGN)
