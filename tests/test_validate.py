"""planck_bayes/studies/validate.py, sbc.py, truth_prior.py, validation_run.py
and the ``validate`` command: the validation passes for the posterior as
it is and fails when its sd is scaled by 0.7 or 1.4."""

import json
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest
from scipy import stats

from planck_bayes.studies import sbc
from planck_bayes.bayes.model.priors import gauge_matrix
from planck_bayes.studies.truth_prior import draw_truth
from planck_bayes.studies.validate import ValidationOptions, realisation, realisation_seed
from planck_bayes.studies.validation_run import RECORDS, RecordFileWarning, run_validation
from planck_bayes.cli import main
from planck_bayes.errors import InputError
from planck_bayes.config import Config
from planck_bayes.mission.focalplane_io import focal_plane_of
from planck_bayes.units import ARCSEC

from conftest import SHORT

LAPLACE = ValidationOptions(method="laplace")


def _strip(records):
    return [{k: v for k, v in r.items() if k != "seconds"} for r in records]


# ---------------------------------------------------------------- sbc.py
def test_rank_histogram_probabilities_and_chi2():
    counts, probs = sbc.rank_histogram(np.array([[0], [99], [50], [49]]), 99, 4)
    assert probs.sum() == pytest.approx(1.0) and np.allclose(probs, 0.25)
    assert counts[:, 0].tolist() == [1, 1, 1, 1]
    # uneven bins: 10 rank values in 3 bins
    _, p3 = sbc.rank_histogram(np.zeros((1, 1), int), 9, 3)
    assert np.allclose(p3 * 10, [4, 3, 3])
    rng = np.random.default_rng(1)
    uniform = rng.integers(0, 100, (4000, 1))
    skewed = np.minimum(99, (rng.random((4000, 1)) ** 1.3 * 100).astype(int))
    assert sbc.chi2_uniformity(*sbc.rank_histogram(uniform, 99, 20))[1][0] > 1e-3
    assert sbc.chi2_uniformity(*sbc.rank_histogram(skewed, 99, 20))[1][0] < 1e-6


def test_ecdf_band_holds_uniform_ranks_at_its_level():
    n, L = 100, 49
    low, high = sbc.ecdf_band(n, L, level=0.9, simulations=1000, seed=3)
    rng = np.random.default_rng(7)
    ranks = rng.integers(0, L + 1, (n, 400))  # 400 parameters, each n uniform ranks
    _, diff = sbc.ecdf_difference(ranks, L)
    inside = sbc.ecdf_inside(diff, low, high).mean()
    assert abs(inside - 0.9) < 4 * np.sqrt(0.09 / 400)
    # ranks of a posterior 30 % too narrow pile up at the ends
    z = rng.standard_normal((n, 50))
    draws = rng.standard_normal((L, n, 50)) * 0.7
    narrow = np.sum(draws < z[None], axis=0)
    _, d2 = sbc.ecdf_difference(narrow, L)
    assert sbc.ecdf_inside(d2, low, high).mean() < 0.5


def test_z_and_coverage_pvalues():
    rng = np.random.default_rng(2)
    z = rng.standard_normal((200, 3)) * np.array([1.0, 0.7, 1.4])
    t = sbc.z_tests(z)
    assert t["p_rms"][0] > 1e-3 and t["p_rms"][1] < 1e-6 and t["p_rms"][2] < 1e-6
    assert sbc.coverage_pvalue(np.abs(z) < 1, 0.68)[1] < 1e-3


# ---------------------------------------------------------------- the prior
def test_truth_prior_widths_and_gauge():
    config = SHORT
    fp = focal_plane_of(config)
    rng = np.random.default_rng(0)
    truths = [draw_truth(config, fp, rng) for _ in range(200)]
    theta = np.array([t.calibration.as_vector() for t in truths]) / ARCSEC
    centre = np.array([10.0, 5.0, 20.0, -10.0, 60.0, 30.0])
    assert np.all(np.abs(theta - centre) <= 60.0)
    assert np.all(np.abs(theta - centre).max(axis=0) > 50.0)  # the whole width is used
    off = np.array([np.column_stack([t.dx, t.dy]).ravel() for t in truths]) / ARCSEC
    g = gauge_matrix(fp.x, fp.y) @ off.T
    assert np.std(g) == pytest.approx(config.priors.gauge_sd_arcsec, rel=0.15)
    assert np.std(off) == pytest.approx(1.0, rel=0.05)


