"""``main``, the command: one line and exit status 2 on bad input, 130 / 143 on
an interrupt; the loudness (-v / -q).
"""

from __future__ import annotations

import logging
import re
import signal
import sys
import threading
import warnings
from contextlib import contextmanager
from pathlib import Path

from planck_bayes._threads import fixed_blas_threads
from planck_bayes.cli._common import _json_alone, log
from planck_bayes.cli.checks import _check_arguments
from planck_bayes.cli.parser import build_parser
from planck_bayes.errors import InputError, PlanckBayesError

__all__ = ["main"]


class _StderrHandler(logging.Handler):
    """Log records as lines on the standard error of the moment (so that a
    test's capture, or a redirected stream, gets them): information as it
    is, steps behind ``planck-bayes: debug:``."""

    def emit(self, record):
        try:
            text = record.getMessage()
            if record.levelno < logging.INFO:
                text = f"planck-bayes: debug: {text}"
            elif record.levelno >= logging.WARNING:
                text = f"planck-bayes: warning: {text}"
            print(text, file=sys.stderr)
        except Exception:  # a logging failure must not end the command
            self.handleError(record)


@contextmanager
def _loudness(args):
    """The package's log level from ``-v`` / ``-q`` for one command; ``-q``
    also turns the progress bars off."""
    level = (logging.WARNING if args.quiet else logging.DEBUG if args.verbose
             else logging.INFO)
    if args.quiet and hasattr(args, "no_progress"):
        args.no_progress = True
    handler = _StderrHandler()
    before = log.level, log.propagate
    log.addHandler(handler)
    log.setLevel(level)
    log.propagate = False
    try:
        yield
    finally:
        log.removeHandler(handler)
        log.setLevel(before[0])
        log.propagate = before[1]


def _os_error_line(exc: OSError) -> str:
    """The error's file and cause; a temporary of :func:`planck_bayes._io.atomic_path`
    (``.NAME.XXXXXXXX.tmp``) is named as the output it stands for, NAME."""
    name = exc.filename
    if name:
        path = Path(str(name))
        hidden = re.fullmatch(r"\.(.+)\.[A-Za-z0-9_]+\.tmp", path.name)
        if hidden:
            name = str(path.with_name(hidden.group(1)))
    where = f"{name}: " if name else ""
    return f"{where}{exc.strerror or exc}"


@contextmanager
def _leap_second_note():
    """ERFA's "dubious year" warnings (UTC epochs beyond its leap-second
    table, or near the ephemeris's edges; ten of them on a mission there)
    as one line at the end; every other warning shown as it comes."""
    dubious = []
    shown = warnings.showwarning

    def show(message, category, filename, lineno, file=None, line=None):
        if category.__name__ == "ErfaWarning" and "dubious year" in str(message):
            dubious.append(message)
        else:
            shown(message, category, filename, lineno, file, line)

    with warnings.catch_warnings():
        warnings.filterwarnings("always", message=r'ERFA function .*dubious year')
        warnings.showwarning = show
        try:
            yield
        finally:
            if dubious:
                print("planck-bayes: warning: some epochs lie beyond the leap-second table that "
                      "converts UTC to TDB (ERFA's \"dubious year\"): they are converted without "
                      "the leap seconds still to come, so may be a few seconds off", file=sys.stderr)


_terminated = False


_sigterm_before = None


def _on_sigterm(signum, frame):
    """SIGTERM taken as Ctrl-C (a run stops at its next saved checkpoint),
    then reported as terminated, status 143."""
    global _terminated
    _terminated = True
    handler = signal.getsignal(signal.SIGINT)
    if callable(handler):
        handler(signal.SIGINT, frame)
    else:
        raise KeyboardInterrupt


def _catch_sigterm() -> None:
    global _terminated, _sigterm_before
    _terminated = False
    if threading.current_thread() is threading.main_thread():
        _sigterm_before = signal.signal(signal.SIGTERM, _on_sigterm)


def _restore_sigterm() -> None:
    global _sigterm_before
    if _sigterm_before is not None and threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _sigterm_before)
    _sigterm_before = None


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    _catch_sigterm()
    try:
        _check_arguments(args)
        with _loudness(args), fixed_blas_threads(), _leap_second_note(), _json_alone(args):
            return args.func(args)  # the BLAS count is the workers' too (planck_bayes/_threads.py)
    except InputError as exc:
        print(f"planck-bayes: error: {exc}", file=sys.stderr)
        return 2
    except PlanckBayesError as exc:
        print(f"planck-bayes: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # a file that could not be read or written
        print(f"planck-bayes: error: {_os_error_line(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        if _terminated:
            print("planck-bayes: terminated", file=sys.stderr)
            return 143
        print("planck-bayes: interrupted", file=sys.stderr)
        return 130
    finally:
        _restore_sigterm()
