"""How the posterior models the detections: one options object.

:class:`PosteriorOptions` holds every choice of the model that is not the
data (the observations) or the point the stand-in is expanded about (the
reference): which offsets are sampled, the priors, the ring errors and
their widths, the amplitudes, the gauge, the beams and their nuisances, the
drift model, the amplitude floor and the ring gain. Angles are in arcsec,
as everywhere at the package's edge; fractions are fractions.
:class:`~planck_bayes.bayes.posterior.density.Posterior` takes one (or its fields
as keywords, over the defaults) and keeps it as ``options``: rebuilding a
posterior elsewhere (:meth:`~planck_bayes.bayes.posterior.density.Posterior.recentred`)
is ``Posterior(obs, post.options, reference=...)``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from planck_bayes.errors import InputError

__all__ = ["PosteriorOptions", "GAUGES"]

GAUGES = ("auto", "on", "off")
"""The gauge prior: "auto" applies it when every detector is sampled."""


@dataclass(frozen=True, eq=False)
class PosteriorOptions:
    """The posterior's model options.

    Parameters
    ----------
    detectors : sequence of str
        Detectors whose offsets are sampled (may be empty).
    priors : Priors or PriorsConfig, optional
        Prior widths (anything with ``global_sd_arcsec``,
        ``offset_sd_arcsec``, ``gauge_sd_arcsec``); default
        :class:`~planck_bayes.bayes.model.priors.Priors`.
    ring_errors : bool
        Marginalise the ring-common star-tracker and nutation errors.
    model_diameter : bool
        Each ring's disc of the planet (True) or the transit's mean.
    use_amplitudes : bool
        Include the amplitudes (the cross-scan information).
    gauge : {"auto", "on", "off"}
        The gauge prior (:mod:`planck_bayes.bayes.model.priors`).
    sigma_star_tracker_arcsec, sigma_nutation_arcsec : float, optional
        Ring-error widths [arcsec]; default the observations' (the
        mission's ``[noise]``).
    star_tracker_corr : (float, float), optional
        The correlated star tracker: stationary sd per coordinate [arcsec]
        and correlation length [rings]; None or a zero sd: none.
    amplitude_floor : float
        Fractional amplitude floor ``f``: amplitude error sd
        ``hypot(sigma_A, f |A|)`` (0: none).
    ring_gain : float
        Prior sd of a fractional gain common to each ring's amplitudes
        (0: none).
    amplitude_iterations : int
        Refits of the groups' peak amplitudes with the ring errors
        marginalised (0: the white-noise fit).
    beams : Beams, optional
        The instrument's nominal beams (the extended model); default
        circular Gaussians of the table's FWHM.
    beam_priors : BeamPriorsConfig, optional
        Their uncertainty, as nuisances; used with ``beams``.
    drift : DriftModel, optional
        The drift model (default, or linear: the paper's eq. 1).

    Raises
    ------
    InputError
        An unknown gauge, a negative floor or gain, a correlated star
        tracker with a negative sd or a non-positive length, a repeated
        detector.
    """

    detectors: tuple = ()
    priors: object = None
    ring_errors: bool = True
    model_diameter: bool = True
    use_amplitudes: bool = True
    gauge: str = "auto"
    sigma_star_tracker_arcsec: float | None = None
    sigma_nutation_arcsec: float | None = None
    star_tracker_corr: tuple | None = None
    amplitude_floor: float = 0.0
    ring_gain: float = 0.0
    amplitude_iterations: int = 2
    beams: object = None
    beam_priors: object = None
    drift: object = None

    def __post_init__(self):
        detectors = tuple(str(d) for d in self.detectors)
        object.__setattr__(self, "detectors", detectors)
        if len(set(detectors)) != len(detectors):
            raise InputError("detectors", list(detectors), "repeated detector")
        if self.gauge not in GAUGES:
            raise InputError("gauge", self.gauge, "must be 'auto', 'on' or 'off'")
        for name in ("amplitude_floor", "ring_gain"):
            if not getattr(self, name) >= 0:
                raise InputError(name, getattr(self, name), "must be >= 0")
        for name in ("sigma_star_tracker_arcsec", "sigma_nutation_arcsec"):
            value = getattr(self, name)
            if value is not None and not value >= 0:
                raise InputError(name, value, "must be >= 0 arcsec")
        corr = self.star_tracker_corr
        if corr is not None:
            if len(corr) != 2 or not (corr[0] >= 0 and corr[1] > 0):
                raise InputError("star_tracker_corr", tuple(corr),
                                 "(sd [arcsec] >= 0, correlation length [rings] > 0)")
            object.__setattr__(self, "star_tracker_corr", (float(corr[0]), float(corr[1])))

    def replace(self, **changes) -> "PosteriorOptions":
        """A copy with ``changes`` (field names; a wrong one is a TypeError)."""
        return dataclasses.replace(self, **changes)

    @property
    def fields(self) -> dict:
        """The options as a dict (the chain identity's record of the model)."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