def test_bad_prior_widths_name_the_field():
    for key, value in (("global_halfwidth_arcsec", 0.0), ("offset_sd_arcsec", -1.0),
                       ("n_draws", 9)):
        with pytest.raises(InputError, match=f"validation.{key}"):
            Config().override(**{f"validation__{key}": value})


# ---------------------------------------------------------------- realisations
def test_seeds_do_not_depend_on_the_count():
    child = np.random.SeedSequence(SHORT.seed).spawn(5)[3]
    mine = realisation_seed(SHORT, 3)
    assert np.array_equal(child.generate_state(4), mine.generate_state(4))


@pytest.mark.slow
def test_records_independent_of_workers_and_chunks(tmp_path):
    a, ra = run_validation(SHORT, LAPLACE, 6, executor=ThreadPoolExecutor(1), chunk_size=6)
    b, rb = run_validation(SHORT, LAPLACE, 6, executor=ThreadPoolExecutor(3), chunk_size=1)
    assert _strip(ra) == _strip(rb) and a == b
    # truths differ between realisations, not only the noise
    assert len({r["truth"][0] for r in ra}) == 6


@pytest.mark.slow
def test_resume_and_extend(tmp_path):
    out = tmp_path / "v"
    run_validation(SHORT, LAPLACE, 3, output_dir=out, executor=ThreadPoolExecutor(2))
    # a kill inside a write: the cut line is dropped
    with open(out / RECORDS, "a") as f:
        f.write('{"index": 7, "na')
    with pytest.warns(RecordFileWarning, match="line 5 dropped"):
        _, rec = run_validation(SHORT, LAPLACE, 5, output_dir=out, executor=ThreadPoolExecutor(2))
    lines = (out / RECORDS).read_text().splitlines()
    assert len(lines) == 1 + 5 and "identity" in json.loads(lines[0])
    _, fresh = run_validation(SHORT, LAPLACE, 5, executor=ThreadPoolExecutor(1))
    assert _strip(rec) == _strip(fresh)
    with pytest.raises(InputError, match="another configuration"):
        run_validation(SHORT.override(seed=1), LAPLACE, 5, output_dir=out)


@pytest.mark.slow
def test_emcee_and_free_focal_plane_records():
    r = realisation(SHORT, 0, ValidationOptions(method="emcee"))
    assert len(r["rank"]) == 14 and all(0 <= k <= 99 for k in r["rank"])
    assert r["draw_spacing"] >= r["tau_max"]  # the draws are a tau apart or more
    lap = realisation(SHORT, 0, LAPLACE)
    assert np.allclose(r["z"], lap["z"], atol=0.3)  # the same posterior, sampled
    free = realisation(SHORT, 0, ValidationOptions(method="laplace", focal_plane="free"))
    assert free["dof_offsets"] == 2 * len(focal_plane_of(SHORT))
    assert 0.5 < free["chi2_offsets"] / free["dof_offsets"] < 1.5


# ---------------------------------------------------------------- the verdict
@pytest.mark.slow
def test_passes_as_it_is_fails_inflated():
    """30 realisations of the short mission, Laplace: K = 1 passes, K = 0.7
    and 1.4 fail. The power: the summed chi-square of the 14 parameters has
    420 degrees of freedom, its ratio to them an sd of sqrt(2/420) = 0.07
    under the null, against 1/K^2 - 1 = +1.04 and -0.49."""
    results = {}
    with ThreadPoolExecutor(1) as ex:
        for k in (1.0, 0.7, 1.4):
            options = ValidationOptions(method="laplace", inflate=k)
            results[k], _ = run_validation(SHORT, options, 30, executor=ex, chunk_size=30)
    assert results[1.0]["passed"], results[1.0]["joint"]
    assert not results[0.7]["passed"] and not results[1.4]["passed"]
    for k in (0.7, 1.4):
        ratio = results[k]["joint"]["ratio"]
        assert abs(ratio - 1 / k**2) < 6 * np.sqrt(2 / 420) / k**2
        assert results[k]["joint"]["p"] < 1e-6


