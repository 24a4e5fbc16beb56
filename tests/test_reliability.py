"""Every bad input a new user can give: one line naming the field and the
value, exit status 2, no traceback, checked before the long computation,
nothing written; one run per run name; files with the umask's mode;
Ctrl-C one line and status 130; every command's --help says what it
reads, what it writes, and gives an example."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
from astropy.table import Table

from planck_bayes import cli
from planck_bayes.cli import build_parser, main
from planck_bayes.errors import InputError

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def run(*args, **kw):
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run([sys.executable, "-m", "planck_bayes", *args], capture_output=True,
                          text=True, env=env, **kw)


def refused(capsys, argv, *needles):
    """main(argv) refuses: status 2, one line on stderr naming each needle."""
    assert main([str(a) for a in argv]) == 2
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("planck-bayes: error: ")
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
    assert "np.float64" not in err and "np.str_" not in err and "Traceback" not in err
    return lines[0]


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    """A 200-ring simulation (60 detections of Jupiter) on disk."""
    d = tmp_path_factory.mktemp("sim")
    assert main(["simulate", "--start", "2008-09-20", "--rings", "200", "-o",
                 str(d / "s.ecsv")]) == 0
    return d / "s.ecsv"


def variant(sim, tmp_path, name, detections=None, rings=None, truth=None):
    """A copy of ``sim`` named ``name`` with each table edited in place."""
    out = tmp_path / f"{name}.ecsv"
    for kind, edit in (("rings", rings), ("truth", truth)):
        t = Table.read(sim.with_name(f"s.{kind}.ecsv"), format="ascii.ecsv")
        if edit:
            edit(t)
        t.write(tmp_path / f"{name}.{kind}.ecsv", format="ascii.ecsv")
    t = Table.read(sim, format="ascii.ecsv")
    t.meta.update(rings_file=f"{name}.rings.ecsv", truth_file=f"{name}.truth.ecsv")
    if detections:
        detections(t)
    t.write(out, format="ascii.ecsv")
    return out


@pytest.fixture
def no_sampling(monkeypatch):
    """Fail the test if the posterior's computation starts."""
    import planck_bayes.bayes.job as job

    def started(*a, **k):
        raise AssertionError("the long computation started before the check")

    monkeypatch.setattr(job, "sample_posterior", started)
    monkeypatch.setattr(job, "build_posterior", started)


# --- bad values: one line, status 2 -----------------------------------------------------------

def test_config_not_utf8(tmp_path, capsys):
    cfg = tmp_path / "c.toml"
    cfg.write_bytes(b'[mission]\nstart = "2008\xff"\n')
    refused(capsys, ["transits", "--config", cfg], "config", "c.toml", "UTF-8", "line 2")


@pytest.mark.parametrize("option, value", [("--max-steps", "0"), ("--max-steps", "-1"),
                                           ("--sampler-seed", "-1"),
                                           ("--sampler-seed", str(2**63)),
                                           ("--sampler-seed", str(2**64))])
def test_sample_numbers(sim, tmp_path, capsys, no_sampling, option, value):
    refused(capsys, ["sample", sim, "--chains-dir", tmp_path, option, value], option, value)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("command", [["tables"], ["bias"], ["figures"], ["validate"],
                                     ["reproduce"], ["compare", "x.nc"]])
@pytest.mark.parametrize("workers", ["-1", "0"])
def test_workers_below_one(capsys, command, workers):
    refused(capsys, [*command, "--workers", workers], "--workers", workers, "all cores")


def test_detectors_all_needs_marginalise(sim, tmp_path, capsys, no_sampling):
    refused(capsys, ["sample", sim, "--chains-dir", tmp_path, "--detectors", "all"],
            "--detectors", "--marginalise-offsets")


def test_values_printed_plainly():
    assert str(InputError("x", np.float64(np.inf), "r")) == "x = inf: r"
    assert str(InputError("x", np.array([1, 2]), "r")) == "x = [1, 2]: r"
    assert str(InputError("x", np.str_("LFI-27M"), "r")) == "x = 'LFI-27M': r"
    assert str(InputError("x", (np.int64(3), 2.5), "r")) == "x = (3, 2.5): r"


# --- bad detection files -----------------------------------------------------------------------

def test_planet_without_transit_there(sim, tmp_path, capsys):
    def saturn(t):
        t["planet"][4] = "saturn"  # Jupiter's ring: Saturn is far off the scan circle
    bad = variant(sim, tmp_path, "p", detections=saturn)
    refused(capsys, ["sample", bad, "--chains-dir", tmp_path / "c"], "rows 5", "'saturn'",
            "no transit there", "deg from detector")


def test_config_metadata_missing(sim, tmp_path, capsys, no_sampling):
    bad = variant(sim, tmp_path, "n", detections=lambda t: t.meta.pop("config"))
    refused(capsys, ["sample", bad, "--chains-dir", tmp_path / "c"], "metadata", "'config'",
            "missing")


@pytest.mark.parametrize("key", ["calibration_arcsec", "detector_offsets_arcsec"])
def test_truth_metadata_missing(sim, tmp_path, capsys, no_sampling, key):
    bad = variant(sim, tmp_path, "t", truth=lambda t: t.meta.pop(key))
    refused(capsys, ["sample", bad, "--chains-dir", tmp_path / "c"], "t.truth.ecsv", key,
            "missing")


def test_duplicated_detections_refused(sim, tmp_path, capsys, no_sampling):
    bad = variant(sim, tmp_path, "d", detections=lambda t: t.insert_row(7, t[2]))
    refused(capsys, ["sample", bad, "--chains-dir", tmp_path / "c"], "rows 3, 8",
            "duplicated detection")


def test_channel_disagreeing_with_detector_refused(sim, tmp_path, capsys, no_sampling):
    def wrong(t):
        t["channel_ghz"][3] = 857
    bad = variant(sim, tmp_path, "ch", detections=wrong)
    refused(capsys, ["sample", bad, "--chains-dir", tmp_path / "c"], "channel_ghz", "rows 4",
            "= 857", "disagrees with detector")


def test_check_detections_callable_by_other_readers(sim):
    from planck_bayes.detections.files import check_detections
    from planck_bayes.mission.focalplane import default_focal_plane

    t = Table.read(sim, format="ascii.ecsv")
    check_detections(t, focal_plane=default_focal_plane())  # the good table passes
    t["detector"][0] = "LFI-99"
    with pytest.raises(InputError, match="LFI-99"):
        check_detections(t, focal_plane=default_focal_plane())


