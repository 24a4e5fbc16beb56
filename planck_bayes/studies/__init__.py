"""Studies: many truths simulated and the estimators run on each -- the
paper's Monte Carlo, Tables 2-5 and Figures 2-3, the simulation-based
calibration (validate, SBC, coverage), the forecast, and a run's posterior
against least squares."""