# ---------------------------------------------------------------- the command
def _cli(args, capsys):
    code = main(["validate", "--start", "2008-09-15", "--rings", "1500", "--method", "laplace",
                 "--no-progress", *args])
    return code, capsys.readouterr()


def _png_shows_something(path):
    """The file is a PNG of more than one colour."""
    from matplotlib.image import imread

    assert path.read_bytes()[:4] == b"\x89PNG"
    image = imread(path)
    assert image.shape[0] > 100 and image.shape[1] > 100
    assert np.ptp(image[..., :3]) > 0.5, path.name


@pytest.mark.slow
def test_command_writes_tables_and_plots(tmp_path, capsys):
    """8 realisations of the short mission, Laplace: the posterior as it is
    passes (exit status 0), and its sd scaled by 0.7 fails (exit status 1):
    the summed chi-square has 8 x 14 = 112 degrees of freedom, its ratio to
    them an sd of sqrt(2/112) = 0.13 under the null against 1/0.7^2 - 1 =
    +1.04. The files say what the records say."""
    out = tmp_path / "v"
    code, io = _cli(["--realisations", "8", "--workers", "1", "--output-dir", str(out)], capsys)
    assert code == 0, io.out
    assert "| psi_ref0 |" in io.out and "**Verdict: passed**" in io.out
    summary = json.loads((out / "summary.json").read_text())
    assert summary["realisations"] == 8 and len(summary["rows"]) == 14 and summary["passed"]
    lines = (out / RECORDS).read_text().splitlines()
    assert len(lines) == 1 + 8 and "identity" in json.loads(lines[0])
    records = [json.loads(line) for line in lines[1:]]
    names = records[0]["names"]
    assert [row["parameter"] for row in summary["rows"]] == names
    z = np.array([r["z"] for r in records])  # (8, 14)
    in68 = np.array([r["in68"] for r in records])
    for j, row in enumerate(summary["rows"]):
        assert row["coverage_68"] == pytest.approx(in68[:, j].mean())
        assert row["mean_z"] == pytest.approx(z[:, j].mean())
        assert row["rms_z"] == pytest.approx(np.sqrt(np.mean(z[:, j] ** 2)))
    assert np.array(summary["counts"]).sum(axis=0).tolist() == [8] * 14  # every rank binned
    joint = summary["joint"]
    assert joint["dof"] == 112 and joint["chi2"] == pytest.approx(sum(r["chi2"] for r in records))
    assert joint["p"] > 0.01
    # the Markdown file is the table printed
    table = (out / "summary.md").read_text()
    assert "| psi_ref0 |" in table and table.strip() in io.out
    for png in ("rank_histograms.png", "ecdf.png"):
        _png_shows_something(out / png)

    narrow = tmp_path / "narrow"
    code, io = _cli(["--realisations", "8", "--workers", "1", "--inflate", "0.7",
                     "--output-dir", str(narrow)], capsys)
    assert code == 1, io.out
    assert "**Verdict: FAILED**" in io.out
    summary = json.loads((narrow / "summary.json").read_text())
    assert not summary["passed"]
    ratio = summary["joint"]["ratio"]
    assert abs(ratio - 1 / 0.7**2) < 6 * np.sqrt(2 / 112) / 0.7**2 and summary["joint"]["p"] < 1e-6
    z_narrow = np.array([json.loads(line)["z"] for line in
                         (narrow / RECORDS).read_text().splitlines()[1:]])
    assert np.allclose(z_narrow, z / 0.7, rtol=1e-6)  # the same fits, the sd scaled


@pytest.mark.parametrize("args, field", [
    (["--realisations", "1"], "--realisations"),
    (["--draws", "5"], "validation.n_draws"),
    (["--inflate", "0"], "--inflate"),
    (["--detectors", "nope"], "--detectors"),
    # the unreachable scheduler waits for its connection timeout (5 s)
    pytest.param(["--scheduler", "tcp://127.0.0.1:9"], "--scheduler", marks=pytest.mark.slow),
])
def test_bad_input_one_line_exit_2_nothing_written(tmp_path, capsys, args, field):
    out = tmp_path / "v"
    code, io = _cli([*args, "--output-dir", str(out)], capsys)
    assert code == 2
    lines = io.err.strip().splitlines()
    assert len(lines) == 1 and field in lines[0]
    assert not out.exists()