@pytest.mark.parametrize("edit, needles", [
    (lambda r: r["ring"].__setitem__([3, 4], r["ring"][[4, 3]]), ("column ring", "not sorted")),
    (lambda r: r["spin_lon_deg"].__setitem__(5, np.nan), ("spin_lon_deg", "rows 6 = nan",
                                                          "finite")),
    (lambda r: r["mjd_tdb"].__setitem__(2, np.inf), ("mjd_tdb", "= inf", "finite")),
])
def test_bad_ring_table_named(sim, tmp_path, capsys, edit, needles):
    bad = variant(sim, tmp_path, "r", rings=edit)
    refused(capsys, ["sample", bad, "--chains-dir", tmp_path / "c"], *needles)


def test_unrelated_hdf5_as_chain_file(sim, tmp_path, capsys, no_sampling):
    with h5py.File(tmp_path / "s.h5", "w") as f:
        f["x"] = np.arange(3)
    refused(capsys, ["sample", sim, "--chains-dir", tmp_path], "chain file", "s.h5",
            "not a planck_bayes chain")
    (tmp_path / "s.h5").write_bytes(b"not HDF5 at all")
    refused(capsys, ["sample", sim, "--chains-dir", tmp_path], "chain file",
            "not a readable HDF5 file")


def _toy_chain(path, chunks=3, rows=10):
    """A chain file of ``chunks`` committed chunks of ``rows`` steps (4 walkers, 2 parameters)."""
    from planck_bayes.bayes.sampling.backend import ChainFile, Checkpoint

    cf = ChainFile(path, {"x": 1})
    cf.read({"check_every": rows})
    state = np.random.RandomState(0).get_state()
    rng = np.random.default_rng(0)
    for i in range(1, chunks + 1):
        cf.append(rng.normal(size=(rows, 4, 2)), rng.normal(size=(rows, 4)),
                  Checkpoint(steps=i * rows, accepted=np.zeros(4), random_state=state))


def test_corrupted_or_older_chain_refused_before_sampling(sim, tmp_path, capsys, no_sampling):
    """A flipped byte in the chain's rows (as a bad disk leaves), a NaN in
    its last row, a chain of the layout before checksums: one line naming
    the file, status 2, before the posterior is built (emcee resumed from
    the corrupted rows; the NaN ended in its traceback)."""
    argv = ["sample", sim, "--chains-dir", tmp_path]
    h5 = tmp_path / "s.h5"
    _toy_chain(h5)
    with h5py.File(h5, "r") as f:
        info = f["mcmc/chain"].id.get_chunk_info_by_coord((10, 0, 0))
    with open(h5, "r+b") as fh:  # a byte of row 12, flipped
        fh.seek(info.byte_offset + 2 * 4 * 2 * 8 + 5)
        b = fh.read(1)
        fh.seek(-1, os.SEEK_CUR)
        fh.write(bytes([b[0] ^ 0x10]))
    refused(capsys, argv, "chain file", str(h5), "corrupted: rows 10-19 of its chain do not "
            "match their checksum")
    _toy_chain(h5.with_name("n.h5"))
    with h5py.File(h5.with_name("n.h5"), "r+") as f:
        f["mcmc/chain"][29, 1, 0] = np.nan
    h5.with_name("n.h5").replace(h5)
    refused(capsys, argv, str(h5), "rows 20-29 of its chain do not match their checksum")
    with h5py.File(h5, "r+") as f:
        f["mcmc"].attrs["planck_bayes_layout"] = 1
    refused(capsys, argv, str(h5), "a chain written by an older version of planck_bayes "
            "(layout 1")


# --- corner and compare on files that are not runs ---------------------------------------------

@pytest.fixture(scope="module")
def bad_runs(tmp_path_factory, sim):
    d = tmp_path_factory.mktemp("runs")
    (d / "garbage.nc").write_bytes(np.random.default_rng(1).bytes(4000))
    (d / "empty.nc").write_bytes(b"")
    shutil.copy(sim, d / "ecsv.nc")
    with h5py.File(d / "hdf5.nc", "w") as f:  # an HDF5 (NetCDF-4) file, not a run
        f["x"] = np.arange(3)
    with h5py.File(d / "whole.h5", "w") as f:
        f["x"] = np.zeros(20000)
    (d / "truncated.nc").write_bytes((d / "whole.h5").read_bytes()[:5000])
    return d


@pytest.mark.parametrize("name, reason", [
    ("garbage.nc", "not a readable NetCDF file"), ("empty.nc", "not a readable NetCDF file"),
    ("ecsv.nc", "not a readable NetCDF file"), ("truncated.nc", "not a readable NetCDF file"),
    ("hdf5.nc", "not a planck_bayes run"), ("missing.nc", "file not found")])
@pytest.mark.parametrize("command", ["corner", "compare"])
def test_corner_compare_refuse_non_runs(bad_runs, tmp_path, capsys, command, name, reason):
    extra = ["-o", tmp_path / "c.png"] if command == "corner" else ["--realisations", "2"]
    refused(capsys, [command, bad_runs / name, *extra], "RUN.nc", name, reason)
    assert list(tmp_path.iterdir()) == []


# --- outputs that cannot be written, refused before the work ----------------------------------

def _unwritable(tmp_path, kind):
    if kind == "parent is a file":
        (tmp_path / "afile").write_text("x")
        return tmp_path / "afile" / "out"
    if kind == "under /proc":
        return "/proc/planck_bayes_no/out"
    if kind == "read-only filesystem":
        for place in ("/sys", "/proc/sys"):
            try:
                open(os.path.join(place, "planck_bayes_probe"), "w").close()
            except OSError:
                return os.path.join(place, "planck_bayes_no", "out")
            os.unlink(os.path.join(place, "planck_bayes_probe"))
        pytest.skip("no read-only filesystem here")
    if kind == "read-only directory":
        if os.geteuid() == 0:
            pytest.skip("root writes into read-only directories")
        ro = tmp_path / "ro"
        ro.mkdir(mode=0o555)
        return ro / "out"
    raise ValueError(kind)


KINDS = ["parent is a file", "under /proc", "read-only filesystem", "read-only directory"]


@pytest.mark.parametrize("kind", KINDS)
def test_unwritable_simulate_output(tmp_path, capsys, monkeypatch, kind):
    import planck_bayes.simulation.simulator as simulator

    monkeypatch.setattr(simulator, "simulate", lambda *a, **k: pytest.fail("simulated first"))
    bad = _unwritable(tmp_path, kind)
    refused(capsys, ["simulate", "--rings", "50", "-o", f"{bad}.ecsv"], "-o", "out.ecsv")


