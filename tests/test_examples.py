"""The examples run (with small arguments) and say what they claim."""

import runpy
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _load(name):
    sys.path.insert(0, str(EXAMPLES))
    try:
        return runpy.run_path(str(EXAMPLES / f"{name}.py"), run_name="example")
    finally:
        sys.path.remove(str(EXAMPLES))


@pytest.mark.slow
def test_sample_posterior_and_corner(tmp_path, capsys):
    run = _load("sample_posterior")["main"](["--max-steps", "500", "--out", str(tmp_path)])
    assert (tmp_path / "example.h5").exists() and (tmp_path / "example.nc").exists()
    rows = {r["parameter"]: r for r in run.summary()}
    assert set(rows) >= {"psi_ref0", "dy[217-1]", "dx[LFI-27M]"}
    # the truth within 5 posterior sd for the globals
    for name in ("psi_ref0", "psi_ref1", "alpha_frp0", "alpha_frp1", "rho0", "rho1"):
        r = rows[name]
        assert abs(r["mean"] - r["truth"]) < 5 * r["sd"], name
    _load("corner_diagnostics")["main"]([str(tmp_path / "example.nc")])
    assert (tmp_path / "example_corner.png").read_bytes()[:4] == b"\x89PNG"
    assert (tmp_path / "example_trace.png").exists()
    assert "r_hat" in capsys.readouterr().out


@pytest.mark.slow
def test_validate_uncertainties_passes_and_its_control_fails(capsys):
    """The example's small validation (Laplace, short mission) passes; the
    independent-detections posterior fails it."""
    ok = _load("validate_uncertainties")["main"](["--realisations", "20", "--workers", "1"])
    assert ok["passed"], ok["joint"]
    bad = _load("validate_uncertainties")["main"](
        ["--realisations", "8", "--independent", "--workers", "1"])
    assert not bad["passed"] and bad["joint"]["ratio"] > 5
    assert "Verdict" in capsys.readouterr().out