def test_bad_prior_in_toml(tmp_path, capsys):
    cfg = tmp_path / "c.toml"
    cfg.write_text("[validation]\nglobal_halfwidth_arcsec = -5.0\n")
    code, io = _cli(["--config", str(cfg), "--output-dir", str(tmp_path / "v")], capsys)
    assert code == 2 and "validation.global_halfwidth_arcsec" in io.err and "-5.0" in io.err


# ---------------------------------------------------------------- the record file, damaged or shared
#: module fixtures built once under -n: their tests on one worker (tests/conftest.py)
XDIST_SHARED = ("two_records",)


@pytest.fixture(scope="module")
def two_records(tmp_path_factory):
    """The record file of two realisations, as the command writes it: the
    identity line, then one line per record."""
    out = tmp_path_factory.mktemp("records")
    code = main(["validate", "--start", "2008-09-15", "--rings", "1500", "--method", "laplace",
                 "--no-progress", "--realisations", "2", "--workers", "1", "--output-dir", str(out)])
    assert code in (0, 1)  # the verdict of two realisations is not what these tests check: the file is
    data = (out / RECORDS).read_bytes()
    assert data.count(b"\n") == 3 and data.endswith(b"\n")
    return data


def _one_line(err, *needles):
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
    return lines[0]


def _replace_line(data, k, line):
    lines = data.split(b"\n")
    lines[k] = line
    return b"\n".join(lines)


@pytest.mark.parametrize("edit, needles", [
    (lambda d: _replace_line(d, 1, d.split(b"\n")[1][:-40]), ["line 2", "not JSON"]),
    (lambda d: _replace_line(d, 2, d.split(b"\n")[2].replace(b"names", b"n\xffmes")),
     ["line 3", "not UTF-8", "0xff"]),
    (lambda d: _replace_line(d, 2, b"[1, 2]"), ["line 3", "not a realisation's record"]),
    (lambda d: _replace_line(d, 2, d.split(b"\n")[2].replace(b'"index": 1', b'"index": -1')),
     ["line 3", "not a realisation's record"]),
    (lambda d: d.split(b"\n")[0][:-10], ["is not a validation record file", "line 1"]),
], ids=["not JSON", "not UTF-8", "not an object", "negative index", "identity cut"])
@pytest.mark.slow
def test_damaged_line_named_exit_2_file_left_alone(tmp_path, capsys, two_records, edit, needles):
    out = tmp_path / "v"
    out.mkdir()
    damaged = edit(two_records)
    (out / RECORDS).write_bytes(damaged)
    code, io = _cli(["--realisations", "3", "--workers", "1", "--output-dir", str(out)], capsys)
    assert code == 2
    _one_line(io.err, "planck-bayes: error: ", *needles)
    assert (out / RECORDS).read_bytes() == damaged
    assert sorted(p.name for p in out.iterdir()) == [RECORDS]  # no summary, no lock left


@pytest.mark.slow
def test_cut_last_line_dropped_with_a_warning_and_resumed(tmp_path, capsys, two_records):
    """An append cut short by a kill: the last line, without its newline,
    is dropped with one line of warning, the file truncated after the last
    complete record, and the rerun appends the realisation again."""
    out = tmp_path / "v"
    out.mkdir()
    (out / RECORDS).write_bytes(two_records[:-60])
    code, io = _cli(["--realisations", "2", "--workers", "1", "--output-dir", str(out)], capsys)
    assert code in (0, 1)
    warning = [line for line in io.err.splitlines() if "warning" in line]
    assert len(warning) == 1 and "Traceback" not in io.err
    assert warning[0].startswith("planck-bayes: warning: ")
    assert "line 3 dropped" in warning[0] and "interrupted append" in warning[0]
    lines = (out / RECORDS).read_bytes().split(b"\n")
    before = two_records.split(b"\n")
    assert len(lines) == 4 and lines[3] == b""
    assert lines[:2] == before[:2]  # the identity and the last good record kept as they were
    assert _strip([json.loads(lines[2])]) == _strip([json.loads(before[2])])