@pytest.mark.parametrize("kind", KINDS)
def test_unwritable_chains_dir_and_json(sim, tmp_path, capsys, no_sampling, kind):
    bad = _unwritable(tmp_path, kind)
    refused(capsys, ["sample", sim, "--chains-dir", bad], "--chains-dir")
    refused(capsys, ["sample", sim, "--chains-dir", tmp_path / "c", "--json", f"{bad}.json"],
            "--json")


@pytest.mark.parametrize("argv", [
    ["transits", "--json", "{d}"],
    ["tables", "--json", "{d}"],
    ["forecast", "--json", "{d}"],
    ["bias", "--json", "{d}"],
    ["compare", "x.nc", "--json", "{d}"],
    ["sample", "{sim}", "--chains-dir", "{d}/c", "--json", "{d}"],
    ["simulate", "-o", "{d}"],
])
def test_json_naming_a_directory(sim, tmp_path, capsys, monkeypatch, no_sampling, argv):
    import planck_bayes.studies.tables as tables

    monkeypatch.setattr(tables, "run_tables", lambda *a, **k: pytest.fail("computed first"))
    argv = [a.format(d=tmp_path, sim=sim) for a in argv]
    refused(capsys, argv, "is a directory")


@pytest.mark.parametrize("option", ["--output-dir"])
@pytest.mark.parametrize("command", ["reproduce", "figures", "bias", "forecast", "validate"])
def test_output_dir_that_is_a_file(tmp_path, capsys, command, option):
    (tmp_path / "afile").write_text("x")
    refused(capsys, [command, option, tmp_path / "afile"], option, "is a file")


def test_os_error_during_the_work_one_line(tmp_path, capsys, monkeypatch):
    """A write that fails once the work has started (a full disk): one line."""
    import errno

    from astropy.table import Table as T

    def full(self, path, *a, **k):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))

    monkeypatch.setattr(T, "write", full)
    line = refused(capsys, ["simulate", "--rings", "50", "-o", tmp_path / "s.ecsv"],
                   os.strerror(errno.ENOSPC), f"{tmp_path / 's.ecsv'}: ")
    assert ".s.ecsv." not in line  # the output named, not its hidden temporary
    assert list(tmp_path.iterdir()) == []
    assert line.count(":") >= 2


def test_reproduce_checks_arguments_before_writing(tmp_path, capsys, monkeypatch):
    import planck_bayes.simulation.simulator as simulator

    monkeypatch.setattr(simulator, "simulate", lambda *a, **k: pytest.fail("simulated first"))
    out = tmp_path / "rep"
    for bad, needle in ((["--realisations", "1"], "--realisations"),
                        (["--max-steps", "0"], "--max-steps"),
                        (["--workers", "0"], "--workers"),
                        (["--rings", "0"], "--rings")):
        refused(capsys, ["reproduce", "--output-dir", out, *bad], needle)
        assert not out.exists()


# --- run names and the lock ------------------------------------------------------------------

@pytest.mark.parametrize("name", ["../x", "a/b", "/abs/x", "..", ".hidden", ""])
def test_run_name_must_be_plain(sim, tmp_path, capsys, no_sampling, name):
    refused(capsys, ["sample", sim, "--chains-dir", tmp_path, "--run", name], "--run",
            "plain name")


def test_second_run_on_a_name_in_use_refused(sim, tmp_path, capsys, no_sampling):
    holder = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(600)"])
    try:
        lock = tmp_path / ".s.lock"
        lock.write_text(f"{holder.pid}\n")
        refused(capsys, ["sample", sim, "--chains-dir", tmp_path], "--run", "'s'",
                f"in use by process {holder.pid}")
        assert holder.poll() is None  # refused at once, not after waiting for the holder to end
        assert lock.read_text() == f"{holder.pid}\n"  # the holder's lock left alone
    finally:
        holder.kill()
        holder.wait()


def test_stale_lock_taken_over_and_removed_on_exit(tmp_path):
    from planck_bayes._io import run_lock

    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    (tmp_path / ".r.lock").write_text(f"{dead.pid}\n")
    with run_lock(tmp_path, "r") as lock:
        assert lock.read_text() == f"{os.getpid()}\n"
        with pytest.raises(InputError, match="in use by process"):
            with run_lock(tmp_path, "r", field="--run"):
                pass
    assert not lock.exists()
    with pytest.raises(KeyboardInterrupt):
        with run_lock(tmp_path, "r"):
            raise KeyboardInterrupt
    assert list(tmp_path.iterdir()) == []


def test_lock_removed_when_the_run_fails(sim, tmp_path, capsys):
    def saturn(t):
        t["planet"][0] = "saturn"
    bad = variant(sim, tmp_path, "f", detections=saturn)
    chains = tmp_path / "c"
    refused(capsys, ["sample", bad, "--chains-dir", chains], "no transit there")
    assert not chains.exists()  # no lock left, nor the empty directory the run made


def test_temporaries_of_a_killed_run_removed_on_resume(tmp_path):
    from planck_bayes._io import remove_stale_temporaries

    (tmp_path / ".r.nc.k2j3x.tmp").write_bytes(b"half")  # as atomic_path leaves on SIGKILL
    (tmp_path / ".r2.nc.aaaa.tmp").write_bytes(b"another run's")
    (tmp_path / "r.nc").write_bytes(b"kept")
    assert [p.name for p in remove_stale_temporaries(tmp_path / "r.nc")] == [".r.nc.k2j3x.tmp"]
    assert sorted(p.name for p in tmp_path.iterdir()) == [".r2.nc.aaaa.tmp", "r.nc"]


# --- a full disk: one line, status 2, the chain kept at its last commit ---------------------

def _limited(limit):
    """A ``preexec_fn``: the child may write no file beyond ``limit`` bytes
    (as ``ulimit -f``: a write there fails with EFBIG, Python ignoring SIGXFSZ)."""
    import resource

    return lambda: resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))


