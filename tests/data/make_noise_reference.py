"""Records the outputs of :class:`~planck_bayes.bayes.noise.RingNoise`'s
public methods on the problems of tests/_noise_cases.py, into
tests/data/noise_reference.npz, which tests/test_noise_reference.py
checks the operator against.

    python tests/data/make_noise_reference.py COMMIT

COMMIT names the code it ran (stored with the values). The record in the
repository was made at commit 789387a, before the operator was split into
the modules of planck_bayes/bayes/noise/.
"""

import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path[:0] = [str(HERE.parents[1]), str(HERE.parent)]

from _noise_cases import CASES, build, outputs  # noqa: E402


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    record = {"commit": np.array(argv[0] if argv else "unknown")}
    for name in CASES:
        for key, value in outputs(*build(name)).items():
            record[f"{name}/{key}"] = np.asarray(value)
    np.savez_compressed(HERE / "noise_reference.npz", **record)
    print(f"wrote {HERE / 'noise_reference.npz'}: {len(record) - 1} arrays", file=sys.stderr)


if __name__ == "__main__":
    main()