def test_second_validation_on_a_directory_in_use_refused(tmp_path, capsys):
    import subprocess
    import sys

    out = tmp_path / "v"
    out.mkdir()
    holder = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        lock = out / ".validate.lock"
        lock.write_text(f"{holder.pid}\n")
        code, io = _cli(["--realisations", "2", "--workers", "1", "--output-dir", str(out)], capsys)
        assert code == 2
        _one_line(io.err, "--output-dir", str(out), f"in use by process {holder.pid}")
        assert lock.read_text() == f"{holder.pid}\n"  # the holder's lock left alone
        assert sorted(p.name for p in out.iterdir()) == [".validate.lock"]
    finally:
        holder.kill()
        holder.wait()


@pytest.mark.slow
def test_lock_of_a_killed_validation_taken_over(tmp_path, capsys, two_records):
    import subprocess
    import sys

    out = tmp_path / "v"
    out.mkdir()
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    (out / ".validate.lock").write_text(f"{dead.pid}\n")
    (out / RECORDS).write_bytes(two_records)
    (out / ".summary.md.k2j3x.tmp").write_text("half")  # as atomic_path leaves on SIGKILL
    code, io = _cli(["--realisations", "2", "--workers", "1", "--output-dir", str(out)], capsys)
    assert code in (0, 1) and "error" not in io.err
    assert sorted(p.name for p in out.iterdir()) == sorted(
        [RECORDS, "summary.md", "summary.json", "rank_histograms.png", "ecdf.png"])
    assert (out / RECORDS).read_bytes() == two_records  # nothing computed again


# ---------------------------------------------------------------- engines
@pytest.mark.slow
def test_dask_local_cluster_gives_the_same_records():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        with distributed.Client(cluster) as client:
            ex = client.get_executor()
            from planck_bayes._executors import executor_workers

            assert executor_workers(ex) == 2
            _, rd = run_validation(SHORT, LAPLACE, 4, executor=ex)
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=2, user_api="blas"):  # the parent's own BLAS count does not matter
        _, rs = run_validation(SHORT, LAPLACE, 4, executor=ThreadPoolExecutor(1))
    assert _strip(rd) == _strip(rs)


def test_mpi4py_futures():
    """Run under ``mpiexec -n 3 python -m mpi4py.futures -m pytest ...`` to
    use real MPI ranks; skipped where mpi4py does not import."""
    futures = pytest.importorskip("mpi4py.futures")
    with futures.MPIPoolExecutor(max_workers=2) as ex:
        _, rm = run_validation(SHORT, LAPLACE, 3, executor=ex)
    _, rs = run_validation(SHORT, LAPLACE, 3, executor=ThreadPoolExecutor(1))
    assert _strip(rm) == _strip(rs)


# ---------------------------------------------------------------- noise hyperparameters
HYPER = SHORT.override(priors__hyper_widths=["star_tracker"], priors__width_log_sd=0.5,
                       priors__width_nodes=2)


def test_widths_drawn_from_their_prior_and_marginalised():
    """With the star tracker's width a hyperparameter each realisation
    draws its true width from the model's log-normal prior, simulates with
    it and fits with the width marginalised; without, the records are those
    of before (the fourth seed stream leaves the first three alone)."""
    from planck_bayes.studies.truth_prior import draw_widths

    assert draw_widths(SHORT, np.random.default_rng(0)) == {}
    draws = np.log([draw_widths(HYPER, np.random.default_rng(k))["star_tracker"] for k in range(400)])
    assert abs(draws.mean()) < 4 * 0.5 / 20 and abs(draws.std() - 0.5) < 0.1  # median 1 arcsec, log-sd 0.5
    rec = realisation(HYPER, 0, LAPLACE)
    width = rec["true_widths_arcsec"]["star_tracker"]
    assert width != pytest.approx(1.0) and abs(rec["width_z"]["star_tracker"]) < 4
    plain = realisation(SHORT, 0, LAPLACE)
    assert "width_z" not in plain
    # the truth and the noise streams are the same with and without the width
    assert np.allclose(rec["truth"], plain["truth"])


def _width_records(scale, n=200, seed=0):
    """Records of a calibrated parameter and a width whose z are ``scale``
    times N(0, 1): its interval ``1 / scale`` times the honest one."""
    rng = np.random.default_rng(seed)
    z = rng.standard_normal(n)
    return [{"index": k, "names": ["a"], "rank": [int(rng.integers(0, 100))], "z": [float(z[k])],
             "in68": [bool(abs(z[k]) < 1)], "in95": [bool(abs(z[k]) < 1.96)],
             "width_z": {"star_tracker": float(scale * rng.standard_normal())},
             "width_z_laplace": {"star_tracker": float(1.4 * scale * rng.standard_normal())}}
            for k in range(n)]


