"""What the two outside-simulator judges' runners share
(benchmarks/litebird_judge_run.py, benchmarks/litebird_spin_judge_run.py):
their records file (one JSON line per realisation, flushed and synced; a
last line cut by a kill dropped), the generator script loaded as a module,
and ``planck-bayes`` run in a child process."""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path


def read_records(path: Path, who: str) -> list[dict]:
    """The records of ``path`` (none when it is not there). A last line cut
    short is dropped with a warning; any other line that is not JSON is one
    line on standard error and exit status 2 (``who`` names the script)."""
    if not path.is_file():
        return []
    records = []
    lines = path.read_text(encoding="utf-8").splitlines()
    for i, line in enumerate(lines):
        if not line.strip():
            continue
        try:
            records.append(json.loads(line))
        except json.JSONDecodeError:
            if i == len(lines) - 1:
                print(f"{who}: {path}: last line {i + 1} cut short, dropped", file=sys.stderr)
                continue
            print(f"{who}: {path}: line {i + 1} is not JSON", file=sys.stderr)
            raise SystemExit(2)
    return records


def append(path: Path, record: dict) -> None:
    """``record`` as the last line of ``path``, synced; a last line cut by a
    kill is removed first."""
    text = path.read_text(encoding="utf-8") if path.is_file() else ""
    if text and not text.endswith("\n"):
        path.write_text(text[: text.rfind("\n") + 1], encoding="utf-8")
    with open(path, "a", encoding="utf-8") as f:
        f.write(json.dumps(record) + "\n")
        f.flush()
        os.fsync(f.fileno())


def load_script(name: str):
    """The benchmarks script ``name``.py as a module."""
    script = Path(__file__).resolve().parent / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, script)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def cli(*argv, log):
    """``planck-bayes ARGV`` in a child process; its output to ``log``."""
    with open(log, "a", encoding="utf-8") as f:
        f.write("$ planck-bayes " + " ".join(map(str, argv)) + "\n")
        f.flush()
        return subprocess.run([sys.executable, "-m", "planck_bayes", *map(str, argv)],
                              stdout=f, stderr=subprocess.STDOUT).returncode
