"""The outside-simulator judge on LiteBIRD's continuous scan
(benchmarks/litebird_spin_judge_run.py): a few realisations made by
litebird_sim's pointing code, then ``planck-bayes detect``, then the
crossing posterior; each truth is recovered in the posterior's gauge. The
50-realisation statistics are docs/litebird.md's table ("The judge on
LiteBIRD's scan: litebird_sim"), not a test.

The realisations need litebird_sim (skipped without it; CI does not
install it); the records' resume and the truths' draws do not."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "litebird_spin_judge_run.py"


def _runner():
    spec = importlib.util.spec_from_file_location("litebird_spin_judge_run", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.slow  # litebird_sim's numba compiles (15 s), two realisations of a week: about a minute
def test_two_realisations_recover_their_truths_and_resume(tmp_path, monkeypatch, capsys):
    """Realisations 0 and 1 of base seed 5 (their truths from the script's
    prior, a week of Jupiter on six LFT detectors): each one's truth in the
    posterior's gauge within the chi-square's 0.9999 quantile of the
    Laplace mode (squared Mahalanobis distance, 18 parameters less the
    gauge's three combinations: 15 degrees of freedom), over 30
    crossings each, the files removed once recorded; a rerun runs nothing.
    A negative control: the truth NOT carried into the gauge (the offsets'
    mean and rotation, 25 arcsec and more, left out of the globals) is far
    outside, so the test sees the gauge."""
    pytest.importorskip("litebird_sim")
    from scipy.stats import chi2

    # 15 degrees of freedom: 18 parameters less the three offset combinations the gauge
    # prior fixes (zero in the mode and the gauged truth alike); 44.3, exceeded by a fair
    # posterior with probability 1e-4
    bound = chi2.ppf(0.9999, 15)
    monkeypatch.setenv("NUMBA_NUM_THREADS", "1")
    run = _runner()
    assert run.main(["--work-dir", str(tmp_path), "--realisations", "2", "--seed", "5"]) in (0, 1)
    records = run.read_records(tmp_path / "records.jsonl")
    assert [r["k"] for r in records] == [0, 1]
    for r in records:
        assert r["status"] == "ok", r
        assert r["n_crossings"] > 30
        assert set(run.GLOBALS) <= set(r["z"]) and len(r["z"]) == 6 + 2 * len(run.DETECTORS)
        assert r["dof"] == 18 and r["gauge_constraints"] == 3 and r["d2"] < bound, r["z"]
        json.dumps(r)
        # negative control: the truth as drawn, not in the gauge
        names, mode = r["names"], np.array(r["mode_arcsec"])
        raw = np.array([r["truth_arcsec"][n] if n in r["truth_arcsec"] else
                        r["offsets_arcsec"][n[3:-1]][0 if n.startswith("dx") else 1]
                        for n in names])
        z_raw = (mode - raw) / np.array(r["sd_arcsec"])
        assert np.max(np.abs(z_raw)) > 10.0, z_raw
    assert records[0]["truth_arcsec"] != records[1]["truth_arcsec"]
    assert not list(tmp_path.glob("r0*"))
    capsys.readouterr()
    run.main(["--work-dir", str(tmp_path), "--realisations", "2", "--seed", "5"])
    assert "0 of 2 realisations to run" in capsys.readouterr().out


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
    run._append(path, {"k": 1, "seed": 1, "status": "failed", "stage": "generate", "exit": 2})
    assert [r["k"] for r in run.read_records(path)] == [0, 1]
    assert run.main(["--work-dir", str(tmp_path), "--realisations", "2", "--seed", "1"]) == 1
    out = capsys.readouterr().out
    assert "0 of 2 realisations to run" in out and "2 failed" in out


def test_bad_arguments_are_one_line_and_status_2(tmp_path, capsys):
    run = _runner()
    for argv in (["--realisations", "0"], ["--days", "-1"]):
        with pytest.raises(SystemExit) as exc:
            run.main(["--work-dir", str(tmp_path), *argv])
        assert exc.value.code == 2
        assert len(capsys.readouterr().err.strip().splitlines()) == 1


def test_truths_differ_between_realisations_and_repeat_with_the_seed(tmp_path):
    """Each realisation's truth is its own and repeats with the seed; the
    configuration the generator reads carries it exactly (its ``[truth]``
    read back by the crossing simulator's ``config_truth``)."""
    from planck_bayes.config import load_config
    from planck_bayes.mission.focalplane_io import focal_plane_of
    from planck_bayes.simulation.crossing_mission import config_truth
    from planck_bayes.units import ARCSEC

    run = _runner()
    a, b = run.draw_truth(19, 0), run.draw_truth(19, 1)
    assert a == run.draw_truth(19, 0) and a != b
    assert a["mission_seed"] != b["mission_seed"]
    for n in run.GLOBALS:
        half = run.DRIFT_HALFWIDTH_ARCSEC if n.endswith("1") else run.CONSTANT_HALFWIDTH_ARCSEC
        assert abs(a["globals"][n]) <= half
    assert set(a["offsets"]) == set(run.DETECTORS)
    path = tmp_path / "judge.toml"
    path.write_text(run.mission_toml(a, 7.0), encoding="utf-8")
    config = load_config(path)
    fp = focal_plane_of(config)
    assert [str(n) for n in fp.names] == list(run.DETECTORS)
    assert len(set(np.asarray(fp.channel_ghz).tolist())) == len(run.DETECTORS)  # six bands
    truth = config_truth(config, fp)
    got = truth.calibration.as_arcsec()
    assert all(abs(got[f"{n}_arcsec"] - a["globals"][n]) < 1e-9 for n in run.GLOBALS)
    for i, n in enumerate(fp.names):
        assert np.allclose([truth.dx[i] / ARCSEC, truth.dy[i] / ARCSEC], a["offsets"][str(n)],
                           atol=1e-9)
    assert config.seed == a["mission_seed"] and config.tod.time_scale == "tdb"


def test_records_of_other_settings_are_refused(tmp_path, capsys):
    """A records file of another noise, span or attitude error is not
    resumed or summarised with these: one line, status 2."""
    run = _runner()
    run._append(tmp_path / "records.jsonl", {"k": 0, "seed": 1, "status": "failed",
                                             "stage": "detect", "exit": 2, "days": 7.0,
                                             "fknee_mhz": 20.0, "star_tracker_arcsec": 1.0})
    assert run.main(["--work-dir", str(tmp_path), "--seed", "1", "--realisations", "1",
                     "--summary-only"]) == 1
    capsys.readouterr()
    assert run.main(["--work-dir", str(tmp_path), "--seed", "1", "--realisations", "1",
                     "--fknee-mhz", "0"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "fknee_mhz" in err
