"""The Bayesian side: the stand-in of the forward model, the ring-noise
operator, the posterior and its priors, sampling, inference data and plots
(its validation and forecast are studies: planck_bayes/studies/)."""
