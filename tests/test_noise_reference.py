"""The ring-noise operator's public methods against the values recorded in
tests/data/noise_reference.npz (tests/data/make_noise_reference.py, at the
commit it states) on the problems of tests/_noise_cases.py: every path --
white noise alone, ring nuisances, phases only, the amplitude projection,
the Gaussian-prior nuisances, the AR(1) coupling cut and joined, the hot
path on and off -- to 1e-10 relative (exact for the integers, the flags and
the seeded draws' shapes)."""

from pathlib import Path

import numpy as np
import pytest

from _noise_cases import CASES, build, outputs

REFERENCE = np.load(Path(__file__).parent / "data" / "noise_reference.npz")
RTOL = 1e-10


@pytest.mark.parametrize("name", list(CASES))
def test_public_methods_as_recorded(name):
    got = outputs(*build(name))
    keys = sorted(k.split("/", 1)[1] for k in REFERENCE.files if k.startswith(name + "/"))
    assert sorted(got) == keys
    for key in keys:
        ref, new = REFERENCE[f"{name}/{key}"], got[key]
        if ref.dtype.kind == "U":
            if str(ref).startswith("raises"):  # an error then: an error now
                assert isinstance(new, str) and new.startswith("raises"), key
            else:
                assert str(new) == str(ref), key
            continue
        new = np.asarray(new)
        assert new.shape == ref.shape, key
        if ref.dtype.kind in "biu":
            assert np.array_equal(new, ref), key
        else:
            scale = np.max(np.abs(ref)) if ref.size else 0.0
            err = np.max(np.abs(new - ref)) if ref.size else 0.0
            assert err <= RTOL * scale, (key, err / scale)
