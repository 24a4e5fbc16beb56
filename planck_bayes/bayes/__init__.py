"""The Bayesian side: the stand-in of the forward model, the ring-noise
operator, the posterior and its priors, sampling, inference data,
validation and plots."""
