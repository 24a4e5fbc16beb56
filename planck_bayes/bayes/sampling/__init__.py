"""The one emcee driver (driver.py), the chain file, the InferenceData and the
plots of a run."""