def test_width_check_passes_honest_and_fails_too_narrow_or_too_wide():
    """The summary's check of a marginalised width, on records of a known
    answer (200 realisations: an rms z's sampling sd 0.05; at the level
    alpha / 10 = 0.001 an rms z outside 0.84-1.17 fails): honest z pass, an
    interval 1.4 times too narrow (rms z 1.4) fails, as does one 1.4 times
    too wide (0.71), and the verdict follows the width; without
    widths the summary has no width rows and its threshold is unchanged."""
    from planck_bayes.studies.validate import summarise
    from planck_bayes.studies.validation_run import summary_markdown

    out = {k: summarise(_width_records(k), n_draws=99) for k in (1.0, 1.4, 1 / 1.4)}
    row = out[1.0]["widths"][0]
    assert row["width"] == "star_tracker" and row["passed"] and out[1.0]["passed"]
    assert abs(row["rms_z"] - 1) < 0.2 and abs(row["rms_z_laplace"] - 1.4) < 0.3
    assert out[1.0]["threshold"] == pytest.approx(0.01 / 10)  # the width one of P = 2 checked
    for k in (1.4, 1 / 1.4):
        assert not out[k]["widths"][0]["passed"] and not out[k]["passed"], out[k]["widths"]
        assert out[k]["rows"][0]["passed"]  # the calibration itself passes
    text = summary_markdown(out[1.4])
    assert "| star_tracker |" in text and "FAIL |" in text.split("| star_tracker |")[1].splitlines()[0]
    plain = [{k: v for k, v in r.items() if not k.startswith("width")} for r in _width_records(1.0)]
    s = summarise(plain, n_draws=99)
    assert "widths" not in s and s["threshold"] == pytest.approx(0.01 / 5)
    assert "star_tracker" not in summary_markdown(s)


@pytest.mark.slow
def test_width_interval_honest_on_the_short_mission():
    """100 Laplace realisations of the short mission, each with its own true
    star-tracker width (log-normal, median 1 arcsec, log-sd 0.5) and the
    width marginalised (docs/validation.md): the reported (adjusted)
    interval of the width passes the summary's check (at alpha / (5 P):
    rms z within about 0.75-1.27 at 100), and the calibration with it; the
    Laplace curvature's interval (rms z 1.39), or the reported one made 1.4
    times narrower or wider, fail the same check."""
    from planck_bayes.studies.validate import summarise

    with ThreadPoolExecutor(1) as ex:
        summary, records = run_validation(HYPER, LAPLACE, 100, executor=ex, chunk_size=100)
    row = summary["widths"][0]
    assert row["passed"] and summary["passed"], (row, summary["joint"])
    assert abs(row["rms_z"] - 1) < 0.2 and row["rms_z_laplace"] > 1.25, row

    def check(z_of):
        recs = [{**r, "width_z": {"star_tracker": z_of(r)}} for r in records]
        return summarise(recs, n_draws=HYPER.validation.n_draws)["widths"][0]

    assert not check(lambda r: r["width_z_laplace"]["star_tracker"])["passed"]
    assert not check(lambda r: 1.4 * r["width_z"]["star_tracker"])["passed"]
    assert not check(lambda r: r["width_z"]["star_tracker"] / 1.4)["passed"]


@pytest.mark.slow
def test_both_width_intervals_honest_on_the_short_mission():
    """Both widths free (star tracker and nutation, each drawn from its
    log-normal prior, log-sd 0.5), 100 Laplace realisations of the short
    mission: the summary's check passes for the calibration and for each
    width, and each width's z has mean within 3 of its sampling sd (0.1)
    of 0 and rms within 3 of its (0.07) of 1. The sandwich taken at the
    widths' mode failed here (the nutation's mean z +0.48, rms 1.23: the
    calibration held at its mode, and the prior weighed against the
    unadjusted likelihood; docs/validation.md)."""
    cfg = HYPER.override(priors__hyper_widths=["star_tracker", "nutation"])
    with ThreadPoolExecutor(1) as ex:
        summary, _ = run_validation(cfg, LAPLACE, 100, executor=ex, chunk_size=100)
    for row in summary["widths"]:
        assert row["passed"], row
        assert abs(row["mean_z"]) < 0.3 and abs(row["rms_z"] - 1) < 0.21, row
    assert summary["passed"], summary["joint"]


