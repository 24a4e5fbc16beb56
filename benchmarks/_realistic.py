"""examples/realistic.toml for the benchmarks: the whole file, or its real
beams alone.

The beam benchmarks (docs/robustness.md's tables and headline,
bench_likelihood.py's extended rows) are measured with the file's
``[beams]`` and ``[priors.beams]`` only; the file also switches the
pointing noise (``[noise]``, the noise keys of ``[priors]``) and a
non-linear drift (``[drift]``, ``[truth] drift_arcsec``) on in the same
file. :func:`realistic_beams` gives those benchmarks the instrument they
were measured with; :func:`realistic` the whole file.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from planck_bayes.config import (Config, DriftConfig, NoiseConfig, PriorsConfig,
                                         load_config)

REALISTIC = Path(__file__).resolve().parents[1] / "examples" / "realistic.toml"

__all__ = ["REALISTIC", "realistic", "realistic_beams", "beams_only"]


def realistic() -> Config:
    """The whole of examples/realistic.toml: beams, pointing noise and drift."""
    return load_config(REALISTIC)


def beams_only(config: Config) -> Config:
    """``config``'s ``[beams]`` and ``[priors.beams]``, with ``[noise]``,
    ``[drift]``, ``[truth] drift_arcsec`` and the rest of ``[priors]`` (the
    widths' hyperparameters, ring gain, amplitude floor, drift prior) at
    their defaults; every other section as in ``config``."""
    return replace(config, noise=NoiseConfig(), drift=DriftConfig(),
                   truth=replace(config.truth, drift_arcsec=Config().truth.drift_arcsec),
                   priors=replace(PriorsConfig(), beams=config.priors.beams))


def realistic_beams() -> Config:
    """examples/realistic.toml's real beams alone (:func:`beams_only`)."""
    return beams_only(realistic())
