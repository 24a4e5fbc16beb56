"""planck_bayes: geometric calibration of a spinning CMB satellite from
planet transits (Harrison & van Leeuwen), by the paper's least squares and
by Bayesian inference."""

__version__ = "0.1.0"