def test_widths_with_the_focal_plane_free_refused():
    with pytest.raises(InputError, match="hyper_widths"):
        realisation(HYPER, 0, ValidationOptions(method="laplace", focal_plane="free"))


def test_widths_with_the_focal_plane_free_refused_before_any_file(tmp_path, capsys):
    toml = tmp_path / "w.toml"
    toml.write_text('[priors]\nhyper_widths = ["star_tracker"]\n')
    out = tmp_path / "v"
    code, cap = _cli(["--config", str(toml), "--focal-plane", "free", "--realisations", "4",
                      "--output-dir", str(out)], capsys)
    assert code == 2 and len(cap.err.strip().splitlines()) == 1 and "hyper_widths" in cap.err
    assert not out.exists() or not any(out.iterdir())


# ---------------------------------------------------------------- non-linear drift
def _drifting():
    """examples/drift_validation.toml: the short mission with a piecewise
    drift (a jump on day 16.5, a change of slope on day 30) and a 30-arcsec
    drift prior."""
    from pathlib import Path

    from planck_bayes.config import load_config

    cfg = load_config(Path(__file__).resolve().parents[1] / "examples" / "drift_validation.toml")
    assert cfg == SHORT.override(drift__model="piecewise", drift__breakpoints_days=[30.0],
                                 drift__jumps_days=[16.5], priors__drift_sd_arcsec=30.0)
    return cfg


DRIFTING = _drifting()


def test_drift_coefficients_drawn_from_the_posterior_prior_and_checked():
    """With a piecewise drift each realisation draws the 6 non-linear
    coefficients from the posterior's own N(0, drift_sd) prior, simulates
    with them and checks them beside the globals; without, the draws are
    those of a linear model (the drift comes after the offsets)."""
    fp = focal_plane_of(SHORT)
    draws = np.array([draw_truth(DRIFTING, fp, np.random.default_rng(k)).drift.ravel()
                      for k in range(300)]) / ARCSEC
    assert draws.shape == (300, 6)
    assert np.all(np.abs(draws.mean(axis=0)) < 4 * 30 / np.sqrt(300))
    assert np.all(np.abs(draws.std(axis=0) - 30) < 4 * 30 / np.sqrt(2 * 300))
    plain, drifting = (draw_truth(c, fp, np.random.default_rng(3)) for c in (SHORT, DRIFTING))
    assert plain.drift.shape == (3, 0)
    assert np.array_equal(plain.dx, drifting.dx) and plain.calibration == drifting.calibration
    rec = realisation(DRIFTING, 0, LAPLACE)
    assert rec["names"][6:12] == ["psi_ref_c2", "psi_ref_c3", "alpha_frp_c2", "alpha_frp_c3",
                                  "rho_c2", "rho_c3"]
    truth = draw_truth(DRIFTING, fp, np.random.default_rng(realisation_seed(DRIFTING, 0).spawn(4)[0]))
    assert np.allclose(rec["truth"][6:12], truth.drift.ravel() / ARCSEC)
    assert np.all(np.abs(rec["z"]) < 5)  # recovered: the right model fitted to its own data
    # the jumps (c3, within Jupiter's transit) are measured far better than
    # their 30-arcsec prior; a change of slope between the planets need not be
    assert np.all(np.array(rec["sd"])[[7, 9, 11]] < 1.0)


def test_drift_with_the_focal_plane_free_refused_before_any_file(tmp_path, capsys):
    toml = tmp_path / "d.toml"
    toml.write_text('[mission]\nstart = "2008-09-15"\nn_rings = 1500\n'
                    '[drift]\nmodel = "piecewise"\nbreakpoints_days = [30.0]\n')
    out = tmp_path / "v"
    code, cap = _cli(["--config", str(toml), "--focal-plane", "free", "--realisations", "4",
                      "--output-dir", str(out)], capsys)
    assert code == 2 and len(cap.err.strip().splitlines()) == 1 and "drift.model" in cap.err
    assert not out.exists() or not any(out.iterdir())


