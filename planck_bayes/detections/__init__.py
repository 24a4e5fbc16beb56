"""Detection lists: reading and checking files, and the observations an
estimator takes (a detection list joined with its ring table)."""