def _one_error_line(p, *needles):
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2 and len(lines) == 1, (p.returncode, p.stderr)
    assert lines[0].startswith("planck-bayes: error: ")
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
    return lines[0]


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="RLIMIT_FSIZE in a preexec_fn")
def test_file_size_limit_while_sampling_keeps_the_chain(tmp_path, capsys):
    """Under a file size limit (``ulimit -f``) the chain's append and, for a
    finished run, RUN.nc fail in one line naming the file and the cause,
    status 2, no lock or temporary left; the chain stays readable at its
    last commit, is not touched by a rerun under the limit, and a rerun
    without the limit resumes to the uninterrupted run's chain, bit for
    bit."""
    import emcee

    sim = tmp_path / "s.ecsv"
    assert main(["simulate", "--start", "2008-09-20", "--rings", "1200", "-o", str(sim)]) == 0
    toml = tmp_path / "small.toml"
    toml.write_text("[sampling]\ncheck_every = 10\n")
    argv = ["sample", sim, "--config", toml, "--max-steps", "100", "--no-progress"]
    whole, chains = tmp_path / "whole", tmp_path / "c"
    assert main([str(a) for a in [*argv, "--chains-dir", whole]]) == 0
    capsys.readouterr()
    size = os.path.getsize(whole / "s.h5")
    p = run(*map(str, [*argv, "--chains-dir", chains]), preexec_fn=_limited(20000))
    _one_error_line(p, str(chains / "s.h5"), "File too large", "none of the first 10 steps")
    assert not chains.exists()  # the first chunk's temporary removed, and the empty directory
    limit = size // 2  # room for some chunks, not all
    p = run(*map(str, [*argv, "--chains-dir", chains]), preexec_fn=_limited(limit))
    _one_error_line(p, str(chains / "s.h5"), "File too large", "kept at its last commit")
    assert sorted(q.name for q in chains.iterdir()) == ["s.h5"]  # no lock, no temporary
    kept = emcee.backends.HDFBackend(str(chains / "s.h5"), read_only=True)
    assert 0 < kept.iteration < 100 and kept.iteration % 10 == 0
    assert np.array_equal(kept.get_chain(),
                          emcee.backends.HDFBackend(str(whole / "s.h5"), read_only=True)
                          .get_chain()[:kept.iteration])
    before = (chains / "s.h5").read_bytes()
    p = run(*map(str, [*argv, "--chains-dir", chains]), preexec_fn=_limited(limit))  # resumed
    _one_error_line(p, str(chains / "s.h5"), "File too large")
    assert (chains / "s.h5").read_bytes() == before
    assert sorted(q.name for q in chains.iterdir()) == ["s.h5"]
    assert main([str(a) for a in [*argv, "--chains-dir", chains]]) == 0
    capsys.readouterr()
    with h5py.File(chains / "s.h5", "r") as a, h5py.File(whole / "s.h5", "r") as b:
        for name in ("chain", "log_prob", "accepted", "tau_history"):
            assert np.array_equal(a["mcmc"][name][()], b["mcmc"][name][()]), name
    # a finished run under the limit: the chain is read, RUN.nc cannot be written
    nc = (chains / "s.nc").read_bytes()
    p = run(*map(str, [*argv, "--chains-dir", chains]),
            preexec_fn=_limited(len(nc) // 2))
    _one_error_line(p, str(chains / "s.nc"), "File too large")
    assert (chains / "s.nc").read_bytes() == nc
    assert sorted(q.name for q in chains.iterdir()) == ["s.h5", "s.nc"]


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="RLIMIT_FSIZE in a preexec_fn")
def test_file_size_limit_while_validating_keeps_the_records(tmp_path):
    """Under a file size limit (``ulimit -f``) validate's record append
    fails in one line naming realisations.jsonl, status 2; the file is cut
    back to its complete records (not left with half a line), and a rerun
    without the limit ends with the uninterrupted run's records (all but
    their wall-clock seconds)."""
    argv = ["validate", "--method", "laplace", "--start", "2008-09-15", "--rings", "1500",
            "--realisations", "8", "--workers", "1", "--no-progress"]
    whole, cut = tmp_path / "whole", tmp_path / "cut"
    p = run(*argv, "--output-dir", str(whole))
    assert p.returncode == 0, p.stderr
    lines = (whole / "realisations.jsonl").read_bytes().splitlines(keepends=True)
    assert len(lines) == 9  # the identity and 8 records, appended 2 at a time
    limit = sum(len(x) for x in lines[:4]) + len(lines[4]) // 2  # the identity, 3.5 records
    p = run(*argv, "--output-dir", str(cut), preexec_fn=_limited(limit))
    line = _one_error_line(p, str(cut / "realisations.jsonl"), "File too large",
                           "records written before are kept")
    assert "Traceback" not in p.stderr, line
    kept = (cut / "realisations.jsonl").read_bytes()
    assert kept.endswith(b"\n") and _records(kept) == _records(b"".join(lines[:3]))  # 2 records
    p = run(*argv, "--output-dir", str(cut))
    assert p.returncode == 0, p.stderr
    assert "dropped" not in p.stderr  # nothing cut short to drop
    assert _records((cut / "realisations.jsonl").read_bytes()) == _records(b"".join(lines))


def _records(data: bytes):
    """The lines of a record file, parsed, each record's wall-clock time left out."""
    out = [json.loads(x) for x in data.splitlines()]
    for r in out:
        r.pop("seconds", None)
    return out


# --- file modes, companions ------------------------------------------------------------------

@pytest.fixture
def umask022():
    old = os.umask(0o022)
    yield
    os.umask(old)


def _mode(p):
    return oct(os.stat(p).st_mode & 0o777)


def test_files_honour_the_umask(tmp_path, umask022):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from planck_bayes._io import atomic_path
    from planck_bayes.bayes.sampling.backend import ChainFile, Checkpoint
    from planck_bayes.bayes.sampling.inference import save_netcdf, to_inference_data
    from planck_bayes.cli._common import _write_png

    assert main(["simulate", "--start", "2008-09-20", "--rings", "200", "-o",
                 str(tmp_path / "s.ecsv")]) == 0
    written = [tmp_path / n for n in ("s.ecsv", "s.rings.ecsv", "s.truth.ecsv")]
    with atomic_path(tmp_path / "t.txt") as tmp:
        tmp.write_text("x")
    written.append(tmp_path / "t.txt")
    fig = plt.figure(figsize=(1, 1))
    written.append(_write_png(fig, tmp_path / "f.png", dpi=20))
    plt.close(fig)
    rng = np.random.default_rng(0)
    idata = to_inference_data(rng.normal(size=(5, 4, 2)), rng.normal(size=(5, 4)), np.ones(4),
                              ["rho0", "rho1"])
    written.append(save_netcdf(idata, tmp_path / "r.nc"))
    cf = ChainFile(tmp_path / "r.h5", {"x": 1})
    cf.read({"check_every": 2})
    state = np.random.RandomState(0).get_state()
    cf.append(np.zeros((2, 4, 2)), np.zeros((2, 4)),
              Checkpoint(steps=2, accepted=np.zeros(4), random_state=state))
    written.append(tmp_path / "r.h5")
    assert {p.name: _mode(p) for p in written} == {p.name: "0o644" for p in written}
    os.umask(0o027)
    with atomic_path(tmp_path / "u.txt") as tmp:
        tmp.write_text("x")
    assert _mode(tmp_path / "u.txt") == "0o640"


def test_companion_names_one_rule(tmp_path):
    from planck_bayes._io import companion
    from planck_bayes.cli._common import _corner_paths
    from planck_bayes.simulation.storage import simulation_paths

    assert companion("d/out.txt", "rings", ".ecsv").as_posix() == "d/out.rings.ecsv"
    assert companion("d/c.png", "trace").as_posix() == "d/c.trace.png"
    assert [p.name for p in simulation_paths("out.txt")] == [
        "out.txt", "out.rings.ecsv", "out.truth.ecsv"]
    assert [p.name for p in simulation_paths("out")] == [
        "out.ecsv", "out.rings.ecsv", "out.truth.ecsv"]
    assert [p.name for p in _corner_paths("ch/r.nc", "out.txt")] == ["out.txt", "out.trace.png"]
    assert [p.name for p in _corner_paths("ch/r.nc")] == ["r_corner.png", "r_trace.png"]
    # and what simulate writes, read back by sample's reader
    from planck_bayes.simulation.storage import read_simulation

    assert main(["simulate", "--start", "2008-09-20", "--rings", "200", "-o",
                 str(tmp_path / "out.txt")]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "out.rings.ecsv", "out.truth.ecsv", "out.txt"]
    back = read_simulation(tmp_path / "out.txt")
    assert len(back.rings) == 200 and back.truth is not None


# --- tables, help, Ctrl-C --------------------------------------------------------------------

def test_tables_headings_name_their_mission():
    from planck_bayes.studies.tables import table_missions, to_markdown
    from planck_bayes.config import Config

    config = Config().override(mission__start="2008-09-15", mission__n_rings=3000)
    missions = table_missions(config)
    assert missions[3] == ("3000 rings (125 d) from 2008-09-15, sinusoidal and precessional "
                           "scanning")
    assert missions[2].startswith("6000 rings (250 d) from 2008-01-01")
    cells = [{"table": k, "row": "r", "column": "c", "paper": 1.0, "mc_dispersion": 1.0,
              "formal_error": 1.0, "ratio": 1.0} for k in (2, 3, 4, 5)]
    heads = [line for line in to_markdown(cells, missions=missions).splitlines()
             if line.startswith("### ")]
    assert len(heads) == 4
    assert "from 2008-01-01" in heads[0]
    assert all("3000 rings (125 d) from 2008-09-15" in h for h in heads[1:])


def _subparsers():
    return build_parser()._subparsers._group_actions[0].choices


def test_every_help_says_reads_writes_example():
    choices = _subparsers()
    assert {"simulate", "sample", "corner", "compare", "tables"} <= set(choices)
    for name, p in choices.items():
        text = p.format_help()
        for word in ("reads:", "writes:", "example:"):
            assert word in text, (name, word)
        example = text.split("example:")[1]
        assert f"planck-bayes {name}" in example, name


def _interrupt(argv, ready, tmp_path, sig=signal.SIGINT, twice=False):
    """Run the command, wait until ``ready()`` (it is inside main), send
    SIGINT to its process group (as a terminal's Ctrl-C; or ``sig``, as a
    batch system's SIGTERM); (status, stderr).

    "While emcee runs" is ready once the chain file exists: the sampler
    writes it at its first checkpoint. The lock is taken before the
    posterior is built, so a signal timed from the lock lands in the build
    on a slower machine (which stops with no chain, rightly)."""
    env = dict(os.environ, PYTHONPATH=ROOT, OPENBLAS_NUM_THREADS="1")
    p = subprocess.Popen([sys.executable, "-m", "planck_bayes", *map(str, argv)], env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         start_new_session=True, cwd=tmp_path)
    try:
        deadline = time.time() + 180
        is_ready = ready()
        while not is_ready and p.poll() is None and time.time() < deadline:
            time.sleep(0.05)
            is_ready = ready()
        assert p.poll() is None, p.communicate()
        assert is_ready, "the command did not reach the point to interrupt in 180 s"
        time.sleep(0.2)
        os.killpg(p.pid, sig)
        if twice:  # a second Ctrl-C, as an impatient user's
            time.sleep(0.3)
            os.killpg(p.pid, sig)
        _, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    return p.returncode, err


def _interrupt_reading_its_config(tmp_path, sig=signal.SIGINT):
    """:func:`_interrupt` of `transits` while it waits on its input (a FIFO
    as --config, opened by the command inside main, never written)."""
    fifo = tmp_path / "c.toml"
    os.mkfifo(fifo)
    writer = []

    def ready():  # the command has opened the FIFO: it is in load_config, inside main
        try:
            writer.append(os.open(fifo, os.O_WRONLY | os.O_NONBLOCK))
        except OSError:  # ENXIO: no reader yet
            return False
        return True  # the write end stays open: the command waits to read
    try:
        return _interrupt(["transits", "--config", fifo], ready, tmp_path, sig)
    finally:
        for fd in writer:
            os.close(fd)


def test_ctrl_c_one_line_status_130(tmp_path):
    """Ctrl-C while the command waits on its input."""
    status, err = _interrupt_reading_its_config(tmp_path)
    assert status == 130, err
    assert err.strip().splitlines() == ["planck-bayes: interrupted"]


@pytest.mark.slow
def test_ctrl_c_while_sampling(tmp_path):
    """A real SIGINT while emcee runs: one line, status 130, the lock removed."""
    assert main(["simulate", "--start", "2008-09-15", "--rings", "1500", "-o",
                 str(tmp_path / "m.ecsv")]) == 0
    chains = tmp_path / "c"
    status, err = _interrupt(["sample", tmp_path / "m.ecsv", "--chains-dir", chains,
                              "--no-progress"], lambda: (chains / "m.h5").exists(), tmp_path)
    assert status == 130, err
    assert err.strip().splitlines() == ["planck-bayes: interrupted"]
    assert not (chains / ".m.lock").exists()


@pytest.mark.slow
def test_killed_run_resumed_leaves_nothing_behind(tmp_path, umask022):
    """SIGKILL while sampling leaves a lock of a dead process (and, killed
    while writing RUN.nc, atomic_path's temporary); the resumed run takes
    the stale lock over, removes both, and its files have the umask's mode."""
    assert main(["simulate", "--start", "2008-09-15", "--rings", "1500", "-o",
                 str(tmp_path / "m.ecsv")]) == 0
    chains = tmp_path / "c"
    env = dict(os.environ, PYTHONPATH=ROOT, OPENBLAS_NUM_THREADS="1")
    p = subprocess.Popen([sys.executable, "-m", "planck_bayes", "sample", str(tmp_path / "m.ecsv"),
                          "--chains-dir", str(chains), "--no-progress"], env=env,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                         start_new_session=True)
    deadline = time.time() + 120
    while not (chains / "m.h5").exists() and time.time() < deadline:
        time.sleep(0.1)
    os.killpg(p.pid, signal.SIGKILL)
    p.wait()
    assert (chains / ".m.lock").read_text() == f"{p.pid}\n"
    (chains / ".m.nc.x8k2q1.tmp").write_bytes(b"half a NetCDF file")
    assert main(["sample", str(tmp_path / "m.ecsv"), "--chains-dir", str(chains),
                 "--max-steps", "500", "--no-progress"]) == 0
    assert sorted(q.name for q in chains.iterdir()) == ["m.h5", "m.nc"]
    assert {_mode(chains / n) for n in ("m.h5", "m.nc")} == {"0o644"}


@pytest.mark.slow
def test_tables_use_and_name_the_mission(tmp_path, capsys, monkeypatch):
    import planck_bayes.studies.montecarlo as montecarlo

    used = []
    real = montecarlo.run_monte_carlo

    def recording(config, **kw):
        m = config.mission
        used.append((m.start, m.n_rings, m.strategy))
        return real(config, **kw)

    monkeypatch.setattr(montecarlo, "run_monte_carlo", recording)
    assert main(["tables", "--rings", "4000", "--start", "2008-07-01", "--realisations", "2",
                 "--workers", "1", "--no-progress"]) == 0
    assert used == [("2008-01-01", 6000, "sinusoidal"), ("2008-07-01", 4000, "sinusoidal"),
                    ("2008-07-01", 4000, "precessional")]
    heads = [line for line in capsys.readouterr().out.splitlines() if line.startswith("### ")]
    assert "6000 rings (250 d) from 2008-01-01, sinusoidal scanning" in heads[0]
    assert all("4000 rings (167 d) from 2008-07-01, sinusoidal and precessional" in h
               for h in heads[1:])


def test_compare_runs_its_monte_carlo_on_the_scheduler(tmp_path, monkeypatch):
    """`compare --scheduler` hands the least-squares Monte Carlo to that
    executor, not to local processes."""
    from contextlib import contextmanager

    import planck_bayes._executors as executors

    seen = {}
    sentinel = object()

    @contextmanager
    def fake_open_executor(*, workers=None, scheduler=None, **kw):
        seen["scheduler"] = scheduler
        yield sentinel

    def fake_rows(nc_path, *, realisations, workers, progress, executor=None):
        seen["executor"] = executor
        return []

    monkeypatch.setattr(executors, "open_executor", fake_open_executor)
    import planck_bayes.cli.compare as compare

    monkeypatch.setattr(compare, "posterior_against_lsq", fake_rows)
    nc = tmp_path / "run.nc"
    nc.write_bytes(b"")
    assert cli.main(["compare", str(nc), "--scheduler", "tcp://127.0.0.1:8786"]) == 0
    assert seen == {"scheduler": "tcp://127.0.0.1:8786", "executor": sentinel}


# --- values refused in one line (not accepted, no traceback) ---------------------------------

@pytest.mark.parametrize("command", ["transits", "simulate", "forecast", "validate", "reproduce",
                                     "bias"])
def test_a_one_ring_mission_refused_before_any_work(tmp_path, capsys, command):
    out = tmp_path / "out"
    args = {"simulate": ["-o", out / "s.ecsv"], "transits": []}.get(command, ["--output-dir", out])
    line = refused(capsys, [command, "--rings", "1", *args], "--rings = 1", "at least 2")
    assert "mission.n_rings" not in line and "override" not in line  # the option the user typed
    assert not out.exists()


def test_a_one_row_attitude_table_refused(tmp_path, capsys):
    table = tmp_path / "att.csv"
    table.write_text("start,end,spin_lon_deg,spin_lat_deg\n"
                     "2008-09-20T00:00:00,2008-09-20T00:59:00,10.0,0.0\n")
    cfg = tmp_path / "m.toml"
    cfg.write_text(f'[attitude]\nfile = "{table}"\n')
    refused(capsys, ["transits", "--config", cfg], "rows = 1", "at least two pointing periods")


@pytest.mark.parametrize("toml, needles", [
    ("seed = 18446744073709551616\n", ["seed", "below 2**63"]),
    ('[mission]\nplanets = ["jupiter", "saturn", "Jupiter"]\n', ["mission.planets", "more than once"]),
    ("[priors]\nglobal_sd_arcsec = 1e300\n", ["priors.global_sd_arcsec", "full turn"]),
    ("[sampling]\nn_walkers = 100000000\n", ["sampling.n_walkers", "at most 10000"]),
])
def test_values_beyond_reason_refused(tmp_path, capsys, toml, needles):
    cfg = tmp_path / "c.toml"
    cfg.write_text(toml)
    refused(capsys, ["transits", "--config", cfg, "--rings", "10"], *needles)


def test_a_seed_of_2_to_the_64_refused_on_the_command_line(tmp_path, capsys):
    refused(capsys, ["simulate", "--rings", "10", "--seed", str(2**64), "-o", tmp_path / "s.ecsv"],
            "--seed", "below 2**63")
    assert not list(tmp_path.iterdir())


def test_a_field_the_options_make_wrong_names_file_and_options(tmp_path, capsys):
    """The TOML's own start is fine for its 10 rings; --rings 200000 carries
    the mission past the ephemeris: the field is named with the file and
    the option that moved it, not "override"."""
    cfg = tmp_path / "late.toml"
    cfg.write_text('[mission]\nstart = "2050-01-01"\nn_rings = 10\n')
    line = refused(capsys, ["transits", "--config", cfg, "--rings", "200000"],
                   f"mission.start ({cfg} with --rings)", "ends after its last day")
    assert "override" not in line


def test_transits_of_a_mission_without_any_say_so(capsys):
    """Ten hourly rings from 2008-09-20 see no planet: a sentence, not an
    empty table; a mission with transits still gets its table."""
    assert main(["transits", "--start", "2008-09-20", "--rings", "10"]) == 0
    out = capsys.readouterr().out
    assert "No planet crosses the focal plane" in out and "|" not in out
    assert main(["transits", "--start", "2008-09-20", "--rings", "1200"]) == 0
    assert "| planet |" in capsys.readouterr().out


def test_a_write_error_names_the_output_not_its_temporary():
    from planck_bayes.cli.app import _os_error_line

    err = OSError(28, "No space left on device", "/out/v/.summary.md.k2x9_q1a.tmp")
    assert _os_error_line(err) == "/out/v/summary.md: No space left on device"
    plain = OSError(13, "Permission denied", "/out/v/summary.md")
    assert _os_error_line(plain) == "/out/v/summary.md: Permission denied"


@pytest.mark.parametrize("start, side", [("2053-10-09", "ends after its last day"),
                                         ("1899-07-29", "starts before its first day")])
def test_a_mission_off_the_ephemeris_says_which_end(capsys, start, side):
    """At a day's resolution the mission and the ephemeris's edge printed
    the same date (2053-10-09 .. 2053-10-09 against .. 2053-10-09): the
    message gives the minutes, the rings and which end is outside."""
    line = refused(capsys, ["transits", "--start", start, "--rings", "10"], "--start", side,
                   "10 rings of 1 h")
    assert f"{start} 00:00 .. {start} 10:00" in line


def test_erfa_s_dubious_years_are_one_line(capsys):
    """A mission near the ephemeris's end, where ERFA warns of a 'dubious
    year' (UTC beyond its leap-second table) at every conversion: one line
    says what it means."""
    assert main(["transits", "--start", "2052-01-01", "--rings", "200"]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("planck-bayes: warning:") and "leap-second" in err[0]
    assert main(["transits", "--start", "2010-01-01", "--rings", "200"]) == 0
    assert capsys.readouterr().err == ""  # within the table: nothing said


@pytest.mark.parametrize("edit, needles", [
    (lambda d: d["amplitude_k"].__setitem__(2, -0.5), ("amplitude_k", "rows 3 = -0.5", "positive")),
    (lambda d: d["phase_err_arcsec"].__setitem__(4, 1e-300), ("phase_err_arcsec", "rows 5",
                                                               "at least 1e-09")),
    (lambda d: d["mjd_tdb"].__setitem__(3, d["mjd_tdb"][3] + 30.0), ("mjd_tdb", "rows 4",
                                                                      "30 days from its ring")),
])
def test_detections_beyond_reason_named(sim, tmp_path, capsys, edit, needles):
    """Accepted silently before (a negative amplitude, a detection's epoch
    30 days off its ring), or ending in numpy's warnings and 'psi_ref0 not
    constrained' (an error of 1e-300 arcsec): one line each."""
    bad = variant(sim, tmp_path, "d", detections=edit)
    refused(capsys, ["lsq", bad], *needles)


def _children(pid):
    """The live processes whose parent is ``pid`` (from /proc)."""
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid and fields[0] != "Z":
            out.append(int(stat.parent.name))
    return out


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc (Linux)")
def test_a_killed_validate_parent_leaves_no_worker(tmp_path):
    """SIGKILL to `validate --workers 2` while its workers compute: they end
    too, none left computing orphaned."""
    env = dict(os.environ, PYTHONPATH=ROOT, OPENBLAS_NUM_THREADS="1")
    p = subprocess.Popen([sys.executable, "-m", "planck_bayes", "validate", "--start", "2008-09-15",
                          "--rings", "1500", "--method", "laplace", "--realisations", "40",
                          "--workers", "2", "--no-progress", "--output-dir", str(tmp_path / "v")],
                         env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.time() + 120
        while len(_children(p.pid)) < 2 and p.poll() is None and time.time() < deadline:
            time.sleep(0.1)
        workers = _children(p.pid)
        assert len(workers) >= 2 and p.poll() is None
        p.kill()
        p.wait()
        deadline = time.time() + 60
        alive = workers
        while alive and time.time() < deadline:
            time.sleep(0.1)
            alive = [w for w in alive if Path(f"/proc/{w}").exists()
                     and "Z" not in Path(f"/proc/{w}/stat").read_text().rsplit(")", 1)[1].split()[:1]]
        assert not alive
    finally:
        if p.poll() is None:
            p.kill()


def test_sigterm_one_line_status_143(tmp_path):
    """SIGTERM (a batch system's stop) while the command waits on its input:
    one line, status 143 (it printed nothing and died at once)."""
    status, err = _interrupt_reading_its_config(tmp_path, signal.SIGTERM)
    assert status == 143, err
    assert err.strip().splitlines() == ["planck-bayes: terminated"]


@pytest.mark.slow
def test_sigterm_while_sampling_stops_at_a_checkpoint(tmp_path):
    """SIGTERM while emcee runs: taken as Ctrl-C (the chain saved at its next
    checkpoint), one line, status 143, the lock removed, the chain file kept."""
    assert main(["simulate", "--start", "2008-09-15", "--rings", "1500", "-o",
                 str(tmp_path / "m.ecsv")]) == 0
    chains = tmp_path / "c"
    status, err = _interrupt(["sample", tmp_path / "m.ecsv", "--chains-dir", chains,
                              "--no-progress"], lambda: (chains / "m.h5").exists(), tmp_path,
                             signal.SIGTERM)
    assert status == 143, err
    assert err.strip().splitlines() == ["planck-bayes: terminated"]
    assert not (chains / ".m.lock").exists() and (chains / "m.h5").exists()


def test_ctrl_c_while_the_modules_load_is_one_line():
    """A Ctrl-C that lands while numpy and astropy load (before main runs):
    one line and status 130, no import traceback."""
    script = ("import builtins, sys\n"
              "real = builtins.__import__\n"
              "def slow(name, *a, **k):\n"
              "    if name == 'numpy':\n"
              "        raise KeyboardInterrupt\n"
              "    return real(name, *a, **k)\n"
              "builtins.__import__ = slow\n"
              "from planck_bayes._entry import main\n"
              "sys.exit(main(['transits']))\n")
    env = dict(os.environ, PYTHONPATH=ROOT)
    res = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env,
                         timeout=120)
    assert res.returncode == 130
    assert res.stderr.strip().splitlines() == ["planck-bayes: interrupted"]


def test_metadata_of_fewer_rings_than_the_detections_refused(sim, tmp_path, capsys):
    def fewer(d):
        d.meta["config"]["mission"]["n_rings"] = 100  # of the fixture's 200

    bad = variant(sim, tmp_path, "m", detections=fewer)
    refused(capsys, ["lsq", bad], "column ring", "beyond the mission's 100 rings")


def test_a_truth_file_cut_short_refused(sim, tmp_path, capsys):
    bad = variant(sim, tmp_path, "t", truth=lambda t: t.remove_rows(slice(117, None)))  # of 200
    refused(capsys, ["lsq", bad], "t.truth.ecsv", "rows = 117", "cut short")


@pytest.mark.slow
def test_a_second_ctrl_c_while_sampling_stops_at_once_in_one_line(tmp_path):
    """Two SIGINTs while emcee runs: the second stops at once (the running
    chunk lost), in one line, status 130, the lock removed (it printed
    emcee's traceback of the likelihood call)."""
    assert main(["simulate", "--start", "2008-09-15", "--rings", "1500", "-o",
                 str(tmp_path / "m.ecsv")]) == 0
    chains = tmp_path / "c"
    status, err = _interrupt(["sample", tmp_path / "m.ecsv", "--chains-dir", chains,
                              "--no-progress"], lambda: (chains / "m.h5").exists(), tmp_path,
                             twice=True)
    assert status == 130, err
    assert err.strip().splitlines() == ["planck-bayes: interrupted"]
    assert not (chains / ".m.lock").exists()


@pytest.mark.slow
def test_a_failed_run_leaves_no_empty_chains_directory(tmp_path, capsys):
    """A run refused after its lock was taken (the fit refused: circular
    beams on real ones) leaves no chains directory it made (an empty one
    was left)."""
    from pathlib import Path as P

    toml = P(ROOT) / "examples" / "realistic_beams.toml"
    sim = tmp_path / "real.ecsv"
    assert main(["simulate", "--config", str(toml), "--start", "2008-09-15", "--rings", "1500",
                 "-o", str(sim)]) == 0
    chains = tmp_path / "fresh" / "chains"
    capsys.readouterr()
    refused(capsys, ["sample", sim, "--beams", "circular", "--chains-dir", chains,
                     "--max-steps", "40", "--no-progress"], "does not describe the detections")
    assert not chains.exists()
    (tmp_path / "kept").mkdir()  # a directory the user made is kept, empty or not
    refused(capsys, ["sample", sim, "--beams", "circular", "--chains-dir", tmp_path / "kept",
                     "--max-steps", "40", "--no-progress"], "does not describe the detections")
    assert (tmp_path / "kept").is_dir()


# --- read-only outputs, as a user who cannot write them -----------------------------------------
# Root writes through any mode, so these run the command as the unprivileged
# user "nobody" (setpriv), in a directory that user owns.

NOBODY = 65534


@pytest.fixture
def nobody_dir():
    """A fresh directory owned by "nobody", and the environment to run as it."""
    import tempfile

    if os.geteuid() != 0 or shutil.which("setpriv") is None:
        pytest.skip("needs root and setpriv to run a command as an unprivileged user")
    d = Path(tempfile.mkdtemp(prefix="planck_bayes_nobody."))
    os.chmod(d, 0o755)
    os.chown(d, NOBODY, NOBODY)
    for sub in (".mpl", ".cache", ".config"):
        (d / sub).mkdir()
        os.chown(d / sub, NOBODY, NOBODY)
    env = dict(os.environ, HOME=str(d), MPLCONFIGDIR=str(d / ".mpl"), XDG_CACHE_HOME=str(d / ".cache"),
               XDG_CONFIG_HOME=str(d / ".config"), PYTHONDONTWRITEBYTECODE="1")
    probe = _as_nobody(["-c", "import planck_bayes"], d, env, module=False)
    if probe.returncode != 0:
        shutil.rmtree(d)
        pytest.skip(f"'nobody' cannot import the package here: {probe.stderr.strip()[-200:]}")
    yield d, env
    shutil.rmtree(d)


def _as_nobody(args, cwd, env, *, module=True):
    cmd = ["setpriv", f"--reuid={NOBODY}", f"--regid={NOBODY}", "--clear-groups", sys.executable]
    cmd += ["-m", "planck_bayes", *map(str, args)] if module else list(args)
    return subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=600)


def _give(path, mode):
    os.chown(path, NOBODY, NOBODY)
    os.chmod(path, mode)


def _sim_for_nobody(sim, d):
    """The module's simulation copied where "nobody" can read it."""
    for name in ("s.ecsv", "s.rings.ecsv", "s.truth.ecsv"):
        shutil.copy(sim.with_name(name), d / name)
        _give(d / name, 0o644)
    return d / "s.ecsv"


def _one_line(r, *needles):
    assert r.returncode == 2, (r.returncode, r.stderr[-2000:])
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("planck-bayes: error: "), r.stderr
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])