@pytest.mark.filterwarnings("ignore:the posterior's mode had not settled")  # its last rebuild: 0.50 sd
def test_a_fit_from_a_start_arcmin_off_converges():
    """Realisation 35 under a 60-arcsec drift prior: a 144-arcsec jump of
    psi_ref that the linear least squares cannot follow puts their roll
    1500 arcsec off. The mode's Gauss-Newton steps, halved where they
    would lower the log-posterior, still reach it: every checked parameter
    within 4 sd of its truth (without the halving the fit diverged)."""
    wide = DRIFTING.override(priors__drift_sd_arcsec=60.0)
    rec = realisation(wide, 35, LAPLACE)
    assert max(abs(v) for v in rec["truth"][6:12]) > 100  # the jump that throws the start
    assert np.all(np.abs(rec["z"]) < 4)


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore::planck_bayes.errors.FitWarning")  # the fits far off the data
def test_a_fit_that_fails_names_its_realisation_and_the_drift_prior():
    """Under a 600-arcsec drift prior (the posterior's default) some drawn
    drifts are beyond the fit's reach: the error names the realisation and
    the prior it was drawn from."""
    from planck_bayes.errors import FitError

    wide = DRIFTING.override(priors__drift_sd_arcsec=600.0)
    with pytest.raises(FitError, match=r"realisation \d+: .*drift_sd_arcsec"):
        for k in range(10):
            realisation(wide, k, LAPLACE)


@pytest.mark.slow
def test_a_start_49_arcmin_off_is_rescued_by_the_phases_alone():
    """Realisation 20 under a 120-arcsec drift prior: the least squares'
    roll is 47 arcmin off and the mode is lost from there (on some CPUs in
    NaN, on others in a mode with a chi-square per degree of freedom of
    4e7); settled on the phases alone first, the fit finds the truth (every
    checked parameter within 4 sd) and describes the detections
    (chi-square per degree of freedom within 0.15 of 1), with no warning."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        rec = realisation(DRIFTING.override(priors__drift_sd_arcsec=120.0), 20, LAPLACE)
    assert np.all(np.abs(rec["z"]) < 4)
    assert abs(rec["fit_chi2_per_dof"] - 1) < 0.15


@pytest.mark.slow
@pytest.mark.parametrize("roll_arcmin", [-30.0, 30.0])
@pytest.mark.parametrize("jitter", [-1e-9, 1e-9])
def test_far_starts_reach_the_truth_whatever_the_rounding(roll_arcmin, jitter):
    """The mode search of realisation 20 (120-arcsec drift prior) from the
    least squares' start moved by 30 arcmin either way in the roll (17 and
    77 arcmin off the truth), and every start scaled by 1 +- 1e-9 (a change
    of the size of another CPU's rounding): each reaches the truth (every
    global and drift coefficient within 4 sd) with a chi-square per degree
    of freedom within its limit. benchmarks/far_starts.py runs the wider
    set and prints the fraction rescued."""
    from planck_bayes.bayes.job import build_posterior, chi2_limit
    from planck_bayes.studies.validate import (DEFAULT_DETECTORS, _geometry, _known_positions,
                                             simulate_realisation)

    cfg = DRIFTING.override(priors__drift_sd_arcsec=120.0)
    sim, truth, _, _ = simulate_realisation(cfg, 20)
    kw = dict(detectors=tuple(DEFAULT_DETECTORS),
              focal_plane=_known_positions(_geometry(cfg).focal_plane, truth, DEFAULT_DETECTORS))
    start = build_posterior(sim, **kw).start
    start[4] += roll_arcmin * 60.0
    s = build_posterior(sim, start=start * (1.0 + jitter), **kw)
    mode, cov = s.posterior.mode(s.posterior.reference_params)
    tv = np.concatenate([truth.calibration.as_vector(), truth.drift.ravel()]) / ARCSEC
    z = (mode[:len(tv)] - tv) / np.sqrt(np.diag(cov))[:len(tv)]
    assert np.all(np.abs(z) < 4)
    assert s.chi2_per_dof <= chi2_limit(len(s.observations) * 2 - s.posterior.noise.n_flat())
