"""The stand-in of the forward model the posterior evaluates, its priors, the gauge
and the posterior's options."""
