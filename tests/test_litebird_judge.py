"""The judge by an outside simulator, end to end (benchmarks/litebird_judge_run.py):
one realisation made by litebird_sim's pointing code,
then ``planck-bayes detect``, then ``planck-bayes sample``; its truth is
recovered in the posterior's gauge. The 50-realisation statistics are
docs/tod.md's table ("The judge: litebird_sim"), not a test: about an hour.

Needs litebird_sim (skipped without it; CI does not install it)."""

from __future__ import annotations

import importlib.util
import json
from argparse import Namespace
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.slow

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "litebird_judge_run.py"


def _runner():
    spec = importlib.util.spec_from_file_location("litebird_judge_run", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_truth_is_recovered_in_the_posteriors_gauge(tmp_path):
    """Realisation 0 of base seed 7 (its truth drawn from the script's prior:
    globals tens of arcsec from the built-in truth, offsets 3 arcsec), 5
    minutes a ring: every global and every gauged offset within 4 posterior
    sd of the truth (a fair posterior misses that by chance with
    probability 1.1e-3 over the 18 parameters), the chain converged. A
    negative control: the truth NOT carried into the gauge (the offsets'
    mean and rotation left out of the globals) is many sd from the
    posterior, so the test sees the gauge."""
    pytest.importorskip("litebird_sim")
    run = _runner()
    args = Namespace(work_dir=tmp_path, seed=7, minutes=5.0, max_steps=4000, keep=False)
    record = run.run_one(0, args, run._generator())
    assert record["status"] == "ok", record
    assert record["converged"]
    assert record["n_detections"] > 60
    z = record["z"]
    assert set(run.GLOBALS) <= set(z) and len(z) == 6 + 2 * len(run.DETECTORS)
    assert max(abs(v) for v in z.values()) < 4.0, z
    # negative control: the truth as drawn, not in the gauge
    post, raw = record["posterior"], record["truth_arcsec"]
    z_raw = [(post[n]["mean"] - raw[n]) / post[n]["sd"] for n in run.GLOBALS]
    assert max(np.abs(z_raw)) > 10.0, z_raw
    json.dumps(record)  # a record is one JSON line
    assert not (tmp_path / "r0000").exists()  # the realisation's files removed once recorded


def test_records_resume_and_a_cut_line_is_dropped(tmp_path, capsys):
    """The records file: a rerun skips the realisations it holds, a last line
    cut short by a kill is dropped (with a warning) and rewritten whole."""
    run = _runner()
    path = tmp_path / "records.jsonl"
    run._append(path, {"k": 0, "seed": 1, "status": "failed", "stage": "detect", "exit": 2})
    with open(path, "a", encoding="utf-8") as f:
        f.write('{"k": 1, "se')
    assert [r["k"] for r in run.read_records(path)] == [0]
    assert "cut short" in capsys.readouterr().err
    run._append(path, {"k": 1, "seed": 1, "status": "failed", "stage": "sample", "exit": 2})
    assert [r["k"] for r in run.read_records(path)] == [0, 1]
    assert run.main(["--work-dir", str(tmp_path), "--realisations", "2", "--seed", "1"]) == 1
    out = capsys.readouterr().out
    assert "0 of 2 realisations to run" in out and "2 failed" in out


def test_truths_differ_between_realisations_and_repeat_with_the_seed():
    run = _runner()
    a, b = run.draw_truth(19, 0), run.draw_truth(19, 1)
    assert a == run.draw_truth(19, 0) and a != b
    assert all(abs(a["globals"][n] - run.CENTRE_ARCSEC[n]) <= run.GLOBAL_HALFWIDTH_ARCSEC
               for n in run.GLOBALS)
    assert set(a["offsets"]) == set(run.DETECTORS)