@pytest.mark.parametrize("existing", ["realisations.jsonl", "summary.md", "ecdf.png"])
def test_validate_refuses_a_read_only_output_before_the_work(nobody_dir, existing):
    d, env = nobody_dir
    out = d / "v"
    out.mkdir()
    _give(out, 0o755)
    (out / existing).write_text("kept\n")
    _give(out / existing, 0o444)
    r = _as_nobody(["validate", "--output-dir", out, "--realisations", "2", "--rings", "1500",
                    "--start", "2008-09-15", "--method", "laplace", "--no-progress"], d, env)
    _one_line(r, "--output-dir", existing, "is read-only")
    assert (out / existing).read_text() == "kept\n"
    assert sorted(p.name for p in out.iterdir()) == [existing]  # nothing else was written


def test_sample_refuses_a_read_only_chain_before_the_work(nobody_dir, sim):
    d, env = nobody_dir
    chains = d / "c"
    chains.mkdir()
    _give(chains, 0o755)
    (chains / "s.nc").write_bytes(b"old")
    _give(chains / "s.nc", 0o444)
    r = _as_nobody(["sample", _sim_for_nobody(sim, d), "--chains-dir", chains, "--run", "s",
                    "--max-steps", "20",
                    "--no-progress"], d, env)
    _one_line(r, "--run", "s.nc", "is read-only")
    assert (chains / "s.nc").read_bytes() == b"old" and not (chains / "s.h5").exists()


@pytest.mark.parametrize("command", [["simulate", "--rings", "50", "-o", "{dir}/out.ecsv"],
                                     ["forecast", "--output-dir", "{dir}"],
                                     ["sample", "{sim}", "--chains-dir", "{dir}"]])
def test_read_only_directory_refused_before_the_work(nobody_dir, sim, command):
    """The case test_unwritable_* skip as root, run as a user the mode binds."""
    d, env = nobody_dir
    ro = d / "ro"
    ro.mkdir()
    _give(ro, 0o555)
    argv = [a.format(dir=ro, sim=_sim_for_nobody(sim, d)) for a in command]
    r = _as_nobody(argv, d, env)
    _one_line(r, "cannot write in", str(ro))
    assert list(ro.iterdir()) == []
